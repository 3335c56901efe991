"""What the generated scenes know about each frame, aligned with the frames and crops a run sees.

Generated sequences hold ``atloc_annotations.npz`` (distractor masks at
render size, light level, glare; ``docs/synthetic.md``). Real datasets have
none: ``sequence_annotations`` returns None and the analyses say so.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np

from atloc.data.image_store import resized_shape
from atloc.data.index import ANNOTATIONS_FILE
from atloc.data.synth.annotations import load_annotations
from atloc.data.transforms import crop_origin
from atloc.errors import AtLocError
from explain.cache import SequenceRef

log = logging.getLogger(__name__)

#: Per-frame annotation values the analyses tabulate (those a scene has).
FRAME_COLUMNS = ("distractor_fraction", "distractor_count", "light_level", "exposure", "glare_strength", "daylight")


@dataclass
class SequenceAnnotations:
    """A sequence's annotations in the order of its frames (N of them)."""

    values: dict[str, np.ndarray]  # FRAME_COLUMNS present, each (N,)
    masks: np.ndarray  # (N, H, W) bool at render size

    def crop_masks(self, resize: int, crop: int, rows: np.ndarray | None = None) -> np.ndarray:
        """Distractor masks on the network's input: (N, crop, crop) float32 in [0, 1] (``rows``: those frames only).

        The same geometry as the test-time images (short side resized to
        ``resize`` with area averaging, then the centre crop), so a value is
        the share of that input pixel the distractors cover.
        """
        masks = self.masks if rows is None else self.masks[np.asarray(rows, dtype=np.int64)]
        n, h, w = masks.shape
        nh, nw = resized_shape(h, w, resize)
        top, left = crop_origin(nh, nw, crop, train=False)
        out = np.empty((n, crop, crop), np.float32)
        interp = cv2.INTER_AREA if nh < h else cv2.INTER_LINEAR
        for i in range(n):
            m = cv2.resize(masks[i].astype(np.float32), (nw, nh), interpolation=interp)
            out[i] = m[top:top + crop, left:left + crop]
        return np.clip(out, 0.0, 1.0)


def sequence_annotations(ref: SequenceRef) -> SequenceAnnotations | None:
    """The annotations of ``ref``'s frames, or None when its dataset has none (real data)."""
    seq_dir = ref.index.scene_dir / ref.name
    if not (seq_dir / ANNOTATIONS_FILE).is_file():
        return None
    raw = load_annotations(seq_dir)
    frame_ids = ref.index.sequences[0].frame_ids
    row_of = {int(f): i for i, f in enumerate(raw["frame_ids"])}
    missing = [int(f) for f in frame_ids if int(f) not in row_of]
    if missing:
        raise AtLocError(f"{seq_dir / ANNOTATIONS_FILE}: no annotation for frame {missing[0]} "
                         f"({len(missing)} of {len(frame_ids)} frames missing)")
    rows = np.array([row_of[int(f)] for f in frame_ids])
    values = {k: raw[k][rows] for k in FRAME_COLUMNS if k in raw}
    return SequenceAnnotations(values, raw["distractor_mask"][rows])


def no_annotations_message(ref: SequenceRef) -> str:
    """What to say when a sequence has no annotations (real datasets)."""
    return (f"{ref.label}: no {ANNOTATIONS_FILE} (only generated scenes have distractor and light "
            f"annotations); skipping what needs them")
