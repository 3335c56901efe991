"""Translation normalisation statistics, and the summary behind ``atloc data inspect``.

RobotCar translations are normalised with the mean and population std of
the training split (docs/design.md §4) and the statistics are stored with the run;
7-Scenes uses mean 0, std 1 (``PoseStats.identity()``).

An axis whose std is below ``MIN_STD`` metres (a trajectory at constant
altitude, a single frame), or below ``FLAT_RATIO`` of the largest axis' std
(millimetres of altitude jitter on a 100 m loop), would turn into
unlearnable unit-variance noise or inf once normalised; that axis gets std
1 instead, so normalising it only subtracts the mean. (What this gives on
the real RobotCar LOOP files: docs/data.md.)
"""

from __future__ import annotations

import json
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from atloc.data.index import DatasetIndex
from atloc.data.pseudo_gt import fit_frames
from atloc.data.readers import ground_truth_choices, open_index
from atloc.errors import DatasetError
from atloc.fileio import write_json_atomic

MIN_STD = 1e-6  # metres
#: An axis whose std is below this fraction of the largest axis' std is treated as flat.
FLAT_RATIO = 1e-3


@dataclass
class PoseStats:
    """Mean and std of positions, each (3,) float64 metres; std is never below ``MIN_STD``.

    Examples:
        An axis with (almost) no spread gets std 1, so normalising it only subtracts the mean:

        >>> stats = PoseStats([10.0, 20.0, 0.5], [40.0, 30.0, 0.001])  # 1 mm of altitude jitter
        >>> stats.t_std.tolist()
        [40.0, 30.0, 1.0]
    """

    t_mean: np.ndarray
    t_std: np.ndarray

    def __post_init__(self) -> None:
        self.t_mean = np.asarray(self.t_mean, dtype=np.float64).reshape(-1)
        self.t_std = np.asarray(self.t_std, dtype=np.float64).reshape(-1)
        if self.t_mean.shape != (3,) or self.t_std.shape != (3,):
            raise DatasetError(f"pose statistics need 3 values each, got {self.t_mean.size} and {self.t_std.size}")
        if not (np.isfinite(self.t_mean).all() and np.isfinite(self.t_std).all()):
            raise DatasetError("pose statistics contain NaN or inf")
        if (self.t_std < 0).any():
            raise DatasetError(f"negative std in pose statistics: {self.t_std.tolist()}")
        flat = (self.t_std < MIN_STD) | (self.t_std < FLAT_RATIO * self.t_std.max())
        self.t_std = np.where(flat, 1.0, self.t_std)

    @classmethod
    def from_index(cls, index: DatasetIndex) -> "PoseStats":
        """Mean and population std (ddof 0) over all frames of ``index``."""
        t = index.positions.astype(np.float64)
        if len(t) == 0:
            raise DatasetError("cannot compute pose statistics of an empty index", index.scene_dir)
        return cls(t.mean(axis=0), t.std(axis=0))

    @classmethod
    def identity(cls) -> "PoseStats":
        """Mean 0, std 1: no normalisation (7-Scenes).

        Examples:
            >>> PoseStats.identity().normalize(np.array([1.0, -2.0, 3.0])).tolist()
            [1.0, -2.0, 3.0]
        """
        return cls(np.zeros(3), np.ones(3))

    def normalize(self, t: Any) -> Any:
        """``(t - mean) / std``. (..., 3) NumPy array or torch tensor -> same kind, same dtype for tensors.

        Args:
            t: positions in metres, shape (..., 3).

        Returns:
            the normalised positions, shape (..., 3): float64 for NumPy, the tensor's dtype (float32 for an
            integer tensor) and device for torch.

        Examples:
            >>> stats = PoseStats([10.0, 20.0, 0.0], [2.0, 4.0, 1.0])
            >>> stats.normalize(np.array([[10.0, 20.0, 0.0], [12.0, 16.0, 1.0]])).tolist()
            [[0.0, 0.0, 0.0], [1.0, -1.0, 1.0]]
            >>> import torch
            >>> stats.normalize(torch.tensor([12.0, 16.0, 1.0], dtype=torch.float16)).dtype
            torch.float16
        """
        mean, std = self._like(t)
        return (t - mean) / std

    def denormalize(self, t: Any) -> Any:
        """``t * std + mean``, the inverse of ``normalize``. (..., 3) -> (..., 3).

        Args:
            t: normalised positions, shape (..., 3), NumPy or torch.

        Returns:
            positions in metres, shape (..., 3), the same kind.

        Examples:
            >>> stats = PoseStats([10.0, 20.0, 0.0], [2.0, 4.0, 1.0])
            >>> t = np.array([[3.5, -1.25, 7.0]])
            >>> stats.denormalize(stats.normalize(t)).tolist()  # the positions back
            [[3.5, -1.25, 7.0]]
        """
        mean, std = self._like(t)
        return t * std + mean

    def _like(self, t: Any) -> tuple[Any, Any]:
        # torch is imported by whoever made a tensor; reading pose files (atloc data) never needs it
        torch = sys.modules.get("torch")
        if torch is not None and isinstance(t, torch.Tensor):
            dtype = t.dtype if t.is_floating_point() else torch.float32
            return (torch.as_tensor(self.t_mean, dtype=dtype, device=t.device),
                    torch.as_tensor(self.t_std, dtype=dtype, device=t.device))
        return self.t_mean, self.t_std

    def to_dict(self) -> dict[str, list[float]]:
        return {"t_mean": self.t_mean.tolist(), "t_std": self.t_std.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "PoseStats":
        """The statistics ``to_dict`` wrote (a run's stats.json); DatasetError for anything else.

        Examples:
            >>> d = PoseStats([10.0, 20.0, 0.0], [2.0, 4.0, 1.0]).to_dict()
            >>> d
            {'t_mean': [10.0, 20.0, 0.0], 't_std': [2.0, 4.0, 1.0]}
            >>> PoseStats.from_dict(d).t_std.tolist()
            [2.0, 4.0, 1.0]
            >>> PoseStats.from_dict({"t_mean": [0.0, 0.0]})
            Traceback (most recent call last):
            ...
            atloc.errors.DatasetError: not pose statistics (KeyError: 't_std')
        """
        try:
            return cls(d["t_mean"], d["t_std"])
        except (KeyError, TypeError, ValueError) as exc:
            raise DatasetError(f"not pose statistics ({type(exc).__name__}: {exc})") from None

    def save(self, path: Path) -> Path:
        """Write JSON atomically (temp file in the same folder, then ``os.replace``)."""
        return write_json_atomic(path, self.to_dict())

    @classmethod
    def load(cls, path: Path) -> "PoseStats":
        path = Path(path)
        if not path.is_file():
            raise DatasetError("pose statistics file not found", path)
        try:
            return cls.from_dict(json.loads(path.read_text()))
        except json.JSONDecodeError as exc:
            raise DatasetError(f"not valid JSON ({exc.msg}, line {exc.lineno})", path) from None
        except DatasetError as exc:
            raise DatasetError(str(exc), path) from None


# ---------------------------------------------------------------- inspect


def summarize(index: DatasetIndex, requested: list[str] | None = None) -> dict[str, Any]:
    """A JSON-ready summary of an index: frames per sequence, translation statistics, extent."""
    stats = PoseStats.from_index(index)
    t = index.positions
    raw_std = t.std(axis=0)  # as measured, before the MIN_STD guard
    out: dict[str, Any] = {
        "dataset": index.kind,
        "root": str(index.root),
        "scene": index.scene,
        "split": index.split,
        "frames": len(index),
        "dropped": index.dropped,
        "sequences": [{"name": s.name, "frames": len(s), "dropped": s.dropped} for s in index.sequences],
        "t_mean": stats.t_mean.tolist(),
        "t_std": raw_std.tolist(),
        "t_min": t.min(axis=0).tolist(),
        "t_max": t.max(axis=0).tolist(),
        "extent_m": float(np.linalg.norm(t.max(axis=0) - t.min(axis=0))),
        "path_length_m": float(sum(np.linalg.norm(np.diff(s.poses[:, :3, 3], axis=0), axis=1).sum()
                                   for s in index.sequences)),
        "intrinsics": asdict(index.intrinsics),
        "aliases": dict(index.aliases),
    }
    if requested:
        out["requested"] = list(requested)
    return out


def main(
    dataset: str,
    root: Path,
    scene: str | None = None,
    split: str = "train",
    sequences: list[str] | None = None,
    **options: Any,
) -> dict[str, Any]:
    """``atloc data inspect``: read a split from pose files alone and summarise it.

    With a ``ground_truth`` other than the format's own (``atloc.data.readers.ground_truth_choices``) read from
    ``pseudo_gt``, the summary names it and adds ``frame_fit``: how its poses map onto the format's default ones
    over the split's frames (``atloc.data.pseudo_gt.fit_frames``).
    """
    index = open_index(dataset, Path(root), scene, split, sequences, require_images=False, **options)
    out = summarize(index, sequences)
    default = ground_truth_choices(dataset)[0]
    out["ground_truth"] = options.get("ground_truth") or default
    if options.get("pseudo_gt") is not None:
        out["pseudo_gt"] = str(Path(options["pseudo_gt"]).absolute())
        own = {k: v for k, v in options.items() if k not in ("ground_truth", "pseudo_gt")}
        plain = open_index(dataset, Path(root), scene, split, sequences, require_images=False, **own)
        out["frame_fit"] = fit_frames(plain, index, default, out["ground_truth"]).as_dict()
    return out
