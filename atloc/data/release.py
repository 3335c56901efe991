"""The original release's test-time image geometry and its normalisation files.

The release (BingCS/AtLoc, Python 2.7, torchvision 0.2) evaluates with
``Resize(256)``, ``CenterCrop(256)``, ``ToTensor()``, ``Normalize(mean=stats[0],
std=sqrt(stats[1]))``. Two details of that stack differ from this project's
own pipeline (``atloc.data.image_store.resize_short_side`` and
``atloc.data.transforms.crop_origin``), and ``DataConfig.preprocess =
"release"`` reproduces them:

- ``Resize`` scales the short side to the size and *truncates* the long one
  (``int(size * long / short)``), with PIL's bilinear filter (antialiased when
  shrinking);
- ``CenterCrop`` puts the corner at ``int(round((h - size) / 2.))``: Python 2's
  ``round`` takes halves away from zero, so an odd margin (341 - 256 = 85)
  puts the crop one pixel right of the floor-centred crop.

RobotCar images as the release's ``process_robotcar.py`` prepared them: ``atloc.data.release_images``.

``stats.txt`` holds the per-channel mean (row 1) and *variance* (row 2) of the
pixels in [0, 1]; ``pose_stats.txt`` the translation mean (row 1) and standard
deviation (row 2); ``train_split.txt`` and ``test_split.txt`` the sequences of
each split, in order, a line starting with ``#`` left out (``release_split``).
``RECORDED`` holds the release's own files of the scenes it ships, parsed from
their verbatim copies in ``atloc.data.release_files``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from atloc.data.formats import dataset_format
from atloc.data.release_files import FILES, SOURCE_COMMIT, SOURCE_REPOSITORY
from atloc.data.robotcar import ROBOTCAR
from atloc.data.sevenscenes import SEVEN_SCENES
from atloc.errors import AtLocError

#: Where the recorded values were read: the release's own ``data/`` folder (``atloc.data.release_files``).
RECORDED_SOURCE = f"{SOURCE_REPOSITORY}@{SOURCE_COMMIT} data/<Dataset>/<scene>/"
#: The release's folder of each dataset format it read, under its ``data/`` (the datasets it was trained on).
DATASET_FOLDERS = {ROBOTCAR.name: "RobotCar", SEVEN_SCENES.name: "7Scenes"}
#: The release's split files (the same names for both datasets; this project's 7-Scenes reader reads the
#: dataset's own TrainSplit.txt / TestSplit.txt instead).
SPLIT_FILES = {"train": "train_split.txt", "test": "test_split.txt"}
#: The formats whose release split files name sequences ``sequenceN`` (the folder ``seq-NN``), by title; the
#: others' lines are folder names.
NUMBERED_SPLIT_LINES = {SEVEN_SCENES.name: SEVEN_SCENES.title}


@dataclass(frozen=True)
class ReleaseStats:
    """A scene's normalisation and splits as the release's files hold them."""

    image_mean: tuple[float, float, float]
    image_variance: tuple[float, float, float]
    #: translation mean and std (metres), RobotCar's ``pose_stats.txt``; None for 7-Scenes (not normalised)
    pose_mean: tuple[float, float, float] | None = None
    pose_std: tuple[float, float, float] | None = None
    source: str = ""
    #: split -> the sequence folders its split file lists, in order; None where the folder has no split files
    splits: dict[str, tuple[str, ...]] | None = None

    @property
    def image_std(self) -> tuple[float, float, float]:
        """The std the release's train.py and eval.py normalise with: the square root of the file's row 2."""
        return tuple(math.sqrt(v) for v in self.image_variance)


def parse_stats_text(text: str, where: str) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """The two rows of three numbers of a release statistics file's text; AtLocError naming ``where`` otherwise."""
    try:
        rows = [line.split() for line in text.splitlines() if line.strip()]
        values = np.array(rows, dtype=np.float64)
    except ValueError:
        raise AtLocError(f"{where}: not a release statistics file (two rows of three numbers)") from None
    if values.shape != (2, 3):
        shape = "x".join(map(str, values.shape)) if values.ndim == 2 else f"{len(rows)} rows of unequal length"
        raise AtLocError(f"{where}: holds {shape} numbers, a release statistics file holds 2x3 "
                         f"(mean; variance or std)")
    if not np.isfinite(values).all():
        raise AtLocError(f"{where}: holds a value that is not finite")
    return tuple(map(float, values[0])), tuple(map(float, values[1]))


def read_stats_file(path: Path) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """A release statistics file (``stats.txt`` or ``pose_stats.txt``): two rows of three numbers.

    Raises AtLocError naming the file when it is missing, not numbers, or not 2x3.
    """
    path = Path(path)
    if not path.is_file():
        raise AtLocError(f"{path}: no such statistics file")
    return parse_stats_text(path.read_text(), str(path))


def release_split(text: str, dataset: str, where: str) -> tuple[str, ...]:
    """The sequence folders a release split file lists, read as the release's loaders read it.

    ``data/dataloaders.py`` keeps every line that does not *start* with ``#`` (``not l.startswith('#')``: a
    ``#`` after a space is no comment), right-stripped, in file order. RobotCar's lines are folder names;
    7-Scenes' are ``sequenceN``, read as ``int(l.split('sequence')[-1])``, the folder ``seq-NN``. A blank line
    (which would name the scene folder itself there) is skipped. AtLocError naming ``where`` (and the line)
    for a 7-Scenes line without a number, or a file that lists nothing.
    """
    numbered = dataset in NUMBERED_SPLIT_LINES
    names = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        if line.startswith("#") or not line.strip():
            continue
        if numbered:
            try:
                names.append(f"seq-{int(line.rstrip().split('sequence')[-1]):02d}")
            except ValueError:
                raise AtLocError(f"{where}:{lineno}: {line.strip()!r} is not a {NUMBERED_SPLIT_LINES[dataset]} "
                                 f"split line (sequenceN)") from None
        else:
            names.append(line.rstrip())
    if not names:
        raise AtLocError(f"{where}: lists no sequence (every line is blank or starts with #)")
    return tuple(names)


def _recorded(dataset: str, scene: str) -> ReleaseStats:
    folder = f"{DATASET_FOLDERS[dataset]}/{scene}"
    where = f"{SOURCE_REPOSITORY}@{SOURCE_COMMIT[:7]} data/{folder}"
    mean, var = parse_stats_text(FILES[f"{folder}/stats.txt"], f"{where}/stats.txt")
    pose_mean = pose_std = None
    if dataset_format(dataset).normalises_translation:  # 7-Scenes' pose_stats.txt is mean 0, std 1
        pose_mean, pose_std = parse_stats_text(FILES[f"{folder}/pose_stats.txt"], f"{where}/pose_stats.txt")
    splits = {split: release_split(FILES[f"{folder}/{name}"], dataset, f"{where}/{name}")
              for split, name in SPLIT_FILES.items()}
    return ReleaseStats(mean, var, pose_mean, pose_std,
                        RECORDED_SOURCE.replace("<Dataset>", DATASET_FOLDERS[dataset]).replace("<scene>", scene),
                        splits)


#: (dataset, scene) -> the release's files of the scene (stats.txt; pose_stats.txt for RobotCar; both splits).
RECORDED: dict[tuple[str, str], ReleaseStats] = {
    (dataset, key.split("/")[1]): _recorded(dataset, key.split("/")[1])
    for dataset, folder in DATASET_FOLDERS.items() for key in FILES
    if key.startswith(folder + "/") and key.endswith("/stats.txt")
}


def read_release_stats(folder: Path, dataset: str) -> ReleaseStats:
    """``stats.txt`` (and for RobotCar ``pose_stats.txt``) of a release scene folder (``data/<Dataset>/<scene>/``),
    with its split files when it holds them (both or neither: the release's folders hold both)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise AtLocError(f"--stats {folder}: not a directory")
    mean, var = read_positive_stats(folder / "stats.txt", "the variance")
    pose_mean = pose_std = None
    if dataset_format(dataset).normalises_translation:
        pose_mean, pose_std = read_positive_stats(folder / "pose_stats.txt", "the std")
    return ReleaseStats(mean, var, pose_mean, pose_std, str(folder), read_split_files(folder, dataset))


def read_positive_stats(path: Path, second: str) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """``read_stats_file`` with its second row (``second``: what it holds, a variance or a std) checked positive."""
    mean, spread = read_stats_file(path)
    if any(v <= 0 for v in spread):
        raise AtLocError(f"{path}: row 2 ({second}) must be positive, got {spread}")
    return mean, spread


def read_split_files(folder: Path, dataset: str) -> dict[str, tuple[str, ...]] | None:
    """The sequences of ``train_split.txt`` and ``test_split.txt`` in ``folder`` (``release_split``), or None when
    it holds neither; AtLocError when it holds one of them only."""
    present = {split: folder / name for split, name in SPLIT_FILES.items() if (folder / name).is_file()}
    if len(present) == 1:
        (have, path), = present.items()
        missing = next(name for split, name in SPLIT_FILES.items() if split != have)
        raise AtLocError(f"--stats {folder}: holds {path.name} but not {missing}; give both or neither")
    return {split: release_split(path.read_text(), dataset, str(path)) for split, path in present.items()} or None


# ---------------------------------------------------------------- the test-time geometry


def release_resized_shape(height: int, width: int, short_side: int) -> tuple[int, int]:
    """(H, W) after torchvision 0.2's ``Resize(short_side)``: the long side truncated, not rounded
    (``int(size * h / w)``, integer division under Python 2)."""
    if min(height, width) == short_side:
        return height, width
    if width < height:
        return short_side * height // width, short_side
    return short_side, short_side * width // height


def release_resize(image: np.ndarray, short_side: int) -> np.ndarray:
    """(H, W, 3) uint8 resized as ``transforms.Resize(short_side)`` on a PIL image (bilinear)."""
    h, w = image.shape[:2]
    nh, nw = release_resized_shape(h, w, short_side)
    if (nh, nw) == (h, w):
        return image  # torchvision returns the image unchanged when the short side already fits
    return np.asarray(Image.fromarray(np.ascontiguousarray(image)).resize((nw, nh), Image.BILINEAR))


def python2_round(x: float) -> int:
    """Python 2's ``round``: halves away from zero (Python 3 rounds them to even)."""
    return int(math.floor(abs(x) + 0.5)) * (1 if x >= 0 else -1)


def release_centre_origin(height: int, width: int, size: int) -> tuple[int, int]:
    """Top-left corner of torchvision 0.2's ``CenterCrop(size)`` under Python 2."""
    return python2_round((height - size) / 2.0), python2_round((width - size) / 2.0)
