"""RobotCar undistortion with the SDK's look-up table, against the SDK's own procedure (scipy map_coordinates)."""

import logging

import cv2
import numpy as np
import pytest
from scipy.ndimage import map_coordinates

from atloc.data.bayer import demosaic_gbrg
from atloc.data.image_store import ImageStore, image_loader
from atloc.data.robotcar import read_robotcar
from atloc.data.undistort import CENTRE_CAMERA, CameraModel
from atloc.errors import DatasetError

from tests.helpers import write_robotcar_scene

H, W = 30, 40


def write_models(folder, height=H, width=W, k1=-0.25, intrinsics=True):
    """A models/ folder with a barrel-distortion look-up table in the SDK's layout (2 x H*W float64: x, then y)."""
    folder.mkdir(parents=True, exist_ok=True)
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    cx, cy, f = (width - 1) / 2, (height - 1) / 2, 0.8 * width
    xn, yn = (u - cx) / f, (v - cy) / f
    r2 = xn ** 2 + yn ** 2
    xd, yd = cx + f * xn * (1 + k1 * r2), cy + f * yn * (1 + k1 * r2)
    np.stack([xd.ravel(), yd.ravel()]).astype(np.float64).tofile(folder / f"{CENTRE_CAMERA}_distortion_lut.bin")
    if intrinsics:
        (folder / f"{CENTRE_CAMERA}.txt").write_text(f"{f} {f} {cx} {cy}\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n")
    return folder


def sdk_undistort(image, lut_file):
    """The SDK's CameraModel.undistort, written out here as the reference."""
    lut = np.fromfile(lut_file, np.double)
    bilinear_lut = lut.reshape([2, lut.size // 2]).transpose()
    coords = bilinear_lut[:, 1::-1].T.reshape((2, image.shape[0], image.shape[1]))
    out = np.rollaxis(np.array([map_coordinates(image[:, :, c].astype(np.float64), coords, order=1)
                                for c in range(image.shape[2])]), 0, 3)
    return out


def test_undistortion_matches_the_sdk(tmp_path):
    models = write_models(tmp_path / "models")
    rng = np.random.default_rng(0)
    image = cv2.GaussianBlur(rng.integers(0, 256, (H, W, 3)).astype(np.uint8), (5, 5), 1.0)
    camera = CameraModel.read(models)
    ours = camera.undistort(image)
    ref = sdk_undistort(image, models / f"{CENTRE_CAMERA}_distortion_lut.bin")
    assert ours.shape == image.shape and ours.dtype == np.uint8
    assert np.abs(ours.astype(float) - ref).max() <= 1.0  # rounding to uint8
    # and it does something: a barrel table moves the pixels away from the centre's neighbourhood
    assert np.abs(ours.astype(float) - image).mean() > 5
    assert camera.intrinsics(W, H).fx == pytest.approx(0.8 * W)


def test_undistortion_of_the_identity_table_is_the_image(tmp_path):
    models = write_models(tmp_path / "models", k1=0.0)
    image = np.random.default_rng(1).integers(0, 256, (H, W, 3)).astype(np.uint8)
    np.testing.assert_array_equal(CameraModel.read(models).undistort(image), image)


def test_bad_models_folders(tmp_path):
    with pytest.raises(DatasetError, match="camera models folder not found"):
        CameraModel.read(tmp_path / "absent")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetError, match=f"no {CENTRE_CAMERA}_distortion_lut.bin"):
        CameraModel.read(tmp_path / "empty")
    models = write_models(tmp_path / "models")
    with pytest.raises(DatasetError, match=r"look-up table has 1200 entries, the images have 20x40 pixels"):
        CameraModel.read(models).undistort(np.zeros((20, 40, 3), np.uint8))
    (models / f"{CENTRE_CAMERA}_distortion_lut.bin").write_bytes(b"x" * 20)
    with pytest.raises(DatasetError, match="20 bytes is not 2 x N float64 values"):
        CameraModel.read(models)


def test_the_store_of_undistorted_images_is_keyed_by_the_table(tmp_path, caplog):
    root = tmp_path / "rc"
    write_robotcar_scene(root)  # 6x8 Bayer images
    index = read_robotcar(root, "loop", "train")
    plain = ImageStore.for_index(index, 6, tmp_path / "cache", progress=False)
    models = write_models(tmp_path / "models", height=6, width=8, k1=-0.5)
    und = ImageStore.for_index(index, 6, tmp_path / "cache", loader=image_loader("robotcar", models), progress=False)
    assert und.path != plain.path and "undistort" in und.meta["loader"]
    raw = cv2.imread(str(index.image_paths[0]), cv2.IMREAD_UNCHANGED)
    expected = CameraModel.read(models).undistort(demosaic_gbrg(raw))
    np.testing.assert_array_equal(und[0], expected)
    write_models(models, height=6, width=8, k1=-0.3)  # another table: another store
    other = ImageStore.for_index(index, 6, tmp_path / "cache", loader=image_loader("robotcar", models), progress=False)
    assert other.path != und.path
    # without camera models a real RobotCar scene is said to be not undistorted, once
    from atloc.runs.config import DataConfig
    from atloc.runs import data as run_data

    run_data._said_not_undistorted = False
    cfg = DataConfig(dataset="robotcar", root=root, scene="loop", resize=6, cache_dir=tmp_path / "cache")
    with caplog.at_level(logging.WARNING, logger="atloc.runs.data"):
        run_data.image_store(index, cfg, progress=False)
        run_data.image_store(index, cfg, progress=False)
    said = [r for r in caplog.records if "not undistorted" in r.getMessage()]
    assert len(said) == 1 and "--camera-models" in said[0].getMessage()
