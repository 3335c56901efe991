"""The street scene's road: a closed rounded-rectangle loop, in local (north, east) metres.

The rectangle's sides run along its own axes, which are turned by
``heading_deg`` from north and east.

Positions along the loop use the arc length ``s`` of the road's centre line
(counter-clockwise seen from above, so with UK left-hand traffic the inside
of the loop is on the driver's left) and a lateral ``offset`` from it,
positive outwards, i.e. to the right of the direction of travel. An offset
curve of a rounded rectangle is again one with radius ``radius + offset``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Loop:
    """Centre line with half extents ``half_north`` x ``half_east`` and corner ``radius``, metres."""

    half_north: float = 50.0
    half_east: float = 35.0
    radius: float = 18.0
    #: The loop is turned by this much (headings grow by it), so that no straight runs at a heading of
    #: 180 degrees, where the hemisphere-restricted log-quaternion target flips sign: the flip then
    #: happens once per lap, inside one corner, instead of all along a straight.
    heading_deg: float = 30.0

    def _turn(self, ne: np.ndarray, sign: float = 1.0) -> np.ndarray:
        """Rotate (..., 2) north/east vectors by +-heading_deg (yaw grows by heading_deg for +1)."""
        a = np.radians(self.heading_deg) * sign
        c, s = np.cos(a), np.sin(a)
        return np.stack([c * ne[..., 0] - s * ne[..., 1], s * ne[..., 0] + c * ne[..., 1]], -1)

    def local(self, north: np.ndarray, east: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World north/east -> the loop's own axes (its 'north', 'east') before the turn."""
        ne = self._turn(np.stack([np.asarray(north, np.float64), np.asarray(east, np.float64)], -1), -1.0)
        return ne[..., 0], ne[..., 1]

    @property
    def _ab(self) -> tuple[float, float]:
        return self.half_east - self.radius, self.half_north - self.radius  # straight half lengths (x, y)

    @property
    def pieces(self) -> np.ndarray:
        """(8,) length of each piece: right side, arc, top, arc, left, arc, bottom, arc."""
        a, b = self._ab
        q = np.pi * self.radius / 2
        return np.array([2 * b, q, 2 * a, q, 2 * b, q, 2 * a, q])

    @property
    def length(self) -> float:
        return float(self.pieces.sum())

    def piece_of(self, s: np.ndarray) -> np.ndarray:
        """(...,) index 0..7 of the piece holding centre-line arc length ``s`` (any real, wrapped)."""
        starts = np.concatenate([[0.0], np.cumsum(self.pieces)[:-1]])
        return np.clip(np.searchsorted(starts, np.mod(s, self.length), side="right") - 1, 0, 7)

    def frame(self, s: np.ndarray, offset: np.ndarray | float = 0.0):
        """Point, unit tangent and lane-speed factor at arc length ``s`` and lateral ``offset``.

        Returns (ne (..., 2) north/east position, tangent (..., 2) north/east,
        k (...,) = d(arc length of the offset curve) / ds).
        """
        s = np.asarray(s, np.float64)
        off = np.broadcast_to(np.asarray(offset, np.float64), s.shape)
        a, b = self._ab
        r = self.radius
        lengths = self.pieces
        starts = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
        sm = np.mod(s, self.length)
        i = self.piece_of(sm)
        local = sm - starts[i]
        # in (x = east, y = north): straights' start point and direction, arcs' centre and start angle
        straight_start = np.array([[self.half_east, -b], [0, 0], [a, self.half_north], [0, 0],
                                   [-self.half_east, b], [0, 0], [-a, -self.half_north], [0, 0]])
        straight_dir = np.array([[0, 1], [0, 0], [-1, 0], [0, 0], [0, -1], [0, 0], [1, 0], [0, 0]], float)
        arc_centre = np.array([[0, 0], [a, b], [0, 0], [-a, b], [0, 0], [-a, -b], [0, 0], [a, -b]], float)
        arc_start = np.array([0, 0, 0, 0.5, 0, 1.0, 0, 1.5]) * np.pi
        is_arc = (i % 2) == 1
        theta = arc_start[i] + local / r
        arc_dir = np.stack([-np.sin(theta), np.cos(theta)], -1)
        tangent = np.where(is_arc[..., None], arc_dir, straight_dir[i])
        centre_pt = np.where(is_arc[..., None], arc_centre[i] + r * np.stack([np.cos(theta), np.sin(theta)], -1),
                             straight_start[i] + local[..., None] * straight_dir[i])
        normal = np.stack([tangent[..., 1], -tangent[..., 0]], -1)  # right of travel = outwards
        xy = centre_pt + off[..., None] * normal
        k = np.where(is_arc, (r + off) / r, 1.0)
        return self._turn(xy[..., ::-1]), self._turn(tangent[..., ::-1]), k

    def offset_of(self, north: np.ndarray, east: np.ndarray) -> np.ndarray:
        """Signed lateral offset of ground points from the centre line (rounded-box distance). (...,) -> (...,)."""
        north, east = self.local(north, east)
        a, b = self._ab
        qx = np.abs(east) - a
        qy = np.abs(north) - b
        outside = np.hypot(np.maximum(qx, 0), np.maximum(qy, 0))
        return outside + np.minimum(np.maximum(qx, qy), 0) - self.radius

    def wrap(self, ds: np.ndarray) -> np.ndarray:
        """Arc-length differences wrapped to [-L/2, L/2)."""
        L = self.length
        return np.mod(np.asarray(ds) + L / 2, L) - L / 2
