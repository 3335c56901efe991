"""Photograph textures for the generated scenes, with mip levels.

The photographs are scikit-image's sample images that ship with the package
(``skimage.data``); the four that need a download (``eagle``, ``kidney``,
``lily``, ``skin``) are never used. Every texture is a square power-of-two
RGB image, so texel coordinates wrap with a bit mask, and carries a mip
pyramid: the renderer picks a level per pixel from the pixel's footprint on
the surface, which keeps distant and grazing surfaces from aliasing into
noise that would flicker from frame to frame.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np
import skimage.data

#: The sample photographs that load offline (22 of them).
PHOTOS: tuple[str, ...] = (
    "astronaut", "brick", "camera", "cat", "cell", "chelsea", "checkerboard", "clock", "coffee", "coins",
    "colorwheel", "grass", "gravel", "hubble_deep_field", "immunohistochemistry", "logo", "microaneurysms",
    "moon", "page", "retina", "rocket", "text",
)


@functools.lru_cache(maxsize=None)
def load_photo(name: str) -> np.ndarray:
    """One sample photograph as float32 RGB in [0, 1]. -> (H, W, 3)."""
    if name not in PHOTOS:
        raise ValueError(f"{name!r} is not one of the offline sample photographs {PHOTOS}")
    img = np.asarray(getattr(skimage.data, name)())
    if img.dtype == bool:
        img = img.astype(np.uint8) * 255
    img = img.astype(np.float32) / (255.0 if img.max() > 1 else 1.0)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    if img.shape[2] == 4:  # logo: composite over white
        alpha = img[..., 3:]
        img = img[..., :3] * alpha + (1 - alpha)
    return np.ascontiguousarray(img[..., :3])


def square(img: np.ndarray, size: int) -> np.ndarray:
    """Centre-crop to a square and resize to ``size`` x ``size``. (H, W, 3) -> (size, size, 3)."""
    h, w = img.shape[:2]
    s = min(h, w)
    y0, x0 = (h - s) // 2, (w - s) // 2
    crop = img[y0:y0 + s, x0:x0 + s]
    interp = cv2.INTER_AREA if s > size else cv2.INTER_LINEAR
    return cv2.resize(crop, (size, size), interpolation=interp)


def tint(img: np.ndarray, colour: tuple[float, float, float], amount: float = 1.0, gain: float = 1.0) -> np.ndarray:
    """Blend the photo's luminance, coloured by ``colour``, into it. (H, W, 3) -> (H, W, 3).

    ``amount`` 1 keeps only the luminance pattern (a grey photo becomes a
    coloured material); ``gain`` scales the result.
    """
    lum = img @ np.array([0.299, 0.587, 0.114], np.float32)
    coloured = lum[..., None] * np.asarray(colour, np.float32)
    return np.clip(((1 - amount) * img + amount * coloured) * gain, 0, 1).astype(np.float32)


class TextureBank:
    """Square RGB textures of one size with mip pyramids, sampled by integer texel lookups.

    Args:
        size: texture side in texels, a power of two.
    """

    def __init__(self, size: int = 256):
        if size & (size - 1):
            raise ValueError(f"texture size must be a power of two, got {size}")
        self.size = size
        self.levels = int(np.log2(size)) - 1  # down to 4x4
        self._images: list[np.ndarray] = []
        self._stack: list[np.ndarray] | None = None
        self.names: list[str] = []

    def add(self, img: np.ndarray, name: str = "") -> int:
        """Add a float RGB image (any size); returns its texture id."""
        self._images.append(square(np.asarray(img, np.float32), self.size))
        self.names.append(name)
        self._stack = None
        return len(self._images) - 1

    def add_photo(self, photo: str, colour: tuple[float, float, float] | None = None, amount: float = 1.0,
                  gain: float = 1.0) -> int:
        img = load_photo(photo)
        if colour is not None or gain != 1.0:
            img = tint(img, colour or (1.0, 1.0, 1.0), amount if colour is not None else 0.0, gain)
        return self.add(img, photo)

    def __len__(self) -> int:
        return len(self._images)

    @property
    def stack(self) -> list[np.ndarray]:
        """Per level, (n_textures, s, s, 3) uint8 with s = size >> level."""
        if self._stack is None:
            base = np.stack(self._images)
            levels = [base]
            for _ in range(1, self.levels):
                prev = levels[-1]
                s = prev.shape[1] // 2
                levels.append(prev.reshape(len(prev), s, 2, s, 2, 3).mean(axis=(2, 4)))
            self._stack = [np.ascontiguousarray((lv * 255 + 0.5).clip(0, 255).astype(np.uint8)) for lv in levels]
        return self._stack

    def sample(self, tex: np.ndarray, u: np.ndarray, v: np.ndarray, footprint: np.ndarray) -> np.ndarray:
        """Nearest-texel lookup at the mip level of each footprint, wrapping.

        Args:
            tex: (P,) int texture ids.
            u, v: (P,) float texel coordinates at level 0 (column, row).
            footprint: (P,) texels of level 0 covered by one pixel.
        Returns:
            (P, 3) float32 RGB in [0, 1].
        """
        stack = self.stack
        level = np.clip(np.floor(np.log2(np.maximum(footprint, 1.0)) + 0.25), 0, self.levels - 1).astype(np.int64)
        iu = np.floor(u).astype(np.int64)
        iv = np.floor(v).astype(np.int64)
        out = np.empty((len(tex), 3), np.uint8)
        for lv in np.unique(level):
            sel = np.nonzero(level == lv)[0]
            mask = (self.size >> lv) - 1
            out[sel] = stack[lv][tex[sel], (iv[sel] >> lv) & mask, (iu[sel] >> lv) & mask]
        return out.astype(np.float32) * (1.0 / 255.0)
