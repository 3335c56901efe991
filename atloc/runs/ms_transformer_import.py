"""``atloc import --model ms-transformer``: a run folder from a checkpoint yolish/multi-scene-pose-transformer
trained (MS-Transformer, Shavit et al., ICCV 2021).

Its ``main.py`` saves a raw ``state_dict`` (``torch.save(model.state_dict(), ...)``: no epoch, no loss
weights); ``atloc.models.ms_transformer.load_ms_transformer_state_dict`` reads it as data (a pickle holding
code is refused), and every size but the attention heads' count comes from its shapes (``nhead`` 8, the
released models'). The network is multi-scene; a run here is of one scene, chosen by name (``--scene``, or
``--ms-scene`` when the folder is named otherwise): the original numbers its scenes by ``np.unique`` of the
label file's names, so a 7-scene checkpoint's are ``SEVEN_SCENES`` (sorted) and a 4-scene Cambridge one's
``CAMBRIDGE_FOUR``.

The run: ``config.json`` with the original's test-time transform (``util/utils.py``'s ``test_transforms``:
``Resize(256)``, ``CenterCrop(224)`` of torchvision under Python 3, ``preprocess="torchvision"``: PIL
bilinear with the long side truncated, the crop's origin ``round((n - 224) / 2)`` with Python 3's rounding),
``stats.json`` with ImageNet's mean and std and no pose normalisation (the heads give metres), an inference
``last.pt`` whose ``architecture`` holds the sizes and the scene, and ``import.json`` (protocol
``ms-transformer``). Its errors are the project's: position L2 and ``2 acos |<q̂, q>|`` of the normalised
quaternions, as its ``utils.pose_err``; it reports ``np.nanmedian``, we report median and mean (NaN only
arises from NaN outputs, which ours keep visible).

``--labels CSV``: one of its label files (``scene, split, seq, img_path, t1..t3, q1..q4``; camera-to-world
poses, the camera centre and its rotation w first, as 7-Scenes' own pose files: on chess seq-03 frames 0 and
226 its poses are 2.6 cm and 0.67 degrees from the dslam pseudo ground truth of tsattler/visloc_pseudo_gt_limitations
read as camera-to-world, 44 and 176 degrees as world-to-camera). Its rows of the chosen scene are read
(``read_labels``), every frame it lists must exist in the scene, its test sequences are the protocol's test
split, and its poses are compared with the scene's own (the largest position and rotation differences go in
``import.json``; beyond ``LABEL_TOLERANCE`` the import stops: the labels are not of this scene's poses).
"""

from __future__ import annotations

import csv
import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from atloc.data.release import ReleaseStats
from atloc.data.sevenscenes import SEVEN_SCENES as SEVEN_SCENES_FORMAT
from atloc.data.stats import PoseStats
from atloc.errors import AtLocError, CheckpointError
from atloc.geometry import matrix_to_quat, rotation_error_deg
from atloc.models.ms_regressor import MSTransformerRegressor
from atloc.models.ms_transformer import (
    CAMBRIDGE_FOUR,
    IMAGENET_MEAN,
    IMAGENET_STD,
    SEVEN_SCENES,
    TEST_CROP,
    TEST_RESIZE,
)
from atloc.models.ms_transformer_checkpoint import (
    load_ms_transformer_state_dict,
    ms_transformer_config_from_state_dict,
)
from atloc.models.uninitialised import without_weight_init
from atloc.runs.config import DataConfig
from atloc.runs.data import open_split
from atloc.runs.release_import import (
    ImportResult,
    ImportedStats,
    check_import_target,
    check_test_split,
    scene_train_mean,
    write_import,
)

log = logging.getLogger(__name__)

REPOSITORY = "yolish/multi-scene-pose-transformer"
LICENCE = ("no licence file in yolish/multi-scene-pose-transformer: the code is read, not used (the network here "
           "is this project's own); the weights' terms are the authors'")
LABEL_COLUMNS = ("scene", "split", "seq", "img_path", "t1", "t2", "t3", "q1", "q2", "q3", "q4")
#: how far a label file's pose may be from the scene's own (metres, degrees): its numbers carry 7 or more digits
LABEL_TOLERANCE = (1e-4, 1e-2)
UNIT_TOLERANCE = 1e-3


@dataclass(frozen=True)
class Label:
    split: str
    seq: str
    frame: str  # the image file's name
    t: tuple[float, float, float]
    q: tuple[float, float, float, float]


def read_labels(path: Path, scene: str) -> list[Label]:
    """The rows of ``scene`` in one of MS-Transformer's label CSVs. A missing column, a field that is not a
    number, a non-unit quaternion or NaN: AtLocError naming the file and line."""
    path = Path(path)
    if not path.is_file():
        raise AtLocError(f"--labels {path}: no such file")
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        missing = [c for c in LABEL_COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise AtLocError(f"{path}: line 1: not an MS-Transformer label file (missing columns "
                             f"{', '.join(missing)})")
        out = []
        for line, row in enumerate(reader, start=2):
            if any(row.get(c) in (None, "") for c in LABEL_COLUMNS):
                raise AtLocError(f"{path}: line {line}: a field is missing")
            if row["scene"] != scene:
                continue
            try:
                values = [float(row[c]) for c in LABEL_COLUMNS[4:]]
            except ValueError:
                raise AtLocError(f"{path}: line {line}: a pose field is not a number") from None
            if not all(math.isfinite(v) for v in values):
                raise AtLocError(f"{path}: line {line}: the pose holds NaN or infinity")
            norm = math.sqrt(sum(v * v for v in values[3:]))
            if abs(norm - 1) > UNIT_TOLERANCE:
                raise AtLocError(f"{path}: line {line}: quaternion of norm {norm:.4f}, not a unit quaternion")
            out.append(Label(row["split"], row["seq"], Path(row["img_path"]).name, tuple(values[:3]),
                             tuple(values[3:])))
    if not out:
        raise AtLocError(f"{path}: no rows of scene {scene!r}")
    return out


def compare_labels(labels: list[Label], data) -> dict:
    """The labels against the scene's own poses: every labelled frame must exist; returns the largest position
    (metres) and rotation (degrees) difference and the labelled test sequences."""
    seqs = sorted({lab.seq for lab in labels})
    index = open_split(data, "test", seqs, require_images=False)
    where = {}
    for i, seq in enumerate(index.sequences):
        for j, path in enumerate(seq.image_paths):
            where[(seq.name, Path(path).name)] = (i, j)
    offsets = np.cumsum([0] + [len(s.frame_ids) for s in index.sequences])
    rows, missing = [], []
    for lab in labels:
        k = where.get((lab.seq, lab.frame))
        if k is None:
            missing.append(f"{lab.seq}/{lab.frame}")
        else:
            rows.append(offsets[k[0]] + k[1])
    if missing:
        raise AtLocError(f"--labels: {len(missing)} labelled frames are not in the scene "
                         f"(first: {', '.join(missing[:3])})")
    poses = index.poses[rows]
    t = np.array([lab.t for lab in labels])
    q = np.array([lab.q for lab in labels]) / np.linalg.norm([lab.q for lab in labels], axis=1, keepdims=True)
    dt = float(np.linalg.norm(poses[:, :3, 3] - t, axis=1).max())
    dr = float(rotation_error_deg(matrix_to_quat(poses[:, :3, :3]), q).max())
    return {"frames": len(labels), "max_position_difference_m": dt, "max_rotation_difference_deg": dr,
            "test_sequences": sorted({lab.seq for lab in labels if lab.split == "test"}),
            "train_sequences": sorted({lab.seq for lab in labels if lab.split == "train"})}


def scene_names(num_scenes: int) -> tuple[str, ...]:
    names = {len(SEVEN_SCENES): SEVEN_SCENES, len(CAMBRIDGE_FOUR): CAMBRIDGE_FOUR}
    if num_scenes not in names:
        raise CheckpointError(f"a checkpoint of {num_scenes} scenes: the scene names are known for the released "
                              f"7-Scenes (7) and Cambridge (4) models only")
    return names[num_scenes]


def import_ms_transformer(checkpoint: Path, dataset: str, root: Path, scene: str, out: Path,
                          stats: Path | None = None, model: str | None = None, camera_models: Path | None = None,
                          labels: Path | None = None, ms_scene: str | None = None):
    """Write the run folder ``out`` for an MS-Transformer ``checkpoint`` (module docstring); arguments as
    ``atloc.runs.release_import.import_release``'s, and ``labels`` (its label CSV), ``ms_scene`` (the scene's
    name in the checkpoint, default ``scene``). AtLocError (one line) before anything is written."""
    if model not in (None, "ms-transformer"):
        raise AtLocError(f"--model {model}: this importer reads MS-Transformer checkpoints")
    if stats is not None:
        raise AtLocError("--stats: MS-Transformer normalises with ImageNet's statistics and not its poses; "
                         "leave it out")

    if dataset != SEVEN_SCENES_FORMAT.name:  # the one format whose label files this importer checks
        raise AtLocError(f"--dataset {dataset}: MS-Transformer runs are read on 7scenes here (its Cambridge "
                         f"models are not imported yet)")
    root, out = check_import_target(dataset, root, scene, out, camera_models)
    state = load_ms_transformer_state_dict(checkpoint)
    config = ms_transformer_config_from_state_dict(state)
    names = scene_names(config.num_scenes)
    wanted = ms_scene or scene
    matches = [i for i, n in enumerate(names) if n.lower() == wanted.lower()]
    if not matches:
        raise AtLocError(f"--ms-scene {wanted}: not a scene of this checkpoint ({', '.join(names)})")
    with without_weight_init():
        net = MSTransformerRegressor(config, scene=matches[0])
    net.load_state_dict(state, strict=True)
    data = DataConfig(dataset=dataset, root=root, scene=scene, resize=TEST_RESIZE, crop_size=TEST_CROP,
                      preprocess="torchvision", val_fraction=0.0)
    checked = compare_labels(read_labels(labels, names[matches[0]]), data) if labels is not None else None
    if checked is not None and (checked["max_position_difference_m"] > LABEL_TOLERANCE[0]
                                or checked["max_rotation_difference_deg"] > LABEL_TOLERANCE[1]):
        raise AtLocError(f"--labels {labels}: its poses differ from the scene's by up to "
                         f"{checked['max_position_difference_m']:.3g} m, {checked['max_rotation_difference_deg']:.3g}°"
                         f": not labels of this scene's poses")
    splits = None
    if checked is not None and checked["test_sequences"]:
        splits = {"test": tuple(checked["test_sequences"]), "train": tuple(checked["train_sequences"])}
    check_test_split(data, splits, "the label file's")
    files = ReleaseStats(tuple(IMAGENET_MEAN), tuple(s * s for s in IMAGENET_STD),
                         source="ImageNet's mean and std (MS-Transformer's util/utils.py Normalize)")
    pose_source = "none: MS-Transformer's heads give metres"
    imported = ImportedStats(files, PoseStats.identity(), pose_source,
                             scene_train_mean(data, splits if splits and splits["train"] else None))
    notes = [f"scene: {names[matches[0]]}, index {matches[0]} of the checkpoint's {config.num_scenes} "
             f"({', '.join(names)}); the original's test loop lets its scene classifier choose",
             f"heads: {config.nhead} (their configs' 'nheads' is never read; the Transformer's default 8 is)",
             "test-time images: Resize(256) + CenterCrop(224) of torchvision under Python 3 "
             "(preprocess=torchvision)",
             "errors: position L2 and 2 acos |<q, q_true>| of normalised quaternions, as its utils.pose_err; it "
             "reports np.nanmedian, atloc eval median and mean"]
    extra = {"architecture": net.architecture(), "licence": LICENCE, "repository": REPOSITORY,
             "labels": None if checked is None else {"file": str(Path(labels).absolute()), **checked}}
    write_import(out, checkpoint, "ms-transformer", net, None, {}, data, imported, splits,
                 "the label file's" if splits else "the scene's own split files", "ms-transformer", notes,
                 extra, architecture=net.architecture())
    return ImportResult(out, "ms-transformer", None, {}, files.source, pose_source,
                        "the label file's" if splits else "the scene's own split files",
                        None if splits is None else list(splits["test"]), protocol="ms-transformer", licence=LICENCE)
