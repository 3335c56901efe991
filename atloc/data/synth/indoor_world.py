"""The indoor scene's static world and renderer: a furnished room with photographs on the walls.

World frame: right-handed, metres, z up, origin at the floor corner of the
room; the room spans ``[0, ROOM[0]] x [0, ROOM[1]] x [0, ROOM[2]]``. Light
comes from a ceiling lamp and a window in the north wall (y = ROOM[1]),
which is also the bright source that flares.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from atloc.data.synth import raycast
from atloc.data.synth.distractors import people_sprites
from atloc.data.synth.light import FrameLight, lambert
from atloc.data.synth.textures import TextureBank

ROOM = np.array([6.0, 5.0, 2.7])
LAMP = np.array([3.0, 2.5, 2.6])
WINDOW = (3.6, 5.2, 0.9, 2.1)  # x range and z range on the north wall
MARKER_SIZE = 0.16
MARKER_RGB = np.array([1.0, 0.0, 1.0], np.float32)
N_SPRITE_PEOPLE = 12
_TO_WINDOW = np.array([0.0, 1.0, 0.35]) / np.linalg.norm([0.0, 1.0, 0.35])  # daylight comes from there

#: Furniture boxes: centre, half extents, photo, tint.
_FURNITURE = (
    ((1.0, 0.45, 0.375), (0.8, 0.4, 0.375), "coins", (0.75, 0.55, 0.35)),  # desk
    ((0.3, 3.4, 0.9), (0.25, 0.6, 0.9), "checkerboard", (0.7, 0.6, 0.5)),  # cabinet
    ((5.7, 2.5, 1.0), (0.25, 0.9, 1.0), "text", (0.85, 0.8, 0.7)),  # shelf
    ((3.0, 4.55, 0.4), (1.0, 0.4, 0.4), "cat", None),  # sofa
    ((4.8, 0.5, 0.3), (0.35, 0.35, 0.3), "rocket", None),  # crate
    ((1.0, 2.2, 0.25), (0.3, 0.3, 0.25), "clock", (0.6, 0.7, 0.8)),  # side table
)
#: Posters per wall face (0: x=0, 1: x=max, 2: y=0, 3: y=max): photo, u range, z range.
_POSTERS = {
    0: (("astronaut", 1.2, 2.6, 1.0, 2.3), ("hubble_deep_field", 3.9, 4.7, 1.3, 2.1)),
    1: (("coffee", 0.6, 2.0, 1.1, 2.0), ("retina", 3.6, 4.6, 1.2, 2.2)),
    2: (("chelsea", 2.2, 3.4, 1.0, 1.9), ("immunohistochemistry", 3.8, 5.0, 1.2, 2.2), ("page", 0.3, 1.6, 1.2, 1.9)),
    3: (("colorwheel", 0.8, 2.0, 1.0, 2.2), ("logo", 2.2, 3.2, 1.4, 2.2)),
}
_WALLS = (("brick", (0.85, 0.55, 0.45)), ("moon", (0.95, 0.92, 0.85)), ("gravel", (0.9, 0.9, 0.95)),
          ("cell", (0.85, 0.9, 0.85)))


@dataclass
class People:
    """People at one instant: foot (Q, 3), width, height (Q,), sprite (Q,) int."""

    foot: np.ndarray
    width: np.ndarray
    height: np.ndarray
    sprite: np.ndarray


class IndoorWorld:
    """The room, its furniture and posters, and the people sprites.

    Attributes:
        box_centre, box_half: (B, 3) furniture boxes (axis-aligned).
        markers: (K, 3) centres of the magenta marker squares on the walls, with
            marker_face (K,) the wall face each is on and marker_corners (K, 4, 3).
    """

    def __init__(self, rng: np.random.Generator):
        self.bank = TextureBank(256)
        self.wall_tex = [self.bank.add_photo(p, c, 0.85) for p, c in _WALLS]
        self.floor_tex = self.bank.add_photo("gravel", (0.55, 0.40, 0.30), 1.0, 1.1)
        self.ceiling_tex = self.bank.add_photo("moon", (1.0, 1.0, 0.97), 1.0, 1.6)
        self.box_centre = np.array([f[0] for f in _FURNITURE], float)
        self.box_half = np.array([f[1] for f in _FURNITURE], float)
        self.box_tex = np.array([self.bank.add_photo(p, c, 0.7) if c else self.bank.add_photo(p)
                                 for _, _, p, c in _FURNITURE])
        self.box_rot = np.tile(np.eye(3), (len(_FURNITURE), 1, 1))
        self.posters = [(face, self.bank.add_photo(p), u0, u1, z0, z1)
                        for face, items in _POSTERS.items() for p, u0, u1, z0, z1 in items]
        self.sprite_alpha, self.sprite_rgb = people_sprites(rng, N_SPRITE_PEOPLE)
        # markers: two per wall, away from posters, at random heights
        marks, faces = [], []
        for face, (u_a, u_b) in {0: (0.6, 2.7), 1: (0.3, 4.8), 2: (1.9, 5.6), 3: (0.4, 5.6)}.items():
            for u in (u_a, u_b):
                z = rng.uniform(0.9, 1.9)
                axis, side = divmod(face, 2)
                p = np.zeros(3)
                p[axis] = ROOM[axis] if side else 0.0
                p[1 - axis], p[2] = u, z
                marks.append(p)
                faces.append(face)
        self.markers, self.marker_face = np.array(marks), np.array(faces)
        corners = []
        for p, face in zip(self.markers, self.marker_face):
            a = face // 2
            du, dz = np.zeros(3), np.array([0.0, 0.0, MARKER_SIZE / 2])
            du[1 - a] = MARKER_SIZE / 2
            corners.append([p - du - dz, p + du - dz, p + du + dz, p - du + dz])
        self.marker_corners = np.array(corners)

    def render(self, K: np.ndarray, width: int, height: int, cam_to_world: np.ndarray, light: FrameLight,
               daylight: float, people: People):
        """Ray-cast one frame. Returns (radiance (H, W, 3) float32, z-depth (H, W) float32, owner (H, W) int64:
        the index of the person drawn there or -1)."""
        rays = raycast.pixel_rays(K, width, height)
        o, d = raycast.world_rays(rays, cam_to_world)
        P = len(d)
        fx = float(K[0, 0])
        t_r, face_r = raycast.intersect_room(o, d, np.zeros(3), ROOM)
        t_b, j_b, face_b, local = raycast.intersect_boxes(o, d, self.box_centre, self.box_rot, self.box_half)
        t_p, j_p, ps, ph = raycast.intersect_billboards(o, d, people.foot, people.width, people.height,
                                                        self.sprite_alpha, people.sprite, 1.0)
        ts = np.stack([t_r, t_b, t_p])
        kind = ts.argmin(axis=0)  # 0 room, 1 furniture, 2 person
        t = ts[kind, np.arange(P)]
        hit = o + t[:, None] * d.astype(np.float64)
        inv_d = 1.0 / np.linalg.norm(d, axis=1)
        rad = np.zeros((P, 3), np.float32)
        nrm = np.zeros((P, 3), np.float32)

        m = kind == 0  # walls, floor, ceiling, posters, window, markers
        if m.any():
            f = face_r[m]
            axis, side = f // 2, f % 2
            nrm_m = np.zeros((m.sum(), 3), np.float32)
            nrm_m[np.arange(len(f)), axis] = np.where(side, -1.0, 1.0)  # facing into the room
            nrm[m] = nrm_m
            hp = hit[m]
            u = np.where(axis == 0, hp[:, 1], hp[:, 0])  # along the wall (floor/ceiling: x)
            v = np.where(axis == 2, hp[:, 1], hp[:, 2])  # height (floor/ceiling: y)
            tex = np.where(f == 4, self.floor_tex, np.where(f == 5, self.ceiling_tex,
                                                            np.array(self.wall_tex)[np.minimum(f, 3)]))
            tpm = np.where(axis == 2, 96.0, 128.0)
            tu, tv = u * tpm, -v * tpm
            for face, tid, u0, u1, z0, z1 in self.posters:
                inside = (f == face) & (u >= u0) & (u < u1) & (v >= z0) & (v < z1)
                tex = np.where(inside, tid, tex)
                scale = 256.0 / (u1 - u0)
                tu = np.where(inside, (u - u0) * scale, tu)
                tv = np.where(inside, (z1 - v) * scale, tv)
                tpm = np.where(inside, scale, tpm)
            cos_inc = np.abs((nrm_m * d[m]).sum(1)) * inv_d[m]
            alb = self.bank.sample(tex, tu, tv, t[m] / fx * tpm / np.maximum(cos_inc, 0.05))
            col = alb * self._shade(hp, nrm_m, light, daylight)[:, None]
            x0, x1, z0, z1 = WINDOW
            win = (f == 3) & (u >= x0) & (u < x1) & (v >= z0) & (v < z1)
            bars = (np.abs(u - (x0 + x1) / 2) < 0.03) | (np.abs(v - (z0 + z1) / 2) < 0.03)
            sky = np.array([0.75, 0.85, 1.0], np.float32) * np.float32(0.4 + 1.2 * daylight)
            col = np.where((win & ~bars)[:, None], sky, col)
            col = np.where((win & bars)[:, None], 0.15 * col, col)
            for p, face in zip(self.markers, self.marker_face):
                a = face // 2
                mu, mz = p[1 - a], p[2]
                mk = (f == face) & (np.abs(u - mu) < MARKER_SIZE / 2) & (np.abs(v - mz) < MARKER_SIZE / 2)
                col = np.where(mk[:, None], MARKER_RGB, col)
            rad[m] = col

        m = kind == 1  # furniture
        if m.any():
            j = j_b[m]
            axis, side = face_b[m] // 2, face_b[m] % 2
            n_m = np.zeros((m.sum(), 3), np.float32)
            n_m[np.arange(len(j)), axis] = np.where(side, 1.0, -1.0)
            loc = local[m]
            ua = np.where(axis == 0, loc[:, 1], loc[:, 0])
            va = np.where(axis == 2, loc[:, 1], loc[:, 2])
            cos_inc = np.abs((n_m * d[m]).sum(1)) * inv_d[m]
            alb = self.bank.sample(self.box_tex[j], ua * 160, -va * 160, t[m] / fx * 160 / np.maximum(cos_inc, 0.05))
            edge = np.sort(np.abs(np.abs(loc) - self.box_half[j]), axis=1)[:, 1] < 0.015  # dark box edges
            alb = np.where(edge[:, None], alb * 0.4, alb)
            rad[m] = alb * self._shade(hit[m], n_m, light, daylight)[:, None]

        m = kind == 2  # people
        if m.any():
            j = j_p[m]
            row, col = raycast.sprite_texel(ps[m], ph[m], self.sprite_alpha.shape[1:])
            n_m = -(d[m] * inv_d[m, None])
            n_m[:, 2] = 0
            n_m /= np.maximum(np.linalg.norm(n_m, axis=1, keepdims=True), 1e-6)
            rad[m] = self.sprite_rgb[people.sprite[j], row, col] * self._shade(hit[m], n_m, light, daylight)[:, None]

        owner = np.where(kind == 2, j_p, -1)
        return rad.reshape(height, width, 3), t.reshape(height, width), owner.reshape(height, width)

    def _shade(self, points: np.ndarray, normals: np.ndarray, light: FrameLight, daylight: float) -> np.ndarray:
        """Ambient + lamp (inverse-square-ish falloff) + daylight from the window. (P, 3) x2 -> (P,)."""
        to_lamp = LAMP - points
        dist = np.linalg.norm(to_lamp, axis=1, keepdims=True)
        lamp = (normals * (to_lamp / dist)).sum(1).clip(0) / (1 + (dist[:, 0] / 2.5) ** 2)
        day = lambert(normals, _TO_WINDOW)
        return (light.ambient + light.level * 1.4 * lamp + 0.6 * daylight * day).astype(np.float32)

    def window_visible(self, o: np.ndarray, target: np.ndarray) -> bool:
        """Whether the segment from ``o`` to a point on the window clears the furniture."""
        d = (target - o).astype(np.float32)[None]
        t_b = raycast.intersect_boxes(o, d, self.box_centre, self.box_rot, self.box_half)[0]
        return bool(t_b[0] >= 1.0)
