"""The data a run trains, validates and evaluates on, as its config describes it.

Which frames validate (docs/design.md §9: the original validated on the test split,
so picking an epoch by it selected on the test set):

- ``--val-seqs``: the named sequences, which must not be test sequences;
  training sequences named there are left out of training;
- otherwise ``--val-fraction`` (default 0.1) of every training sequence,
  held out in blocks of ``VAL_BLOCK`` frames spread evenly along it, at a
  different phase in each sequence (the golden-ratio sequence), so that
  where several traversals cover one route a stretch held out of one is
  trained on in the others: the validation frames lie on the route without
  being trained on. The rest trains, each run of consecutive frames its own
  piece, so AtLoc+ tuples never jump across a held-out block;
- ``--val-fraction 0``: no validation, no ``best.pt``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import replace
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from torch.utils.data import DataLoader

from atloc.data.aliases import resolve_sequences
from atloc.data.datasets import TUPLE_OFFSETS, PoseDataset
from atloc.data.formats import EMBEDDED_FORMAT, FORMAT_NAMES, dataset_format
from atloc.data.image_store import ImageLoader, ImageStore, image_loader, loader_cache_name, store_key
from atloc.data.index import DatasetIndex, Sequence
from atloc.data.readers import open_index
from atloc.data.stats import PoseStats
from atloc.data.synth.street import main as synth_street
from atloc.data.transforms import ColorJitter, ImageStats
from atloc.errors import AtLocError, DatasetError
from atloc.runs.config import DataConfig, TrainConfig
from atloc.runs.run_dir import RunStats

log = logging.getLogger(__name__)

#: Where ``atloc train`` / ``atloc demo`` put the embedded scenes when no dataset is given.
EMBEDDED_ROOT = Path("data/embedded")
EMBEDDED_SCENE = "street"
#: Frames per held-out validation block (fewer in sequences under 10 blocks long).
VAL_BLOCK = 20
GOLDEN = (5 ** 0.5 - 1) / 2

ValidationSource = Literal["holdout", "sequences", "test", "none"]


def resolve_dataset(data: DataConfig, generate: bool = True) -> tuple[str, Path, str | None]:
    """(kind, absolute root, scene) of a DataConfig.

    Without ``--dataset``: the embedded street scene under ``data/embedded``,
    generated first when ``generate`` and absent.
    """
    if data.dataset is not None:
        if data.root is None:
            raise AtLocError(f"--dataset {data.dataset} needs --root")
        return data.dataset, Path(data.root).absolute(), data.scene
    if data.root is not None:
        raise AtLocError(f"--root needs --dataset ({' or '.join(FORMAT_NAMES)})")
    root, scene = EMBEDDED_ROOT.absolute(), EMBEDDED_SCENE
    if generate and not (root / scene / "atloc_dataset.json").is_file():
        log.info("no dataset given: generating the embedded street scene in %s", root / scene)
        synth_street(out=root, scene=scene)
    return EMBEDDED_FORMAT, root, scene


def reader_options(data: DataConfig, kind: str) -> dict:
    """Reader keyword arguments the config sets: ``ground_truth`` (validated as one of ``kind``'s,
    ``TrainConfig.validate``) and ``pseudo_gt``, when set."""
    given = {"ground_truth": data.ground_truth, "pseudo_gt": data.pseudo_gt}
    return {k: v for k, v in given.items() if v is not None}


def reader_settings(data: DataConfig, kind: str) -> dict:
    """Every reader option that shapes an index of the config's dataset: the reader's own defaults (RobotCar's
    coverage, 7-Scenes' focal length; ``DatasetFormat.options``), with ``reader_options`` over them. What
    explain's cache keys hold."""
    return {**dataset_format(kind).options, **reader_options(data, kind)}


def open_split(data: DataConfig, split: str, sequences: list[str] | None = None,
               require_images: bool = True) -> DatasetIndex:
    """The index of ``split`` (or of the named sequences) of the config's dataset (already resolved)."""
    kind, root, scene = resolve_dataset(data, generate=False)
    return open_index(kind, root, scene, split=split, sequences=sequences, require_images=require_images,
                      **reader_options(data, kind))


def validation_source(cfg: TrainConfig) -> ValidationSource:
    """Which frames validated the run (so which ``best.pt`` may be trusted for test numbers)."""
    if cfg.schema < 2:
        return "sequences" if cfg.data.val_seqs else "test"  # before schema 2 the default was the test split
    if cfg.data.val_seqs:
        return "sequences"
    return "holdout" if cfg.data.val_fraction > 0 else "none"


def holdout(index: DatasetIndex, fraction: float, block: int = VAL_BLOCK) -> tuple[DatasetIndex, DatasetIndex]:
    """Split each sequence into training pieces and held-out validation blocks (module docstring).

    Returns (train, val): ``train`` has one ``Sequence`` per run of
    consecutive training frames (named after its sequence), ``val`` one per
    sequence with its held-out frames. A sequence too short for two blocks
    stays whole in training.
    """
    train_seqs, val_seqs = [], []
    for k, seq in enumerate(index.sequences):
        n = len(seq)
        size = max(1, min(block, n // 10))
        blocks = math.ceil(n / size)
        held = round(blocks * fraction)
        if fraction <= 0 or blocks < 2 or held < 1:
            train_seqs.append(seq)
            continue
        phase = (0.5 + k * GOLDEN) % 1.0
        chosen = np.unique(np.floor((np.arange(held) + phase) * blocks / held).astype(int) % blocks)
        val_mask = np.zeros(n, dtype=bool)
        for b in chosen:
            val_mask[b * size:(b + 1) * size] = True
        val_seqs.append(_subsequence(seq, np.flatnonzero(val_mask), dropped=0))
        edges = np.flatnonzero(np.diff(np.r_[0, (~val_mask).astype(np.int8), 0]))
        for k, (a, b) in enumerate(zip(edges[::2], edges[1::2])):
            train_seqs.append(_subsequence(seq, np.arange(a, b), dropped=seq.dropped if k == 0 else 0))
    return replace(index, sequences=train_seqs), replace(index, split="val", sequences=val_seqs)


def _subsequence(seq: Sequence, rows: np.ndarray, dropped: int) -> Sequence:
    return Sequence(seq.name, seq.frame_ids[rows], [seq.image_paths[i] for i in rows], seq.poses[rows], dropped)


def training_and_validation(cfg: TrainConfig) -> tuple[DatasetIndex, DatasetIndex | None]:
    """The training frames and the validation frames (None without validation) of a run's config."""
    train = open_split(cfg.data, "train")
    source = validation_source(cfg)
    if source == "none":
        return train, None
    if source == "holdout":
        train, val = holdout(train, cfg.data.val_fraction)
        if not len(val):
            log.warning("the training sequences are too short to hold out validation frames; no validation")
            return train, None
        return train, val
    if source == "test":
        return train, open_split(cfg.data, "test")
    val = open_split(cfg.data, "test", cfg.data.val_seqs)  # any sequence of the scene, by name or alias
    try:
        test_names = {s.name for s in open_split(cfg.data, "test", require_images=False).sequences}
    except DatasetError:  # a scene without a test split: nothing to clash with
        test_names = set()
    named = dict(zip(resolve_sequences(cfg.data.val_seqs, val.aliases), cfg.data.val_seqs))
    clash = [named.get(s.name, s.name) for s in val.sequences if s.name in test_names]
    if clash:
        raise AtLocError(f"--val-seqs {' '.join(clash)}: a test sequence; choosing checkpoints on it would "
                         f"select on the test set")
    val_names = {s.name for s in val.sequences}
    kept = [s for s in train.sequences if s.name not in val_names]
    if not kept:
        raise AtLocError(f"--val-seqs {' '.join(cfg.data.val_seqs)}: leaves no training sequence")
    return replace(train, sequences=kept), val


def image_store(index: DatasetIndex, data: DataConfig, progress: bool = True) -> ImageStore:
    """The image store of an index with the run's resize, cache folder and (RobotCar) undistortion."""
    if dataset_format(index.kind).undistorts and data.camera_models is None and not index.metadata:
        _say_not_undistorted_once()
    return ImageStore.for_index(index, data.resize, data.cache_dir, loader=run_image_loader(index, data),
                                progress=progress, resize_method=data.preprocess)


def run_image_loader(index: DatasetIndex, data: DataConfig) -> ImageLoader:
    """The image loader of an index under the run's config: the reader's, undistorting RobotCar with
    ``camera_models``."""
    undistorts = dataset_format(index.kind).undistorts
    return image_loader(index.kind, data.camera_models if undistorts else None, data.preprocess)


def image_store_key(index: DatasetIndex, data: DataConfig) -> str:
    """The key of the store ``image_store(index, data)`` opens, the identity of its pixels, without opening it."""
    return store_key(index.image_paths, data.resize, loader_cache_name(run_image_loader(index, data)),
                     data.preprocess)


_said_not_undistorted = False


def _say_not_undistorted_once() -> None:
    global _said_not_undistorted
    if not _said_not_undistorted:
        log.warning("RobotCar images are not undistorted: give the dataset SDK's models/ folder with "
                    "--camera-models to undistort them as the original release does")
        _said_not_undistorted = True


def compute_run_stats(index: DatasetIndex, store: ImageStore) -> RunStats:
    """Statistics of the training frames: positions normalised where the format does (RobotCar, Cambridge
    Landmarks; ``DatasetFormat.normalises_translation``), not on 7-Scenes (docs/design.md §4)."""
    normalises = dataset_format(index.kind).normalises_translation
    pose = PoseStats.from_index(index) if normalises else PoseStats.identity()
    return RunStats(index.kind, pose, ImageStats.from_images(store.images), index.positions.mean(axis=0))


def color_jitter(data: DataConfig) -> ColorJitter:
    """The run's colour jitter (whether it is used depends on ``data.jitter`` and the dataset)."""
    return ColorJitter(data.jitter_brightness, data.jitter_contrast, data.jitter_saturation, data.jitter_hue)


def make_dataset(index: DatasetIndex, store: ImageStore, stats: RunStats, data: DataConfig, train: bool,
                 tuples: bool = False, whole_image: bool = False) -> PoseDataset:
    """The PoseDataset of a split with the run's crop, jitter policy and tuples (AtLoc+ training).

    ``whole_image``: the whole stored image instead of the run's crop (test time only: the geomapnet protocol).
    """
    jitter = data.jitter if data.jitter is not None else dataset_format(index.kind).jitter_default
    dataset = PoseDataset(index, store, stats.pose, None if whole_image else data.crop_size, train=train,
                          jitter=color_jitter(data) if (train and jitter) else None,
                          tuple_offsets=TUPLE_OFFSETS if tuples else None, random_crop=data.random_crop,
                          preprocess=data.preprocess)
    if train and data.permute_poses is not None:  # one frame's pose given to another: nothing to learn but noise
        dataset.targets = permuted_targets(dataset.targets, data.permute_poses)
    return dataset


def permuted_targets(targets: torch.Tensor, seed: int) -> torch.Tensor:
    """(N, 6) targets shuffled among the frames by a permutation drawn from ``seed`` (torch's global random
    state untouched): every pose is still some frame's, so the poses' statistics are those of the real ones."""
    order = torch.randperm(len(targets), generator=torch.Generator().manual_seed(int(seed)))
    return targets[order].clone()


def eval_loader(dataset: PoseDataset, batch_size: int, workers: int) -> DataLoader:
    return DataLoader(dataset, batch_size=batch_size, shuffle=False, num_workers=workers,
                      persistent_workers=False)
