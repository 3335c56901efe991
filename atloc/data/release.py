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

RobotCar images: the release's ``process_robotcar.py`` read each centre image
with the SDK's ``image.load_image`` (``colour_demosaicing``'s bilinear
demosaicing, GBRG, in floating point; then ``CameraModel.undistort``) and cast
the result with ``np.uint8`` (truncation; the few border values the bilinear
kernels push past 255 wrap around), before the resize. ``ReleaseRobotCarLoader``
does the same.

``stats.txt`` holds the per-channel mean (row 1) and *variance* (row 2) of the
pixels in [0, 1]; ``pose_stats.txt`` the translation mean (row 1) and standard
deviation (row 2). ``RECORDED`` holds values of the scenes whose files the
release's README says it ships, with where they were read.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from atloc.errors import AtLocError

#: Where the recorded values were read: MapNet's release, whose data folder AtLoc's README says it builds on
#: ("We provide pre-computed values for RobotCar and 7Scenes"); AtLoc's own copies are not in the reference
#: store this project could read, so these are MapNet's.
RECORDED_SOURCE = "NVlabs/geomapnet@e9a7a8810b47304f913b05219b250680829f2946 data/<Dataset>/<scene>/"


@dataclass(frozen=True)
class ReleaseStats:
    """A scene's normalisation as the release's files hold it."""

    image_mean: tuple[float, float, float]
    image_variance: tuple[float, float, float]
    #: translation mean and std (metres), RobotCar's ``pose_stats.txt``; None for 7-Scenes (not normalised)
    pose_mean: tuple[float, float, float] | None = None
    pose_std: tuple[float, float, float] | None = None
    source: str = ""

    @property
    def image_std(self) -> tuple[float, float, float]:
        """The std the release's train.py and eval.py normalise with: the square root of the file's row 2."""
        return tuple(math.sqrt(v) for v in self.image_variance)


def _recorded(dataset: str, scene: str, mean, var, pose_mean=None, pose_std=None) -> ReleaseStats:
    folder = {"robotcar": "RobotCar", "7scenes": "7Scenes"}[dataset]
    return ReleaseStats(tuple(mean), tuple(var), None if pose_mean is None else tuple(pose_mean),
                        None if pose_std is None else tuple(pose_std),
                        RECORDED_SOURCE.replace("<Dataset>", folder).replace("<scene>", scene))


#: (dataset, scene) -> the recorded files (stats.txt; pose_stats.txt for RobotCar).
RECORDED: dict[tuple[str, str], ReleaseStats] = {
    ("robotcar", "loop"): _recorded("robotcar", "loop", (0.4924442, 0.4984831, 0.5621617),
                                    (0.0934229, 0.0932571, 0.1091389),
                                    (5736292.7439845, 620252.9973381, 110.5609640),
                                    (110.9041306, 98.5296895, 1.3837798)),
    ("robotcar", "full"): _recorded("robotcar", "full", (0.5545220, 0.5545220, 0.5545220),
                                    (0.0902526, 0.0902526, 0.0902526),
                                    (5735463.5530597, 620011.0471804, 104.4224044),
                                    (369.8005511, 265.4193959, 3.1115201)),
    ("7scenes", "chess"): _recorded("7scenes", "chess", (0.5009650708326967, 0.44131254119115326, 0.4458285283490355),
                                    (0.04329720281018845, 0.05278270383679337, 0.04760929057962018)),
    ("7scenes", "fire"): _recorded("7scenes", "fire", (0.5222627479256025, 0.4620521564670138, 0.4212473626365915),
                                   (0.05550322239689903, 0.05943252514694064, 0.05525370066993807)),
    ("7scenes", "heads"): _recorded("7scenes", "heads", (0.4570619554738563, 0.4504317877348855, 0.45860575164675245),
                                    (0.0787417062494827, 0.07747845434384654, 0.07183367877515742)),
    ("7scenes", "office"): _recorded("7scenes", "office", (0.4703657901067227, 0.4414751487847252, 0.4351020758221029),
                                     (0.071051398043776, 0.07191485421006868, 0.06783299267371162)),
    ("7scenes", "pumpkin"): _recorded("7scenes", "pumpkin",
                                      (0.5503370888799516, 0.4492568432042766, 0.4579284152018214),
                                      (0.040531586125575447, 0.04899782680513673, 0.03385843494567825)),
    ("7scenes", "redkitchen"): _recorded("7scenes", "redkitchen",
                                         (0.5262172203420504, 0.44004530645278234, 0.43208461913515117),
                                         (0.048724596330763648, 0.06484063059696283, 0.057242557972325747)),
    ("7scenes", "stairs"): _recorded("7scenes", "stairs",
                                     (0.4472714732115507, 0.4312183359438831, 0.4291487246732027),
                                     (0.03258580609153208, 0.026187369714893854, 0.012088559224843476)),
}


def read_stats_file(path: Path) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """A release statistics file (``stats.txt`` or ``pose_stats.txt``): two rows of three numbers.

    Raises AtLocError naming the file when it is missing, not numbers, or not 2x3.
    """
    path = Path(path)
    if not path.is_file():
        raise AtLocError(f"{path}: no such statistics file")
    try:
        rows = [line.split() for line in path.read_text().splitlines() if line.strip()]
        values = np.array(rows, dtype=np.float64)
    except ValueError:
        raise AtLocError(f"{path}: not a release statistics file (two rows of three numbers)") from None
    if values.shape != (2, 3):
        shape = "x".join(map(str, values.shape)) if values.ndim == 2 else f"{len(rows)} rows of unequal length"
        raise AtLocError(f"{path}: holds {shape} numbers, a release statistics file holds 2x3 "
                         f"(mean; variance or std)")
    if not np.isfinite(values).all():
        raise AtLocError(f"{path}: holds a value that is not finite")
    return tuple(map(float, values[0])), tuple(map(float, values[1]))


def read_release_stats(folder: Path, dataset: str) -> ReleaseStats:
    """``stats.txt`` (and for RobotCar ``pose_stats.txt``) of a release scene folder (``data/<Dataset>/<scene>/``)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise AtLocError(f"--stats {folder}: not a directory")
    mean, var = read_stats_file(folder / "stats.txt")
    if any(v <= 0 for v in var):
        raise AtLocError(f"{folder / 'stats.txt'}: row 2 (the variance) must be positive, got {var}")
    pose_mean = pose_std = None
    if dataset == "robotcar":
        pose_mean, pose_std = read_stats_file(folder / "pose_stats.txt")
        if any(s <= 0 for s in pose_std):
            raise AtLocError(f"{folder / 'pose_stats.txt'}: row 2 (the std) must be positive, got {pose_std}")
    return ReleaseStats(mean, var, pose_mean, pose_std, str(folder))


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
    from PIL import Image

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


# ---------------------------------------------------------------- RobotCar images as process_robotcar.py prepared them


class ReleaseRobotCarLoader:
    """A RobotCar centre image as the release's ``process_robotcar.py`` stored it, before its resize: the SDK's
    demosaicing (``colour_demosaicing.demosaicing_CFA_Bayer_bilinear``, pattern GBRG) in floating point, the
    SDK camera model's undistortion when given, then ``np.uint8`` (module docstring). (H, W, 3) uint8 RGB."""

    def __init__(self, camera=None):
        self.camera = camera  # atloc.data.undistort.CameraModel or None

    @property
    def cache_name(self) -> str:
        base = f"{__name__}.ReleaseRobotCarLoader"
        return base if self.camera is None else f"{base}+undistort:{self.camera.name}:{self.camera.digest}"

    def __call__(self, path: Path) -> np.ndarray:
        import warnings

        with warnings.catch_warnings():  # its other algorithms import scipy names scipy deprecates
            warnings.simplefilter("ignore", DeprecationWarning)
            from colour_demosaicing import demosaicing_CFA_Bayer_bilinear

        from atloc.data.robotcar import read_bayer

        mosaic = read_bayer(path)
        raw = mosaic.astype(np.float64)
        if mosaic.dtype == np.uint16:  # the release's files are 8-bit; a 16-bit mosaic to 8-bit units first
            raw = raw / 257.0
        rgb = demosaicing_CFA_Bayer_bilinear(raw, "GBRG")
        if self.camera is not None:
            rgb = self.camera.undistort(rgb.astype(np.float32))
        return release_uint8(rgb)


def release_uint8(values: np.ndarray) -> np.ndarray:
    """``np.uint8(float array)`` as the release's numpy did it on x86: truncation toward zero, then modulo 256."""
    return np.trunc(values).astype(np.int64).astype(np.uint8)
