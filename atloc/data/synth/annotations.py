"""Per-frame annotations of a generated sequence: ``<seq>/atloc_annotations.npz``.

What the renderer knows and a reader of the real format cannot: where the
distractors are, how bright the light was, where the glare sat. The keys are
documented in ``docs/synthetic.md``; ``load_annotations`` unpacks the masks.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from atloc.data.index import ANNOTATIONS_FILE
from atloc.data.synth.light import FrameLight
from atloc.errors import DatasetError, first_line
from atloc.fileio import atomic_path

#: Keys every annotation file holds (more may follow in later versions).
REQUIRED_KEYS = ("frame_ids", "poses", "cam_to_world", "K", "distractor_fraction", "distractor_mask",
                 "mask_shape", "distractor_count", "light_level", "ambient", "exposure", "glare_strength",
                 "glare_xy")
#: The per-frame values a renderer records (``frame_record``), in the order they are stored, with their types;
#: ``daylight`` only for scenes that have it (indoor).
FRAME_VALUES = {"distractor_fraction": np.float32, "distractor_count": np.int64, "light_level": np.float32,
                "ambient": np.float32, "exposure": np.float32, "daylight": np.float32, "glare_strength": np.float32,
                "glare_xy": np.float32}


def frame_record(owner: np.ndarray, light: FrameLight, glare: float, glare_xy: np.ndarray, **more: float) -> dict:
    """What one rendered frame adds to its sequence's annotations.

    ``owner`` (H, W) is the distractor id of each pixel, -1 where none; the
    record holds the frame's mask (``mask``) and its ``FRAME_VALUES``
    (``more``: those a scene adds, e.g. ``daylight``).
    """
    mask = owner >= 0
    return dict(mask=mask, distractor_fraction=float(mask.mean()), distractor_count=len(np.unique(owner[mask])),
                light_level=light.level, ambient=light.ambient, exposure=light.exposure, glare_strength=glare,
                glare_xy=glare_xy, **more)


def stack_records(records: list[dict]) -> dict[str, np.ndarray]:
    """A sequence's ``frame_record``s (N of them) as arrays (N, ...), in ``FRAME_VALUES`` order; no masks."""
    return {k: np.array([r[k] for r in records], dtype) for k, dtype in FRAME_VALUES.items() if k in records[0]}


def save_annotations(seq_dir: Path, masks: np.ndarray, **arrays: np.ndarray) -> Path:
    """Write the annotations of one sequence. ``masks``: (N, H, W) bool distractor masks, stored packed.

    The file is written under a temporary name and renamed, so a reader
    never sees half of it.
    """
    masks = np.asarray(masks, bool)
    n, h, w = masks.shape
    packed = np.packbits(masks.reshape(n, h * w), axis=1)
    path = Path(seq_dir) / ANNOTATIONS_FILE
    with atomic_path(path) as tmp:
        np.savez_compressed(tmp, distractor_mask=packed, mask_shape=np.array([h, w], np.int64), **arrays)
    return path


def load_annotations(seq_dir: str | Path) -> dict[str, np.ndarray]:
    """Read ``<seq_dir>/atloc_annotations.npz``; ``distractor_mask`` comes back unpacked as (N, H, W) bool.

    Raises ``DatasetError`` when the file is missing or lacks a key.
    """
    path = Path(seq_dir) / ANNOTATIONS_FILE
    if not path.is_file():
        raise DatasetError("no annotations file (only generated datasets have one)", path)
    if not zipfile.is_zipfile(path):
        raise DatasetError("not an annotations file (not an .npz archive)", path)
    try:
        with np.load(path, allow_pickle=False) as data:
            out = {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:  # truncated, overwritten, not an .npz
        raise DatasetError(f"not a readable annotations file ({first_line(exc)})", path) from None
    missing = [k for k in REQUIRED_KEYS if k not in out]
    if missing:
        raise DatasetError(f"annotations lack keys {missing}", path)
    h, w = (int(x) for x in out["mask_shape"])
    n = len(out["frame_ids"])
    try:
        masks = np.unpackbits(out["distractor_mask"], axis=1, count=h * w).reshape(n, h, w)
    except ValueError:
        raise DatasetError(f"distractor_mask {out['distractor_mask'].shape} does not hold {n} masks of "
                           f"{h}x{w}", path) from None
    out["distractor_mask"] = masks.astype(bool)
    return out
