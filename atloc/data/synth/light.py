"""Illumination and camera effects: Lambert shading, glare (lens flare), exposure, sensor noise.

Radiance is computed in linear units where an albedo of 1 under light 1 is
full white; the camera multiplies by its exposure, adds the flare of a bright
source in or near the view, adds noise and clips to 8 bits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FrameLight:
    """What lights one frame.

    Attributes:
        level: scene illumination scale (sun or lamp intensity), >= 0.
        ambient: light reaching every surface regardless of orientation.
        exposure: the camera's global gain.
        glare_gain: how strongly the bright source flares when in view (0: no flare).
    """

    level: float
    ambient: float
    exposure: float
    glare_gain: float


def lambert(normals: np.ndarray, to_light: np.ndarray) -> np.ndarray:
    """max(0, n . l) for unit normals (P, 3) and a unit direction to the light (3,). -> (P,) float32."""
    return np.maximum(normals @ to_light.astype(np.float32), 0).astype(np.float32)


def glare_strength(K: np.ndarray, cam_to_world: np.ndarray, to_source: np.ndarray, width: int, height: int,
                   gain: float, visible: bool) -> tuple[float, np.ndarray]:
    """Flare strength of a bright source at world direction ``to_source`` (3,), and its pixel position.

    The strength falls off with the angle between the optical axis and the
    source and reaches 0 at 1.6 times the half diagonal field of view, so a
    source just outside the frame still veils the image. Returns
    (strength, (2,) pixel position; NaN when the source is behind the camera).
    """
    dc = cam_to_world[:3, :3].T @ to_source  # direction in the optical frame
    if dc[2] <= 1e-6:
        return 0.0, np.array([np.nan, np.nan])
    xy = np.array([K[0, 0] * dc[0] / dc[2] + K[0, 2], K[1, 1] * dc[1] / dc[2] + K[1, 2]])
    if not visible or gain <= 0:
        return 0.0, xy
    half_diag = np.arctan(np.hypot(width / (2 * K[0, 0]), height / (2 * K[1, 1])))
    angle = np.arccos(np.clip(dc[2] / np.linalg.norm(dc), -1, 1))
    fall = max(0.0, 1.0 - angle / (1.6 * half_diag))
    return float(gain * fall ** 2), xy


def add_flare(img: np.ndarray, xy: np.ndarray, strength: float) -> None:
    """Add a lens flare in place: a bright blob at ``xy``, ghosts mirrored through the centre, a veil.

    img: (H, W, 3) float32 linear radiance (before exposure, which scales the flare too).
    """
    if strength <= 0 or not np.all(np.isfinite(xy)):
        return
    h, w = img.shape[:2]
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    scale = np.float32(0.5 * (w + h) / 2)
    centre = np.array([(w - 1) / 2, (h - 1) / 2])
    # (offset along source -> centre line, radius, colour) of blob and ghosts
    parts = [(0.0, 0.35, (1.0, 0.95, 0.8)), (1.4, 0.10, (0.5, 0.8, 0.4)), (1.8, 0.18, (0.3, 0.4, 0.9)),
             (2.4, 0.06, (0.9, 0.5, 0.3))]
    for k, (off, radius, colour) in enumerate(parts):
        px, py = xy + off * (centre - xy)
        r2 = ((xx - px) ** 2 + (yy - py) ** 2) / (radius * scale) ** 2
        blob = np.exp(-r2).astype(np.float32) * (1.0 if k == 0 else 0.25)
        img += strength * blob[..., None] * np.asarray(colour, np.float32)
    img += np.float32(0.12 * strength)  # veiling glare lifts the whole image


def sensor(radiance: np.ndarray, exposure: float, rng: np.random.Generator, noise: float = 1.5) -> np.ndarray:
    """Exposure, additive Gaussian noise (in 8-bit levels) and clipping. (H, W, 3) float32 -> uint8."""
    img = radiance * np.float32(exposure * 255.0)
    img += rng.standard_normal(img.shape, dtype=np.float32) * np.float32(noise)
    return np.clip(img + 0.5, 0, 255).astype(np.uint8)
