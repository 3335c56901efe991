"""The run directory and the data a run trains and evaluates on.

A run directory holds everything about one trained model (DESIGN §5)::

    config.json            the TrainConfig it was trained with
    stats.json             translation and image normalisation, training mean position
    checkpoints/last.pt    after every epoch;  checkpoints/best.pt  by validation median position error
    metrics.jsonl          one line per epoch
    metrics.json           from ``atloc eval``: per sequence and overall
    predictions/<seq>.csv  from ``atloc eval``: per frame
    trajectory_<seq>.png   from ``atloc eval``
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from torch import nn
from torch.utils.data import DataLoader

from atloc.data.datasets import TUPLE_OFFSETS, PoseDataset
from atloc.data.image_store import ImageStore
from atloc.data.index import DatasetIndex
from atloc.data.readers import open_index
from atloc.data.stats import PoseStats
from atloc.data.transforms import ColorJitter, ImageStats
from atloc.errors import AtLocError
from atloc.fileio import write_json_atomic
from atloc.models import build_model
from atloc.train.checkpoint import load_checkpoint
from atloc.train.config import TrainConfig

log = logging.getLogger(__name__)

#: Where ``atloc train`` / ``atloc demo`` put the embedded scenes when no dataset is given.
EMBEDDED_ROOT = Path("data/embedded")
EMBEDDED_SCENE = "street"


class RunDir:
    """Paths inside a run directory."""

    def __init__(self, path: Path):
        self.path = Path(path)

    config = property(lambda self: self.path / "config.json")
    stats = property(lambda self: self.path / "stats.json")
    checkpoints = property(lambda self: self.path / "checkpoints")
    last = property(lambda self: self.path / "checkpoints" / "last.pt")
    best = property(lambda self: self.path / "checkpoints" / "best.pt")
    metrics_log = property(lambda self: self.path / "metrics.jsonl")
    metrics = property(lambda self: self.path / "metrics.json")
    predictions = property(lambda self: self.path / "predictions")

    def trajectory_plot(self, sequence: str) -> Path:
        return self.path / f"trajectory_{sequence}.png"

    def checkpoint(self, which: str) -> Path:
        """``best``, ``last`` or a path."""
        if which in ("best", "last"):
            return getattr(self, which)
        return Path(which)

    def ensure_writable(self) -> None:
        """Create the folder, or fail with one line before any work starts."""
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            probe = self.path / f".write-test-{os.getpid()}"
            probe.write_text("")
            probe.unlink()
        except OSError as exc:
            raise AtLocError(f"{self.path}: run directory is not writable ({exc.strerror})") from None

    def read_metrics_log(self) -> list[dict]:
        if not self.metrics_log.is_file():
            return []
        return [json.loads(line) for line in self.metrics_log.read_text().splitlines() if line.strip()]

    def append_metrics(self, row: dict) -> None:
        with self.metrics_log.open("a") as fh:
            fh.write(json.dumps(row) + "\n")
            fh.flush()
            os.fsync(fh.fileno())


@dataclass
class RunStats:
    """Normalisation a run was trained with; reused unchanged at test time."""

    kind: str
    pose: PoseStats
    image: ImageStats
    train_mean_m: np.ndarray  # (3,) mean training position, metres: the "always predict the mean" baseline

    def save(self, path: Path) -> None:
        d = {"kind": self.kind, "pose": self.pose.to_dict(), "image": self.image.to_dict(),
             "train_mean_m": np.asarray(self.train_mean_m, dtype=float).tolist()}
        write_json_atomic(path, d)

    @classmethod
    def load(cls, path: Path) -> "RunStats":
        try:
            d = json.loads(Path(path).read_text())
            return cls(d["kind"], PoseStats.from_dict(d["pose"]), ImageStats.from_dict(d["image"]),
                       np.asarray(d["train_mean_m"], dtype=np.float64))
        except FileNotFoundError:
            raise AtLocError(f"{path}: no normalisation statistics (is this a run directory?)") from None
        except (ValueError, KeyError, TypeError) as exc:
            raise AtLocError(f"{path}: not a valid statistics file ({exc})") from None


def resolve_dataset(data) -> tuple[str, Path, str | None]:
    """(kind, root, scene) of a DataConfig; the embedded street scene, generated if absent, by default."""
    if data.dataset is not None:
        if data.root is None:
            raise AtLocError(f"--dataset {data.dataset} needs --root")
        return data.dataset, Path(data.root), data.scene
    if data.root is not None:
        raise AtLocError("--root needs --dataset (7scenes or robotcar)")
    root, scene = EMBEDDED_ROOT, EMBEDDED_SCENE
    if not (root / scene / "atloc_dataset.json").is_file():
        from atloc.data.synth.street import main as synth_street

        log.info("no dataset given: generating the embedded street scene in %s", root / scene)
        synth_street(out=root, scene=scene)
    return "robotcar", root, scene


def open_split(data, split: str, sequences: list[str] | None = None) -> DatasetIndex:
    """The index of ``split`` (or of the named sequences) of the run's dataset, images required."""
    kind, root, scene = resolve_dataset(data)
    return open_index(kind, root, scene, split=split, sequences=sequences, require_images=True)


def compute_run_stats(index: DatasetIndex, store: ImageStore) -> RunStats:
    """Statistics of the training split: RobotCar normalises translation, 7-Scenes does not (DESIGN §4)."""
    pose = PoseStats.from_index(index) if index.kind == "robotcar" else PoseStats.identity()
    return RunStats(index.kind, pose, ImageStats.from_images(store.images), index.positions.mean(axis=0))


def color_jitter(data) -> ColorJitter:
    """The run's colour jitter (whether it is used depends on ``data.jitter`` and the dataset)."""
    return ColorJitter(data.jitter_brightness, data.jitter_contrast, data.jitter_saturation, data.jitter_hue)


def make_dataset(index: DatasetIndex, store: ImageStore, stats: RunStats, data, train: bool,
                 tuples: bool = False) -> PoseDataset:
    """The PoseDataset of a split with the run's crop, jitter policy and tuples (AtLoc+ training)."""
    jitter = data.jitter if data.jitter is not None else index.kind == "robotcar"
    return PoseDataset(index, store, stats.pose, data.crop_size, train=train,
                       jitter=color_jitter(data) if (train and jitter) else None,
                       tuple_offsets=TUPLE_OFFSETS if tuples else None, random_crop=data.random_crop)


def eval_loader(dataset: PoseDataset, batch_size: int, workers: int) -> DataLoader:
    return DataLoader(dataset, batch_size=batch_size, shuffle=False, num_workers=workers,
                      persistent_workers=False)


def load_run_model(run: Path, checkpoint: str = "best") -> tuple[nn.Module, TrainConfig, dict]:
    """The trained model of a run (eval mode), its config and checkpoint."""
    run_dir = RunDir(run)
    cfg = TrainConfig.load(run_dir.config)
    path = run_dir.checkpoint(checkpoint)
    if checkpoint == "best" and not path.is_file() and run_dir.last.is_file():
        path = run_dir.last  # no validation improved yet (or none ran): fall back to last
    ck = load_checkpoint(path, cfg.model)
    model = build_model(cfg.model, pretrained=False, dropout=cfg.dropout)
    try:
        model.load_state_dict(ck["model_state_dict"])
    except RuntimeError as exc:
        raise AtLocError(f"{path}: weights do not fit {cfg.model!r} ({' '.join(str(exc).split())[:200]})") from None
    return model.eval(), cfg, ck
