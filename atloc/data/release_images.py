"""RobotCar images as the original release prepared them (``DataConfig.preprocess = "release"``).

The release's ``process_robotcar.py`` read each centre image
with the SDK's ``image.load_image`` (``colour_demosaicing``'s bilinear
demosaicing, GBRG, in float64; then ``CameraModel.undistort``, in float64 too)
and cast the result with ``np.uint8`` (truncation; the few border values the
bilinear kernels push past 255 wrap around), before the resize.
``ReleaseRobotCarLoader`` does the same. (The script as shipped cannot run:
its dataset's image paths point into ``centre_processed``, the folder it is
to write, even with undistortion on; and it saves item i under the i-th
timestamp of the split, not of the list the dataset's images were taken
from, which adds a frame of lag: ``atloc.data.pairing``, pairing
``release-processed``.)
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from atloc.data.bayer import read_bayer


class ReleaseRobotCarLoader:
    """A RobotCar centre image as the release's ``process_robotcar.py`` stored it, before its resize: the SDK's
    demosaicing (``colour_demosaicing.demosaicing_CFA_Bayer_bilinear``, pattern GBRG) in float64, the SDK
    camera model's undistortion in float64 when given (``CameraModel.undistort_as_sdk``), then ``np.uint8``
    (module docstring). (H, W, 3) uint8 RGB."""

    def __init__(self, camera=None):
        self.camera = camera  # atloc.data.undistort.CameraModel or None

    @property
    def cache_name(self) -> str:
        # the name it had in atloc.data.release, where the stores' keys were first written: they stay valid
        base = "atloc.data.release.ReleaseRobotCarLoader"
        # "as-sdk": images stored before the undistortion followed the SDK's float64 arithmetic are not served
        return base if self.camera is None else f"{base}+undistort-as-sdk:{self.camera.name}:{self.camera.digest}"

    def __call__(self, path: Path) -> np.ndarray:
        with warnings.catch_warnings():  # its other algorithms import scipy names scipy deprecates
            warnings.simplefilter("ignore", DeprecationWarning)
            from colour_demosaicing import demosaicing_CFA_Bayer_bilinear

        mosaic = read_bayer(path)
        raw = mosaic.astype(np.float64)
        if mosaic.dtype == np.uint16:  # the release's files are 8-bit; a 16-bit mosaic to 8-bit units first
            raw = raw / 257.0
        rgb = demosaicing_CFA_Bayer_bilinear(raw, "GBRG")
        if self.camera is not None:
            # in float64 as the SDK: a value a rounding error below a whole number truncates a level lower
            rgb = self.camera.undistort_as_sdk(rgb)
        return release_uint8(rgb)


def release_uint8(values: np.ndarray) -> np.ndarray:
    """``np.uint8(float array)`` as the release's numpy did it on x86: truncation toward zero, then modulo 256."""
    return np.trunc(values).astype(np.int64).astype(np.uint8)
