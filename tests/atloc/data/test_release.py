"""The release's test-time geometry, statistics files and RobotCar image preparation (atloc.data.release)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from atloc.data.release import (ReleaseRobotCarLoader, python2_round, read_release_stats, read_stats_file,
                                release_centre_origin, release_resize, release_resized_shape, release_uint8)
from atloc.errors import AtLocError


@pytest.mark.parametrize("shape, expected", [((480, 640), (256, 341)), ((960, 1280), (256, 341)),
                                             ((640, 480), (341, 256)), ((256, 300), (256, 300)),
                                             ((120, 160), (256, 341))])
def test_resized_shape_truncates_the_long_side(shape, expected):
    assert release_resized_shape(*shape, 256) == expected


@given(h=st.integers(40, 2000), w=st.integers(40, 2000), size=st.integers(32, 400))
@settings(max_examples=200, deadline=None)
def test_resized_shape_is_torchvision_0_2s_rule(h, w, size):
    """Short side to ``size``, the long side ``int(size * long / short)`` (Python 2 integer division)."""
    got = release_resized_shape(h, w, size)
    if min(h, w) == size:
        assert got == (h, w)
    else:
        assert min(got) == size
        assert max(got) == (size * max(h, w)) // min(h, w)
        assert got[0] <= got[1] if h < w else got[0] >= got[1]  # the short side stays the short side


def test_python2_rounds_halves_away_from_zero():
    assert [python2_round(x) for x in (42.5, 43.5, 0.5, -0.5, 2.4, 2.6)] == [43, 44, 1, -1, 2, 3]
    assert [round(x) for x in (42.5, 43.5)] == [42, 44]  # what Python 3 would have done instead


def test_centre_crop_corner_matches_torchvision_0_2_under_python_2():
    assert release_centre_origin(256, 341, 256) == (0, 43)
    assert release_centre_origin(256, 340, 256) == (0, 42)
    assert release_centre_origin(341, 256, 256) == (43, 0)


def test_resize_is_pil_bilinear():
    from PIL import Image

    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (96, 128, 3), dtype=np.uint8)
    expected = np.asarray(Image.fromarray(img).resize((85, 64), Image.BILINEAR))
    np.testing.assert_array_equal(release_resize(img, 64), expected)
    assert release_resize(img[:64], 64) is not None and release_resize(img[:64], 64).shape == (64, 128, 3)


def test_uint8_truncates_and_wraps():
    np.testing.assert_array_equal(release_uint8(np.array([0.0, 200.9, 255.0, 256.5, 325.5])),
                                  np.array([0, 200, 255, 0, 69], np.uint8))


def hand_bilinear_gbrg(raw: np.ndarray) -> np.ndarray:
    """Bilinear demosaicing written out: each channel's samples on its GBRG sites, convolved with the
    bilinear kernels (scipy's default reflect border), no normalisation at the border (as the SDK's)."""
    from scipy.ndimage import convolve

    h, w = raw.shape
    r, g, b = (np.zeros((h, w)) for _ in range(3))
    g[0::2, 0::2], g[1::2, 1::2] = 1, 1
    b[0::2, 1::2] = 1
    r[1::2, 0::2] = 1
    k_g = np.array([[0, 1, 0], [1, 4, 1], [0, 1, 0]]) / 4
    k_rb = np.array([[1, 2, 1], [2, 4, 2], [1, 2, 1]]) / 4
    x = raw.astype(np.float64)
    return np.stack([convolve(x * r, k_rb), convolve(x * g, k_g), convolve(x * b, k_rb)], -1)


def test_robotcar_loader_demosaics_as_the_sdk_and_casts_as_the_release(tmp_path):
    import cv2

    rng = np.random.default_rng(1)
    raw = rng.integers(0, 256, (12, 16), dtype=np.uint8)
    raw[:2] = 250  # bright border rows: the bilinear kernels push some values past 255, which wrap
    cv2.imwrite(str(tmp_path / "1.png"), raw)
    got = ReleaseRobotCarLoader()(tmp_path / "1.png")
    floats = hand_bilinear_gbrg(raw)
    assert floats.max() > 255  # the wrap case is exercised
    np.testing.assert_array_equal(got, release_uint8(floats))
    assert got.shape == (12, 16, 3) and got.dtype == np.uint8


def test_stats_files_are_checked(tmp_path):
    (tmp_path / "stats.txt").write_text("0.5 0.5 0.5\n0.1 0.1 0.1\n")
    assert read_stats_file(tmp_path / "stats.txt") == ((0.5, 0.5, 0.5), (0.1, 0.1, 0.1))
    stats = read_release_stats(tmp_path, "7scenes")
    np.testing.assert_allclose(stats.image_std, np.sqrt(0.1))
    with pytest.raises(AtLocError, match="pose_stats.txt: no such statistics file"):
        read_release_stats(tmp_path, "robotcar")
    (tmp_path / "stats.txt").write_text("0.5 0.5 0.5\n-0.1 0.1 0.1\n")
    with pytest.raises(AtLocError, match="variance"):
        read_release_stats(tmp_path, "7scenes")
    (tmp_path / "stats.txt").write_text("0.5 0.5\n0.1 0.1\n")
    with pytest.raises(AtLocError, match="holds 2x2 numbers"):
        read_stats_file(tmp_path / "stats.txt")
    (tmp_path / "stats.txt").write_text("0.5 0.5 0.5\n0.1 0.1\n")
    with pytest.raises(AtLocError, match="stats.txt: not a release statistics file"):
        read_stats_file(tmp_path / "stats.txt")


def test_the_store_key_names_the_resize_method(tmp_path):
    from atloc.data.image_store import store_key

    (tmp_path / "a.png").write_bytes(b"x")
    paths = [tmp_path / "a.png"]
    assert store_key(paths, 256, "l") != store_key(paths, 256, "l", "release")
    assert store_key(paths, 256, "l") == store_key(paths, 256, "l", "atloc")
