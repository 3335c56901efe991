"""The release's test-time geometry, statistics files and RobotCar image preparation (atloc.data.release)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from atloc.data.release import (python2_round, read_release_stats, read_stats_file, release_centre_origin,
                                release_resize, release_resized_shape)
from atloc.data.release_images import ReleaseRobotCarLoader, release_uint8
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


# ---------------------------------------------------------------- the release's own files (atloc.data.release_files)


def test_recorded_values_are_the_release_files():
    """The numbers and sequences as the release's data/ files state them (BingCS/AtLoc 1f540b6, typed here from
    the files), not MapNet's: loop's pose_stats.txt differs from MapNet's by 1.5 cm in the mean."""
    from atloc.data.release import RECORDED

    loop, full = RECORDED[("robotcar", "loop")], RECORDED[("robotcar", "full")]
    assert loop.pose_mean == (5736292.7289502, 620253.0134265, 110.5609196)
    assert loop.pose_std == (110.9067456, 98.5294802, 1.3838869)
    assert (loop.image_mean, loop.image_variance) == ((0.4924442, 0.4984831, 0.5621617),
                                                      (0.0934229, 0.0932571, 0.1091389))
    # test_split.txt: "# 2014-05-14-13-50-20", "# 2014-05-14-13-46-12", "2014-06-23-15-36-04", "# 2014-06-23-15-41-25"
    assert loop.splits == {"train": ("2014-06-26-09-24-58", "2014-06-26-08-53-56"), "test": ("2014-06-23-15-36-04",)}
    assert full.splits == {"train": ("2014-11-28-12-07-13", "2014-12-02-15-30-08"),
                           "test": ("2014-12-12-10-45-15", "2014-12-09-13-21-02")}
    assert full.pose_mean == (5735463.5530597, 620011.0471804, 104.4224044)
    assert full.pose_std == (369.8005511, 265.4193959, 3.1115201)
    assert full.image_variance == (0.0902526,) * 3
    kitchen = RECORDED[("7scenes", "redkitchen")]  # its test split lists sequence12 alone, the others start with #
    assert kitchen.splits["test"] == ("seq-12",)
    assert kitchen.image_variance == (4.872459633076364760e-02, 6.484063059696282272e-02, 5.724255797232574716e-02)
    assert RECORDED[("7scenes", "office")].splits["test"] == ("seq-02", "seq-06", "seq-07", "seq-09")
    assert sorted(s for d, s in RECORDED if d == "7scenes") == sorted(
        ["chess", "fire", "heads", "office", "pumpkin", "redkitchen", "stairs"])
    for key, stats in RECORDED.items():
        assert stats.source.startswith("BingCS/AtLoc@1f540b6ac3a0c36b1afa6f5cc17536aa68c56178 data/")
        assert (stats.pose_mean is None) == (key[0] == "7scenes")


def test_the_written_out_files_are_small_and_7scenes_poses_are_not_normalised():
    from atloc.data import release_files
    from atloc.data.release import parse_stats_text

    assert len(release_files.FILES) == 36 and sum(map(len, release_files.FILES.values())) < 5000
    for key, text in release_files.FILES.items():
        if key.startswith("7Scenes/") and key.endswith("pose_stats.txt"):
            assert parse_stats_text(text, key) == ((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))


def test_split_files_are_read_as_the_release_reads_them():
    from atloc.data.release import release_split

    text = "# 2014-05-14-13-50-20\n2014-06-23-15-36-04  \n\n #not-a-comment\n# 2014-06-23-15-41-25"
    assert release_split(text, "robotcar", "f") == ("2014-06-23-15-36-04", " #not-a-comment")
    assert release_split("sequence3\n# sequence4\nsequence12\n", "7scenes", "f") == ("seq-03", "seq-12")
    with pytest.raises(AtLocError, match=r"^t.txt:2: 'seq3' is not a 7-Scenes split line"):
        release_split("sequence1\nseq3\n", "7scenes", "t.txt")
    with pytest.raises(AtLocError, match="t.txt: lists no sequence"):
        release_split("# a\n\n", "robotcar", "t.txt")


def test_a_stats_folder_gives_its_split_files(tmp_path):
    (tmp_path / "stats.txt").write_text("0.5 0.5 0.5\n0.1 0.1 0.1\n")
    (tmp_path / "pose_stats.txt").write_text("1 2 3\n4 5 6\n")
    assert read_release_stats(tmp_path, "robotcar").splits is None
    (tmp_path / "train_split.txt").write_text("b\na\n")
    with pytest.raises(AtLocError, match="holds train_split.txt but not test_split.txt"):
        read_release_stats(tmp_path, "robotcar")
    (tmp_path / "test_split.txt").write_text("# a\nc\n")
    assert read_release_stats(tmp_path, "robotcar").splits == {"train": ("b", "a"), "test": ("c",)}


def test_the_release_ground_truth_reproduces_the_release_loop_statistics(real_robotcar_root):
    """The release's train.py computes pose_stats.txt over its training split (np.mean, np.std of the positions,
    written with %8.7f): ``--ground-truth release`` over the shared LOOP training sequences, in the split's
    order, gives the release's own file to its last digit (within half a unit of the 7th decimal)."""
    from atloc.data.release import RECORDED
    from atloc.data.robotcar import read_robotcar

    loop = RECORDED[("robotcar", "loop")]
    index = read_robotcar(real_robotcar_root, "loop", sequences=list(loop.splits["train"]), require_images=False,
                          ground_truth="release")
    assert [len(s) for s in index.sequences] == [3164, 3040]
    positions = index.positions
    np.testing.assert_allclose(positions.mean(axis=0), loop.pose_mean, rtol=0, atol=5e-8)
    np.testing.assert_allclose(positions.std(axis=0), loop.pose_std, rtol=0, atol=5e-8)
    index_sdk = read_robotcar(real_robotcar_root, "loop", sequences=list(loop.splits["train"]),
                              require_images=False)  # the control: the official ground truth misses by 0.24 m
    assert np.abs(index_sdk.positions.mean(axis=0) - loop.pose_mean).max() > 0.1


# ---------------------------------------------------------------- undistortion in float64, as the SDK


def sdk_undistort_float(image: np.ndarray, lut_file) -> np.ndarray:
    """The SDK's CameraModel.undistort written out: map_coordinates(order=1) on each channel at the table's
    positions, in the image's dtype (the release passes the float64 demosaiced image)."""
    from scipy.ndimage import map_coordinates

    lut = np.fromfile(lut_file, np.double)
    bilinear_lut = lut.reshape([2, lut.size // 2]).transpose()
    coords = bilinear_lut[:, 1::-1].T.reshape((2, image.shape[0], image.shape[1]))
    return np.rollaxis(np.array([map_coordinates(image[:, :, c], coords, order=1)
                                 for c in range(image.shape[2])]), 0, 3).astype(image.dtype)


def test_float_values_a_hair_below_a_level_truncate_as_the_sdk(tmp_path):
    """On a float64 image the SDK's path keeps 99.9999999999 below 100 and np.uint8 makes it 99; rounded to
    float32 first it would be 100.0, a level up."""
    from atloc.data.undistort import CameraModel
    from tests.atloc.data.test_undistort import write_models

    models = write_models(tmp_path / "models", height=6, width=8, k1=0.0)  # the identity table
    image = np.full((6, 8, 3), 100.0) - np.array([1e-10, 0.0, 3e-9])
    camera = CameraModel.read(models)
    got = release_uint8(camera.undistort_as_sdk(image))
    np.testing.assert_array_equal(got[..., 0], 99)
    np.testing.assert_array_equal(got[..., 1], 100)
    np.testing.assert_array_equal(got[..., 2], 99)
    assert (release_uint8(image.astype(np.float32)) == 100).all()  # what a cast to float32 first gave


def test_the_release_loader_undistorts_as_the_sdk_bit_for_bit(tmp_path):
    """Demosaicing, the SDK's undistortion and np.uint8, against the written-out SDK on the same float image: equal
    on every pixel (a barrel table; flat patches make sums of equal neighbours land a rounding error below)."""
    import cv2

    from atloc.data.undistort import CENTRE_CAMERA, CameraModel
    from tests.atloc.data.test_undistort import write_models

    h, w = 30, 40
    models = write_models(tmp_path / "models", height=h, width=w)
    rng = np.random.default_rng(4)
    table = models / f"{CENTRE_CAMERA}_distortion_lut.bin"  # jittered: positions with every bit used, as the SDK's
    (np.fromfile(table, np.float64) + rng.uniform(-0.3, 0.3, 2 * h * w)).tofile(table)
    raw = rng.integers(0, 256, (h, w), dtype=np.uint8)
    raw[5:15, 5:20] = 100  # flat: equal neighbours
    cv2.imwrite(str(tmp_path / "1.png"), raw)
    camera = CameraModel.read(models)
    got = ReleaseRobotCarLoader(camera)(tmp_path / "1.png")
    floats = sdk_undistort_float(hand_bilinear_gbrg(raw), table)
    np.testing.assert_array_equal(got, release_uint8(floats))
    below = floats - np.round(floats)
    assert ((below < 0) & (below > -1e-9)).sum() > 0  # the case is exercised
    assert "undistort-as-sdk" in ReleaseRobotCarLoader(camera).cache_name  # older stored images are not served
