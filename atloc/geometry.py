"""Rotations, quaternions and poses, batched, for NumPy arrays and torch tensors.

Conventions (docs/design.md §3):

- A quaternion is ``(..., 4)`` ordered ``(u, v) = (w, x, y, z)``, real part first.
- ``q`` and ``-q`` are the same rotation; ``quat_hemisphere`` picks ``u >= 0``.
- ``qlog(q) = arccos(u) v / |v|`` (0 when ``|v| = 0``) after restricting to
  ``u >= 0``; ``qexp(w) = (cos|w|, sin|w| w / |w|)``. The rotation angle is
  ``2 |qlog(q)|``.
- A pose is a ``(..., 4, 4)`` rigid transform. For 7-Scenes it is
  camera-to-world; for RobotCar it is body-to-world (docs/design.md §4).

Every function accepts either NumPy arrays or torch tensors and returns the
same kind (NumPy results are float64). The implementation is written once in torch: NumPy inputs are
wrapped without copying and the result is converted back, so both paths share
one code path (and torch inputs keep their gradients).
"""

from __future__ import annotations

import functools
from typing import Callable, TypeVar

import numpy as np
import torch

Array = TypeVar("Array", np.ndarray, torch.Tensor)

_EPS = 1e-12


def _array_api(fn: Callable) -> Callable:
    """Let a torch implementation take and return NumPy arrays too."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        if not any(isinstance(a, np.ndarray) for a in args):
            return fn(*args, **kwargs)
        targs = [torch.from_numpy(_c_float64(a)) if isinstance(a, np.ndarray) else a for a in args]
        out = fn(*targs, **kwargs)
        if isinstance(out, tuple):
            return tuple(o.numpy() for o in out)
        return out.numpy()

    return wrapper


def _c_float64(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    # torch.from_numpy refuses negative strides and warns on read-only memory
    return a if a.flags.c_contiguous and a.flags.writeable else a.copy()


def _check_last(x: torch.Tensor, shape: tuple[int, ...], name: str) -> None:
    if tuple(x.shape[x.ndim - len(shape):]) != shape or x.ndim < len(shape):
        want = "(..., " + ", ".join(map(str, shape)) + ")"
        raise ValueError(f"{name}: expected shape {want}, got {tuple(x.shape)}")


# ---------------------------------------------------------------- quaternions


@_array_api
def quat_normalize(q: Array) -> Array:
    """Unit quaternion. ``q``: (..., 4) -> (..., 4).

    Args:
        q: quaternions ``(w, x, y, z)`` of any non-zero length, shape (..., 4).

    Returns:
        ``q / |q|``, shape (..., 4); NumPy in, NumPy (float64) out; torch in, torch out.

    Examples:
        >>> q = quat_normalize(np.array([[2.0, 0.0, 0.0, 0.0], [1.0, 1.0, 1.0, 1.0]]))
        >>> q.tolist()
        [[1.0, 0.0, 0.0, 0.0], [0.5, 0.5, 0.5, 0.5]]
        >>> np.linalg.norm(q, axis=-1).tolist()
        [1.0, 1.0]
        >>> quat_normalize(torch.tensor([0.0, 0.0, 3.0, 4.0], dtype=torch.float64)).tolist()
        [0.0, 0.0, 0.6, 0.8]
    """
    _check_last(q, (4,), "q")
    return q / torch.linalg.norm(q, dim=-1, keepdim=True).clamp_min(_EPS)


@_array_api
def quat_hemisphere(q: Array) -> Array:
    """Pick the sign of ``q`` with ``u >= 0``. (..., 4) -> (..., 4).

    Where ``u == 0`` exactly (180 degree rotations) both signs qualify; the
    first non-zero imaginary component is then made positive, so ``q`` and
    ``-q`` always map to the same quaternion (and the same log).

    Args:
        q: quaternions ``(w, x, y, z)``, shape (..., 4).

    Returns:
        ``q`` or ``-q``, whichever has a positive first non-zero component, shape (..., 4).

    Examples:
        >>> quat_hemisphere(np.array([-0.5, 0.5, -0.5, 0.5])).tolist()
        [0.5, -0.5, 0.5, -0.5]
        >>> q = np.array([0.0, 0.0, -1.0, 0.0])  # 180 degrees about y: u == 0
        >>> (quat_hemisphere(q) + 0.0).tolist(), bool((quat_hemisphere(q) == quat_hemisphere(-q)).all())
        ([0.0, 0.0, 1.0, 0.0], True)
    """
    _check_last(q, (4,), "q")
    nonzero = q != 0
    first = nonzero.to(torch.int8).argmax(dim=-1, keepdim=True)  # index of the first non-zero component
    lead = torch.take_along_dim(q, first, dim=-1)
    return torch.where(lead < 0, -q, q)


@_array_api
def quat_conjugate(q: Array) -> Array:
    """``(u, -v)``, the inverse of a unit quaternion. (..., 4) -> (..., 4).

    Args:
        q: quaternions ``(w, x, y, z)``, shape (..., 4).

    Returns:
        ``(w, -x, -y, -z)``, shape (..., 4).

    Examples:
        >>> quat_conjugate(np.array([1.0, 2.0, 3.0, 4.0])).tolist()
        [1.0, -2.0, -3.0, -4.0]
        >>> q = quat_normalize(np.array([0.9, 0.1, -0.3, 0.2]))
        >>> (quat_multiply(q, quat_conjugate(q)).round(12) + 0.0).tolist()  # q q* = identity
        [1.0, 0.0, 0.0, 0.0]
    """
    _check_last(q, (4,), "q")
    return torch.cat([q[..., :1], -q[..., 1:]], dim=-1)


@_array_api
def quat_multiply(a: Array, b: Array) -> Array:
    """Hamilton product ``a b`` (apply ``b`` then ``a``). (..., 4), (..., 4) -> (..., 4).

    Args:
        a: quaternions, shape (..., 4).
        b: quaternions, shape (..., 4), broadcast against ``a``.

    Returns:
        the products ``a b``, shape (..., 4): the rotation ``b`` followed by ``a``.

    Examples:
        >>> i, j = np.array([0.0, 1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0, 0.0])
        >>> quat_multiply(i, j).tolist(), quat_multiply(j, i).tolist()  # i j = k = -j i
        ([0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, -1.0])
        >>> a, b = quat_normalize(np.array([0.9, 0.1, -0.3, 0.2])), quat_normalize(np.array([0.5, 0.5, 0.1, -0.7]))
        >>> bool(np.allclose(quat_to_matrix(quat_multiply(a, b)), quat_to_matrix(a) @ quat_to_matrix(b)))
        True
    """
    _check_last(a, (4,), "a")
    _check_last(b, (4,), "b")
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        dim=-1,
    )


@_array_api
def quat_to_matrix(q: Array) -> Array:
    """Rotation matrix of a quaternion (normalised first). (..., 4) -> (..., 3, 3).

    Args:
        q: quaternions ``(w, x, y, z)`` of any non-zero length, shape (..., 4).

    Returns:
        rotation matrices, shape (..., 3, 3); ``q`` and ``-q`` give the same one.

    Examples:
        >>> R = quat_to_matrix(np.array([1.0, 0.0, 0.0, 1.0]))  # 90 degrees about z
        >>> (R.round(12) + 0.0).tolist()
        [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
        >>> (np.round(R @ [1.0, 0.0, 0.0], 12) + 0.0).tolist()  # the x axis turns into the y axis
        [0.0, 1.0, 0.0]
        >>> bool(np.array_equal(quat_to_matrix(np.array([-1.0, 0.0, 0.0, -1.0])), R))
        True
        >>> quat_to_matrix(np.ones((5, 2, 4))).shape
        (5, 2, 3, 3)
    """
    _check_last(q, (4,), "q")
    w, x, y, z = quat_normalize(q).unbind(-1)
    return torch.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ],
        dim=-1,
    ).reshape(*q.shape[:-1], 3, 3)


@_array_api
def matrix_to_quat(R: Array) -> Array:
    """Unit quaternion with ``u >= 0`` of a rotation matrix. (..., 3, 3) -> (..., 4).

    Shepperd's method: of the four candidate formulas take, per matrix, the one
    whose divisor is largest, so the result is accurate for every angle
    including 180 degrees.

    Args:
        R: rotation matrices, shape (..., 3, 3).

    Returns:
        unit quaternions ``(w, x, y, z)`` on the ``u >= 0`` hemisphere (``quat_hemisphere``), shape (..., 4).

    Examples:
        >>> (matrix_to_quat(np.diag([1.0, -1.0, -1.0])) + 0.0).tolist()  # 180 degrees about x
        [0.0, 1.0, 0.0, 0.0]
        >>> q = quat_normalize(np.array([-0.2, 0.3, -0.5, 0.8]))  # u < 0: comes back as -q
        >>> bool(np.allclose(matrix_to_quat(quat_to_matrix(q)), -q, atol=1e-12))
        True
    """
    _check_last(R, (3, 3), "R")
    m = R
    r00, r11, r22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    trace = r00 + r11 + r22
    # 4*u^2, 4*x^2, 4*y^2, 4*z^2 up to the same constant
    cand = torch.stack([1 + trace, 1 + r00 - r11 - r22, 1 - r00 + r11 - r22, 1 - r00 - r11 + r22], dim=-1)
    best = cand.argmax(dim=-1, keepdim=True)
    s = 2 * torch.sqrt(cand.clamp_min(_EPS))  # 4 * |component|
    q_w = torch.stack([s[..., 0] / 4, (m[..., 2, 1] - m[..., 1, 2]) / s[..., 0],
                       (m[..., 0, 2] - m[..., 2, 0]) / s[..., 0], (m[..., 1, 0] - m[..., 0, 1]) / s[..., 0]], -1)
    q_x = torch.stack([(m[..., 2, 1] - m[..., 1, 2]) / s[..., 1], s[..., 1] / 4,
                       (m[..., 0, 1] + m[..., 1, 0]) / s[..., 1], (m[..., 0, 2] + m[..., 2, 0]) / s[..., 1]], -1)
    q_y = torch.stack([(m[..., 0, 2] - m[..., 2, 0]) / s[..., 2], (m[..., 0, 1] + m[..., 1, 0]) / s[..., 2],
                       s[..., 2] / 4, (m[..., 1, 2] + m[..., 2, 1]) / s[..., 2]], -1)
    q_z = torch.stack([(m[..., 1, 0] - m[..., 0, 1]) / s[..., 3], (m[..., 0, 2] + m[..., 2, 0]) / s[..., 3],
                       (m[..., 1, 2] + m[..., 2, 1]) / s[..., 3], s[..., 3] / 4], -1)
    all_q = torch.stack([q_w, q_x, q_y, q_z], dim=-2)  # (..., 4 candidates, 4)
    q = torch.take_along_dim(all_q, best[..., None].expand(*best.shape[:-1], 1, 4), dim=-2).squeeze(-2)
    return quat_hemisphere(quat_normalize(q))


@_array_api
def qlog(q: Array) -> Array:
    """Log-quaternion ``arccos(u) v / |v|`` of a unit quaternion, on ``u >= 0``. (..., 4) -> (..., 3).

    ``atan2(|v|, u)`` equals ``arccos(u)`` for unit quaternions and stays
    accurate (and differentiable) as ``|v| -> 0``, where the result tends to 0.

    Args:
        q: quaternions ``(w, x, y, z)``, shape (..., 4); normalised and moved to ``u >= 0`` first.

    Returns:
        log-quaternions, shape (..., 3): the rotation axis times half the angle (norm at most pi / 2).

    Examples:
        >>> q = np.array([np.cos(0.3), np.sin(0.3), 0.0, 0.0])  # 0.6 rad about x
        >>> np.round(qlog(q), 12).tolist()
        [0.3, 0.0, 0.0]
        >>> bool(np.allclose(qlog(-q), qlog(q)))  # q and -q: the same rotation, the same log
        True
        >>> qlog(np.array([1.0, 0.0, 0.0, 0.0])).tolist(), qlog(np.ones((2, 5, 4))).shape
        ([0.0, 0.0, 0.0], (2, 5, 3))
    """
    _check_last(q, (4,), "q")
    q = quat_hemisphere(quat_normalize(q))
    u, v = q[..., :1], q[..., 1:]
    n = torch.linalg.norm(v, dim=-1, keepdim=True)
    small = n < 1e-8
    n_safe = torch.where(small, torch.ones_like(n), n)
    # atan2(n, u) / n -> 1 / u as n -> 0 (u -> 1 on the hemisphere)
    scale = torch.where(small, 1.0 / u.clamp_min(_EPS), torch.atan2(n, u) / n_safe)
    return v * scale


@_array_api
def qexp(w: Array) -> Array:
    """Unit quaternion ``(cos|w|, sin|w| w / |w|)`` of a log-quaternion. (..., 3) -> (..., 4).

    Args:
        w: log-quaternions, shape (..., 3).

    Returns:
        unit quaternions ``(w, x, y, z)``, shape (..., 4); ``u >= 0`` while ``|w| <= pi / 2``.

    Examples:
        >>> w = np.array([[0.1, -0.2, 0.3], [0.0, 0.0, 0.0]])
        >>> q = qexp(w)
        >>> q.shape, q[1].tolist()
        ((2, 4), [1.0, 0.0, 0.0, 0.0])
        >>> np.linalg.norm(q, axis=-1).round(12).tolist()
        [1.0, 1.0]
        >>> bool(np.allclose(qlog(qexp(w)), w, rtol=0, atol=1e-12))  # exp then log: the input back
        True
    """
    _check_last(w, (3,), "w")
    n = torch.linalg.norm(w, dim=-1, keepdim=True)
    small = n < 1e-8
    n_safe = torch.where(small, torch.ones_like(n), n)
    sinc = torch.where(small, 1.0 - n * n / 6.0, torch.sin(n) / n_safe)
    return torch.cat([torch.cos(n), w * sinc], dim=-1)


# ---------------------------------------------------------------- rotations


@_array_api
def rotation_deviation(R: Array) -> tuple[Array, Array]:
    """How far matrices are from rotations. (..., 3, 3) -> (max |R^T R - I| (...), det (...)).

    Args:
        R: matrices, shape (..., 3, 3).

    Returns:
        the largest entry of ``|R^T R - I|``, shape (...), and the determinant, shape (...).

    Examples:
        >>> dev, det = rotation_deviation(np.stack([np.eye(3), np.diag([1.0, 1.0, -1.0]), 2 * np.eye(3)]))
        >>> dev.tolist(), np.round(det, 12).tolist()  # a rotation, a reflection, a scaling
        ([0.0, 0.0, 3.0], [1.0, -1.0, 8.0])
    """
    _check_last(R, (3, 3), "R")
    eye = torch.eye(3, dtype=R.dtype, device=R.device)
    dev = (R.transpose(-1, -2) @ R - eye).abs().amax(dim=(-1, -2))
    return dev, torch.linalg.det(R)


def is_rotation(R: Array, atol: float = 1e-3) -> Array:
    """True where ``R`` is orthonormal within ``atol`` and has det +1. (..., 3, 3) -> (...) bool.

    Args:
        R: matrices, shape (..., 3, 3).
        atol: the largest ``|R^T R - I|`` entry and ``|det - 1|`` still accepted.

    Returns:
        bool, shape (...).

    Examples:
        >>> is_rotation(np.stack([np.eye(3), np.diag([1.0, 1.0, -1.0]), 1.01 * np.eye(3)])).tolist()
        [True, False, False]
        >>> bool(is_rotation(1.0001 * np.eye(3))), bool(is_rotation(1.0001 * np.eye(3), atol=1e-6))
        (True, False)
    """
    dev, det = rotation_deviation(R)
    if isinstance(dev, np.ndarray):
        return (dev <= atol) & (np.abs(det - 1) <= atol)
    return (dev <= atol) & ((det - 1).abs() <= atol)


def euler_zyx_to_matrix(roll: Array, pitch: Array, yaw: Array) -> Array:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` (the RobotCar INS convention). (...) x3 -> (..., 3, 3).

    Args:
        roll: angles about x in radians, shape (...); an array or tensor (a Python float is not accepted).
        pitch: angles about y, the shape of ``roll``.
        yaw: angles about z, the shape of ``roll``.

    Returns:
        rotation matrices, shape (..., 3, 3).

    Examples:
        >>> R = euler_zyx_to_matrix(np.array(0.0), np.array(0.0), np.array(np.pi / 2))  # yaw 90 degrees
        >>> (R.round(12) + 0.0).tolist()
        [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
        >>> roll, pitch, yaw = np.array([0.1, 0.2]), np.array([-0.3, 0.4]), np.array([0.5, -0.6])
        >>> R = euler_zyx_to_matrix(roll, pitch, yaw)
        >>> R.shape, is_rotation(R).tolist()
        ((2, 3, 3), [True, True])
        >>> zero = np.zeros(2)
        >>> Rz, Ry, Rx = (euler_zyx_to_matrix(zero, zero, yaw), euler_zyx_to_matrix(zero, pitch, zero),
        ...               euler_zyx_to_matrix(roll, zero, zero))
        >>> bool(np.allclose(R, Rz @ Ry @ Rx))  # roll first, yaw last
        True
    """
    return _euler_zyx(roll, pitch, yaw)


@_array_api
def _euler_zyx(roll: torch.Tensor, pitch: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    cr, sr = torch.cos(roll), torch.sin(roll)
    cp, sp = torch.cos(pitch), torch.sin(pitch)
    cy, sy = torch.cos(yaw), torch.sin(yaw)
    return torch.stack(
        [
            cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,
            sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,
            -sp, cp * sr, cp * cr,
        ],
        dim=-1,
    ).reshape(*roll.shape, 3, 3)


# ---------------------------------------------------------------- poses


@_array_api
def make_pose(R: Array, t: Array) -> Array:
    """4x4 rigid transform from rotation and translation. (..., 3, 3), (..., 3) -> (..., 4, 4).

    Args:
        R: rotations, shape (..., 3, 3).
        t: translations, shape (..., 3); the batch shapes of ``R`` and ``t`` broadcast.

    Returns:
        ``[[R, t], [0, 1]]``, shape (..., 4, 4).

    Examples:
        >>> make_pose(np.eye(3), np.array([1.0, 2.0, 3.0])).tolist()
        [[1.0, 0.0, 0.0, 1.0], [0.0, 1.0, 0.0, 2.0], [0.0, 0.0, 1.0, 3.0], [0.0, 0.0, 0.0, 1.0]]
        >>> make_pose(np.eye(3), np.zeros((5, 3))).shape  # one rotation, five translations
        (5, 4, 4)
    """
    _check_last(R, (3, 3), "R")
    _check_last(t, (3,), "t")
    batch = torch.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = torch.zeros(*batch, 4, 4, dtype=R.dtype, device=R.device)
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1
    return T


@_array_api
def pose_inverse(T: Array) -> Array:
    """Inverse of a rigid transform. (..., 4, 4) -> (..., 4, 4).

    Args:
        T: rigid transforms, shape (..., 4, 4).

    Returns:
        ``[[R^T, -R^T t], [0, 1]]``, shape (..., 4, 4) (exact for rigid transforms only; no general inverse).

    Examples:
        >>> T = make_pose(quat_to_matrix(np.array([1.0, 0.0, 0.0, 1.0])), np.array([1.0, 2.0, 3.0]))
        >>> (pose_inverse(T)[:3, 3].round(12) + 0.0).tolist()
        [-2.0, 1.0, -3.0]
        >>> bool(np.allclose(pose_inverse(T) @ T, np.eye(4)))
        True
    """
    _check_last(T, (4, 4), "T")
    Rt = T[..., :3, :3].transpose(-1, -2)
    return make_pose(Rt, -(Rt @ T[..., :3, 3:]).squeeze(-1))


@_array_api
def pose_to_tq(T: Array) -> tuple[Array, Array]:
    """Translation and unit quaternion (``u >= 0``) of a pose. (..., 4, 4) -> ((..., 3), (..., 4)).

    Args:
        T: poses, shape (..., 4, 4).

    Returns:
        translations, shape (..., 3), and unit quaternions ``(w, x, y, z)`` with ``u >= 0``, shape (..., 4).

    Examples:
        >>> T = make_pose(quat_to_matrix(np.array([-1.0, 0.0, 0.0, 1.0])), np.array([1.0, 2.0, 3.0]))
        >>> t, q = pose_to_tq(T)
        >>> t.tolist(), (q.round(4) + 0.0).tolist()  # the quaternion comes back on u >= 0
        ([1.0, 2.0, 3.0], [0.7071, 0.0, 0.0, -0.7071])
    """
    _check_last(T, (4, 4), "T")
    return T[..., :3, 3].clone(), matrix_to_quat(T[..., :3, :3])


@_array_api
def tq_to_pose(t: Array, q: Array) -> Array:
    """Pose from translation and quaternion. (..., 3), (..., 4) -> (..., 4, 4).

    Args:
        t: translations, shape (..., 3).
        q: quaternions ``(w, x, y, z)``, shape (..., 4) (normalised first).

    Returns:
        poses, shape (..., 4, 4).

    Examples:
        >>> t, q = np.array([[1.0, 2.0, 3.0]]), np.array([[0.9, 0.1, -0.3, 0.2]])
        >>> T = tq_to_pose(t, q)
        >>> T.shape
        (1, 4, 4)
        >>> t2, q2 = pose_to_tq(T)  # and back
        >>> bool(np.allclose(t2, t)), bool(np.allclose(q2, quat_normalize(q)))
        (True, True)
    """
    return make_pose(quat_to_matrix(q), t)


@_array_api
def relative_pose(T_a: Array, T_b: Array) -> Array:
    """``T_a^-1 T_b``: pose of b in the frame of a. (..., 4, 4) x2 -> (..., 4, 4).

    Args:
        T_a: poses, shape (..., 4, 4).
        T_b: poses, shape (..., 4, 4).

    Returns:
        the pose of b in a's frame, shape (..., 4, 4); ``T_a @ relative_pose(T_a, T_b)`` is ``T_b``.

    Examples:
        >>> T_a = make_pose(quat_to_matrix(np.array([1.0, 0.0, 0.0, 1.0])), np.array([1.0, 0.0, 0.0]))  # facing +y
        >>> T_b = make_pose(np.eye(3), np.array([1.0, 2.0, 0.0]))  # 2 m further along +y
        >>> T_ab = relative_pose(T_a, T_b)
        >>> (T_ab[:3, 3].round(12) + 0.0).tolist()  # 2 m along a's own x axis
        [2.0, 0.0, 0.0]
        >>> bool(np.allclose(T_a @ T_ab, T_b))
        True
    """
    return pose_inverse(T_a) @ T_b


# ---------------------------------------------------------------- errors


@_array_api
def position_error(t_hat: Array, t: Array) -> Array:
    """Euclidean distance ``|t_hat - t|_2`` (in the units of t, metres). (..., 3) x2 -> (...).

    Args:
        t_hat: estimated positions, shape (..., 3).
        t: true positions, shape (..., 3).

    Returns:
        distances, shape (...).

    Examples:
        >>> t_hat = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
        >>> position_error(t_hat, np.array([[3.0, 4.0, 0.0], [1.0, 1.0, 1.0]])).tolist()
        [5.0, 0.0]
    """
    _check_last(t_hat, (3,), "t_hat")
    _check_last(t, (3,), "t")
    return torch.linalg.norm(t_hat - t, dim=-1)


@_array_api
def rotation_error_deg(q_hat: Array, q: Array) -> Array:
    """Angle ``2 arccos |<q_hat, q>|`` in degrees, both normalised first. (..., 4) x2 -> (...).

    Computed as ``4 atan2(|a - b|, |a + b|)`` with ``b`` on ``a``'s hemisphere,
    the same angle without arccos' loss of precision near |<a, b>| = 1 (where
    arccos turns a rounding error of 1e-16 into 1e-6 degrees).

    Args:
        q_hat: estimated quaternions ``(w, x, y, z)``, shape (..., 4).
        q: true quaternions, shape (..., 4).

    Returns:
        the angle of the rotation between them in degrees, in [0, 180], shape (...).

    Examples:
        >>> q = quat_normalize(np.array([0.9, 0.1, -0.3, 0.2]))
        >>> float(rotation_error_deg(q, -q)), float(rotation_error_deg(q, q))  # q and -q: the same rotation
        (0.0, 0.0)
        >>> q90 = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])  # 90 degrees about z
        >>> f"{float(rotation_error_deg(q90, np.array([1.0, 0.0, 0.0, 0.0]))):.6f}"
        '90.000000'
        >>> f"{float(rotation_error_deg(quat_multiply(q90, q), q)):.6f}"  # q, then 90 more degrees
        '90.000000'
    """
    _check_last(q_hat, (4,), "q_hat")
    _check_last(q, (4,), "q")
    a, b = quat_normalize(q_hat), quat_normalize(q)
    b = torch.where((a * b).sum(-1, keepdim=True) < 0, -b, b)
    return 4 * torch.rad2deg(torch.atan2((a - b).norm(dim=-1), (a + b).norm(dim=-1)))


def pose_errors(T_hat: Array, T: Array) -> tuple[Array, Array]:
    """Position (metres) and rotation (degrees) error of poses. (..., 4, 4) x2 -> ((...), (...)).

    Args:
        T_hat: estimated poses, shape (..., 4, 4).
        T: true poses, shape (..., 4, 4).

    Returns:
        position errors (``position_error``), shape (...), and rotation errors (``rotation_error_deg``), shape (...).

    Examples:
        >>> T = make_pose(np.eye(3), np.zeros(3))
        >>> T_hat = make_pose(euler_zyx_to_matrix(np.array(0.0), np.array(0.0), np.array(np.radians(10.0))),
        ...                   np.array([0.3, 0.4, 0.0]))
        >>> t_err, r_err = pose_errors(np.stack([T_hat, T]), np.stack([T, T]))
        >>> np.round(t_err, 6).tolist(), np.round(r_err, 6).tolist()
        ([0.5, 0.0], [10.0, 0.0])
    """
    t_hat, q_hat = pose_to_tq(T_hat)
    t, q = pose_to_tq(T)
    return position_error(t_hat, t), rotation_error_deg(q_hat, q)


def angle_of(q: Array) -> Array:
    """Rotation angle in degrees of a quaternion, in [0, 180]. (..., 4) -> (...).

    Args:
        q: quaternions ``(w, x, y, z)``, shape (..., 4) (normalised first).

    Returns:
        the angle of each rotation in degrees, shape (...); ``2 |qlog(q)|`` in radians.

    Examples:
        >>> q = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [-1.0, 1.0, 0.0, 0.0]])
        >>> np.round(angle_of(q), 6).tolist()
        [0.0, 180.0, 90.0]
        >>> bool(np.allclose(np.radians(angle_of(q)), 2 * np.linalg.norm(qlog(q), axis=-1)))
        True
    """
    if isinstance(q, np.ndarray):
        identity = np.zeros_like(q, dtype=np.float64)
        identity[..., 0] = 1
    else:
        identity = torch.zeros_like(q)
        identity[..., 0] = 1
    return rotation_error_deg(q, identity)

