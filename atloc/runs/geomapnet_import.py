"""``atloc import --model posenet|mapnet``: a run folder from a checkpoint NVlabs/geomapnet trained.

geomapnet's ``common/train.py`` saves ``{"epoch", "model_state_dict", "optim_state_dict",
"criterion_state_dict"}`` as ``epoch_NNN.pth.tar`` (torch 0.4.1's pickle), ``epoch_N`` before training epoch N
(0-based), so after N epochs, as the AtLoc release. Its PoseNet (``models/posenet.py``) is torchvision's
ResNet34 with ``avgpool`` -> ``AdaptiveAvgPool2d(1)`` and ``fc`` -> ``Linear(512, 2048)``, then ReLU, dropout and
``fc_xyz`` / ``fc_wpqr`` (3 each: position, log quaternion): this project's ``posenet`` family key for key.
MapNet (and MapNet++, the same network fine-tuned) wraps it as ``self.mapnet``, so its keys start with
``mapnet.``; at test time it predicts each frame with that PoseNet (eval.py keeps the middle frame of each
tuple, whose offset is 0: the frame itself), so ``mapnet`` loads the same network.

The variant comes from the keys (``mapnet.`` means MapNet) and ``--model`` must agree; DataParallel's
``module.`` is stripped where it stands (geomapnet's own ``load_state_dict`` takes whatever prefix separates
the first parameter names). The weights load strictly: a missing or extra key is an error naming the file and
the first keys (only BatchNorm's ``num_batches_tracked``, which torch 0.4.0 did not write, may be absent).

The run folder is the release import's (``atloc.runs.release_import.write_import``): ``config.json``
(``preprocess="release"``: torchvision 0.2's ``Resize(256)``, PIL bilinear with the long side truncated; the
square centre crop 256 the explain layer reads; dropout 0, geomapnet's ``F.dropout`` without ``training=``
being a no-op under torch 0.4.1; RobotCar ``ground_truth="release"``), ``stats.json`` (``stats.txt``'s mean and
the square root of its variance; ``pose_stats.txt``'s mean and std, for 7-Scenes too, as eval.py reads it),
an inference ``last.pt`` and ``import.json`` with ``protocol: geomapnet``: ``atloc eval`` then scores the
whole resized image, as geomapnet's eval.py (``atloc.evaluate``).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import torch

from atloc.data.formats import dataset_format
from atloc.data.geomapnet import LICENCE, RECORDED, read_geomapnet_stats
from atloc.data.pairing import release_shifts
from atloc.data.stats import PoseStats
from atloc.errors import AtLocError, CheckpointError
from atloc.models import build_model, infer_model_name
from atloc.models.torch_file import read_torch_file
from atloc.runs.release_import import (ImportedStats, ImportResult, check_import_target, check_test_split,
                                       epoch_note, import_statistics, imported_data_config, scene_train_mean,
                                       write_import)

log = logging.getLogger(__name__)

#: The families a geomapnet checkpoint loads as.
GEOMAPNET_MODELS = ("posenet", "mapnet")
#: MapNet's PoseNet attribute (``MapNet(mapnet=posenet)``) and DataParallel's, as key prefixes.
MAPNET_PREFIX, PARALLEL_PREFIX = "mapnet.", "module."
#: What each family is called in messages.
TITLES = {"posenet": "PoseNet", "mapnet": "MapNet"}
#: Keys a checkpoint may lack: BatchNorm's batch counter (torch 0.4.1 added it; unused in evaluation).
OPTIONAL_SUFFIX = "num_batches_tracked"
#: How many keys an error names.
SHOWN_KEYS = 3


@dataclass
class GeomapnetCheckpoint:
    model: object  # the built network (``build_model(name)``) with the checkpoint's weights, eval mode
    name: str  # posenet or mapnet
    epoch: int | None
    #: the loss weights of ``criterion_state_dict`` (PoseNetCriterion ``sax, saq``; MapNetCriterion ``srx, srq``)
    criterion: dict[str, float] = field(default_factory=dict)
    #: the prefixes stripped from the keys, outermost first (``module.``, ``mapnet.``)
    prefixes: list[str] = field(default_factory=list)


def strip_prefixes(state: dict) -> tuple[dict, list[str]]:
    """The state dict without the ``module.`` and ``mapnet.`` prefixes every key carries, and those prefixes in
    the order they were stripped (``module.mapnet.`` -> both)."""
    prefixes = []
    while state:
        prefix = next((p for p in (PARALLEL_PREFIX, MAPNET_PREFIX) if all(k.startswith(p) for k in state)), None)
        if prefix is None:
            break
        state = {k[len(prefix):]: v for k, v in state.items()}
        prefixes.append(prefix)
    return state, prefixes


def family_of_keys(raw_keys: list[str], prefixes: list[str]) -> str:
    """``mapnet`` when the keys are MapNet's (every key, or any key under DataParallel's prefix, starts with
    ``mapnet.``), else ``posenet``."""
    if MAPNET_PREFIX in prefixes:
        return "mapnet"
    inner = [k[len(PARALLEL_PREFIX):] if k.startswith(PARALLEL_PREFIX) else k for k in raw_keys]
    return "mapnet" if any(k.startswith(MAPNET_PREFIX) for k in inner) else "posenet"


def _keys_said(keys: list[str]) -> str:
    shown = ", ".join(keys[:SHOWN_KEYS])
    return shown + (f" (+{len(keys) - SHOWN_KEYS} more)" if len(keys) > SHOWN_KEYS else "")


def load_geomapnet_checkpoint(path: str | Path, name: str | None = None) -> GeomapnetCheckpoint:
    """Build the network a geomapnet checkpoint holds and load its weights strictly (module docstring).

    ``name``: ``posenet`` or ``mapnet``, checked against the keys (default: what the keys say). Raises
    CheckpointError (one line naming the file) for an unreadable file or one holding code
    (``read_torch_file``), no ``model_state_dict``, the other variant's keys, missing or extra keys, or weights
    of other shapes.
    """
    path = Path(path)
    if name is not None and name not in GEOMAPNET_MODELS:
        raise AtLocError(f"--model {name}: a geomapnet checkpoint is one of {', '.join(GEOMAPNET_MODELS)}")
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    raw = read_torch_file(path, "a geomapnet checkpoint")
    if not isinstance(raw, dict) or not isinstance(raw.get("model_state_dict"), dict):
        raise CheckpointError(f"{path}: no 'model_state_dict' in the checkpoint (geomapnet's train.py saves one)")
    raw_state = raw["model_state_dict"]
    not_tensor = [k for k, v in raw_state.items() if not isinstance(v, torch.Tensor)]
    if not_tensor:
        raise CheckpointError(f"{path}: model_state_dict holds values that are not tensors ({_keys_said(not_tensor)})")
    state, prefixes = strip_prefixes(dict(raw_state))
    found = family_of_keys(list(raw_state), prefixes)
    if name is not None and name != found:
        said = ("MapNet's (keys mapnet.*)" if found == "mapnet" else
                "PoseNet's (no key under mapnet.)")
        raise CheckpointError(f"{path}: its keys are geomapnet {said}, not {TITLES[name]}'s: import it with "
                              f"--model {found}")
    model = build_model(found, pretrained=False, init_weights=False)  # every parameter is loaded next, strictly
    expected = model.state_dict()
    missing = [k for k in expected if k not in state and not k.endswith(OPTIONAL_SUFFIX)]
    extra = [k for k in state if k not in expected]
    if missing or extra:
        parts = ([f"missing keys {_keys_said(missing)}"] if missing else []) + (
            [f"extra keys {_keys_said(extra)}"] if extra else [])
        hint = ""
        try:
            atloc = infer_model_name(state)
        except AtLocError:
            atloc = None
        if atloc in ("atloc", "atloc-lstm", "atloc-plus"):
            hint = f"; the keys are an AtLoc release {atloc!r} checkpoint's: import it with --model {atloc}"
        raise CheckpointError(f"{path}: weights do not fit geomapnet's {TITLES[found]}: {'; '.join(parts)}{hint}")
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as exc:  # a shape that differs
        detail = " ".join(str(exc).split())[:300]
        raise CheckpointError(f"{path}: weights do not fit geomapnet's {TITLES[found]}: {detail}") from None
    criterion_state, _ = strip_prefixes(dict(raw.get("criterion_state_dict") or {}))
    criterion = {k: float(v.reshape(-1)[0]) for k, v in criterion_state.items()
                 if isinstance(v, torch.Tensor) and v.numel() == 1}
    epoch = raw.get("epoch")
    if epoch is not None and not isinstance(epoch, int):
        raise CheckpointError(f"{path}: 'epoch' is {epoch!r}, not a whole number")
    return GeomapnetCheckpoint(model.eval(), found, epoch, criterion, prefixes)


def import_geomapnet(checkpoint: Path, dataset: str, root: Path, scene: str, out: Path, stats: Path | None = None,
                     model: str | None = None, camera_models: Path | None = None) -> ImportResult:
    """Write the run folder ``out`` for the geomapnet checkpoint ``checkpoint`` (module docstring).

    Args:
        checkpoint: geomapnet's ``epoch_NNN.pth.tar`` (PoseNet, MapNet or MapNet++).
        dataset: ``robotcar`` or ``7scenes``; root: the folder holding the scene folders; scene: ``loop``...
        out: the run folder to create (must not hold a run).
        stats: geomapnet's ``data/<Dataset>/<scene>/`` (``stats.txt``, ``pose_stats.txt``; RobotCar split files
            when it holds them); by default geomapnet's files recorded for the scenes it ships
            (``atloc.data.geomapnet.RECORDED``).
        model: ``posenet`` or ``mapnet`` (``--model``): an error when the keys say the other.
        camera_models: RobotCar: the SDK's ``models/`` folder, to undistort as geomapnet's
            process_robotcar_images.py did.

    Raises AtLocError (one line naming the file or value) before anything is written.
    """
    if model is not None and model not in GEOMAPNET_MODELS:
        raise AtLocError(f"--model {model}: a geomapnet checkpoint is one of {', '.join(GEOMAPNET_MODELS)}")
    root, out = check_import_target(dataset, root, scene, out, camera_models)
    loaded = load_geomapnet_checkpoint(checkpoint, model)
    files, splits, splits_source = import_statistics(stats, dataset, scene, RECORDED, read_geomapnet_stats,
                                                     "geomapnet", "geomapnet")
    data = imported_data_config(dataset, root, scene, camera_models)
    check_test_split(data, splits, "geomapnet's")
    pose = PoseStats(files.pose_mean, files.pose_std)  # eval.py un-normalises with pose_stats.txt, either dataset
    # RobotCar's pose_stats.txt mean is the training positions' mean (its loader computes it); 7-Scenes' is 0
    train_mean = pose.t_mean if dataset_format(dataset).normalises_translation else scene_train_mean(data, splits)
    pose_source = f"{files.source.rstrip('/')}/pose_stats.txt"
    title = TITLES[loaded.name]
    notes = [f"model: geomapnet's {title}" + (" (or MapNet++: the same network, fine-tuned), which predicts each "
                                             "frame with its PoseNet: eval.py keeps the middle frame of each "
                                             "tuple, the frame itself" if loaded.name == "mapnet" else ""),
             "dropout: geomapnet's PoseNet calls F.dropout without training=, which torch 0.4.1 defaults to False: "
             "the model trained and was evaluated without dropout",
             "test-time images: Resize(256) of torchvision 0.2 (preprocess=release) and no crop, the whole resized "
             "image (atloc eval --protocol geomapnet); the run's crop_size 256 is the square centre crop the "
             "explain layer reads",
             epoch_note(loaded.epoch, "geomapnet's trainer")]
    if loaded.prefixes:
        notes.append(f"keys: the prefixes {', '.join(loaded.prefixes)} stripped")
    if loaded.name == "mapnet":
        notes.append("not reproduced: eval.py --pose_graph (MapNet+PGO, pose-graph optimisation with visual "
                     "odometry)")
    if release_shifts(dataset):
        notes.append("ground truth and pairing: geomapnet's robotcar.py is the AtLoc release's loader (the "
                     "samarth-robo SDK fork's interpolate_ins_poses under Python 2.7), so ground truth release and "
                     "pairing release; --pairing release-processed scores the images as its "
                     "process_robotcar_images.py stored them")
    write_import(out, checkpoint, loaded.name, loaded.model, loaded.epoch, loaded.criterion, data,
                 ImportedStats(files, pose, pose_source, train_mean), splits, splits_source, "geomapnet", notes,
                 {"family_source": "NVlabs/geomapnet models/posenet.py", "prefixes": loaded.prefixes,
                  "licence": LICENCE})
    return ImportResult(out, loaded.name, loaded.epoch, dict(loaded.criterion), files.source, pose_source,
                        splits_source, None if splits is None else list(splits["test"]), protocol="geomapnet",
                        licence=LICENCE)


def looks_like_mapnet(path: Path) -> bool:
    """Whether a readable checkpoint's ``model_state_dict`` keys are geomapnet's MapNet's (for a hint; any
    failure to read it answers False)."""
    try:
        raw = read_torch_file(Path(path), "a geomapnet checkpoint", mmap=True)
    except AtLocError:
        return False
    state = raw.get("model_state_dict") if isinstance(raw, dict) else None
    if not isinstance(state, dict) or not state:
        return False
    stripped, prefixes = strip_prefixes(dict(state))
    return family_of_keys(list(state), prefixes) == "mapnet"
