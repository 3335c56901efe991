"""Property tests of atloc.geometry, for NumPy and torch inputs."""

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from atloc import geometry as g

finite = st.floats(-10, 10, allow_nan=False, width=64)
quats = arrays(np.float64, (4,), elements=finite).filter(lambda q: np.linalg.norm(q) > 1e-3).map(
    lambda q: q / np.linalg.norm(q))
logs = arrays(np.float64, (3,), elements=st.floats(-1.5, 1.5, allow_nan=False, width=64))  # |w| < pi/2 * sqrt(3)
translations = arrays(np.float64, (3,), elements=finite)


def same_rotation(q1, q2, atol=1e-9):
    return abs(abs(float(np.dot(q1, q2))) - 1) < atol


@settings(max_examples=200, deadline=None)
@given(quats)
def test_quat_matrix_round_trip(q):
    R = g.quat_to_matrix(q)
    assert g.is_rotation(R, atol=1e-9)
    q2 = g.matrix_to_quat(R)
    assert q2[0] >= 0
    assert same_rotation(q, q2)
    np.testing.assert_allclose(g.quat_to_matrix(q2), R, atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(quats)
def test_qlog_qexp_round_trip_on_hemisphere(q):
    w = g.qlog(q)
    assert np.linalg.norm(w) <= math.pi / 2 + 1e-9  # the hemisphere bounds the log
    np.testing.assert_allclose(g.qexp(w), g.quat_hemisphere(q), atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(logs)
def test_qexp_qlog_round_trip(w):
    if np.linalg.norm(w) > math.pi / 2:  # outside the hemisphere qlog picks the other sign
        w = w * (math.pi / 2 - 1e-6) / np.linalg.norm(w)
    np.testing.assert_allclose(g.qlog(g.qexp(w)), w, atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(quats)
def test_q_and_minus_q_are_the_same_rotation(q):
    np.testing.assert_allclose(g.quat_to_matrix(q), g.quat_to_matrix(-q), atol=1e-12)
    np.testing.assert_allclose(g.qlog(q), g.qlog(-q), atol=1e-12)
    assert g.rotation_error_deg(q, -q) < 1e-5


@settings(max_examples=100, deadline=None)
@given(quats, quats)
def test_rotation_error_is_the_angle_of_the_relative_rotation(q1, q2):
    rel = g.quat_multiply(g.quat_conjugate(q1), q2)
    expected = 2 * np.degrees(np.linalg.norm(g.qlog(rel)))
    assert abs(g.rotation_error_deg(q1, q2) - expected) < 1e-4
    # the same from matrices: angle from the trace of R1^T R2
    R = g.quat_to_matrix(q1).T @ g.quat_to_matrix(q2)
    angle = np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))
    assert abs(g.rotation_error_deg(q1, q2) - angle) < 1e-4


def test_identity():
    q = np.array([1.0, 0, 0, 0])
    np.testing.assert_array_equal(g.qlog(q), np.zeros(3))
    np.testing.assert_array_equal(g.qexp(np.zeros(3)), q)
    np.testing.assert_allclose(g.quat_to_matrix(q), np.eye(3))
    np.testing.assert_allclose(g.matrix_to_quat(np.eye(3)), q)
    assert g.rotation_error_deg(q, q) == 0


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_180_degree_rotations(axis):
    R = -np.eye(3)
    R[axis, axis] = 1
    q = g.matrix_to_quat(R)
    expected = np.zeros(4)
    expected[1 + axis] = 1
    np.testing.assert_allclose(np.abs(q), expected, atol=1e-12)
    np.testing.assert_allclose(g.quat_to_matrix(q), R, atol=1e-12)
    # the log of a 180 degree rotation has norm pi/2 (u = 0)
    assert np.linalg.norm(g.qlog(q)) == pytest.approx(math.pi / 2)
    assert g.angle_of(q) == pytest.approx(180)


def test_180_degrees_about_an_oblique_axis():
    axis = np.array([1.0, 2.0, -2.0]) / 3
    R = 2 * np.outer(axis, axis) - np.eye(3)  # Rodrigues at pi
    q = g.matrix_to_quat(R)
    assert same_rotation(q, np.concatenate([[0.0], axis]))


@pytest.mark.parametrize("eps", [0.0, 1e-15, 1e-12, 1e-9, 1e-7, 1e-5])
def test_near_zero_imaginary_part(eps):
    v = np.array([eps, -eps / 2, eps / 3])
    q = np.concatenate([[np.sqrt(1 - v @ v)], v])
    w = g.qlog(q)
    assert np.all(np.isfinite(w))
    np.testing.assert_allclose(w, v, atol=1e-15, rtol=1e-6)  # log q ~ v for small v
    np.testing.assert_allclose(g.qexp(w), q, atol=1e-15)
    wt = torch.tensor(w, requires_grad=True)
    g.qexp(wt).sum().backward()
    assert torch.isfinite(wt.grad).all()
    qt = torch.tensor(q, requires_grad=True)
    g.qlog(qt).sum().backward()
    assert torch.isfinite(qt.grad).all()


def test_torch_and_numpy_agree_and_batch():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(5, 7, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    for fn in (g.qlog, g.quat_to_matrix, g.quat_hemisphere):
        a = fn(q)
        b = fn(torch.from_numpy(q))
        assert isinstance(a, np.ndarray) and isinstance(b, torch.Tensor)
        np.testing.assert_allclose(a, b.numpy(), atol=1e-12)
    assert g.qlog(q).shape == (5, 7, 3)
    assert g.quat_to_matrix(q).shape == (5, 7, 3, 3)
    assert g.matrix_to_quat(g.quat_to_matrix(q)).shape == (5, 7, 4)
    # batched result equals the per-element result
    np.testing.assert_allclose(g.qlog(q)[3, 2], g.qlog(q[3, 2]), atol=1e-15)


@settings(max_examples=100, deadline=None)
@given(quats, translations, quats, translations)
def test_pose_helpers(q1, t1, q2, t2):
    T1, T2 = g.tq_to_pose(t1, q1), g.tq_to_pose(t2, q2)
    np.testing.assert_allclose(g.pose_inverse(T1) @ T1, np.eye(4), atol=1e-9)
    t, q = g.pose_to_tq(T1)
    np.testing.assert_allclose(t, t1)
    assert same_rotation(q, q1)
    rel = g.relative_pose(T1, T2)
    np.testing.assert_allclose(T1 @ rel, T2, atol=1e-9)
    dt, dr = g.pose_errors(T1, T2)
    assert dt == pytest.approx(np.linalg.norm(t1 - t2))
    assert dr == pytest.approx(g.rotation_error_deg(q1, q2), abs=1e-6)


def test_position_error_in_metres():
    assert g.position_error(np.array([3.0, 4.0, 0.0]), np.zeros(3)) == pytest.approx(5.0)


def test_euler_zyx_matches_composition():
    roll, pitch, yaw = 0.1, -0.3, 2.5
    def rx(a): return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    def ry(a): return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    def rz(a): return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    R = g.euler_zyx_to_matrix(np.array(roll), np.array(pitch), np.array(yaw))
    np.testing.assert_allclose(R, rz(yaw) @ ry(pitch) @ rx(roll), atol=1e-12)


def test_rotation_checks():
    assert g.is_rotation(np.eye(3))
    assert not g.is_rotation(np.diag([1.0, 1.0, -1.0]))  # det -1
    assert not g.is_rotation(np.eye(3) * 1.01)  # not orthonormal
    assert g.is_rotation(np.eye(3) + 1e-5)


def test_bad_shapes_say_the_expected_shape():
    with pytest.raises(ValueError, match=r"\(\.\.\., 4\)"):
        g.qlog(np.zeros(3))
    with pytest.raises(ValueError, match=r"\(\.\.\., 3, 3\)"):
        g.matrix_to_quat(np.eye(4))
