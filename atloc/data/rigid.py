"""Rigid transforms in NumPy for the dataset readers, so ``atloc data`` and the indexers never import torch.

The same conventions and results as ``atloc.geometry`` (which serves the
model and takes torch tensors too; ``tests/atloc/data/test_rigid.py`` checks
the two agree).
"""

from __future__ import annotations

import numpy as np


def euler_zyx_to_matrix(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` (the RobotCar INS convention). (...) x3 -> (..., 3, 3) float64.

    Args:
        roll: angles about x in radians, shape (...) (a float too).
        pitch: angles about y, the shape of ``roll``.
        yaw: angles about z, the shape of ``roll``.

    Returns:
        rotation matrices, shape (..., 3, 3).

    Examples:
        >>> (euler_zyx_to_matrix(0.0, 0.0, np.pi / 2).round(12) + 0.0).tolist()  # yaw 90 degrees
        [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
        >>> R = euler_zyx_to_matrix(np.array([0.1, 0.2]), np.array([-0.3, 0.4]), np.array([0.5, -0.6]))
        >>> R.shape, np.round(np.linalg.det(R), 12).tolist()
        ((2, 3, 3), [1.0, 1.0])
        >>> Rz, Ry, Rx = euler_zyx_to_matrix(0, 0, 0.5), euler_zyx_to_matrix(0, -0.3, 0), euler_zyx_to_matrix(0.1, 0, 0)
        >>> bool(np.allclose(R[0], Rz @ Ry @ Rx))  # roll first, yaw last
        True
    """
    roll, pitch, yaw = (np.asarray(a, dtype=np.float64) for a in (roll, pitch, yaw))
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    return np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,
                     sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,
                     -sp, cp * sr, cp * cr], -1).reshape(*np.shape(roll), 3, 3)


def make_pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """4x4 rigid transforms from rotations and translations. (..., 3, 3), (..., 3) -> (..., 4, 4) float64.

    Args:
        R: rotations, shape (..., 3, 3).
        t: translations, shape (..., 3); the batch shapes of ``R`` and ``t`` broadcast.

    Returns:
        ``[[R, t], [0, 1]]``, shape (..., 4, 4).

    Examples:
        >>> make_pose(np.eye(3), [1.0, 2.0, 3.0]).tolist()
        [[1.0, 0.0, 0.0, 1.0], [0.0, 1.0, 0.0, 2.0], [0.0, 0.0, 1.0, 3.0], [0.0, 0.0, 0.0, 1.0]]
        >>> make_pose(np.eye(3), np.zeros((5, 3))).shape  # one rotation, five translations
        (5, 4, 4)
    """
    R, t = np.asarray(R, dtype=np.float64), np.asarray(t, dtype=np.float64)
    if R.shape[-2:] != (3, 3) or t.shape[-1:] != (3,):
        raise ValueError(f"expected R (..., 3, 3) and t (..., 3), got {R.shape} and {t.shape}")
    batch = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros((*batch, 4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def rotation_deviation(R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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
    R = np.asarray(R, dtype=np.float64)
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"R: expected shape (..., 3, 3), got {R.shape}")
    dev = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max(axis=(-1, -2))
    return dev, np.linalg.det(R)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices of unit quaternions ``(w, x, y, z)`` (normalised first). (..., 4) -> (..., 3, 3) float64.

    Args:
        q: quaternions ``(w, x, y, z)`` of any non-zero length, shape (..., 4).

    Returns:
        rotation matrices, shape (..., 3, 3); ``q`` and ``-q`` give the same one.

    Examples:
        >>> R = quat_to_matrix([1.0, 0.0, 0.0, 1.0])  # 90 degrees about z
        >>> (R.round(12) + 0.0).tolist()
        [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
        >>> bool(np.array_equal(quat_to_matrix([-1.0, 0.0, 0.0, -1.0]), R)), quat_to_matrix(np.ones((5, 4))).shape
        (True, (5, 3, 3))
    """
    q = np.asarray(q, dtype=np.float64)
    if q.shape[-1:] != (4,):
        raise ValueError(f"q: expected shape (..., 4), got {q.shape}")
    w, x, y, z = np.moveaxis(q / np.linalg.norm(q, axis=-1, keepdims=True), -1, 0)
    return np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                     2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                     2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
                    -1).reshape(*q.shape[:-1], 3, 3)


def world_to_camera_to_pose(R_wc: np.ndarray, t_wc: np.ndarray) -> np.ndarray:
    """Camera-to-world 4x4 poses of world-to-camera rotations and translations (``p_cam = R p_world + t``):
    rotation ``R^T``, camera centre ``-R^T t``. (..., 3, 3), (..., 3) -> (..., 4, 4) float64.

    Args:
        R_wc: world-to-camera rotations, shape (..., 3, 3).
        t_wc: world-to-camera translations, shape (..., 3).

    Returns:
        camera-to-world poses, shape (..., 4, 4): the inverse of ``make_pose(R_wc, t_wc)``.

    Examples:
        >>> R_wc = euler_zyx_to_matrix(0.0, 0.0, np.pi / 2)
        >>> T = world_to_camera_to_pose(R_wc, [1.0, 2.0, 3.0])
        >>> (T[:3, 3].round(12) + 0.0).tolist()  # the camera centre: -R^T t
        [-2.0, 1.0, -3.0]
        >>> bool(np.allclose(T @ make_pose(R_wc, [1.0, 2.0, 3.0]), np.eye(4)))
        True
    """
    R_wc, t_wc = np.asarray(R_wc, dtype=np.float64), np.asarray(t_wc, dtype=np.float64)
    Rt = np.swapaxes(R_wc, -1, -2)
    return make_pose(Rt, -np.einsum("...ij,...j->...i", Rt, t_wc))


def fit_similarity(source: np.ndarray, target: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """The similarity ``target ~ s R source + t`` of least squared error between matched points (Umeyama's
    closed form: SVD of their cross-covariance, a reflection ruled out). (N, 3), (N, 3) -> (s, R (3, 3), t (3,)).

    Needs three points not on one line for a unique rotation; raises ValueError for fewer than three points or
    for points that all coincide.

    Args:
        source: points, shape (N, 3), N >= 3.
        target: the matched points, shape (N, 3).

    Returns:
        the scale ``s`` (float), the rotation ``R``, shape (3, 3) (det +1), and the translation ``t``, shape (3,).

    Examples:
        >>> source = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 3.0]])
        >>> R_true = euler_zyx_to_matrix(0.3, -0.2, 1.0)
        >>> target = 2.5 * source @ R_true.T + [1.0, -2.0, 0.5]
        >>> s, R, t = fit_similarity(source, target)  # the known similarity comes back
        >>> f"{s:.6f}", bool(np.allclose(R, R_true)), np.round(t, 6).tolist()
        ('2.500000', True, [1.0, -2.0, 0.5])
        >>> s, R, t = fit_similarity(source, source * [1.0, 1.0, -1.0])  # a mirror image: still a rotation
        >>> f"{np.linalg.det(R):.6f}"
        '1.000000'
    """
    source, target = np.asarray(source, dtype=np.float64), np.asarray(target, dtype=np.float64)
    if source.shape != target.shape or source.ndim != 2 or source.shape[1] != 3:
        raise ValueError(f"expected two (N, 3) arrays of matched points, got {source.shape} and {target.shape}")
    if len(source) < 3:
        raise ValueError(f"a similarity needs at least 3 matched points, got {len(source)}")
    mu_s, mu_t = source.mean(axis=0), target.mean(axis=0)
    a, b = source - mu_s, target - mu_t
    var_s = float((a * a).sum(axis=1).mean())
    if var_s == 0.0:
        raise ValueError("the source points all coincide")
    U, S, Vt = np.linalg.svd(b.T @ a / len(a))
    sign = np.ones(3)
    sign[2] = np.sign(np.linalg.det(U) * np.linalg.det(Vt)) or 1.0
    R = (U * sign) @ Vt
    s = float((S * sign).sum() / var_s)
    return s, R, mu_t - s * R @ mu_s
