"""Per-frame annotations of a generated sequence: ``<seq>/atloc_annotations.npz``.

What the renderer knows and a reader of the real format cannot: where the
distractors are, how bright the light was, where the glare sat. The keys are
documented in ``docs/synthetic.md``; ``load_annotations`` unpacks the masks.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from atloc.data.index import ANNOTATIONS_FILE
from atloc.errors import DatasetError

#: Keys every annotation file holds (more may follow in later versions).
REQUIRED_KEYS = ("frame_ids", "poses", "cam_to_world", "K", "distractor_fraction", "distractor_mask",
                 "mask_shape", "distractor_count", "light_level", "ambient", "exposure", "glare_strength",
                 "glare_xy")


def save_annotations(seq_dir: Path, masks: np.ndarray, **arrays: np.ndarray) -> Path:
    """Write the annotations of one sequence. ``masks``: (N, H, W) bool distractor masks, stored packed.

    The file is written under a temporary name and renamed, so a reader
    never sees half of it.
    """
    masks = np.asarray(masks, bool)
    n, h, w = masks.shape
    packed = np.packbits(masks.reshape(n, h * w), axis=1)
    path = Path(seq_dir) / ANNOTATIONS_FILE
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, distractor_mask=packed, mask_shape=np.array([h, w], np.int64), **arrays)
    tmp.replace(path)
    return path


def load_annotations(seq_dir: str | Path) -> dict[str, np.ndarray]:
    """Read ``<seq_dir>/atloc_annotations.npz``; ``distractor_mask`` comes back unpacked as (N, H, W) bool.

    Raises ``DatasetError`` when the file is missing or lacks a key.
    """
    path = Path(seq_dir) / ANNOTATIONS_FILE
    if not path.is_file():
        raise DatasetError("no annotations file (only generated datasets have one)", path)
    with np.load(path) as data:
        out = {k: data[k] for k in data.files}
    missing = [k for k in REQUIRED_KEYS if k not in out]
    if missing:
        raise DatasetError(f"annotations lack keys {missing}", path)
    h, w = (int(x) for x in out["mask_shape"])
    n = len(out["frame_ids"])
    out["distractor_mask"] = np.unpackbits(out["distractor_mask"], axis=1, count=h * w).reshape(n, h, w).astype(bool)
    return out
