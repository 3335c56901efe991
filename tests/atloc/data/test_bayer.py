import numpy as np
import pytest

from atloc.data.bayer import demosaic_gbrg, mosaic_gbrg


@pytest.mark.parametrize("colour", [(200, 100, 30), (30, 100, 200), (10, 220, 90)])
def test_flat_colour_survives_round_trip(colour):
    rgb = np.empty((32, 48, 3), np.uint8)
    rgb[:] = colour
    back = demosaic_gbrg(mosaic_gbrg(rgb))
    # away from the border the demosaiced colour is exact for a flat image
    assert tuple(back[8:-8, 8:-8].reshape(-1, 3).min(0)) == colour
    assert tuple(back[8:-8, 8:-8].reshape(-1, 3).max(0)) == colour


def test_smooth_image_round_trip_is_close():
    yy, xx = np.mgrid[0:64, 0:96].astype(np.float64)
    rgb = np.stack([128 + 100 * np.sin(xx / 15), 128 + 100 * np.cos(yy / 11), 60 + xx + yy / 4], -1)
    rgb = rgb.clip(0, 255).astype(np.uint8)
    back = demosaic_gbrg(mosaic_gbrg(rgb)).astype(np.int16)
    err = np.abs(back[4:-4, 4:-4] - rgb[4:-4, 4:-4].astype(np.int16))
    assert err.mean() < 3.0
    # red and blue must not be swapped: their errors would then be ~100
    assert err[..., 0].mean() < 3.0 and err[..., 2].mean() < 3.0


def test_mosaic_layout_is_gbrg():
    rgb = np.zeros((2, 2, 3), np.uint8)
    rgb[..., 0], rgb[..., 1], rgb[..., 2] = 1, 2, 3  # R=1 G=2 B=3
    assert mosaic_gbrg(rgb).tolist() == [[2, 3], [1, 2]]


def test_bad_shapes():
    with pytest.raises(ValueError, match="even"):
        mosaic_gbrg(np.zeros((3, 4, 3), np.uint8))
    with pytest.raises(ValueError, match=r"\(H, W\)"):
        demosaic_gbrg(np.zeros((4, 4, 3), np.uint8))
