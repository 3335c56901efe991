"""What the generated scenes know about each frame, aligned with the frames and crops a run sees.

Generated sequences hold ``atloc_annotations.npz`` (distractor masks at
render size, light level, glare; ``docs/synthetic.md``). Real datasets have
none: ``sequence_annotations`` returns None and the analyses say so.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from atloc.data.image_store import resize_to_shape, resized_shape_of
from atloc.data.index import ANNOTATIONS_FILE
from atloc.data.synth.annotations import load_annotations
from atloc.data.synth.light import add_flare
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
    glare_xy: np.ndarray | None = None  # (N, 2) render pixel position of the bright source (NaN: behind the camera)

    def crop_masks(self, resize: int, crop: int, rows: np.ndarray | None = None, preprocess: str = "atloc"
                   ) -> np.ndarray:
        """Distractor masks on the network's input: (N, crop, crop) float32 in [0, 1] (``rows``: those frames only).

        The same geometry as the test-time images (short side resized to
        ``resize`` with area averaging, then the centre crop), so a value is
        the share of that input pixel the distractors cover. ``preprocess``: the run's
        (``DataConfig.preprocess``), which places the crop.
        """
        masks = self.masks if rows is None else self.masks[np.asarray(rows, dtype=np.int64)]
        return crop_maps(masks, resize, crop, preprocess=preprocess)

    def crop_glare(self, resize: int, crop: int, preprocess: str = "atloc") -> np.ndarray | None:
        """The flare strength of what the network sees: (N,) float64, None without glare annotations.

        ``glare_strength`` is the whole render's (it falls off with the
        source's angle to the optical axis); the flare's light is not even
        (a blob at ``glare_xy``, ghosts mirrored through the centre, a veil,
        ``atloc.data.synth.light.add_flare``). Redrawn at unit strength at
        render size and brought to the crop like the masks, the crop's value
        is the strength times the flare's mean over the crop over its mean
        over the render: the strength itself for an even flare, more when
        the blob sits in the crop, less when the crop leaves it out. (Before
        exposure, noise and 8-bit clipping, which the annotations do not undo.)
        """
        if self.glare_xy is None or "glare_strength" not in self.values:
            return None
        strength = self.values["glare_strength"].astype(np.float64)
        _, h, w = self.masks.shape
        out = np.zeros(len(strength))
        for i in np.flatnonzero(strength > 0):
            flare = np.zeros((h, w, 3), np.float32)
            add_flare(flare, self.glare_xy[i].astype(np.float64), 1.0)
            unit = flare.mean(axis=2)
            if unit.mean() > 0:
                out[i] = strength[i] * crop_maps(unit[None], resize, crop, clip=False,
                                                 preprocess=preprocess).mean() / unit.mean()
        return out


def crop_maps(maps: np.ndarray, resize: int, crop: int, clip: bool = True, preprocess: str = "atloc") -> np.ndarray:
    """Per-pixel maps at render size brought to the network's input: (N, H, W) -> (N, crop, crop) float32.

    The test-time images' geometry (``atloc.data.image_store.resize_short_side``:
    short side to ``resize``, area averaging when shrinking, linear when
    growing, then the centre crop); ``clip`` keeps the values in [0, 1] (masks). ``preprocess``
    ``release``: the release's stored size and crop corner (``atloc.data.release``), the values still
    area-averaged (a share of each input pixel, not the image filter's weights).
    """
    n, h, w = maps.shape
    nh, nw = resized_shape_of(preprocess)(h, w, resize)
    top, left = crop_origin(nh, nw, crop, train=False, preprocess=preprocess)
    out = np.empty((n, crop, crop), np.float32)
    for i in range(n):
        m = resize_to_shape(maps[i].astype(np.float32), nh, nw)  # as the images were stored
        out[i] = m[top:top + crop, left:left + crop]
    return np.clip(out, 0.0, 1.0) if clip else out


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
    glare_xy = raw["glare_xy"][rows] if "glare_xy" in raw else None
    return SequenceAnnotations(values, raw["distractor_mask"][rows], glare_xy)


def no_annotations_message(ref: SequenceRef) -> str:
    """What to say when a sequence has no annotations (real datasets)."""
    return (f"{ref.label}: no {ANNOTATIONS_FILE} (only generated scenes have distractor and light "
            f"annotations); skipping what needs them")
