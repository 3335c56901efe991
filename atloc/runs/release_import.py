"""``atloc import``: a run folder from a checkpoint of the original AtLoc release.

The release's ``train.py`` saves ``{"epoch", "model_state_dict",
"optim_state_dict", "criterion_state_dict"}`` (``epoch_300.pth.tar``: a
torch 0.4 pickle, possibly with DataParallel's ``module.`` prefix). The
variant comes from the key names (``atloc.models.release_checkpoint``). What the
weights were trained with, and so what evaluating them needs, is written
beside them as a run of this project:

- ``config.json``: the release's test-time geometry (short side 256, centre
  crop 256, ``preprocess="release"``: ``atloc.data.release``), its RobotCar
  ground truth (``ground_truth="release"``), dropout 0 (the release calls
  ``F.dropout`` without ``training=``, a no-op under its torch 0.4.1);
- ``stats.json``: the image mean and std (the square root of ``stats.txt``'s
  second row, as its train.py and eval.py take it) and the translation
  normalisation of ``pose_stats.txt`` (RobotCar; 7-Scenes is not normalised),
  from ``--stats DIR`` or the release's own files ``atloc.data.release.RECORDED``
  holds;
- ``checkpoints/last.pt``: an inference checkpoint (no optimiser state: an
  imported run is evaluated and explained, not resumed). Its epoch is the
  last one trained: the release saves ``epoch_N`` before training epoch N
  (0-based), so after N epochs, and ``atloc eval`` calls it epoch N;
- ``import.json``: where it all came from (the file and its hash, the epoch,
  the learned loss weights, each statistic's source), the release's splits
  (``train_split.txt`` / ``test_split.txt`` of ``--stats DIR`` or the
  recorded ones, comments honoured) and the protocol ``atloc eval`` uses by
  default for it (``release``, whose test split is the recorded one:
  ``protocol_sequences``), and what that protocol cannot reproduce (notes).

Nothing is written unless everything was read, and the scene must hold the
release's test split (its poses readable; ``atloc eval`` would fail on it
later otherwise): the run is assembled in a temporary folder beside
``--out`` and renamed into place, and an existing run folder is never
overwritten.

The steps are shared with the other importers (``atloc.runs.importers``; geomapnet's,
``atloc.runs.geomapnet_import``): ``check_import_target`` (before anything is read), ``import_statistics``
(``--stats`` or the recorded files), ``imported_data_config``, ``check_test_split`` and ``write_import`` (the run
folder, assembled and renamed by ``write_run_folder``).
"""

from __future__ import annotations

import json
import logging
import math
import os
import shutil
import socket
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from atloc.data.formats import dataset_format
from atloc.data.index import METADATA_FILE
from atloc.data.release import DATASET_FOLDERS, RECORDED, read_release_stats
from atloc.data.stats import PoseStats
from atloc.data.transforms import ImageStats
from atloc.errors import AtLocError, first_line
from atloc.fileio import file_digest, write_json_atomic
from atloc.models import MODEL_NAMES
from atloc.models.release_checkpoint import load_original_checkpoint
from atloc.runs.checkpoint import inference_payload, save_checkpoint
from atloc.runs.config import DataConfig, OptimConfig, TrainConfig
from atloc.runs.data import open_split
from atloc.runs.run_dir import RunDir, RunStats

log = logging.getLogger(__name__)

#: The release's test-time geometry: ``Resize(256)``, ``CenterCrop(256)`` (tools/options.py ``--cropsize``).
RELEASE_SIZE = 256
#: The release's loss-weight names -> ours (AtLocCriterion ``sax, saq``; AtLocPlusCriterion ``srx, srq`` too).
LOSS_WEIGHT_NAMES = {"sax": "beta", "saq": "gamma", "srx": "beta_rel", "srq": "gamma_rel"}
IMPORT_FILE = "import.json"


@dataclass
class ImportResult:
    run: Path
    model: str
    epoch: int | None
    loss_weights: dict[str, float]  # the release's names
    image_stats_source: str
    pose_stats_source: str
    splits_source: str = ""
    #: the release's test split (None: the scene's own split files)
    test_split: list[str] | None = None
    #: the ``atloc eval --protocol`` the run is scored with by default (``import.json``'s)
    protocol: str = "release"
    #: the licence the source states for its weights, when it states one
    licence: str | None = None


def import_release(checkpoint: Path, dataset: str, root: Path, scene: str, out: Path, stats: Path | None = None,
                   model: str | None = None, camera_models: Path | None = None) -> ImportResult:
    """Write the run folder ``out`` for the release checkpoint ``checkpoint`` (module docstring).

    Args:
        checkpoint: the release's ``.pth.tar``.
        dataset: ``robotcar`` or ``7scenes``; root: the folder holding the scene folders; scene: ``loop``...
        out: the run folder to create (must not hold a run).
        stats: the release's ``data/<Dataset>/<scene>/`` (``stats.txt``, RobotCar ``pose_stats.txt``, the split
            files when it holds them); by default the release's files recorded for the scenes it ships.
        model: the expected variant (``MODEL_NAMES``); an error when the checkpoint holds another.
        camera_models: RobotCar: the SDK's ``models/`` folder, to undistort as the release's
            process_robotcar.py did.

    Raises AtLocError (one line naming the file or value) before anything is written.
    """
    if model is not None and model not in MODEL_NAMES:
        raise AtLocError(f"--model {model}: must be one of {', '.join(MODEL_NAMES)}")
    root, out = check_import_target(dataset, root, scene, out, camera_models)

    original = load_original_checkpoint(checkpoint, name=model)
    release, splits, splits_source = import_statistics(stats, dataset, scene, RECORDED, read_release_stats,
                                                       "the release", "release")
    data = imported_data_config(dataset, root, scene, camera_models)
    check_test_split(data, splits, "the release's")
    if dataset_format(dataset).normalises_translation:
        pose = PoseStats(np.asarray(release.pose_mean, dtype=np.float64), np.asarray(release.pose_std,
                                                                                     dtype=np.float64))
        train_mean = np.asarray(release.pose_mean, dtype=np.float64)  # the training positions' mean
        pose_source = release.source
    else:
        pose = PoseStats.identity()  # the release's train.py writes mean 0, std 1 for 7-Scenes
        train_mean = scene_train_mean(data, splits)
        pose_source = "identity (7-Scenes is not normalised; the release writes mean 0, std 1)"
    trained = original.epoch
    notes = ["dropout: the release calls F.dropout without training=, which torch 0.4.1 defaults to False: "
             "the model trained without dropout",
             "test-time images: Resize(256) + CenterCrop(256) of torchvision 0.2 under Python 2 "
             "(preprocess=release)",
             epoch_note(trained, "the release")]
    if original.trained_as:
        notes.append(f"model: an {original.trained_as} checkpoint around the LSTM variant, loaded as the network "
                     f"it wraps ({original.name}): AtLoc+ predicts each frame with it (the release's eval.py keeps "
                     f"the middle frame of each tuple)")
    write_import(out, checkpoint, original.name, original.model, trained, original.criterion, data,
                 ImportedStats(release, pose, pose_source, train_mean), splits, splits_source, "release",
                 notes, {"trained_as": original.trained_as})
    return ImportResult(out, original.name, original.epoch, dict(original.criterion), release.source, pose_source,
                        splits_source, None if splits is None else list(splits["test"]))


@dataclass
class ImportedStats:
    """A source's statistics files of a scene and what the run normalises with."""

    files: object  # atloc.data.release.ReleaseStats: stats.txt (and the source's pose_stats.txt), their source
    pose: object  # atloc.data.stats.PoseStats the run (un)normalises translation with
    pose_source: str
    train_mean: np.ndarray  # the training positions' mean (the mean-position baseline)


def import_statistics(stats: Path | None, dataset: str, scene: str, recorded: dict, read, who: str, kind: str
                      ) -> tuple[object, dict | None, str]:
    """(the scene's statistics files, the splits to record or None for the scene's own, where they came from):
    from ``--stats DIR`` (``read(DIR, dataset)``) or the ``recorded`` files of the scenes the source (``who``:
    the release, geomapnet) ships; the recorded splits when ``--stats`` holds none. ``kind``: what the
    files are called in the error (``release``, ``geomapnet``)."""
    if stats is not None:
        files = read(Path(stats), dataset)
    elif (dataset, scene) in recorded:
        files = recorded[(dataset, scene)]
        log.info("statistics and splits of %s/%s: %s's own files, recorded from %s", dataset, scene, who,
                 files.source)
    else:
        known = ", ".join(s for d, s in recorded if d == dataset)
        pose = " and pose_stats.txt" if dataset_format(dataset).normalises_translation or kind != "release" else ""
        raise AtLocError(f"--scene {scene}: no recorded {kind} statistics (recorded for {dataset}: {known}); "
                         f"give --stats DIR, {who}'s data folder of the scene with stats.txt{pose}")
    splits, splits_source = files.splits, files.source
    if splits is None and (dataset, scene) in recorded:  # a --stats folder without split files
        splits, splits_source = recorded[(dataset, scene)].splits, recorded[(dataset, scene)].source
    if splits is None:
        splits_source = "the scene's own split files"
        if kind == "release" or not dataset_format(dataset).ships_split_files:  # geomapnet's 7-Scenes: its own
            log.warning("--stats %s holds no split files and %s ships none for %s/%s: the %s protocol reads the "
                        "scene's own split files", stats, who, dataset, scene, kind)
    return files, splits, splits_source


def imported_data_config(dataset: str, root: Path, scene: str, camera_models: Path | None):
    """The DataConfig of an imported run: torchvision 0.2's ``Resize(256)`` (``preprocess="release"``), the
    square centre crop 256 (the release's test-time crop; what the explain layer reads), no validation, and
    for RobotCar the release's ground truth."""
    return DataConfig(dataset=dataset, root=root, scene=scene, resize=RELEASE_SIZE, crop_size=RELEASE_SIZE,
                      preprocess="release", camera_models=Path(camera_models).absolute() if camera_models else None,
                      val_fraction=0.0,
                      **({"ground_truth": "release"} if "release" in dataset_format(dataset).ground_truths else {}))


def epoch_note(trained: int | None, who: str) -> str:
    """The note on an imported checkpoint's epoch: ``epoch_N`` is saved before epoch N (0-based) trains."""
    if trained is None:
        return "epoch: the checkpoint holds none"
    return (f"epoch: {who} saved epoch_{trained} before training epoch {trained} (0-based), so after {trained} "
            f"epochs: atloc eval calls it epoch {trained}")


def write_import(out: Path, checkpoint: Path, name: str, model, trained: int | None, weights: dict[str, float],
                 data, stats: ImportedStats, splits: dict | None, splits_source: str, protocol: str,
                 notes: list[str], extra: dict | None = None, architecture: dict | None = None):
    """Write the run folder of an imported checkpoint (``write_run_folder``) and return its config: the model
    ``name`` with ``model``'s weights, trained ``trained`` epochs (``epoch_N``: N), the learned loss
    ``weights`` (the source's names), ``data``, the statistics, the recorded splits, the ``protocol`` ``atloc
    eval`` defaults to, the notes and ``extra`` keys of ``import.json``; ``architecture``: the network's
    settings an imported family is rebuilt from (``PoseRegressor.architecture()``), kept in the checkpoint."""
    files = stats.files
    run_stats = RunStats(data.dataset, stats.pose, ImageStats(files.image_mean, files.image_std), stats.train_mean)
    # epoch_N is saved before epoch N (0-based) trains: N epochs done, the last of them N - 1, as our checkpoints
    # count (atloc eval shows epoch + 1)
    cfg = TrainConfig(out=out, model=name, pretrained="off", precision="fp32", dropout=0.0,
                      data=data, optim=OptimConfig(epochs=max(1, trained or 0)))
    cfg.validate()
    payload = {"kind": "inference", "epoch": (trained if trained is not None else 0) - 1,
               "model_name": name,
               "model_state_dict": model.state_dict(), "criterion_state_dict": loss_weight_tensors(weights),
               "config": cfg.to_dict(), "stats": run_stats.to_dict(),
               **({"architecture": architecture} if architecture is not None else {})}
    generated = (Path(data.root) / data.scene / METADATA_FILE).is_file()
    notes = notes + release_caveats(cfg, data.dataset, generated=generated,
                                    who="the release" if protocol == "release" else protocol)
    provenance = {
        "source": str(Path(checkpoint).absolute()), "sha256": file_digest(Path(checkpoint)),
        "epoch": trained, "model": name, **(extra or {}),
        "loss_weights": dict(weights),
        "image_stats": {"source": files.source, "mean": list(files.image_mean),
                        "variance": list(files.image_variance), "std": list(files.image_std)},
        "pose_stats": {"source": stats.pose_source, "mean": stats.pose.t_mean.tolist(),
                       "std": stats.pose.t_std.tolist()},
        "splits": None if splits is None else {"source": splits_source, **{k: list(v) for k, v in splits.items()}},
        "protocol": protocol,
        "notes": notes,
    }
    write_run_folder(out, cfg, run_stats, payload, provenance)
    return cfg


def read_import(run: Path) -> dict | None:
    """``import.json`` of a run folder, None for a run trained here."""
    path = Path(run) / IMPORT_FILE
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except ValueError:
        raise AtLocError(f"{path}: not JSON; import the checkpoint again with `atloc import`") from None


def check_import_target(dataset: str, root: Path, scene: str, out: Path, camera_models: Path | None
                        ) -> tuple[Path, Path]:
    """(root, out) made absolute, after the checks every import makes before reading anything: the dataset kind,
    the scene folder, ``--camera-models`` for RobotCar only, and an ``--out`` that holds no run."""
    if dataset not in DATASET_FOLDERS:
        raise AtLocError(f"--dataset {dataset}: must be {' or '.join(DATASET_FOLDERS)} (the datasets the "
                         f"imported code bases read)")
    root, out = Path(root).absolute(), Path(out).absolute()
    if not (root / scene).is_dir():
        raise AtLocError(f"--root {root} --scene {scene}: no folder {root / scene}")
    if camera_models is not None and not dataset_format(dataset).undistorts:
        raise AtLocError("--camera-models applies to --dataset robotcar only")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise AtLocError(f"--out {out}: exists and is not empty; an import never overwrites a run")
    return root, out


def loss_weight_tensors(weights: dict[str, float]) -> dict:
    """A checkpoint's learned loss weights (``sax, saq, srx, srq``: the names the AtLoc release and geomapnet
    share) under this project's names, as the scalar tensors an inference checkpoint holds."""
    ours = {LOSS_WEIGHT_NAMES[k]: v for k, v in weights.items() if k in LOSS_WEIGHT_NAMES}
    return {k: _scalar(v) for k, v in ours.items()}


def write_run_folder(out: Path, cfg, run_stats, payload: dict, provenance: dict) -> None:
    """Write an imported run: ``config.json``, ``stats.json``, ``checkpoints/last.pt`` (the inference part of
    ``payload``) and ``import.json``, assembled in a temporary folder beside ``out`` and renamed into place (an
    empty ``out`` is replaced; nothing is left behind on failure)."""
    tmp = out.parent / f".{out.name}.import-{socket.gethostname()}-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        run = RunDir(tmp)
        run.checkpoints.mkdir(parents=True)
        cfg.save(run.config)
        run_stats.save(run.stats)
        save_checkpoint(run.last, inference_payload(payload))
        write_json_atomic(tmp / IMPORT_FILE, provenance)
        if out.is_dir():
            out.rmdir()  # empty (checked by check_import_target)
        os.replace(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def scene_train_mean(data, splits: dict | None) -> np.ndarray:
    """Mean training position of a scene over the recorded training split (the scene's own when ``splits`` is
    None): the mean-position baseline, from its pose files alone."""
    index = open_split(data, "train", list(splits["train"]) if splits else None, require_images=False)
    return index.positions.mean(axis=0)


def check_test_split(data, splits: dict | None, whose: str) -> None:
    """AtLocError (one line) unless the scene holds every sequence of the recorded test split (``whose``: the
    release's, geomapnet's; the scene's own when ``splits`` is None) with readable poses: the evaluation an
    imported run is for reads them."""
    names = list(splits["test"]) if splits else None
    try:
        open_split(data, "test", names, require_images=False)
    except AtLocError as exc:
        wanted = f"{whose} test split ({', '.join(names)})" if names else "its test split"
        raise AtLocError(f"--root {data.root} --scene {data.scene}: cannot read {wanted} there "
                         f"({first_line(exc)})") from None


def protocol_sequences(run: Path, data, kind: str, split: str, protocol: str = "release"
                       ) -> tuple[list[str] | None, str]:
    """(the sequences ``protocol`` (``release`` or ``geomapnet``) evaluates as ``split``, where that list came
    from) for a run.

    A run imported for that protocol: the split its ``import.json`` recorded (the source's split files). Any
    other run on a scene the protocol's source ships (not a generated one, which declares its own sequences): the
    source's recorded split (``atloc.data.release.RECORDED``, ``atloc.data.geomapnet.RECORDED``; geomapnet's
    7-Scenes split is the dataset's own). Otherwise (None, the scene's own split files).
    """
    provenance = read_import(run)
    if provenance is not None and provenance.get("protocol", "release") == protocol:
        recorded = provenance.get("splits")
        if recorded and recorded.get(split):
            return list(recorded[split]), recorded["source"]
        return None, "the scene's own split files"
    table = recorded_files(protocol)
    if ((kind, data.scene) in table and table[(kind, data.scene)].splits and data.root is not None
            and not (Path(data.root) / data.scene / METADATA_FILE).is_file()):
        source = table[(kind, data.scene)]
        return list(source.splits[split]), source.source
    return None, "the scene's own split files"


def recorded_files(protocol: str) -> dict:
    """(dataset, scene) -> the statistics and splits the protocol's source ships (``ReleaseStats``)."""
    if protocol == "ms-transformer":  # it ships label files, not statistics (atloc.runs.ms_transformer_import)
        return {}
    if protocol == "geomapnet":
        from atloc.data.geomapnet import RECORDED
    else:
        from atloc.data.release import RECORDED
    return RECORDED


def release_caveats(cfg, kind: str, generated: bool, who: str = "the release") -> list[str]:
    """What an imported protocol cannot reproduce for a run of config ``cfg``, one sentence each: the LSTM's
    random initial states (the AtLoc release's), and (RobotCar, not a generated scene) images that are not
    undistorted; ``who`` undistorted them (``the release``, ``geomapnet``)."""
    out = []
    if cfg.model == "atloc-lstm":
        out.append("LSTM initial states: zero here, while the release's FourDirectionalLSTM draws them with "
                   "torch.randn at every forward pass, in evaluation too (its predictions are not reproducible)")
    if dataset_format(kind).undistorts and not generated and cfg.data.camera_models is None:
        out.append(f"images not undistorted (no --camera-models): {who} undistorted them with the SDK's "
                   "camera model")
    return out


def _scalar(value: float):
    if not math.isfinite(value):
        raise AtLocError(f"a learned loss weight is {value}")
    return torch.tensor(float(value))
