"""The viewers' world and camera conventions, against hand-worked cases and properties (views.frames)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from atloc.data.index import Intrinsics
from views import frames as fr

angles = st.floats(-np.pi, np.pi, allow_nan=False)
small = st.floats(-0.3, 0.3, allow_nan=False)


def robotcar_pose(roll: float, pitch: float, yaw: float, nea=(5736000.0, 620000.0, 60.0)) -> np.ndarray:
    """A RobotCar index pose: body-to-NED Rz(yaw) Ry(pitch) Rx(roll) (scipy's), (northing, easting, altitude)."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
    T[:3, 3] = nea
    return T


def test_a_car_facing_north_looks_north_with_east_on_the_right():
    cam = fr.camera_poses("robotcar", robotcar_pose(0, 0, 0))
    x, y, z = cam[:3, 0], cam[:3, 1], cam[:3, 2]  # image right, image down, viewing direction in ENU
    np.testing.assert_allclose(z, [0, 1, 0], atol=1e-12)   # north
    np.testing.assert_allclose(x, [1, 0, 0], atol=1e-12)   # east is to the right
    np.testing.assert_allclose(y, [0, 0, -1], atol=1e-12)  # image down is down
    np.testing.assert_allclose(cam[:3, 3], [620000.0, 5736000.0, 60.0])  # (east, north, up)


def test_a_car_facing_east_looks_east_with_south_on_the_right():
    cam = fr.camera_poses("robotcar", robotcar_pose(0, 0, np.pi / 2))
    np.testing.assert_allclose(cam[:3, 2], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(cam[:3, 0], [0, -1, 0], atol=1e-12)


def test_nose_up_pitch_tilts_the_view_up():
    cam = fr.camera_poses("robotcar", robotcar_pose(0, 0.2, 0))
    assert cam[2, 2] == pytest.approx(np.sin(0.2))  # positive pitch (NED) raises the nose


@settings(max_examples=200, deadline=None)
@given(small, small, angles)
def test_converted_cameras_are_right_handed_and_look_along_the_body_x_axis(roll, pitch, yaw):
    T = robotcar_pose(roll, pitch, yaw)
    cam = fr.camera_poses("robotcar", T)
    R = cam[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(np.cross(R[:, 0], R[:, 1]), R[:, 2], atol=1e-12)  # x right, y down, z forward
    body_x_ned = T[:3, 0]  # the body's forward axis in north-east-down
    np.testing.assert_allclose(R[:, 2], [body_x_ned[1], body_x_ned[0], -body_x_ned[2]], atol=1e-12)
    # the heading in the ground plane is (sin yaw, cos yaw) in (east, north)
    h = R[:2, 2] / np.linalg.norm(R[:2, 2])
    np.testing.assert_allclose(h, [np.sin(yaw), np.cos(yaw)], atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3), st.floats(-50, 50)), min_size=2, max_size=5))
def test_positions_swap_northing_and_easting_and_keep_distances(rows):
    nea = np.array(rows)
    enu = fr.nea_to_enu(nea)
    np.testing.assert_allclose(enu, nea[:, [1, 0, 2]])
    d0 = np.linalg.norm(nea[:, None] - nea[None], axis=-1)
    np.testing.assert_allclose(np.linalg.norm(enu[:, None] - enu[None], axis=-1), d0, atol=1e-9)


def test_sevenscenes_cameras_pass_through_unchanged():
    rng = np.random.default_rng(0)
    T = np.tile(np.eye(4), (5, 1, 1))
    T[:, :3, :3] = Rotation.random(5, random_state=1).as_matrix()
    T[:, :3, 3] = rng.normal(size=(5, 3))
    np.testing.assert_array_equal(fr.camera_poses("7scenes", T), T)
    with pytest.raises(ValueError, match="kind"):
        fr.camera_poses("kitti", T)


def test_batched_shapes():
    T = np.stack([robotcar_pose(0, 0, a) for a in np.linspace(0, 3, 6)]).reshape(2, 3, 4, 4)
    assert fr.camera_poses("robotcar", T).shape == (2, 3, 4, 4)
    assert fr.viewing_direction(T).shape == (2, 3, 3)
    assert fr.rotation_wxyz(T).shape == (2, 3, 4)
    with pytest.raises(ValueError, match="expected shape"):
        fr.camera_poses("robotcar", np.eye(3))


K_CAM = Intrinsics(fx=500.0, fy=480.0, cx=320.0, cy=240.0, width=640, height=480)


def test_a_point_on_the_optical_axis_projects_to_the_principal_point_and_corners_to_corners():
    cam = fr.camera_poses("robotcar", robotcar_pose(0.05, -0.1, 1.0))
    ahead = cam[:3, 3] + 7.0 * cam[:3, 2]
    uv, depth = fr.project(K_CAM.matrix(), cam, ahead)
    np.testing.assert_allclose(uv, [320.0, 240.0], atol=1e-9)
    assert depth == pytest.approx(7.0)
    corners = fr.transform_points(cam, fr.frustum_corners(K_CAM.matrix(), 640, 480, 2.0))
    uv, depth = fr.project(K_CAM.matrix(), cam[None], corners)
    np.testing.assert_allclose(uv, [[0, 0], [640, 0], [640, 480], [0, 480]], atol=1e-6)  # UTM-sized centre
    np.testing.assert_allclose(depth, 2.0)
    behind = cam[:3, 3] - 3.0 * cam[:3, 2]
    assert not fr.in_image(*fr.project(K_CAM.matrix(), cam, behind), 640, 480)
    # a point right of the car (east when facing north) lands right of centre
    north = fr.camera_poses("robotcar", robotcar_pose(0, 0, 0))
    uv, _ = fr.project(K_CAM.matrix(), north, north[:3, 3] + [1.0, 10.0, 0.0])
    assert uv[0] > 320 and uv[1] == pytest.approx(240.0)


def test_frustum_segments_start_at_the_centre_and_outline_the_image():
    seg = fr.frustum_segments(K_CAM.matrix(), 640, 480, 1.0)
    assert seg.shape == (8, 2, 3)
    np.testing.assert_allclose(seg[:4, 0], 0.0)
    np.testing.assert_allclose(seg[:, :, 2][seg[:, :, 2] != 0], 1.0)


def test_crop_intrinsics_follow_a_pixel_through_resize_and_centre_crop():
    native = Intrinsics(964.828979, 964.828979, 643.788025, 484.407990, 1280, 960)
    crop = fr.crop_intrinsics(native, (64, 85), 64)
    # a ray through native pixel (900, 300): after scaling by 85/1280 and 64/960 and cutting 10 columns
    ray = np.linalg.inv(native.matrix()) @ [900.0, 300.0, 1.0]
    u, v, w = crop.matrix() @ ray
    assert (u / w, v / w) == pytest.approx((900 * 85 / 1280 - 10, 300 * 64 / 960))
    assert (crop.width, crop.height) == (64, 64)


def test_rotation_quaternions_round_trip():
    cam = fr.camera_poses("robotcar", robotcar_pose(0.1, 0.2, -2.5))
    q = fr.rotation_wxyz(cam)
    R = Rotation.from_quat([q[1], q[2], q[3], q[0]]).as_matrix()
    np.testing.assert_allclose(R, cam[:3, :3], atol=1e-9)


def test_up_is_z_for_robotcar_and_estimated_from_upright_cameras_for_7scenes():
    assert fr.up_name(fr.up_vector("robotcar", np.eye(4)[None])) == "+z"
    # KinectFusion-style world: the first camera's frame, so image down (optical y) is world +y
    level = np.tile(np.eye(4), (4, 1, 1))
    level[:, :3, :3] = Rotation.from_euler("y", [[0.0], [0.5], [1.0], [1.5]]).as_matrix()
    assert fr.up_name(fr.up_vector("7scenes", level)) == "-y"
    # a z-up world with cameras looking horizontally (optical y = -z)
    zup = fr.camera_poses("robotcar", np.stack([robotcar_pose(0, 0, a) for a in (0.0, 1.0, 2.0)]))
    assert fr.up_name(fr.up_vector("7scenes", zup)) == "+z"
