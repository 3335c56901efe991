"""Image transforms: crops, the RobotCar colour jitter, per-channel statistics, normalisation.

Per-sample work (crop, jitter) runs on uint8 (H, W, 3) arrays inside the
DataLoader workers; normalisation runs once per batch on the training device
(``ImageNormalizer``), so workers ship uint8 and the conversion to float is
one vectorised op. The batch comes out channels-last (NHWC memory), which is
the fast layout for convolutions on CPU and GPU.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import nn

from atloc.data.release import release_centre_origin
from atloc.errors import AtLocError
from atloc.fileio import write_json_atomic


# ---------------------------------------------------------------- crops


def crop_origin(height: int, width: int, size: int, train: bool, generator: torch.Generator | None = None,
                preprocess: str = "atloc") -> tuple[int, int]:
    """Top-left corner of a ``size`` x ``size`` crop: uniform at random in training, centred in test.

    ``preprocess``: ``atloc`` centres with floor division; ``release`` as the original release's
    ``CenterCrop`` under Python 2 (``atloc.data.release.release_centre_origin``: an odd margin's half pixel
    goes right/down); ``torchvision`` as today's ``CenterCrop``, ``int(round(margin / 2))`` with Python 3's
    rounding (half to even: a margin of 117 gives 58, of 119 gives 60).
    """
    if size > height or size > width:
        raise AtLocError(f"crop {size} is larger than the stored images ({width}x{height})")
    if not train:
        if preprocess == "release":
            return release_centre_origin(height, width, size)
        if preprocess == "torchvision":
            return int(round((height - size) / 2.0)), int(round((width - size) / 2.0))
        return (height - size) // 2, (width - size) // 2
    r = int(torch.randint(0, height - size + 1, (1,), generator=generator))
    c = int(torch.randint(0, width - size + 1, (1,), generator=generator))
    return r, c


def crop(image: np.ndarray, origin: tuple[int, int], size: int) -> np.ndarray:
    """(H, W, 3) -> (size, size, 3), a view."""
    r, c = origin
    return image[r:r + size, c:c + size]


# ---------------------------------------------------------------- colour jitter


@dataclass(frozen=True)
class ColorJitter:
    """torchvision's ``ColorJitter(brightness, contrast, saturation, hue)`` on uint8 RGB images.

    The same factor ranges and random order of the four operations as
    torchvision, computed with OpenCV: torchvision's hue goes through its own
    float RGB->HSV conversion, OpenCV's ``RGB2HSV_FULL`` costs a fraction of
    that (docs/benchmarks.md), and the loader must keep up with the model on
    2 shared cores. ``tests/atloc/data/test_transforms.py``
    checks each operation against torchvision's.
    """

    brightness: float = 0.7
    contrast: float = 0.7
    saturation: float = 0.7
    hue: float = 0.5

    def __post_init__(self):
        for name in ("brightness", "contrast", "saturation"):
            if not 0 <= getattr(self, name) <= 1:
                raise AtLocError(f"colour jitter {name} {getattr(self, name)} is outside [0, 1]")
        if not 0 <= self.hue <= 0.5:
            raise AtLocError(f"colour jitter hue {self.hue} is outside [0, 0.5]")

    def sample(self, generator: torch.Generator | None = None) -> tuple[list[int], float, float, float, float]:
        """(order of the 4 ops, brightness, contrast, saturation, hue factors), like torchvision's get_params."""
        order = torch.randperm(4, generator=generator).tolist()
        u = torch.rand(4, generator=generator).tolist()
        b = 1 + self.brightness * (2 * u[0] - 1)
        c = 1 + self.contrast * (2 * u[1] - 1)
        s = 1 + self.saturation * (2 * u[2] - 1)
        h = self.hue * (2 * u[3] - 1)
        return order, b, c, s, h

    def __call__(self, image: np.ndarray, generator: torch.Generator | None = None) -> np.ndarray:
        """(H, W, 3) uint8 -> (H, W, 3) uint8."""
        order, b, c, s, h = self.sample(generator)
        for op in order:
            if op == 0 and self.brightness:
                image = adjust_brightness(image, b)
            elif op == 1 and self.contrast:
                image = adjust_contrast(image, c)
            elif op == 2 and self.saturation:
                image = adjust_saturation(image, s)
            elif op == 3 and self.hue:
                image = adjust_hue(image, h)
        return image


def adjust_brightness(image: np.ndarray, factor: float) -> np.ndarray:
    """``clip(factor * image)``. (H, W, 3) uint8."""
    return cv2.addWeighted(image, factor, image, 0.0, 0.0)


def _gray(image: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)


def adjust_contrast(image: np.ndarray, factor: float) -> np.ndarray:
    """Blend with the mean grey level: ``clip(f * image + (1 - f) * mean(gray))``. (H, W, 3) uint8."""
    mean = float(_gray(image).mean())
    return cv2.addWeighted(image, factor, image, 0.0, (1.0 - factor) * mean)


def adjust_saturation(image: np.ndarray, factor: float) -> np.ndarray:
    """Blend with the grey image: ``clip(f * image + (1 - f) * gray)``. (H, W, 3) uint8."""
    gray = cv2.cvtColor(_gray(image), cv2.COLOR_GRAY2RGB)
    return cv2.addWeighted(image, factor, gray, 1.0 - factor, 0.0)


def adjust_hue(image: np.ndarray, factor: float) -> np.ndarray:
    """Rotate the hue by ``factor`` turns (in [-0.5, 0.5]). (H, W, 3) uint8."""
    hsv = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2HSV_FULL)  # hue in 0..255 = one turn
    shift = int(round(factor * 256)) % 256
    hsv[..., 0] = (hsv[..., 0].astype(np.int16) + shift).astype(np.uint8)  # wraps around mod 256
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB_FULL)


# ---------------------------------------------------------------- statistics and normalisation


@dataclass
class ImageStats:
    """Per-channel mean and standard deviation of the training images, pixel values in [0, 1].

    The original release stored the variance and used it as the std; this is the std.
    """

    mean: tuple[float, float, float]
    std: tuple[float, float, float]

    @classmethod
    def from_images(cls, images: np.ndarray, chunk: int = 256) -> "ImageStats":
        """Exact statistics over all pixels of ``images`` (N, H, W, 3) uint8, in chunks."""
        if images.ndim != 4 or images.shape[-1] != 3 or len(images) == 0:
            raise AtLocError(f"expected images of shape (N, H, W, 3) with N > 0, got {images.shape}")
        total = np.zeros(3)
        total_sq = np.zeros(3)
        for start in range(0, len(images), chunk):
            block = np.asarray(images[start:start + chunk], dtype=np.float64).reshape(-1, 3)
            total += block.sum(0)
            total_sq += (block * block).sum(0)
        n = images.shape[0] * images.shape[1] * images.shape[2]
        mean = total / n
        std = np.sqrt(np.maximum(total_sq / n - mean * mean, 0.0))
        std = np.where(std > 1e-6, std, 1.0)  # a constant channel: leave it unscaled
        return cls(tuple(float(m) / 255 for m in mean), tuple(float(s) / 255 for s in std))

    def to_dict(self) -> dict:
        return {"mean": list(self.mean), "std": list(self.std)}

    @classmethod
    def from_dict(cls, d: dict) -> "ImageStats":
        return cls(tuple(map(float, d["mean"])), tuple(map(float, d["std"])))

    def save(self, path: Path) -> None:
        write_json_atomic(path, self.to_dict())

    @classmethod
    def load(cls, path: Path) -> "ImageStats":
        try:
            return cls.from_dict(json.loads(Path(path).read_text()))
        except (OSError, KeyError, ValueError, TypeError) as exc:
            raise AtLocError(f"{path}: not an image statistics file ({exc})") from None


class ImageNormalizer(nn.Module):
    """uint8 (N, H, W, 3) or (N, T, H, W, 3) -> float (N, 3, H, W) / (N, T, 3, H, W), normalised.

    The 4-d output is channels-last in memory. Buffers move with ``.to(device)``.
    """

    def __init__(self, stats: ImageStats):
        super().__init__()
        self.register_buffer("mean", torch.tensor(stats.mean, dtype=torch.float32) * 255)
        self.register_buffer("std", torch.tensor(stats.std, dtype=torch.float32) * 255)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        if images.dtype != torch.uint8 or images.shape[-1] != 3 or images.ndim not in (4, 5):
            raise ValueError(f"expected uint8 images (N, H, W, 3) or (N, T, H, W, 3), got "
                             f"{images.dtype} {tuple(images.shape)}")
        x = (images.float() - self.mean) / self.std
        if images.ndim == 4:
            return x.permute(0, 3, 1, 2)  # a channels-last view, no copy
        return x.permute(0, 1, 4, 2, 3)
