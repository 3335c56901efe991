"""Bayer GBRG mosaics (Oxford RobotCar's stereo centre camera): sampled from RGB, demosaiced, read from a PNG.

The pattern, top-left 2x2 block::

    G B
    R G

OpenCV names its Bayer codes by a different pair of pixels than the sensor
convention, and the "obvious" ``COLOR_BayerGB2RGB`` swaps red and blue for a
GBRG sensor. OpenCV 5 adds ``COLOR_BayerGBRG2RGB`` named in the sensor
convention; on older versions the same conversion is ``COLOR_BayerGR2RGB``.
``tests/atloc/data/test_bayer.py`` checks the choice by round trip.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from atloc.data.scene import read_image
from atloc.errors import DatasetError

_GBRG_TO_RGB = getattr(cv2, "COLOR_BayerGBRG2RGB", cv2.COLOR_BayerGR2RGB)


def mosaic_gbrg(rgb: np.ndarray) -> np.ndarray:
    """Sample an RGB image through a GBRG colour filter. (H, W, 3) uint8 -> (H, W) uint8.

    H and W must be even.
    """
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"expected an RGB image of shape (H, W, 3), got {rgb.shape}")
    h, w = rgb.shape[:2]
    if h % 2 or w % 2:
        raise ValueError(f"a Bayer mosaic needs even height and width, got {h}x{w}")
    raw = np.empty((h, w), dtype=rgb.dtype)
    raw[0::2, 0::2] = rgb[0::2, 0::2, 1]  # G
    raw[0::2, 1::2] = rgb[0::2, 1::2, 2]  # B
    raw[1::2, 0::2] = rgb[1::2, 0::2, 0]  # R
    raw[1::2, 1::2] = rgb[1::2, 1::2, 1]  # G
    return raw


def demosaic_gbrg(raw: np.ndarray) -> np.ndarray:
    """Demosaic a GBRG Bayer image with OpenCV. (H, W) uint8/uint16 -> (H, W, 3) RGB, same dtype."""
    if raw.ndim != 2:
        raise ValueError(f"expected a single-channel Bayer image of shape (H, W), got {raw.shape}")
    return cv2.cvtColor(raw, _GBRG_TO_RGB)


def read_bayer(path: Path) -> np.ndarray:
    """A centre-camera PNG's raw mosaic, (H, W) uint8 or uint16; DatasetError naming the file otherwise."""
    path = Path(path)
    raw = read_image(path, cv2.IMREAD_UNCHANGED)
    if raw.ndim != 2:
        raise DatasetError(f"expected a single-channel Bayer image, got shape {raw.shape}", path)
    if raw.dtype not in (np.uint8, np.uint16):
        raise DatasetError(f"unsupported pixel type {raw.dtype}", path)
    return raw
