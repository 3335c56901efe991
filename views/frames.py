"""World and camera conventions of the viewers: pure, batched functions (docs/design.md §4).

Each dataset format says how its poses are shown (``atloc.data.formats.DisplayFrame``, the format's
``display``); ``camera_poses`` applies it, the one place the conversions happen. The formats store poses
differently (``atloc.data.index``):

- **7-Scenes** and **Cambridge Landmarks**: ``poses[i]`` is the camera-to-world matrix of an *optical*
  camera (x right, y down, z forward) in the dataset's own right-handed world
  frame. The viewers show it unchanged (up to a shift of the origin).
- **RobotCar**: ``poses[i]`` pairs the INS *body* rotation (body x forward,
  y right, z down; ``R = Rz(yaw) Ry(pitch) Rx(roll)`` from body to
  north-east-down) with the translation ``(northing, easting, altitude)``.
  That triple is a left-handed frame (it is north-east-down with the third
  axis flipped), which the training target keeps for parity with the papers.

The display frame of RobotCar is **east, north, up** (x east, y north, z up;
right-handed), in metres from an origin (the first ground-truth frame, so
float32 viewers keep millimetres). Positions map as
``(northing, easting, altitude) -> (easting, northing, altitude)``; rotations
as ``R_enu = NED_TO_ENU @ R_ned`` (``NED_TO_ENU`` is a proper rotation: the
handedness problem lives in the position triple only). A camera drawn in a
viewer is the optical frame: ``R_cam = R_body @ OPTICAL_TO_BODY`` (optical
z = body x, forward; optical x = body y, right; optical y = body z, down).

Every camera pose these functions return is optical-camera-to-display-world,
a (..., 4, 4) rigid transform whose rotation columns are the camera's x
(image right), y (image down) and z (viewing direction) in the world: the
convention of Rerun's ``Pinhole`` (``camera_xyz=RDF``) and of viser's
frustums (OpenCV). A world point ``p`` projects to pixel ``K (R^T (p - t))``
divided by its depth (``project``).
"""

from __future__ import annotations

import numpy as np

from atloc.data import robotcar, robotcar_camera
from atloc.data.formats import FORMAT_NAMES, DisplayFrame, dataset_format
from atloc.data.index import Intrinsics
from atloc.data.transforms import crop_origin
from atloc.errors import DatasetError
from atloc.geometry import matrix_to_quat, quat_to_matrix

#: North-east-down -> east-north-up, a proper rotation (det +1). (3, 3); RobotCar's ``DisplayFrame.rotation``
NED_TO_ENU = np.array(robotcar.NED_TO_ENU)
#: (northing, easting, altitude) -> (east, north, up): a swap, det -1 (the stored triple is left-handed). (3, 3)
NEA_TO_ENU = np.array(robotcar.NEA_TO_ENU)
#: Columns: the optical x (right), y (down), z (forward) axes in body coordinates (x forward, y right, z down).
OPTICAL_TO_BODY = np.array(robotcar_camera.OPTICAL_TO_BODY)

#: The formats' names (``atloc.data.formats.FORMAT_NAMES``; the name older code imports).
KINDS = FORMAT_NAMES


def _check(a: np.ndarray, tail: tuple[int, ...], name: str) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim < len(tail) or a.shape[a.ndim - len(tail):] != tail:
        raise ValueError(f"{name}: expected shape (..., {', '.join(map(str, tail))}), got {a.shape}")
    return a


def display_frame(kind: str) -> DisplayFrame:
    """The display conventions of dataset format ``kind``; ValueError naming the formats for another name."""
    try:
        return dataset_format(kind).display
    except DatasetError:
        raise ValueError(f"dataset kind {kind!r}: expected one of {', '.join(KINDS)}") from None


def display_positions(kind: str, t: np.ndarray) -> np.ndarray:
    """Stored positions of format ``kind`` -> display coordinates (RobotCar's ``(northing, easting, altitude)``
    -> ``(east, north, up)``). (..., 3) -> (..., 3)."""
    return _check(t, (3,), "t") @ np.asarray(display_frame(kind).position).T


def display_rotations(kind: str, R: np.ndarray) -> np.ndarray:
    """Stored sensor-to-world rotations of format ``kind`` -> optical-camera-to-display-world rotations (RobotCar:
    north-east-down into east-north-up, the body turned into the optical frame). (..., 3, 3) -> (..., 3, 3)."""
    d = display_frame(kind)
    return np.asarray(d.rotation) @ _check(R, (3, 3), "R") @ np.asarray(d.camera)


def nea_to_enu(nea: np.ndarray) -> np.ndarray:
    """RobotCar positions ``(northing, easting, altitude)`` -> ``(east, north, up)``. (..., 3) -> (..., 3)."""
    return _check(nea, (3,), "nea") @ NEA_TO_ENU.T


def make_poses(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Rigid transforms from rotations (..., 3, 3) and translations (..., 3) -> (..., 4, 4)."""
    R, t = _check(R, (3, 3), "R"), _check(t, (3,), "t")
    out = np.zeros((*np.broadcast_shapes(R.shape[:-2], t.shape[:-1]), 4, 4))
    out[..., :3, :3], out[..., :3, 3], out[..., 3, 3] = R, t, 1.0
    return out


def camera_poses(kind: str, poses: np.ndarray) -> np.ndarray:
    """Dataset poses (``DatasetIndex`` convention, module docstring) -> optical camera-to-display-world poses.

    (..., 4, 4) -> (..., 4, 4); no origin shift (``shift_origin``).
    """
    poses = _check(poses, (4, 4), "poses")
    if display_frame(kind).identity:
        return poses.copy()
    return make_poses(display_rotations(kind, poses[..., :3, :3]), display_positions(kind, poses[..., :3, 3]))


def camera_poses_tq(kind: str, t: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``camera_poses`` of positions (..., 3) and unit quaternions (w, x, y, z) (..., 4), as in a predictions CSV."""
    return camera_poses(kind, make_poses(quat_to_matrix(_check(q, (4,), "q")), t))


def shift_origin(poses: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Poses (..., 4, 4) with their translation minus ``origin`` (3,)."""
    out = np.array(poses, dtype=np.float64, copy=True)
    out[..., :3, 3] -= np.asarray(origin, dtype=np.float64)
    return out


def viewing_direction(poses: np.ndarray) -> np.ndarray:
    """Unit optical axis (camera z) of camera-to-world poses in the world. (..., 4, 4) -> (..., 3)."""
    return _check(poses, (4, 4), "poses")[..., :3, 2]


def world_to_camera(poses: np.ndarray, points: np.ndarray) -> np.ndarray:
    """World points in each camera's optical frame: ``R^T (p - t)``. poses (..., 4, 4), points (..., 3) -> (..., 3)."""
    poses, points = _check(poses, (4, 4), "poses"), _check(points, (3,), "points")
    rel = points - poses[..., :3, 3]
    return np.einsum("...ji,...j->...i", poses[..., :3, :3], rel)


def project(K: np.ndarray, poses: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (..., 2) and depths (...,) of world points (..., 3) seen by cameras (..., 4, 4) with calibration K (3, 3).

    A point behind the camera has depth <= 0 (its pixel is then meaningless).
    """
    cam = world_to_camera(poses, points)
    z = cam[..., 2]
    uvw = cam @ np.asarray(K, dtype=np.float64).T
    with np.errstate(divide="ignore", invalid="ignore"):
        return uvw[..., :2] / z[..., None], z


def in_image(uv: np.ndarray, depth: np.ndarray, width: int, height: int) -> np.ndarray:
    """Whether projected points lie in front of the camera and inside a ``width`` x ``height`` image. -> (...,) bool."""
    return (depth > 0) & (uv[..., 0] >= 0) & (uv[..., 0] <= width) & (uv[..., 1] >= 0) & (uv[..., 1] <= height)


def frustum_corners(K: np.ndarray, width: int, height: int, depth: float) -> np.ndarray:
    """The image corners at ``depth`` along the optical axis, in camera coordinates. -> (4, 3).

    Order: top-left, top-right, bottom-right, bottom-left (pixels (0, 0), (w, 0), (w, h), (0, h)).
    """
    K = np.asarray(K, dtype=np.float64)
    px = np.array([[0.0, 0.0, 1.0], [width, 0.0, 1.0], [width, height, 1.0], [0.0, height, 1.0]])
    rays = px @ np.linalg.inv(K).T
    return rays * (depth / rays[:, 2:3])


def frustum_segments(K: np.ndarray, width: int, height: int, depth: float) -> np.ndarray:
    """A frustum as 8 segments in camera coordinates (4 edges from the centre, the image rectangle). -> (8, 2, 3)."""
    c = frustum_corners(K, width, height, depth)
    centre = np.zeros(3)
    edges = [(centre, c[i]) for i in range(4)] + [(c[i], c[(i + 1) % 4]) for i in range(4)]
    return np.array(edges)


def transform_points(poses: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points (M, 3) in camera coordinates into the world of each pose (..., 4, 4) -> (..., M, 3)."""
    poses = _check(poses, (4, 4), "poses")
    return np.einsum("...ij,mj->...mi", poses[..., :3, :3], np.asarray(points, np.float64)) + poses[..., None, :3, 3]


def vertical_fov(intrinsics: Intrinsics) -> float:
    """Vertical field of view in radians (viser's frustum ``fov``)."""
    return float(2.0 * np.arctan2(intrinsics.height / 2.0, intrinsics.fy))


def crop_intrinsics(native: Intrinsics, resized: tuple[int, int], crop: int, preprocess: str = "atloc"
                    ) -> Intrinsics:
    """Intrinsics of a centre ``crop`` x ``crop`` of the image resized to ``resized`` = (height, width).

    The image store resizes the native image so its short side is the resize
    and the test-time sample is the centre crop (``atloc.data.transforms.crop_origin``, which places it
    by the run's ``preprocess``).
    """
    h, w = resized
    scaled = native.scaled(w, h)
    top, left = crop_origin(h, w, crop, train=False, preprocess=preprocess)
    return Intrinsics(scaled.fx, scaled.fy, scaled.cx - left, scaled.cy - top, crop, crop)


def rotation_wxyz(poses: np.ndarray) -> np.ndarray:
    """Unit quaternions (w, x, y, z), w >= 0, of the rotations of poses (..., 4, 4) -> (..., 4)."""
    return matrix_to_quat(_check(poses, (4, 4), "poses")[..., :3, :3])


def up_vector(kind: str, camera_to_world: np.ndarray) -> np.ndarray:
    """The display world's up direction as a unit vector (3,).

    The format's own where it fixes one (``DisplayFrame.up``; RobotCar's display frame is east-north-up: +z).
    For 7-Scenes and Cambridge Landmarks the world frame is whatever the dataset's reconstruction chose, so up
    is estimated as the mean of the cameras' "image up" axes (-y optical), snapped to the nearest world axis
    (cameras are held roughly upright).
    """
    fixed = display_frame(kind).up
    if fixed is not None:
        return np.array(fixed, dtype=np.float64)
    poses = _check(camera_to_world, (4, 4), "camera_to_world").reshape(-1, 4, 4)
    if not len(poses):
        return np.array([0.0, 0.0, 1.0])
    mean_up = -poses[:, :3, 1].mean(axis=0)
    axis = int(np.argmax(np.abs(mean_up)))
    out = np.zeros(3)
    out[axis] = 1.0 if mean_up[axis] >= 0 else -1.0
    return out


def up_name(up: np.ndarray) -> str:
    """``"+z"``, ``"-y"``, ...: an axis-aligned up vector (3,) by name (viser's ``set_up_direction``)."""
    axis = int(np.argmax(np.abs(up)))
    return f"{'+' if up[axis] > 0 else '-'}{'xyz'[axis]}"
