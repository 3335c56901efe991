"""How a per-frame error is drawn: a colour scale from 0 to a round number near the large errors, its legend.

Both viewers and the app colour paths by error with one ``ErrorScale``:
``ErrorScale.for_errors(errors)`` picks the top (``nice_ceiling`` of the 95th
percentile, so a few outliers do not flatten it), ``colors`` maps errors to
RGB, ``legend_image`` / ``legend_markdown`` say what the colours mean.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from matplotlib import colormaps


@dataclass(frozen=True)
class ErrorScale:
    """Colours of a per-frame error: ``colormap`` from 0 to ``vmax`` (larger errors saturate)."""

    vmax: float
    unit: str = "m"
    colormap: str = "turbo"

    @classmethod
    def for_errors(cls, errors: np.ndarray, unit: str = "m", percentile: float = 95.0) -> "ErrorScale":
        """A scale whose top is a round number near the ``percentile``-th error (so a few outliers don't flatten it)."""
        finite = np.asarray(errors, np.float64)
        finite = finite[np.isfinite(finite)]
        top = float(np.percentile(finite, percentile)) if len(finite) else 1.0
        return cls(nice_ceiling(top), unit)

    def colors(self, errors: np.ndarray) -> np.ndarray:
        """(N,) errors -> (N, 3) uint8 RGB."""
        x = np.clip(np.nan_to_num(np.asarray(errors, np.float64), nan=self.vmax) / self.vmax, 0.0, 1.0)
        return (colormaps[self.colormap](x)[..., :3] * 255).round().astype(np.uint8)

    def levels(self, errors: np.ndarray, n: int = 24) -> np.ndarray:
        """(N,) errors -> (N,) int colour level in 0..n-1 (for strips of one colour)."""
        x = np.clip(np.nan_to_num(np.asarray(errors, np.float64), nan=self.vmax) / self.vmax, 0.0, 1.0)
        return np.minimum((x * n).astype(np.int64), n - 1)

    def level_colors(self, n: int = 24) -> np.ndarray:
        """The colour of each level's centre: (n, 3) uint8."""
        return self.colors((np.arange(n) + 0.5) / n * self.vmax)

    def ticks(self, count: int = 5) -> np.ndarray:
        return np.linspace(0.0, self.vmax, count)

    def legend_image(self, width: int = 320, bar_height: int = 24, title: str = "") -> np.ndarray:
        """A colour bar with tick labels: (H, W, 3) uint8 RGB."""
        pad, text_h = 12, 16
        height = bar_height + 2 * text_h + 2 * pad
        img = np.full((height, width, 3), 255, np.uint8)
        bar = self.colors(np.linspace(0.0, self.vmax, width - 2 * pad))
        top = pad + text_h
        img[top:top + bar_height, pad:width - pad] = bar[None]
        font = cv2.FONT_HERSHEY_SIMPLEX
        if title:
            cv2.putText(img, title, (pad, pad + 10), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        for k, v in enumerate(self.ticks()):
            x = pad + int(round(k / 4 * (width - 2 * pad - 1)))
            label = f"{v:g}" + (f"{self.unit}+" if k == 4 else "")
            (tw, _), _ = cv2.getTextSize(label, font, 0.4, 1)
            cv2.line(img, (x, top + bar_height), (x, top + bar_height + 4), (0, 0, 0), 1)
            cv2.putText(img, label, (min(max(x - tw // 2, 0), width - tw), top + bar_height + 16), font, 0.4,
                        (0, 0, 0), 1, cv2.LINE_AA)
        return img

    def legend_markdown(self, what: str) -> str:
        """A Markdown legend: what the colours mean, with the colour of each tick as hex."""
        rows = [f"| {v:g} {self.unit}{'+' if k == 4 else ''} | `#{c[0]:02x}{c[1]:02x}{c[2]:02x}` |"
                for k, (v, c) in enumerate(zip(self.ticks(), self.colors(self.ticks())))]
        return "\n".join([f"**{what}** coloured by error ({self.colormap}, 0 to {self.vmax:g} {self.unit}; "
                          f"larger errors take the top colour)", "", "| error | colour |", "| --- | --- |", *rows])


def nice_ceiling(x: float) -> float:
    """The smallest of 1, 2, 2.5, 5 x 10^k at or above ``x`` (x > 0; 1 for x <= 0)."""
    if not np.isfinite(x) or x <= 0:
        return 1.0
    base = 10.0 ** math.floor(math.log10(x))
    for m in (1.0, 2.0, 2.5, 5.0, 10.0):
        if m * base >= x * (1 - 1e-12):
            return float(m * base)
    return float(10 * base)  # pragma: no cover
