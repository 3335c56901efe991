"""``atloc.data.robotcar_images``: the centre camera's Bayer PNGs as RGB."""

import cv2
import numpy as np

from atloc.data.bayer import mosaic_gbrg
from atloc.data.robotcar_images import load_image

from tests.atloc.data.test_robotcar import SEQ_A
from tests.helpers import raises_dataset_error


def test_load_image_demosaics_gbrg(robotcar):
    root, stamps = robotcar
    img = load_image(root / "loop" / SEQ_A / "stereo" / "centre" / f"{stamps[SEQ_A][0]}.png")
    assert img.shape == (6, 8, 3) and img.dtype == np.uint8
    assert tuple(img[2, 3]) == (200, 100, 30)


def test_load_image_uint16_is_scaled(tmp_path):
    rgb = np.zeros((8, 8, 3), np.uint16)
    rgb[:] = (257 * 200, 257 * 100, 257 * 30)
    raw = mosaic_gbrg(rgb)
    cv2.imwrite(str(tmp_path / "x.png"), raw)
    img = load_image(tmp_path / "x.png")
    assert img.dtype == np.uint8 and tuple(img[3, 3]) == (200, 100, 30)


def test_load_image_errors(tmp_path):
    colour = tmp_path / "colour.png"
    cv2.imwrite(str(colour), np.zeros((4, 4, 3), np.uint8))
    assert "single-channel" in raises_dataset_error(colour, load_image, colour)
    corrupt = tmp_path / "corrupt.png"
    corrupt.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00garbage")
    raises_dataset_error(corrupt, load_image, corrupt)
    raises_dataset_error(tmp_path / "absent.png", load_image, tmp_path / "absent.png")
