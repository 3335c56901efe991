"""The features of a whole split of a run: its sequences' cached forward passes (``explain.cache``), concatenated.

The analyses that compare frames across a split (``explain.embeddings``,
``explain.neighbours``, ``explain.retrieval``) read one ``SplitFeatures``:
the features of every frame with its true pose, the model's own error and
where the frame comes from (sequence, row, frame id).

    data = split_features(run, "train", "attended")
    data.features.shape, data.labels
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from atloc.errors import AtLocError
from atloc.runs import Run
from explain.cache import FEATURE_KINDS, SequenceRef, sequence_features, split_sequences
from explain.cache_key import cache_key

SPLITS = ("test", "train")


def check_feature(feature: str) -> str:
    if feature not in FEATURE_KINDS:
        raise AtLocError(f"feature {feature!r} does not exist; features: {', '.join(FEATURE_KINDS)}")
    return feature


def check_split(split: str) -> str:
    if split not in SPLITS:
        raise AtLocError(f"split {split!r} does not exist; splits: {', '.join(SPLITS)}")
    return split


@dataclass
class SplitFeatures:
    """The cached features of a split of one run, sequences concatenated (N frames in all)."""

    run: Run
    split: str
    feature: str
    refs: list[SequenceRef]
    features: np.ndarray  # (N, D) float32
    t_true: np.ndarray  # (N, 3) metres
    q_true: np.ndarray  # (N, 4) (w, x, y, z)
    t_error_m: np.ndarray  # (N,) the model's own regression error
    r_error_deg: np.ndarray  # (N,)
    frame_ids: np.ndarray  # (N,) int64 timestamps / frame numbers
    frame: np.ndarray  # (N,) int64 row of the frame in its sequence
    sequence: np.ndarray  # (N,) int64 index into ``refs``

    def __len__(self) -> int:
        return len(self.features)

    @property
    def labels(self) -> list[str]:
        return [r.label for r in self.refs]

    def key(self) -> list[dict]:
        """What the split's frames are (each sequence's ``explain.cache_key.cache_key``): part of every cache key."""
        return [cache_key(r) for r in self.refs]


def split_features(run: Run, split: str = "test", feature: str = "attended", progress: bool = False
                   ) -> SplitFeatures:
    """The cached forward pass of every sequence of ``split`` (computed on first use), concatenated."""
    check_split(split)
    check_feature(feature)
    parts = [sequence_features(run, name, progress=progress) for name in split_sequences(run, split)]
    if not parts:
        raise AtLocError(f"{run.dir.path}: the {split} split has no sequences")
    cat = lambda name: np.concatenate([getattr(p, name) for p in parts])  # noqa: E731
    return SplitFeatures(
        run=run, split=split, feature=feature, refs=[p.ref for p in parts],
        features=np.concatenate([p.feature(feature) for p in parts]).astype(np.float32, copy=False),
        t_true=cat("t_true"), q_true=cat("q_true"), t_error_m=cat("t_error_m"), r_error_deg=cat("r_error_deg"),
        frame_ids=cat("frame_ids").astype(np.int64),
        frame=np.concatenate([np.arange(len(p), dtype=np.int64) for p in parts]),
        sequence=np.concatenate([np.full(len(p), i, dtype=np.int64) for i, p in enumerate(parts)]))
