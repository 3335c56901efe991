"""RobotCar image undistortion with the dataset SDK's camera models (its ``models/`` folder).

The SDK ships, per camera, ``<camera>.txt`` (first line ``fx fy cx cy``,
then the 4x4 ``G_camera_image``) and ``<camera>_distortion_lut.bin``: float64
values, ``2 x (H*W)``, for every pixel of the undistorted image (row-major)
the ``(x, y)`` position in the distorted image to sample. The SDK's
``CameraModel.undistort`` samples it bilinearly with
``scipy.ndimage.map_coordinates(order=1)``, outside the image 0; here
``cv2.remap`` with ``INTER_LINEAR`` and a constant 0 border does the same
(``tests/atloc/data/test_undistort.py`` compares the two). The original AtLoc
release undistorts every centre image the SDK's way before resizing
(``data/process_robotcar.py``): on the float64 demosaiced image, then
truncated to uint8, where a value a rounding error below a whole number (a
weighted sum of equal neighbours can land there) truncates a level lower
than the same value rounded to float32 would; ``CameraModel.undistort_as_sdk`` repeats the
SDK's own arithmetic for the release's images
(``atloc.data.release_images.ReleaseRobotCarLoader``). The image
store undistorts with ``undistort`` when a run is given ``--camera-models``.

The RobotCar centre camera is ``stereo_narrow_left`` (docs/design.md §4).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from atloc.data.index import Intrinsics
from atloc.errors import DatasetError
from atloc.fileio import file_digest

CENTRE_CAMERA = "stereo_narrow_left"


@dataclass(frozen=True)
class CameraModel:
    """One camera of the SDK's ``models/`` folder: its look-up table and, when present, its intrinsics."""

    name: str
    lut_path: Path
    intrinsics_path: Path | None
    focal: tuple[float, float] | None = None
    principal: tuple[float, float] | None = None
    digest: str = field(default="", compare=False)

    @classmethod
    def read(cls, models_dir: Path, camera: str = CENTRE_CAMERA) -> "CameraModel":
        """Find ``camera``'s files in ``models_dir``; DatasetError naming the folder or file when absent or bad."""
        models_dir = Path(models_dir)
        if not models_dir.is_dir():
            raise DatasetError("camera models folder not found", models_dir)
        lut = models_dir / f"{camera}_distortion_lut.bin"
        if not lut.is_file():
            raise DatasetError(f"no {lut.name} in the camera models folder", models_dir)
        size = lut.stat().st_size
        if size == 0 or size % 16:
            raise DatasetError(f"{size} bytes is not 2 x N float64 values", lut)
        focal = principal = None
        txt = models_dir / f"{camera}.txt"
        if txt.is_file():
            try:
                first = [float(v) for v in txt.read_text().split("\n", 1)[0].split()]
            except ValueError:
                raise DatasetError("first line is not 'fx fy cx cy'", txt, 1) from None
            if len(first) != 4:
                raise DatasetError(f"first line has {len(first)} numbers, expected 'fx fy cx cy'", txt, 1)
            focal, principal = (first[0], first[1]), (first[2], first[3])
        return cls(camera, lut, txt if txt.is_file() else None, focal, principal, file_digest(lut))

    def intrinsics(self, width: int, height: int) -> Intrinsics | None:
        """The pinhole intrinsics of the undistorted image, when the model folder has them."""
        if self.focal is None or self.principal is None:
            return None
        return Intrinsics(self.focal[0], self.focal[1], self.principal[0], self.principal[1], width, height)

    def maps(self, height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
        """(map_x, map_y), each (H, W) float32: where each undistorted pixel samples the distorted image."""
        return _read_maps(self.lut_path, self.digest, height, width)

    def undistort(self, image: np.ndarray) -> np.ndarray:
        """(H, W, C) demosaiced image -> the undistorted (H, W, C) image of the same dtype."""
        if image.ndim != 3:
            raise ValueError(f"undistortion needs a demosaiced (H, W, C) image, got shape {image.shape}")
        map_x, map_y = self.maps(*image.shape[:2])
        return cv2.remap(image, map_x, map_y, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                         borderValue=0)

    def undistort_as_sdk(self, image: np.ndarray) -> np.ndarray:
        """(H, W, C) image -> undistorted as the SDK's ``CameraModel.undistort`` computes it: each channel
        sampled by ``scipy.ndimage.map_coordinates(order=1)`` (0 outside the image) at the table's float64
        positions, in the image's own dtype (the release passes the float64 demosaiced image, unrounded)."""
        from scipy.ndimage import map_coordinates

        if image.ndim != 3:
            raise ValueError(f"undistortion needs a demosaiced (H, W, C) image, got shape {image.shape}")
        rows_cols = _read_coordinates(self.lut_path, self.digest, *image.shape[:2])
        return np.stack([map_coordinates(image[:, :, c], rows_cols, order=1) for c in range(image.shape[2])],
                        axis=-1).astype(image.dtype, copy=False)


def _read_table(path: Path, height: int, width: int) -> np.ndarray:
    """(2, H, W) float64: row 0 x (column), row 1 y (row) in the distorted image of each undistorted pixel."""
    lut = np.fromfile(path, dtype=np.float64)
    if lut.size != 2 * height * width:
        raise DatasetError(f"look-up table has {lut.size // 2} entries, the images have {height}x{width} pixels",
                           path)
    return lut.reshape(2, height, width)


@functools.lru_cache(maxsize=4)
def _read_maps(path: Path, digest: str, height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    lut = _read_table(path, height, width)
    return (lut[0].astype(np.float32), lut[1].astype(np.float32))


@functools.lru_cache(maxsize=2)
def _read_coordinates(path: Path, digest: str, height: int, width: int) -> np.ndarray:
    """(2, H, W) float64 (row, column) positions, the order ``map_coordinates`` takes them in."""
    return np.ascontiguousarray(_read_table(path, height, width)[::-1])

