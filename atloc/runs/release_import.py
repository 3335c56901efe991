"""``atloc import``: a run folder from a checkpoint of the original AtLoc release.

The release's ``train.py`` saves ``{"epoch", "model_state_dict",
"optim_state_dict", "criterion_state_dict"}`` (``epoch_300.pth.tar``: a
torch 0.4 pickle, possibly with DataParallel's ``module.`` prefix). The
variant comes from the key names (``atloc.models.checkpoint``). What the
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

from atloc.errors import AtLocError, first_line
from atloc.fileio import file_digest, write_json_atomic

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
    from atloc.data.index import METADATA_FILE
    from atloc.data.release import RECORDED, read_release_stats
    from atloc.data.stats import PoseStats
    from atloc.data.transforms import ImageStats
    from atloc.models import MODEL_NAMES
    from atloc.models.checkpoint import load_original_checkpoint
    from atloc.runs.checkpoint import inference_payload, save_checkpoint
    from atloc.runs.config import DataConfig, OptimConfig, TrainConfig
    from atloc.runs.layout import RunDir, RunStats

    if dataset not in ("robotcar", "7scenes"):
        raise AtLocError(f"--dataset {dataset}: must be robotcar or 7scenes")
    if model is not None and model not in MODEL_NAMES:
        raise AtLocError(f"--model {model}: must be one of {', '.join(MODEL_NAMES)}")
    root, out = Path(root).absolute(), Path(out).absolute()
    if not (root / scene).is_dir():
        raise AtLocError(f"--root {root} --scene {scene}: no folder {root / scene}")
    if camera_models is not None and dataset != "robotcar":
        raise AtLocError("--camera-models applies to --dataset robotcar only")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise AtLocError(f"--out {out}: exists and is not empty; an import never overwrites a run")

    original = load_original_checkpoint(checkpoint, name=model)
    if stats is not None:
        release = read_release_stats(Path(stats), dataset)
    elif (dataset, scene) in RECORDED:
        release = RECORDED[(dataset, scene)]
        log.info("statistics and splits of %s/%s: the release's own files, recorded from %s", dataset, scene,
                 release.source)
    else:
        known = ", ".join(s for d, s in RECORDED if d == dataset)
        raise AtLocError(f"--scene {scene}: no recorded release statistics (recorded for {dataset}: {known}); "
                         f"give --stats DIR, the release's data folder of the scene with stats.txt"
                         + (" and pose_stats.txt" if dataset == "robotcar" else ""))
    splits, splits_source = release.splits, release.source
    if splits is None and (dataset, scene) in RECORDED:  # a --stats folder without split files
        splits, splits_source = RECORDED[(dataset, scene)].splits, RECORDED[(dataset, scene)].source
    if splits is None:
        splits_source = "the scene's own split files"
        log.warning("--stats %s holds no split files and the release ships no %s/%s: the release protocol reads "
                    "the scene's own split files", stats, dataset, scene)

    image = ImageStats(release.image_mean, release.image_std)
    data = DataConfig(dataset=dataset, root=root, scene=scene, resize=RELEASE_SIZE, crop_size=RELEASE_SIZE,
                      preprocess="release", camera_models=Path(camera_models).absolute() if camera_models else None,
                      val_fraction=0.0, **({"ground_truth": "release"} if dataset == "robotcar" else {}))
    _check_test_split(data, splits)
    if dataset == "robotcar":
        pose = PoseStats(np.asarray(release.pose_mean, dtype=np.float64), np.asarray(release.pose_std,
                                                                                     dtype=np.float64))
        train_mean = np.asarray(release.pose_mean, dtype=np.float64)  # the training positions' mean
        pose_source = release.source
    else:
        pose = PoseStats.identity()  # the release's train.py writes mean 0, std 1 for 7-Scenes
        train_mean = _train_mean(data, splits)
        pose_source = "identity (7-Scenes is not normalised; the release writes mean 0, std 1)"
    run_stats = RunStats(dataset, pose, image, train_mean)
    # epoch_N is saved before epoch N (0-based) trains: N epochs done, the last of them N - 1, as our checkpoints
    # count (atloc eval shows epoch + 1)
    trained = original.epoch
    cfg = TrainConfig(out=out, model=original.name, pretrained="off", precision="fp32", dropout=0.0,
                      data=data, optim=OptimConfig(epochs=max(1, trained or 0)))
    cfg.validate()
    weights = dict(original.criterion)
    ours = {LOSS_WEIGHT_NAMES[k]: v for k, v in weights.items() if k in LOSS_WEIGHT_NAMES}
    criterion = {k: _scalar(v) for k, v in ours.items()}
    payload = {"kind": "inference", "epoch": (trained if trained is not None else 0) - 1,
               "model_name": original.name,
               "model_state_dict": original.model.state_dict(), "criterion_state_dict": criterion,
               "config": cfg.to_dict(), "stats": run_stats.to_dict()}
    notes = ["dropout: the release calls F.dropout without training=, which torch 0.4.1 defaults to False: "
             "the model trained without dropout",
             "test-time images: Resize(256) + CenterCrop(256) of torchvision 0.2 under Python 2 "
             "(preprocess=release)",
             f"epoch: the release saved epoch_{trained} before training epoch {trained} (0-based), so after "
             f"{trained} epochs: atloc eval calls it epoch {trained}" if trained is not None else
             "epoch: the checkpoint holds none"]
    if original.trained_as:
        notes.append(f"model: an {original.trained_as} checkpoint around the LSTM variant, loaded as the network "
                     f"it wraps ({original.name}): AtLoc+ predicts each frame with it (the release's eval.py keeps "
                     f"the middle frame of each tuple)")
    notes += release_caveats(cfg, dataset, generated=(root / scene / METADATA_FILE).is_file())
    provenance = {
        "source": str(Path(checkpoint).absolute()), "sha256": file_digest(Path(checkpoint)),
        "epoch": original.epoch, "model": original.name, "trained_as": original.trained_as,
        "loss_weights": weights,
        "image_stats": {"source": release.source, "mean": list(release.image_mean),
                        "variance": list(release.image_variance), "std": list(release.image_std)},
        "pose_stats": {"source": pose_source, "mean": pose.t_mean.tolist(), "std": pose.t_std.tolist()},
        "splits": None if splits is None else {"source": splits_source, **{k: list(v) for k, v in splits.items()}},
        "protocol": "release",
        "notes": notes,
    }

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
            out.rmdir()  # empty (checked above)
        os.replace(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return ImportResult(out, original.name, original.epoch, weights, release.source, pose_source, splits_source,
                        None if splits is None else list(splits["test"]))


def read_import(run: Path) -> dict | None:
    """``import.json`` of a run folder, None for a run trained here."""
    path = Path(run) / IMPORT_FILE
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except ValueError:
        raise AtLocError(f"{path}: not JSON; import the checkpoint again with `atloc import`") from None


def _train_mean(data, splits: dict | None) -> np.ndarray:
    """Mean training position of a scene over the release's training split (the mean-position baseline), from
    its pose files alone."""
    from atloc.runs.data import open_split

    index = open_split(data, "train", list(splits["train"]) if splits else None, require_images=False)
    return index.positions.mean(axis=0)


def _check_test_split(data, splits: dict | None) -> None:
    """AtLocError (one line) unless the scene holds every sequence of the release's test split with readable poses:
    the evaluation an imported run is for reads them."""
    from atloc.runs.data import open_split

    names = list(splits["test"]) if splits else None
    try:
        open_split(data, "test", names, require_images=False)
    except AtLocError as exc:
        wanted = f"the release's test split ({', '.join(names)})" if names else "its test split"
        raise AtLocError(f"--root {data.root} --scene {data.scene}: cannot read {wanted} there "
                         f"({first_line(exc)})") from None


def protocol_sequences(run: Path, data, kind: str, split: str) -> tuple[list[str] | None, str]:
    """(the sequences the release protocol evaluates as ``split``, where that list came from) for a run.

    An imported run: the split its ``import.json`` recorded (the release's split files). A run trained here on a
    scene the release ships (not a generated one, which declares its own sequences): the release's recorded
    split. Otherwise (None, the scene's own split files).
    """
    from atloc.data.index import METADATA_FILE
    from atloc.data.release import RECORDED

    provenance = read_import(run)
    if provenance is not None:
        recorded = provenance.get("splits")
        if recorded and recorded.get(split):
            return list(recorded[split]), recorded["source"]
    elif ((kind, data.scene) in RECORDED and data.root is not None
          and not (Path(data.root) / data.scene / METADATA_FILE).is_file()):
        release = RECORDED[(kind, data.scene)]
        return list(release.splits[split]), release.source
    return None, "the scene's own split files"


def release_caveats(cfg, kind: str, generated: bool) -> list[str]:
    """What the release protocol cannot reproduce for a run of config ``cfg``, one sentence each: the LSTM's
    random initial states, and (RobotCar, not a generated scene) images that are not undistorted."""
    out = []
    if cfg.model == "atloc-lstm":
        out.append("LSTM initial states: zero here, while the release's FourDirectionalLSTM draws them with "
                   "torch.randn at every forward pass, in evaluation too (its predictions are not reproducible)")
    if kind == "robotcar" and not generated and cfg.data.camera_models is None:
        out.append("images not undistorted (no --camera-models): the release undistorted them with the SDK's "
                   "camera model")
    return out


def _scalar(value: float):
    import torch

    if not math.isfinite(value):
        raise AtLocError(f"a learned loss weight is {value}")
    return torch.tensor(float(value))
