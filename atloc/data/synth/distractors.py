"""Moving distractors: people as camera-facing sprites, vehicles as painted boxes, and keep-out checks.

AtLoc claims robustness to dynamic objects; the generated scenes put them in
every sequence (more in the test sequences). They must never drive through
or stand inside the camera: every generator rejects distractors that enter a
keep-out zone around the camera, and the tests check the distance of every
distractor to every camera centre.
"""

from __future__ import annotations

import numpy as np

from atloc.data.synth.textures import load_photo, square

#: Sprite raster (rows, columns) of a person, 2:1 like a standing person.
SPRITE_SHAPE = (64, 32)
#: Walking frames per person (legs together, legs apart).
WALK_FRAMES = 2

_SKIN = ((0.87, 0.70, 0.58), (0.62, 0.45, 0.33), (0.40, 0.28, 0.20), (0.95, 0.80, 0.70))
_CLOTH_PHOTOS = ("coffee", "astronaut", "chelsea", "rocket", "immunohistochemistry", "colorwheel")


def _silhouette(phase: int) -> tuple[np.ndarray, np.ndarray]:
    """Boolean masks (body, head) of a walking person. -> ((64, 32), (64, 32))."""
    hs, ws = SPRITE_SHAPE
    yy, xx = np.mgrid[0:hs, 0:ws].astype(np.float32) + 0.5
    head = (xx - 16) ** 2 + (yy - 6.5) ** 2 <= 5.2 ** 2
    neck = (abs(xx - 16) <= 2) & (yy >= 10) & (yy < 13)
    torso = (abs(xx - 16) <= 7.5 - np.maximum(0, 14 - yy) * 0.8) & (yy >= 12) & (yy < 37)
    arms = (abs(abs(xx - 16) - 9.5) <= 1.8) & (yy >= 14) & (yy < 35)
    spread = 2.5 if phase else 0.8  # legs apart while stepping
    leg_off = 3.2 + spread * (yy - 37) / 27
    legs = (abs(abs(xx - 16) - leg_off) <= 2.6) & (yy >= 37)
    return head | neck | torso | arms | legs, head | neck


def people_sprites(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` people, ``WALK_FRAMES`` sprites each (person k uses sprites k*WALK_FRAMES + phase).

    Clothes are coloured photographs, so people carry texture like real ones.
    Returns alpha (n*2, 64, 32) bool and rgb (n*2, 64, 32, 3) float32.
    """
    hs, ws = SPRITE_SHAPE
    alpha = np.zeros((n * WALK_FRAMES, hs, ws), bool)
    rgb = np.zeros((n * WALK_FRAMES, hs, ws, 3), np.float32)
    yy = np.arange(hs)[:, None] * np.ones((1, ws))
    for k in range(n):
        photo = square(load_photo(_CLOTH_PHOTOS[rng.integers(len(_CLOTH_PHOTOS))]), 128)
        y0, x0 = rng.integers(0, 128 - hs, size=2)
        cloth = photo[y0:y0 + hs, x0:x0 + ws]
        lum = cloth.mean(axis=2, keepdims=True)
        shirt = rng.uniform(0.15, 0.95, 3).astype(np.float32)
        trousers = rng.uniform(0.05, 0.45) * np.array([1.0, 1.0, 1.1], np.float32) * rng.uniform(0.6, 1.0, 3)
        skin = np.asarray(_SKIN[rng.integers(len(_SKIN))], np.float32)
        # upper body: the shirt colour mixed with the photograph; legs: plain trousers with a little texture
        upper = np.clip(0.5 * shirt + 0.6 * cloth * shirt.mean() + 0.2 * lum, 0, 1)
        lower = np.clip(trousers * (0.8 + 0.4 * lum), 0, 1)
        body_rgb = np.where((yy >= 37)[..., None], lower, upper)
        for phase in range(WALK_FRAMES):
            body, head = _silhouette(phase)
            i = k * WALK_FRAMES + phase
            alpha[i] = body
            rgb[i] = np.where(head[..., None], skin, body_rgb)
    return alpha, rgb


def paint_colours(rng: np.random.Generator, n: int) -> np.ndarray:
    """Car paint colours, many of them grey-ish like real traffic. -> (n, 3) float32."""
    grey = rng.uniform(0.1, 0.9, (n, 1))
    vivid = rng.uniform(0.05, 0.95, (n, 3))
    mix = (rng.random((n, 1)) < 0.45).astype(np.float64)
    return (mix * vivid + (1 - mix) * grey * np.ones((1, 3))).astype(np.float32)


def vehicle_albedo(paint: np.ndarray, tex_lum: np.ndarray, is_side: np.ndarray, rel_h: np.ndarray) -> np.ndarray:
    """Colour of a vehicle box at hit points: paint with grain, a window band and a dark wheel band.

    Args:
        paint: (P, 3) paint of the box hit; tex_lum: (P,) photo luminance for grain.
        is_side: (P,) bool, the hit is on a vertical face; rel_h: (P,) height on the box, 0 bottom to 1 top.
    Returns:
        (P, 3) float32 albedo.
    """
    base = paint * (0.8 + 0.35 * tex_lum[:, None])
    glass = np.array([0.10, 0.13, 0.17], np.float32) + 0.15 * tex_lum[:, None]
    window = is_side & (rel_h > 0.58) & (rel_h < 0.92)
    wheels = is_side & (rel_h < 0.22)
    out = np.where(window[:, None], glass, base)
    out = np.where(wheels[:, None], 0.06 + 0.1 * tex_lum[:, None], out)
    return out.astype(np.float32)


def point_box_distance(points: np.ndarray, centre: np.ndarray, rot: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Euclidean distance from points to oriented boxes (0 inside). (N, 3), (B, 3), (B, 3, 3), (B, 3) -> (N, B)."""
    local = np.einsum("bji,nbj->nbi", rot, points[:, None, :] - centre[None])
    outside = np.maximum(np.abs(local) - half[None], 0)
    return np.linalg.norm(outside, axis=2)
