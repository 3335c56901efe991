"""``open_run``: the one way to open a trained run, from wherever the caller stands.

Everything that reads runs (``atloc eval``, the explain layer, the viewers,
the app) goes through it: the config, the normalisation statistics, the
model from a chosen checkpoint (with the content hash of the bytes it was
loaded from, the key of anything computed from it), and the run's dataset with its sequences and aliases.

Paths: a run records its data root as an absolute path. When the data has
moved, opening says where it looked (the recorded path, and the absolute
path that was tried for a relative one) and ``root=`` (``--root``) points
it at the new place; nothing is generated or rewritten.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from torch import nn

from atloc.data.aliases import sequence_label, sequence_stem
from atloc.data.datasets import PoseDataset
from atloc.data.formats import EMBEDDED_FORMAT
from atloc.data.image_store import ImageStore
from atloc.data.index import DatasetIndex
from atloc.data.readers import ground_truth_choices, scene_aliases, sequence_names
from atloc.errors import AtLocError, CheckpointError
from atloc.fileio import FileChanged, content_digest, file_identity
from atloc.models import build_model
from atloc.runs.checkpoint import load_checkpoint
from atloc.runs.config import DataConfig, TrainConfig, check_ground_truth
from atloc.runs.data import image_store, make_dataset, open_split, resolve_dataset, validation_source
from atloc.runs.run_dir import RunDir, RunStats

#: ``checkpoint="auto"``: best.pt when the run validated on frames outside the test split, else last.pt.
CHECKPOINT_CHOICES = ("auto", "best", "last")
#: How often a checkpoint rewritten while it is opened is read again before giving up.
LOAD_TRIES = 3


@dataclass
class Run:
    """An opened run: its files, config, statistics, the model of one checkpoint, its data."""

    dir: RunDir
    config: TrainConfig
    stats: RunStats
    model: nn.Module | None  # eval mode, on the CPU; None when opened without the model
    checkpoint_path: Path
    epoch: int  # 0-based epoch of the checkpoint
    data_root: Path
    _digest: str | None = field(default=None, repr=False)

    @property
    def name(self) -> str:
        return self.dir.path.name

    @property
    def model_name(self) -> str:
        return self.config.model

    @property
    def digest(self) -> str:
        """Content hash of the checkpoint bytes the model was loaded from (``open_run`` hashes them as it loads):
        caches keyed by it never serve another checkpoint, even one written to the same path since."""
        if self._digest is None:  # a Run made by hand, not by open_run: the file as it is now
            self._digest = content_digest(self.checkpoint_path)
        return self._digest

    @property
    def kind(self) -> str:
        return self.config.data.dataset or EMBEDDED_FORMAT

    @property
    def ground_truth(self) -> str:
        """The ground truth the run trained on: its config's, else its dataset's default."""
        return self.config.data.ground_truth or ground_truth_choices(self.kind)[0]

    @property
    def scene_dir(self) -> Path:
        """The folder of the run's scene (its sequence folders inside)."""
        return self.data_root / self.config.data.scene if self.config.data.scene else self.data_root

    def sequence_names(self) -> list[str]:
        """Every name ``--seq`` takes for this run's scene (aliases first), as the reader resolves them."""
        return sequence_names(self.kind, self.scene_dir)

    def aliases(self) -> dict[str, str]:
        """The alias table (alias -> folder) the reader applies to this run's scene."""
        return scene_aliases(self.kind, self.scene_dir)

    def index(self, split: str = "test", sequences: list[str] | None = None,
              require_images: bool = True, ground_truth: str | None = None,
              pseudo_gt: Path | None = None) -> DatasetIndex:
        """Frames of a split, or of named sequences (folders or aliases), of the run's dataset.

        ``ground_truth``: a ground truth of the run's dataset to read instead of the run's (``atloc eval
        --ground-truth``), one of ``atloc.data.readers.ground_truth_choices``; ``pseudo_gt``: the folder of a
        7-Scenes pseudo ground truth's files (default: the run's, when it trained on the same one).
        """
        data = self.ground_truth_config(ground_truth, pseudo_gt)
        return open_split(data, split, sequences, require_images)

    def ground_truth_config(self, ground_truth: str | None = None, pseudo_gt: Path | None = None) -> DataConfig:
        """The run's data config reading ``ground_truth`` from ``pseudo_gt`` instead of its own, checked (one
        line naming the flag: a ground truth of another dataset, a pseudo ground truth without its folder)."""
        data = self.config.data
        if ground_truth is None and pseudo_gt is None:
            return data
        ground_truth = ground_truth or data.ground_truth
        if pseudo_gt is None and ground_truth == data.ground_truth:
            pseudo_gt = data.pseudo_gt  # the run's own pseudo ground truth, where it trained on one
        data = replace(data, ground_truth=ground_truth,
                       pseudo_gt=Path(pseudo_gt).absolute() if pseudo_gt is not None else None)
        check_ground_truth(data)
        return data

    def images(self, index: DatasetIndex, progress: bool = True) -> ImageStore:
        """The resized images of an index, from the image cache (built on first use)."""
        return image_store(index, self.config.data, progress)

    def dataset(self, index: DatasetIndex, store: ImageStore | None = None, progress: bool = True,
                whole_image: bool = False) -> PoseDataset:
        """Test-time samples (centre crops, no jitter) of an index; ``whole_image``: the whole stored images,
        uncropped (the geomapnet protocol)."""
        return make_dataset(index, store or self.images(index, progress), self.stats, self.config.data, train=False,
                            whole_image=whole_image)

    def label(self, sequence: str, index: DatasetIndex) -> str:
        """``LOOP1 (2014-06-23-15-41-25)``: a sequence for tables and titles."""
        return sequence_label(sequence, index.aliases)

    def stem(self, sequence: str, index: DatasetIndex) -> str:
        """``LOOP1_2014-06-23-15-41-25``: a sequence for file names."""
        return sequence_stem(sequence, index.aliases)


def choose_checkpoint(run_dir: RunDir, cfg: TrainConfig, which: str) -> Path:
    """The checkpoint file ``which`` (auto, best, last or a path) names, checked to exist."""
    if which == "auto":
        trusted = validation_source(cfg) in ("holdout", "sequences")
        path = run_dir.best if trusted and run_dir.best.is_file() else run_dir.last
    else:
        path = run_dir.checkpoint(which)
    if not path.is_file():
        there = ", ".join(p.name for p in (run_dir.last, run_dir.best) if p.is_file()) or "none"
        raise CheckpointError(f"{path}: no such checkpoint (checkpoints in {run_dir.checkpoints}: {there})")
    return path


def locate_data(cfg: TrainConfig, config_path: Path, root: Path | None = None) -> TrainConfig:
    """The config with its data root resolved to a folder that exists (``root`` overrides the recorded one)."""
    kind, recorded, scene = resolve_dataset(cfg.data, generate=False)
    if root is not None:
        root = Path(root).absolute()
        if not root.is_dir():
            raise AtLocError(f"--root {root}: not a directory")
        found = root
    else:
        typed = Path(cfg.data.root) if cfg.data.root is not None else None
        if not recorded.is_dir():
            shown = f"{typed}" if typed is not None and not typed.is_absolute() else f"{recorded}"
            tried = f" (tried {recorded})" if shown != str(recorded) else ""
            raise AtLocError(f"data root {shown} recorded in {config_path}{tried} is not a directory: "
                             f"the data has moved; give its new place with --root")
        found = recorded
    data = replace(cfg.data, dataset=kind, root=found, scene=scene)
    return replace(cfg, data=data)


def open_run(path: Path, checkpoint: str = "auto", root: Path | None = None, load_model: bool = True) -> Run:
    """Open the run in ``path`` (see the module docstring).

    Args:
        path: the run directory.
        checkpoint: ``auto`` (best.pt if the run validated outside the test split, else last.pt),
            ``best``, ``last`` or a checkpoint file.
        root: the dataset root to use instead of the recorded one (the data has moved).
        load_model: build the model and load the checkpoint's weights (False: config, stats and data only).

    Raises AtLocError (one line, naming the file or value) for a folder that
    is not a run, a missing or foreign checkpoint, or data that has moved.
    """
    run_dir = RunDir(Path(path))
    if not run_dir.path.is_dir():
        raise AtLocError(f"{run_dir.path}: no such run directory")
    cfg = TrainConfig.load(run_dir.config)
    stats = RunStats.load(run_dir.stats)
    cfg = locate_data(cfg, run_dir.config, root)
    ck_path = choose_checkpoint(run_dir, cfg, checkpoint)
    for _ in range(LOAD_TRIES):
        # the digest must be of the bytes the weights came from: the file's identity is the same before the load
        # and after the hash, or it was rewritten meanwhile (training writes last.pt every epoch) and is read again
        before = file_identity(ck_path)
        model, epoch = load_weights(ck_path, cfg, load_model)
        try:
            digest = content_digest(ck_path)
        except FileChanged:
            continue
        if file_identity(ck_path) == before:
            return Run(run_dir, cfg, stats, model, ck_path, epoch, cfg.data.root, digest)
    raise CheckpointError(f"{ck_path}: rewritten while it was being read, {LOAD_TRIES} times; open the run again "
                          f"once it is written")


def load_weights(ck_path: Path, cfg: TrainConfig, load_model: bool = True) -> tuple[nn.Module | None, int]:
    """(the model of the run's family with the checkpoint's weights, eval mode, or None without ``load_model``;
    the checkpoint's 0-based epoch)."""
    ck = load_checkpoint(ck_path, cfg.model)
    epoch = int(ck["epoch"])
    if not load_model:
        return None, epoch
    model = build_model(cfg.model, pretrained=False, dropout=cfg.dropout, attention_init=cfg.attention_init,
                        init_weights=False, architecture=ck.get("architecture"))  # every parameter is loaded next
    try:
        model.load_state_dict(ck["model_state_dict"])  # copied out of the file's mapped pages
    except RuntimeError as exc:
        raise CheckpointError(f"{ck_path}: weights do not fit {cfg.model!r} "
                              f"({' '.join(str(exc).split())[:200]})") from None
    return model.eval(), epoch

