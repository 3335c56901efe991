"""Place along a route: the arc length of the nearest point on a reference path, and whether a path is a loop.

Pure NumPy over positions in metres: a path is (M, 3), its vertices in
travel order; points are (N, 3). The nearest point is looked for on the
path's segments, not only at its vertices, so the arc length is continuous.
A loop (its ends near each other, ``is_loop``) is closed by the segment from
its last vertex back to its first, so one place gets one position whatever
frame a traversal starts at (``explain.embeddings``' colours,
``explain.robustness``' bins, ``explain.retrieval``'s distance to the
training trajectory).

    closed = is_loop(path)
    arc, offset = route_position(points, path, closed)   # (N,), (N,) metres
"""

from __future__ import annotations

import numpy as np

#: A reference path whose ends are closer than this share of its length is a loop.
LOOP_TOLERANCE = 0.1


def is_loop(path: np.ndarray, tolerance: float = LOOP_TOLERANCE) -> bool:
    """Whether a path's ends are within ``tolerance`` of its length of each other. (M, 3) -> bool."""
    if len(path) < 3:
        return False
    length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    return length > 0 and float(np.linalg.norm(path[-1] - path[0])) <= tolerance * length


def route_segments(path: np.ndarray, closed: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Segments of a path: starts (S, 3), vectors (S, 3), arc length at each start (S,); closed adds last->first."""
    path = np.asarray(path, dtype=np.float64)
    ends = np.concatenate([path[1:], path[:1]]) if closed else path[1:]
    starts = path[:len(ends)]
    vectors = ends - starts
    lengths = np.linalg.norm(vectors, axis=1)
    return starts, vectors, np.concatenate([[0.0], np.cumsum(lengths)[:-1]])


def route_length(path: np.ndarray, closed: bool) -> float:
    """Length (m) of a path, with the closing segment when ``closed``. (M, 3) -> float."""
    _, vectors, _ = route_segments(path, closed)
    return float(np.linalg.norm(vectors, axis=1).sum())


def route_position(points: np.ndarray, path: np.ndarray, closed: bool | None = None, chunk: int = 2048
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Place of each point along a path: (arc length (m) of the nearest point on the path, distance (m) to it).

    (N, 3), (M, 3) -> (N,), (N,). The nearest point is on the path's
    segments (not only its vertices), so the arc length is continuous;
    ``closed`` (default: ``is_loop(path)``) adds the segment from the last
    point back to the first, so the arc length runs over [0, route_length).
    """
    points = np.asarray(points, dtype=np.float64)
    path = np.asarray(path, dtype=np.float64)
    if len(path) == 0:
        raise ValueError("route_position: empty path")
    if len(path) == 1:
        return np.zeros(len(points)), np.linalg.norm(points - path[0], axis=1)
    closed = is_loop(path) if closed is None else closed
    starts, vectors, arc0 = route_segments(path, closed)
    len2 = (vectors ** 2).sum(axis=1)
    arc, offset = np.empty(len(points)), np.empty(len(points))
    step = max(1, chunk * 256 // len(starts))
    for lo in range(0, len(points), step):
        p = points[lo:lo + step, None, :] - starts[None]  # (n, S, 3)
        t = np.clip(np.divide((p * vectors).sum(-1), len2, out=np.zeros(p.shape[:2]), where=len2 > 0), 0.0, 1.0)
        dist = np.linalg.norm(p - t[..., None] * vectors, axis=-1)  # (n, S)
        best = dist.argmin(axis=1)
        rows = np.arange(len(best))
        arc[lo:lo + step] = arc0[best] + t[rows, best] * np.sqrt(len2[best])
        offset[lo:lo + step] = dist[rows, best]
    return arc, offset
