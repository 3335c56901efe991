"""The street scene's static world and its renderer: road, pavements, photo facades, sky, markers.

World frame: local north-east-down (right-handed), origin on the ground at
the loop's centre; ``utm = UTM_ORIGIN + (north, east, -down)``. The camera
is a forward-looking pinhole at the vehicle body origin; its optical axes
are the body's (y, z, x).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from atloc.data.synth import raycast
from atloc.data.synth.distractors import people_sprites, vehicle_albedo
from atloc.data.synth.light import FrameLight, lambert
from atloc.data.synth.loop import Loop
from atloc.data.synth.textures import TextureBank

LANE_HALF = 1.75  # the camera drives in the inner lane, offset -LANE_HALF
ROAD_HALF = 3.5  # two lanes
PARKING_HALF = 5.5  # parking strips either side of the road
FACADE_OFFSET = 9.0  # building fronts
BACKDROP_OFFSET = 17.0  # set-back buildings behind gaps in the outer row
MARKER_SIZE = 1.0  # side of the square magenta markers (geometry fiducials), metres
MARKER_HEIGHT = 2.0  # centre height above the ground
MAX_DIST = 150.0  # distractors farther than this are lost in the haze and not cast against
MARKER_RGB = np.array([1.0, 0.0, 1.0], np.float32)
TEX_SIZE = 256
N_SPRITE_PEOPLE = 24  # distinct looks; person k wears look k % N_SPRITE_PEOPLE

#: (photo, tint or None) of the facade materials.
_FACADES = (
    ("brick", (0.85, 0.45, 0.35)), ("brick", (0.9, 0.85, 0.75)), ("page", (0.95, 0.9, 0.8)), ("text", (0.8, 0.85, 0.9)),
    ("camera", (0.9, 0.8, 0.65)), ("moon", (0.95, 0.92, 0.85)), ("coins", (0.8, 0.75, 0.6)),
    ("clock", (0.85, 0.9, 0.95)),
    ("cell", (0.7, 0.8, 0.9)), ("checkerboard", (0.6, 0.5, 0.45)), ("microaneurysms", (0.9, 0.75, 0.6)),
    ("astronaut", None), ("chelsea", None), ("coffee", None), ("rocket", None), ("hubble_deep_field", None),
    ("immunohistochemistry", None), ("retina", None), ("colorwheel", None), ("logo", None), ("cat", None),
)
SKIES = {  # zenith, horizon
    "clear": ((0.30, 0.50, 0.88), (0.72, 0.82, 0.95)),
    "dusk": ((0.22, 0.28, 0.52), (0.98, 0.68, 0.42)),
    "grey": ((0.56, 0.59, 0.64), (0.78, 0.79, 0.81)),
}


@dataclass
class Facades:
    """Vertical facade quads: (M, 2) north/east end points, (M,) height, texture, u offset, marker flag."""

    p0: np.ndarray
    p1: np.ndarray
    height: np.ndarray
    tex: np.ndarray
    u0: np.ndarray
    marker: np.ndarray  # bool: a marker at the middle of the quad, MARKER_HEIGHT up


@dataclass
class Distractors:
    """Distractors at one instant. Boxes: centre (B, 3), rot (B, 3, 3) box-to-world, half (B, 3),
    paint (B, 3). People: foot (Q, 3), width, height (Q,), sprite (Q,) int."""

    centre: np.ndarray
    rot: np.ndarray
    half: np.ndarray
    paint: np.ndarray
    foot: np.ndarray
    width: np.ndarray
    height: np.ndarray
    sprite: np.ndarray

    #: (B + Q,) index of each distractor in the unculled set (boxes first, then people)
    ids: np.ndarray | None = None

    @property
    def count(self) -> int:
        return len(self.centre) + len(self.foot)

    def subset(self, boxes: np.ndarray, people: np.ndarray) -> "Distractors":
        """The distractors selected by bool masks (B,) and (Q,), remembering their original indices."""
        ids = np.arange(self.count) if self.ids is None else self.ids
        nb = len(self.centre)
        return Distractors(self.centre[boxes], self.rot[boxes], self.half[boxes], self.paint[boxes], self.foot[people],
                           self.width[people], self.height[people], self.sprite[people],
                           np.concatenate([ids[:nb][boxes], ids[nb:][people]]))


def yaw_rotation(yaw: np.ndarray) -> np.ndarray:
    """Rz(yaw) in NED (heading from north towards east). (...,) -> (..., 3, 3)."""
    c, s = np.cos(yaw), np.sin(yaw)
    z, o = np.zeros_like(c), np.ones_like(c)
    return np.stack([c, -s, z, s, c, z, z, z, o], -1).reshape(*np.shape(yaw), 3, 3)


class StreetWorld:
    """Static structure of the loop (from ``rng``) plus textures and sprites for distractors.

    Attributes:
        markers: (K, 3) NED centres of the magenta marker squares on facades
            (fiducials for the geometry tests; each faces the road), with
            marker_corners (K, 4, 3) their corners in order around the square.
    """

    def __init__(self, rng: np.random.Generator, loop: Loop | None = None):
        self.loop = loop or Loop()
        self.bank = TextureBank(TEX_SIZE)
        self.facade_tex = [self.bank.add_photo(p, c, 0.8 if c else 0.0) if c else self.bank.add_photo(p)
                           for p, c in _FACADES]
        self.asphalt = self.bank.add_photo("gravel", (0.36, 0.36, 0.38), 1.0, 0.9)
        self.parking = self.bank.add_photo("gravel", (0.42, 0.40, 0.38), 1.0, 0.9)
        self.pavement = self.bank.add_photo("brick", (0.70, 0.66, 0.60), 1.0, 1.0)
        self.grass = self.bank.add_photo("grass", (0.35, 0.55, 0.22), 1.0, 1.0)
        self.grain = self.bank.add_photo("gravel")  # vehicle paint grain
        self.facades = self._layout(rng)
        self.sprite_alpha, self.sprite_rgb = people_sprites(rng, N_SPRITE_PEOPLE)
        fac = self.facades
        mid = ((fac.p0 + fac.p1) / 2)[fac.marker]  # a marker sits at the middle of its quad
        along = (fac.p1 - fac.p0)[fac.marker]
        along = np.concatenate([along / np.linalg.norm(along, axis=1, keepdims=True), np.zeros((len(mid), 1))], 1)
        self.markers = np.concatenate([mid, np.full((len(mid), 1), -MARKER_HEIGHT)], 1)
        up = np.array([0.0, 0.0, -1.0])
        corners = [(-1, -1), (1, -1), (1, 1), (-1, 1)]
        self.marker_corners = np.stack([self.markers + MARKER_SIZE / 2 * (a * along + b * up) for a, b in corners], 1)

    # ------------------------------------------------------------ layout

    def _layout(self, rng: np.random.Generator) -> Facades:
        loop = self.loop
        p0, p1, height, tex, marker = [], [], [], [], []
        starts = np.concatenate([[0.0], np.cumsum(loop.pieces)])
        for side in (-1, 1):
            off = side * FACADE_OFFSET
            n_building = 0
            for piece in range(8):
                a, b = starts[piece], starts[piece + 1]
                if piece % 2:  # corner: a few straight pieces of the arc
                    cuts = np.linspace(a, b, (3 if side < 0 else 5) + 1)
                else:
                    cuts = [a]
                    while cuts[-1] < b - 1e-9:
                        cuts.append(min(b, cuts[-1] + rng.uniform(8, 18)))
                        if b - cuts[-1] < 5:
                            cuts[-1] = b
                    cuts = np.array(cuts)
                for s0, s1 in zip(cuts[:-1], cuts[1:]):
                    gap = side > 0 and piece % 2 == 0 and rng.random() < 0.18
                    o = BACKDROP_OFFSET if gap else off
                    q = loop.frame(np.array([s0, s1]), o)[0]
                    p0.append(q[0])
                    p1.append(q[1])
                    # low buildings at the corners keep the view down each straight open to a low sun
                    height.append(rng.uniform(4, 8) if piece % 2 else rng.uniform(7, 20) + (8 if gap else 0))
                    tex.append(self.facade_tex[rng.integers(len(self.facade_tex))])
                    marker.append(not gap and n_building % 3 == 1 and s1 - s0 > 4)
                    n_building += 1
        m = len(p0)
        return Facades(np.array(p0), np.array(p1), np.array(height), np.array(tex), rng.uniform(0, 64, m),
                       np.array(marker))

    # ------------------------------------------------------------ rendering

    def render(self, K: np.ndarray, width: int, height: int, cam_to_world: np.ndarray, to_sun: np.ndarray,
               light: FrameLight, sky: str, dyn: Distractors):
        """Ray-cast one frame.

        Returns (radiance (H, W, 3) float32 before exposure, depth (H, W)
        float32 z-depth in metres (inf for sky), owner (H, W) int64: -1, or
        the index of the distractor drawn there, boxes first then people).
        """
        rays = raycast.pixel_rays(K, width, height)
        o, d = raycast.world_rays(rays, cam_to_world)
        P = len(d)
        fx = float(K[0, 0])
        fac = self.facades
        cull = raycast.HorizontalFrustum(o, d)
        keep = cull.segments(fac.p0, fac.p1)
        dyn = dyn.subset(cull.discs(dyn.centre, np.hypot(dyn.half[:, 0], dyn.half[:, 1]), MAX_DIST),
                         cull.discs(dyn.foot, dyn.width / 2, MAX_DIST))
        t_g = raycast.intersect_plane(o, d, 2, 0.0)
        t_w, j_w, along, h_w = raycast.intersect_vertical_segments(
            o, d, fac.p0[keep], fac.p1[keep], np.zeros(keep.sum(), np.float32),
            fac.height[keep].astype(np.float32), -1.0)
        j_w = np.where(j_w >= 0, np.nonzero(keep)[0][np.maximum(j_w, 0)], -1)
        t_b, j_b, face, local = raycast.intersect_boxes(o, d, dyn.centre, dyn.rot, dyn.half)
        t_p, j_p, ps, ph = raycast.intersect_billboards(o, d, dyn.foot, dyn.width, dyn.height, self.sprite_alpha,
                                                        dyn.sprite, -1.0)
        ts = np.stack([np.full(P, np.inf, np.float32), t_g, t_w, t_b, t_p])
        kind = ts.argmin(axis=0)  # 0 sky, 1 ground, 2 facade, 3 vehicle, 4 person
        t = ts[kind, np.arange(P)]
        dist = t * np.linalg.norm(d, axis=1)
        hit = o + t[:, None] * d.astype(np.float64)
        zen, hor = (np.asarray(c, np.float32) for c in SKIES[sky])
        rad = np.zeros((P, 3), np.float32)
        sun_l = to_sun.astype(np.float32)
        inv_d = 1.0 / np.linalg.norm(d, axis=1)

        m = kind == 0  # sky: a gradient with the sun's glow
        if m.any():
            dn = d[m] * inv_d[m, None]
            up = np.clip(-dn[:, 2], 0, 1)[:, None]
            g = np.sqrt(up)
            cos_sun = np.clip(dn @ sun_l, -1, 1)
            ang = np.arccos(cos_sun)[:, None]
            glow = light.level * (2.5 * np.exp(-(ang / 0.035) ** 2) + 0.25 * np.exp(-(ang / 0.35) ** 2))
            rad[m] = (1 - g) * hor + g * zen + glow * np.array([1.0, 0.95, 0.85], np.float32)

        m = kind == 1  # ground: road, lines, parking, pavement, grass by offset from the centre line
        if m.any():
            n_, e_ = hit[m, 0], hit[m, 1]
            off = np.abs(self.loop.offset_of(n_, e_))
            tex = np.where(off < ROAD_HALF, self.asphalt, np.where(off < PARKING_HALF, self.parking,
                           np.where(off < FACADE_OFFSET, self.pavement, self.grass)))
            tpm = 48.0
            cos_inc = np.abs(d[m, 2]) * inv_d[m]
            fp = t[m] / fx * tpm / np.maximum(cos_inc, 0.02)
            alb = self.bank.sample(tex, e_ * tpm, n_ * tpm, fp)
            ln, le = self.loop.local(n_, e_)
            dash = (np.mod(ln + le, 6.0) < 3.0) & (off < 0.08)
            edge = np.abs(off - ROAD_HALF + 0.12) < 0.08
            kerb = np.abs(off - PARKING_HALF - 0.1) < 0.1
            alb = np.where((dash | edge)[:, None], 0.85, alb)
            alb = np.where(kerb[:, None], 0.75, alb)
            rad[m] = alb * (light.ambient + light.level * max(0.0, -float(sun_l[2])))

        m = kind == 2  # facades: the photograph, windows, markers
        if m.any():
            j = j_w[m]
            e = (fac.p1 - fac.p0)[j]
            nrm = np.stack([-e[:, 1], e[:, 0], np.zeros(len(j))], 1) / np.linalg.norm(e, axis=1, keepdims=True)
            nrm = np.where(((nrm * d[m]).sum(1) > 0)[:, None], -nrm, nrm).astype(np.float32)
            tpm = 32.0
            a_m = along[m] + fac.u0[j]
            cos_inc = np.abs((nrm * d[m]).sum(1)) * inv_d[m]
            fp = t[m] / fx * tpm / np.maximum(cos_inc, 0.05)
            alb = self.bank.sample(fac.tex[j], a_m * tpm, -h_w[m] * tpm, fp)
            wx, wy = np.mod(a_m, 3.0), np.mod(h_w[m], 3.2)
            window = (wx > 0.9) & (wx < 2.1) & (wy > 1.0) & (wy < 2.5) & (h_w[m] > 3.0)
            alb = np.where(window[:, None], alb * 0.35 + np.array([0.05, 0.08, 0.12], np.float32), alb)
            shade = light.ambient + light.level * lambert(nrm, sun_l)
            col = alb * shade[:, None]
            seg_len = np.linalg.norm(e, axis=1)
            is_marker = fac.marker[j] & (np.abs(along[m] - seg_len / 2) < MARKER_SIZE / 2) & \
                (np.abs(h_w[m] - MARKER_HEIGHT) < MARKER_SIZE / 2)
            rad[m] = np.where(is_marker[:, None], MARKER_RGB, col)

        m = kind == 3  # vehicles
        if m.any():
            j = j_b[m]
            axis, side = face[m] // 2, face[m] % 2
            nrm = dyn.rot[j, :, axis] * np.where(side, 1.0, -1.0)[:, None]
            loc = local[m]
            half = dyn.half[j]
            grain = self.bank.sample(np.full(len(j), self.grain), (loc[:, 0] + loc[:, 2]) * 40, loc[:, 1] * 40,
                                     t[m] / fx * 40).mean(1)
            rel_h = (half[:, 2] - loc[:, 2]) / (2 * half[:, 2])  # box z points down (NED)
            alb = vehicle_albedo(dyn.paint[j], grain, axis != 2, rel_h)
            rad[m] = alb * (light.ambient + light.level * lambert(nrm.astype(np.float32), sun_l))[:, None]

        m = kind == 4  # people
        if m.any():
            j = j_p[m]
            row, col = raycast.sprite_texel(ps[m], ph[m], self.sprite_alpha.shape[1:])
            alb = self.sprite_rgb[dyn.sprite[j], row, col]
            rad[m] = alb * (light.ambient + 0.6 * light.level * max(0.0, float(np.hypot(*sun_l[:2]))))

        fog = (1 - np.exp(-np.where(kind == 0, 0, dist) / 350.0)).astype(np.float32)[:, None]
        rad = rad * (1 - fog) + fog * hor * (0.5 + 0.5 * min(1.0, light.ambient + light.level))
        ids = np.append(dyn.ids, -1)  # index -1 of a miss lands on the appended -1
        nb = len(dyn.centre)
        owner = np.where(kind == 3, ids[np.where(j_b >= 0, j_b, -1)],
                         np.where(kind == 4, ids[np.where(j_p >= 0, nb + j_p, -1)], -1))
        depth = np.where(kind == 0, np.inf, t).astype(np.float32)
        return rad.reshape(height, width, 3), depth.reshape(height, width), owner.reshape(height, width)

    def sun_visible(self, o: np.ndarray, to_sun: np.ndarray, dyn: Distractors) -> bool:
        """Whether the ray from ``o`` towards the sun clears the buildings and vehicles."""
        d = to_sun.astype(np.float32)[None]
        fac = self.facades
        t_w = raycast.intersect_vertical_segments(o, d, fac.p0, fac.p1, np.zeros(len(fac.p0), np.float32),
                                                  fac.height.astype(np.float32), -1.0)[0]
        t_b = raycast.intersect_boxes(o, d, dyn.centre, dyn.rot, dyn.half)[0]
        return bool(np.isinf(t_w[0]) and np.isinf(t_b[0]))
