"""The images of an Oxford RobotCar sequence: ``stereo/centre/<timestamp>.png``, the centre camera's raw
Bayer GBRG mosaic (``atloc.data.bayer``), demosaiced to RGB and, with the SDK's camera models, undistorted
(``atloc.data.undistort``); or prepared as the original release prepared them
(``atloc.data.release_images.ReleaseRobotCarLoader``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from atloc.data.bayer import demosaic_gbrg, read_bayer
from atloc.data.release_images import ReleaseRobotCarLoader
from atloc.data.undistort import CameraModel
from atloc.errors import DatasetError

#: Where a sequence folder holds its centre images, ``<timestamp>.png`` each.
IMAGE_FOLDER = "stereo/centre"


def load_image(path: Path) -> np.ndarray:
    """A centre-camera PNG (raw Bayer GBRG) as (H, W, 3) uint8 RGB.

    16-bit PNGs are demosaiced at 16 bits, then scaled to 8 (65535 -> 255).
    """
    rgb = demosaic_gbrg(read_bayer(path))
    if rgb.dtype == np.uint16:
        rgb = np.round(rgb / 257.0).astype(np.uint8)
    return rgb


class RobotCarImageLoader:
    """``load_image``, then undistortion with the SDK's camera model when one is given.

    ``cache_name`` names what the pixels depend on, for the image store's key:
    the loader, and the look-up table's content hash when undistorting.
    """

    def __init__(self, camera: CameraModel | None = None):
        self.camera = camera

    @property
    def cache_name(self) -> str:
        base = f"{load_image.__module__}.{load_image.__qualname__}"
        return base if self.camera is None else f"{base}+undistort:{self.camera.name}:{self.camera.digest}"

    def __call__(self, path: Path) -> np.ndarray:
        rgb = load_image(path)
        if self.camera is None:
            return rgb
        try:
            return self.camera.undistort(rgb)
        except DatasetError as exc:
            raise DatasetError(f"{exc} (image {path})") from None


def robotcar_image_loader(camera_models: Path | None = None, preprocess: str = "atloc"):
    """The image loader of a RobotCar scene: ``load_image``, undistorted with the SDK's ``models/`` folder
    ``camera_models`` when given (``atloc.data.undistort``); ``preprocess`` ``release``: demosaiced and cast as
    the original release prepared them (``atloc.data.release_images.ReleaseRobotCarLoader``)."""
    camera = CameraModel.read(camera_models) if camera_models is not None else None
    if preprocess == "release":
        return ReleaseRobotCarLoader(camera)
    return RobotCarImageLoader(camera)
