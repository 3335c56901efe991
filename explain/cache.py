"""One forward pass per (checkpoint, sequence), cached: the data every analysis reads (docs/design.md §7).

For each frame of a sequence: the encoder and attended features, the
network output, the predicted and true poses with their errors, and the
attention summaries (``atloc.models.attention.attention_statistics``; NaN
for models without attention). Stored as ``RUN/explain/<digest>/<seq>/features.npz``
where ``<digest>`` is the checkpoint's content hash, so a retrained run never
reads stale results; each file also records its key (``explain.cache_key``:
the checkpoint, the frames' images, poses and annotations, the data and
reader options, the code that computed it, the computation's options) and is
recomputed when the key differs. Writes are atomic (two processes computing
the same file both end with a complete one).

    python -m explain.cache --run runs/demo/atloc --seq LOOP1 LOOP2
"""

from __future__ import annotations

import argparse
import functools
import json
import logging
import zipfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from atloc.command import Command, add_progress_argument, add_run_arguments, add_seq_argument, positive_int
from atloc.data.datasets import PoseDataset
from atloc.data.index import DatasetIndex
from atloc.data.readers import unknown_sequence
from atloc.data.transforms import ImageNormalizer
from atloc.demo.defaults import demo_runs
from atloc.errors import AtLocError, NoSuchSequence
from atloc.pose_metrics import FramePoses
from atloc.fileio import atomic_path
from atloc.models.attention import attention_statistics
from atloc.runs import Run, open_run
from explain.cache_key import cache_key

log = logging.getLogger(__name__)


@dataclass
class SequenceRef:
    """One sequence of a run's dataset: folder name, label and stem for titles and files, its frames."""

    run: Run
    name: str
    label: str
    stem: str
    index: DatasetIndex

    def __len__(self) -> int:
        return len(self.index)

    @functools.cached_property
    def dataset(self) -> PoseDataset:
        """The test-time samples (centre crops) of the sequence, opened once (the image store checks every file)."""
        return self.run.dataset(self.index, progress=False)


def open_sequence(run: Run, seq: str) -> SequenceRef:
    """The sequence ``seq`` (folder name or alias) of the run's dataset; a one-line error lists those there are."""
    try:
        index = run.index("test", [seq])
    except NoSuchSequence:
        raise unknown_sequence(run.kind, run.scene_dir, seq) from None
    name = index.sequences[0].name
    return SequenceRef(run, name, run.label(name, index), run.stem(name, index), index)


def sequence_dir(ref: SequenceRef) -> Path:
    """``RUN/explain/<checkpoint digest>/<sequence stem>``: where a sequence's cached results live."""
    return ref.run.dir.path / "explain" / ref.run.digest / ref.stem


def features_key(ref: SequenceRef) -> dict:
    """The cache key of ``features.npz``, for the writer (``sequence_features``) and the readers alike."""
    return cache_key(ref, kind="features")


def read_cached(path: Path, key: dict, arrays: bool = True) -> dict[str, np.ndarray] | None:
    """The arrays of ``path`` if it exists and was computed for ``key``, else None (also for a damaged file).

    ``arrays=False`` reads the key alone and returns {} for a match (is the result there?).
    """
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            if json.loads(str(data["key"])) != key:
                return None
            return {k: data[k] for k in data.files if k != "key"} if arrays else {}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:  # a damaged or foreign file: recompute
        log.warning("%s: unreadable cache file (%s); recomputing", path, exc)
        return None


def write_cached(path: Path, key: dict, arrays: dict[str, np.ndarray]) -> Path:
    """Write ``arrays`` and their key atomically (a reader sees the old file or the whole new one)."""
    with atomic_path(path) as tmp:
        np.savez(tmp, key=np.array(json.dumps(key)), **arrays)
    return path


def cached(path: Path, key: dict, compute: Callable[[], dict[str, np.ndarray]], overwrite: bool = False
           ) -> dict[str, np.ndarray]:
    """The arrays cached at ``path`` for ``key``, computed and written first when absent, stale or ``overwrite``."""
    if not overwrite:
        found = read_cached(path, key)
        if found is not None:
            log.debug("%s: reused", path)
            return found
    arrays = compute()
    write_cached(path, key, arrays)
    return arrays


def frame_batches(ref: SequenceRef, batch_size: int = 64, frames: np.ndarray | None = None,
                  progress: bool = False, desc: str = "") -> Iterator[tuple[np.ndarray, torch.Tensor, torch.Tensor]]:
    """Test-time crops of a sequence in batches: (frame rows (B,), uint8 (B, S, S, 3), normalised (B, 3, S, S)).

    ``frames``: rows of the sequence to take (default all), e.g. from ``check_frames``.
    """
    if batch_size < 1:
        raise AtLocError(f"batch size {batch_size}: must be at least 1")
    dataset = ref.dataset
    normalise = ImageNormalizer(ref.run.stats.image)
    rows = np.arange(len(dataset)) if frames is None else np.asarray(frames, dtype=np.int64)
    for start in tqdm(range(0, len(rows), batch_size), disable=not progress, desc=desc or ref.label,
                      unit="batch", leave=False):
        chunk = rows[start:start + batch_size]
        images = torch.stack([dataset[int(i)]["image"] for i in chunk])
        yield chunk, images, normalise(images).contiguous()


def check_frames(ref: SequenceRef, frames: list[int] | np.ndarray | None) -> np.ndarray:
    """Frame rows (0-based positions in the sequence), checked to exist. None -> all."""
    if frames is None:
        return np.arange(len(ref))
    rows = np.asarray(list(frames), dtype=np.int64)
    bad = rows[(rows < 0) | (rows >= len(ref))]
    if len(bad):
        raise AtLocError(f"frame {int(bad[0])} is out of range: {ref.label} has frames 0..{len(ref) - 1}")
    return rows


@dataclass
class SequenceFeatures:
    """The cached forward pass of one sequence (N frames). Positions in metres, quaternions (w, x, y, z)."""

    ref: SequenceRef
    arrays: dict[str, np.ndarray]

    def __getattr__(self, name: str) -> np.ndarray:
        try:
            return self.__dict__["arrays"][name]
        except KeyError:
            raise AttributeError(name) from None

    def __len__(self) -> int:
        return len(self.arrays["frame_ids"])

    def feature(self, which: str) -> np.ndarray:
        """``encoder`` (N, 2048) or ``attended`` (N, D) features."""
        if which not in FEATURE_KINDS:
            raise AtLocError(f"feature {which!r} does not exist; features: {', '.join(FEATURE_KINDS)}")
        return self.arrays[which]

    @property
    def has_attention(self) -> bool:
        return bool(np.isfinite(self.arrays["row_entropy"]).all())


#: Which feature an analysis reads: the encoder's output, or what the pose heads see (after attention).
FEATURE_KINDS = ("attended", "encoder")


@torch.no_grad()
def compute_features(ref: SequenceRef, batch_size: int = 64, progress: bool = False) -> dict[str, np.ndarray]:
    """One fp32 forward pass over the sequence: the arrays of ``features.npz`` (module docstring)."""
    model = ref.run.model
    if model is None:
        raise AtLocError(f"{ref.run.dir.path}: opened without its model")
    model.eval()
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("encoder", "attended", "outputs", "row_entropy",
                                                          "row_max", "branch_ratio")}
    for _, _, x in frame_batches(ref, batch_size, progress=progress, desc=f"features {ref.label}"):
        f = model.forward_features(x)
        parts["encoder"].append(f.encoder.float().numpy())
        parts["attended"].append(f.attended.float().numpy())
        parts["outputs"].append(model.pose_from_features(f.attended).float().numpy())
        if f.attention is not None:
            stats = attention_statistics(f.attention, f.encoder, f.attended)
            for k, v in stats.items():
                parts[k].append(v.numpy())
        else:
            for k in ("row_entropy", "row_max", "branch_ratio"):
                parts[k].append(np.full(len(x), np.nan))
    arrays = {k: np.concatenate(v) for k, v in parts.items()}
    poses = FramePoses.from_outputs(arrays["outputs"], ref.index, ref.run.stats.pose)
    arrays.update(frame_ids=ref.index.sequences[0].frame_ids.astype(np.int64), t_true=poses.t_true,
                  q_true=poses.q_true, t_pred=poses.t_pred, q_pred=poses.q_pred, t_error_m=poses.t_error_m,
                  r_error_deg=poses.r_error_deg)
    return arrays


def sequence_features(run: Run, seq: str | SequenceRef, overwrite: bool = False, batch_size: int = 64,
                      progress: bool = False) -> SequenceFeatures:
    """The cached forward pass of ``seq`` (computed on first use)."""
    ref = seq if isinstance(seq, SequenceRef) else open_sequence(run, seq)
    path = sequence_dir(ref) / "features.npz"
    arrays = cached(path, features_key(ref), lambda: compute_features(ref, batch_size, progress), overwrite)
    return SequenceFeatures(ref, arrays)


def is_cached(run: Run, seq: str) -> bool:
    """Whether the forward pass of ``seq`` for the run's checkpoint is cached (so reading it costs no compute)."""
    ref = open_sequence(run, seq)
    return read_cached(sequence_dir(ref) / "features.npz", features_key(ref), arrays=False) is not None


def split_sequences(run: Run, split: str) -> list[str]:
    """The sequence folders of a split of the run's dataset."""
    if split not in ("train", "test"):
        raise AtLocError(f"split {split!r} does not exist; splits: train, test")
    return [s.name for s in run.index(split, require_images=False).sequences]


def open_runs(paths: list[Path] | None, checkpoint: str = "auto", root: Path | None = None) -> list[Run]:
    """Open the runs to compare: ``paths``, or the demo's two runs (relative to the working directory)."""
    if not paths:
        paths = demo_runs()
        missing = [p for p in paths if not p.is_dir()]
        if missing:
            raise AtLocError(f"no --run given and {missing[0].absolute()} does not exist: run `atloc demo` "
                             f"first or name runs with --run")
    return [open_run(p, checkpoint, root) for p in paths]


def run_labels(runs: list[Run]) -> list[str]:
    """Short names for runs in tables and legends: the model name, or the folder name when models repeat."""
    models = [r.model_name for r in runs]
    if len(set(models)) == len(models):
        return models
    names = [r.name for r in runs]
    return names if len(set(names)) == len(names) else [str(r.dir.path) for r in runs]


def main(run: Path, seq: list[str] | None = None, split: str = "test", checkpoint: str = "auto",
         root: Path | None = None, overwrite: bool = False, batch_size: int = 64, progress: bool = True) -> list[Path]:
    """Cache the forward pass of ``seq`` (default: every sequence of ``split``); returns the files."""
    opened = open_run(run, checkpoint, root)
    paths = []
    for name in seq or split_sequences(opened, split):
        feats = sequence_features(opened, name, overwrite, batch_size, progress)
        paths.append(sequence_dir(feats.ref) / "features.npz")
        print(f"{feats.ref.label}: {len(feats)} frames -> {paths[-1]}")
    return paths


def add_flags(parser: argparse.ArgumentParser) -> None:
    """The command's flags, one to one with ``main``'s parameters."""
    add_run_arguments(parser)
    add_seq_argument(parser, many=True, default="the split's")
    parser.add_argument("--split", default="test", choices=["train", "test"])
    parser.add_argument("--overwrite", action="store_true", help="recompute even when cached")
    parser.add_argument("--batch-size", type=positive_int, default=64)
    add_progress_argument(parser)

COMMAND = Command(main, add_flags)


if __name__ == "__main__":
    COMMAND.run_as_main()
