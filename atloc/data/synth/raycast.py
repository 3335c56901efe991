"""Vectorised ray casting for pinhole cameras: one ray per pixel, all sharing the camera centre.

Pixel convention (OpenCV's): pixel ``(u, v)`` (column, row) has its centre at
integer coordinates, so the ray of pixel ``(u, v)`` passes through
``((u - cx) / fx, (v - cy) / fy, 1)`` in the optical frame (x right, y down,
z forward). A 3D point ``X`` in the camera frame is drawn at
``K X / X_z``. Ray directions are kept with optical z component 1, so the
ray parameter ``t`` of a hit *is* its z-depth.

Every ``intersect_*`` returns ``(t, idx, ...)`` with ``t = inf`` where a ray
misses; callers keep the nearest hit over primitive groups.
"""

from __future__ import annotations

import numpy as np

_EPS = 1e-4


def _miss(P: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """What an intersection returns for P rays when there is nothing to hit."""
    return np.full(P, np.inf, np.float32), np.full(P, -1, np.int64), np.zeros(P, np.float32), np.zeros(P, np.float32)


def pixel_rays(K: np.ndarray, width: int, height: int) -> np.ndarray:
    """Optical-frame ray directions with z = 1, row-major. -> (H*W, 3) float64."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    x = (u.ravel() - K[0, 2]) / K[0, 0]
    y = (v.ravel() - K[1, 2]) / K[1, 1]
    return np.stack([x, y, np.ones_like(x)], axis=1)


def world_rays(rays_cam: np.ndarray, cam_to_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Origin (3,) float64 and world directions (P, 3) float32 of a camera's pixel rays."""
    d = (rays_cam @ cam_to_world[:3, :3].T).astype(np.float32)
    return cam_to_world[:3, 3].astype(np.float64), d


def project(K: np.ndarray, cam_to_world: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates and z-depth of world points. (..., 3) -> ((..., 2), (...))."""
    R, c = cam_to_world[:3, :3], cam_to_world[:3, 3]
    Xc = (np.asarray(X, np.float64) - c) @ R  # R^T (X - c), batched
    z = Xc[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = (Xc[..., :2] / z[..., None]) * np.array([K[0, 0], K[1, 1]]) + np.array([K[0, 2], K[1, 2]])
    return uv, z


class HorizontalFrustum:
    """A conservative cull by the horizontal field of view of a frame's rays (world axes 0 and 1).

    Primitives wholly outside the left or right bounding half-plane of the
    rays' horizontal directions cannot be hit and are skipped; everything is
    kept when the rays span a half-turn or more.
    """

    def __init__(self, o: np.ndarray, d: np.ndarray, margin_deg: float = 2.0):
        dh = d[:, :2].astype(np.float64)
        f = dh.mean(axis=0)
        f /= max(np.linalg.norm(f), 1e-12)
        rt = np.array([-f[1], f[0]])
        self.o = o[:2]
        self.all = bool(np.any(dh @ f <= 0))
        hf = min(np.abs(np.arctan2(dh @ rt, dh @ f)).max() + np.radians(margin_deg), np.radians(89.0))
        self.normals = np.stack([-(np.sin(hf) * f + np.cos(hf) * rt), -np.sin(hf) * f + np.cos(hf) * rt])

    def segments(self, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
        """(M,) bool: segments (M, 2) x2 that may be in view."""
        if self.all:
            return np.ones(len(p0), bool)
        a, b = (p0 - self.o) @ self.normals.T, (p1 - self.o) @ self.normals.T  # (M, 2)
        return ~((a > 0) & (b > 0)).any(axis=1)

    def discs(self, centre: np.ndarray, radius: np.ndarray, max_dist: float = np.inf) -> np.ndarray:
        """(B,) bool: discs (B, 2), (B,) that may be in view and are nearer than ``max_dist``."""
        r = centre[:, :2] - self.o
        near = np.linalg.norm(r, axis=1) - radius < max_dist
        if self.all:
            return near
        return near & ~((r @ self.normals.T) > radius[:, None]).any(axis=1)


def intersect_plane(o: np.ndarray, d: np.ndarray, axis: int, value: float) -> np.ndarray:
    """Ray parameter where rays meet the plane ``X[axis] = value``. -> (P,) float32, inf on a miss."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (np.float32(value - o[axis])) / d[:, axis]
    return np.where(t > _EPS, t, np.inf).astype(np.float32)


def intersect_vertical_segments(o: np.ndarray, d: np.ndarray, p0: np.ndarray, p1: np.ndarray,
                                h_lo: np.ndarray, h_hi: np.ndarray, up: float):
    """Vertical wall quads standing on 2D segments of the first two world axes.

    Args:
        o: (3,) ray origin; d: (P, 3) directions.
        p0, p1: (M, 2) segment end points (world axes 0 and 1).
        h_lo, h_hi: (M,) height range of each wall along the vertical axis 2,
            measured as ``up * X[2]`` (``up`` is +1 for z-up, -1 for NED's down axis).
    Returns:
        t (P,), idx (P,) int64 (-1 on a miss), along (P,) metres from p0,
        height (P,) ``up * X[2]`` of the hit.
    """
    P = len(d)
    if len(p0) == 0:
        return _miss(P)
    e = (p1 - p0).astype(np.float32)  # (M, 2)
    w = (p0 - o[:2]).astype(np.float32)  # (M, 2)
    dx, dy = d[:, 0:1], d[:, 1:2]  # (P, 1)
    denom = dx * e[:, 1] - dy * e[:, 0]  # (P, M)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / denom
        t = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]) * inv
        s = (w[:, 0] * dy - w[:, 1] * dx) * inv  # fraction along the segment
    h = np.float32(up) * (np.float32(o[2]) + t * d[:, 2:3])
    ok = (t > _EPS) & (s >= 0) & (s <= 1) & (h >= h_lo) & (h <= h_hi)
    t = np.where(ok, t, np.inf)
    idx = np.argmin(t, axis=1)
    rows = np.arange(P)
    tmin = t[rows, idx]
    hit = np.isfinite(tmin)
    seg_len = np.linalg.norm(e, axis=1)
    along = s[rows, idx] * seg_len[idx]
    height = h[rows, idx]
    return tmin.astype(np.float32), np.where(hit, idx, -1), along.astype(np.float32), height.astype(np.float32)


def intersect_boxes(o: np.ndarray, d: np.ndarray, centre: np.ndarray, rot: np.ndarray, half: np.ndarray):
    """Oriented boxes, seen from outside (slab method in each box's frame).

    Args:
        centre: (B, 3); rot: (B, 3, 3) box-to-world rotations; half: (B, 3) half extents.
    Returns:
        t (P,), idx (P,) (-1 on a miss), face (P,) in 0..5 (``2 * axis + (side > 0)``),
        local (P, 3) hit point in the box frame.
    """
    P = len(d)
    if len(centre) == 0:
        return _miss(P)[:2] + (np.zeros(P, np.int64), np.zeros((P, 3), np.float32))
    o_l = np.einsum("bji,bj->bi", rot, o - centre).astype(np.float32)  # (B, 3)
    d_l = np.matmul(d[None], rot.astype(np.float32)).transpose(1, 0, 2)  # (P, B, 3); matmul beats einsum here
    hf = half.astype(np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d_l
        t1 = (-hf - o_l) * inv
        t2 = (hf - o_l) * inv
    tnear = np.minimum(t1, t2)
    tfar = np.maximum(t1, t2)
    tnear = np.where(np.isnan(tnear), -np.inf, tnear)
    tfar = np.where(np.isnan(tfar), np.inf, tfar)
    t_in = np.maximum(np.maximum(tnear[..., 0], tnear[..., 1]), tnear[..., 2])  # (P, B)
    t_out = np.minimum(np.minimum(tfar[..., 0], tfar[..., 1]), tfar[..., 2])
    ok = (t_out >= t_in) & (t_in > _EPS)
    t = np.where(ok, t_in, np.inf)
    idx = np.argmin(t, axis=1)
    rows = np.arange(P)
    tmin = t[rows, idx]
    hit = np.isfinite(tmin)
    axis = tnear[rows, idx].argmax(axis=1)
    local = o_l[idx] + np.where(hit, tmin, 0)[:, None] * d_l[rows, idx]
    side = local[rows, axis] > 0
    return tmin.astype(np.float32), np.where(hit, idx, -1), 2 * axis + side, local.astype(np.float32)


def intersect_billboards(o: np.ndarray, d: np.ndarray, base: np.ndarray, width: np.ndarray, height: np.ndarray,
                         alpha: np.ndarray, sprite: np.ndarray, up: float):
    """Upright rectangles that turn to face the camera, cut out by sprite alpha masks.

    Args:
        base: (Q, 3) foot point of each billboard; width, height: (Q,) metres.
        alpha: (S, hs, ws) bool sprite masks (row 0 at the top); sprite: (Q,) int sprite id.
        up: +1 if world axis 2 points up, -1 if it points down.
    Returns:
        t (P,), idx (P,) (-1 on a miss), s (P,) in [0, 1] left to right, h (P,) in [0, 1] bottom to top.
    """
    P = len(d)
    if len(base) == 0:
        return _miss(P)
    n = o[:2] - base[:, :2]  # horizontal normal towards the camera, (Q, 2)
    n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-9)
    a = np.stack([n[:, 1], -n[:, 0]], axis=1)  # horizontal axis in the plane
    nf, af = n.astype(np.float32), a.astype(np.float32)
    w = (base[:, :2] - o[:2]).astype(np.float32)  # (Q, 2)
    dn = d[:, :2] @ nf.T  # (P, Q)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w * nf).sum(1) / dn
    hx = t[..., None] * d[:, None, :2] - w  # hit minus base, horizontal, (P, Q, 2)
    s = (hx * af).sum(-1) / width.astype(np.float32) + 0.5
    h = np.float32(up) * (np.float32(o[2]) + t * d[:, 2:3] - base[:, 2].astype(np.float32)) / height.astype(np.float32)
    ok = (t > _EPS) & (s >= 0) & (s < 1) & (h >= 0) & (h < 1)
    row, col = sprite_texel(s, h, alpha.shape[1:])
    ok &= alpha[sprite[None, :], row, col]
    t = np.where(ok, t, np.inf)
    idx = np.argmin(t, axis=1)
    rows = np.arange(P)
    tmin = t[rows, idx]
    hit = np.isfinite(tmin)
    return (tmin.astype(np.float32), np.where(hit, idx, -1), s[rows, idx].astype(np.float32),
            h[rows, idx].astype(np.float32))


def sprite_texel(s: np.ndarray, h: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Row and column of the sprite texel at billboard coordinates (``s``, ``h``).

    ``s`` runs left to right and ``h`` bottom to top, in [0, 1], as
    ``intersect_billboards`` returns them; ``shape`` is a sprite's (rows, columns).
    """
    hs, ws = shape
    return np.clip(((1 - h) * hs).astype(np.int64), 0, hs - 1), np.clip((s * ws).astype(np.int64), 0, ws - 1)


def intersect_room(o: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """Where rays from inside an axis-aligned box leave it.

    Returns t (P,) and face (P,) in 0..5 (``2 * axis + (side is hi)``).
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        t_lo = (lo - o).astype(np.float32) / d
        t_hi = (hi - o).astype(np.float32) / d
    t_exit = np.where(d > 0, t_hi, t_lo)
    t_exit = np.where(d == 0, np.inf, t_exit)
    axis = t_exit.argmin(axis=1)
    rows = np.arange(len(d))
    t = t_exit[rows, axis]
    side = d[rows, axis] > 0
    return t.astype(np.float32), 2 * axis + side
