"""How saliency maps are drawn: one rendering for the app's Frames view, the PNGs and WebM, the Rerun recording.

Pure functions, arrays in and uint8 RGB out: a map (N, H, W) in [0, 1] is
upsampled smoothly to the display size, put through a perceptual colour map
(inferno), and blended by value over the test-time crop dimmed toward grey,
with a colour bar beside it; ``Display`` holds the choices (an optional
Gaussian blur in crop pixels, named in the caption, or the raw map alone).
The crop is the stored uint8 RGB (no un-normalisation and no channel swap:
the original release swapped red and blue and un-normalised with the
variance). Display only: the cached maps (``explain.saliency``) do not
depend on it, so this module is not part of their cache key.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Iterable
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from atloc.errors import AtLocError


def heatmap(maps: np.ndarray, colormap: str = "inferno") -> np.ndarray:
    """(N, H, W) in [0, 1] -> (N, H, W, 3) uint8 RGB through a matplotlib colour map."""
    return (colormaps[colormap](np.clip(maps, 0, 1))[..., :3] * 255).round().astype(np.uint8)


def stretch(maps: np.ndarray, percentile: float = 99.0) -> np.ndarray:
    """For display: each map divided by its ``percentile``-th value and clipped to [0, 1]. (N, H, W) -> (N, H, W).

    Gradient maps are sparse: divided by the maximum, a few pixels reach 1
    and the rest is too faint to see; the stored maps keep the maximum.
    """
    top = np.percentile(maps.reshape(len(maps), -1), percentile, axis=1)
    return np.clip(maps / np.maximum(top, np.finfo(np.float32).tiny)[:, None, None], 0, 1).astype(np.float32)


#: What the crop is blended toward under the map (mid grey): ``Display.dim`` of it.
GREY = 128.0


@dataclass(frozen=True)
class Display:
    """How a saliency map is drawn, the same in the app, the PNGs and video, and the Rerun recording.

    Display only: the cached maps do not depend on it. ``percentile``: the
    value each frame's map is divided by (then clipped; gradient maps are
    sparse and their maximum is one pixel); ``blur_sigma``: a Gaussian blur
    of the map, in crop pixels, before it is upsampled (0: none); ``dim``:
    how far the crop is blended toward grey; ``alpha``: the weight of the
    colour at value 1 (value v: ``alpha * v``); ``greyscale``: the crop in
    grey under the map (its own colours, e.g. demosaicing fringes, are then
    not read as saliency); ``raw``: the map alone, its crop pixels as blocks
    (nearest, no blur), instead of the overlay; ``scale``: ``frame``, each
    map divided by its own ``percentile``-th value (so two frames' colours
    are not comparable: each frame's 1 is its own), or ``sequence``, maps
    given already on one scale for every frame (``sequence_scale``), drawn
    as they are.
    """

    colormap: str = "inferno"
    size: int = 256
    dim: float = 0.5
    alpha: float = 0.8
    blur_sigma: float = 0.0
    percentile: float = 99.0
    greyscale: bool = True
    raw: bool = False
    scale: str = "frame"

    def __post_init__(self) -> None:
        if self.colormap not in colormaps:
            raise AtLocError(f"colour map {self.colormap!r} does not exist (matplotlib's names, e.g. inferno, magma)")
        if self.size < 1:
            raise AtLocError(f"display size {self.size}: must be at least 1 pixel")
        for name in ("dim", "alpha"):
            if not 0 <= getattr(self, name) <= 1:
                raise AtLocError(f"display {name} {getattr(self, name)}: must be in [0, 1]")
        if not self.blur_sigma >= 0:
            raise AtLocError(f"blur sigma {self.blur_sigma}: must be 0 (none) or more crop pixels")
        if not 0 < self.percentile <= 100:
            raise AtLocError(f"display percentile {self.percentile}: must be in (0, 100]")
        if self.scale not in SCALES:
            raise AtLocError(f"display scale {self.scale!r}: must be one of {', '.join(SCALES)}")

    def blur_text(self) -> str:
        return f"blur sigma {self.blur_sigma:g} crop px" if self.blur_sigma > 0 and not self.raw else "no blur"

    def scale_text(self) -> str:
        """What 1 is: ``1 = the frame's 99th pct (frames not comparable)`` or the sequence's."""
        top = "max" if self.percentile >= 100 else f"{self.percentile:g}th pct"
        if self.scale == "sequence":
            return f"1 = the sequence's {top} (one scale for every frame)"
        return f"1 = the frame's {top} (each frame its own scale)"

    def caption(self) -> str:
        """What the picture is, for a caption: ``inferno over the crop dimmed 50%, ...``."""
        scale = self.scale_text()
        if self.raw:
            return f"raw map ({self.colormap}, {scale}, {self.blur_text()}, nearest to {self.size} px)"
        base = "the grey crop" if self.greyscale else "the crop"
        return (f"{self.colormap} over {base} dimmed {self.dim:.0%} (weight {self.alpha:g} x value), {scale}, "
                f"{self.blur_text()}, cubic to {self.size} px")

    def bar_label(self) -> str:
        """The colour bar's label: what 1 means."""
        top = "max" if self.percentile >= 100 else f"{self.percentile:g}th pct"
        return f"saliency (1 = the {'sequence' if self.scale == 'sequence' else 'frame'}'s {top})"


#: ``Display.scale``: each frame on its own scale, or one for the whole sequence.
SCALES = ("frame", "sequence")


def sequence_scale(raw: np.ndarray, percentile: float = 99.0) -> tuple[np.ndarray, float]:
    """Maps in the method's own units (N, H, W), non-negative, put on one scale for the whole sequence: divided by
    the ``percentile``-th value of all their pixels together and clipped to [0, 1]. -> (maps, that value)."""
    raw = np.nan_to_num(np.asarray(raw, np.float32))
    top = float(np.percentile(raw, percentile)) if raw.size else 1.0
    return np.clip(raw / max(top, float(np.finfo(np.float32).tiny)), 0, 1).astype(np.float32), top


def _display_shape(height: int, width: int, size: int) -> tuple[int, int]:
    """(h, w) with the longer side ``size``, the aspect kept."""
    scale = size / max(height, width)
    return max(1, round(height * scale)), max(1, round(width * scale))


def _resize(frames: np.ndarray, shape: tuple[int, int], interpolation: int) -> np.ndarray:
    """(N, h, w[, 3]) -> (N, H, W[, 3]) with OpenCV (dtype kept)."""
    h, w = shape
    if frames.shape[1:3] == (h, w):
        return frames.copy()
    return np.stack([cv2.resize(f, (w, h), interpolation=interpolation) for f in frames]) if len(frames) else \
        np.zeros((0, h, w, *frames.shape[3:]), frames.dtype)


def display_values(maps: np.ndarray, display: Display = Display()) -> np.ndarray:
    """The values drawn: (N, h, w) in [0, 1] -> (N, H, W) in [0, 1] at the display size.

    Blurred (``blur_sigma`` crop pixels), stretched (``percentile``; not on the ``sequence`` scale), then
    upsampled with bicubic interpolation (clipped back to [0, 1]); raw: only
    stretched, and upsampled by nearest neighbour.
    """
    m = np.clip(np.nan_to_num(np.asarray(maps, np.float32)), 0, 1)
    if display.blur_sigma > 0 and not display.raw:
        m = np.stack([cv2.GaussianBlur(f, (0, 0), display.blur_sigma, borderType=cv2.BORDER_REFLECT) for f in m])
    if display.scale == "frame":  # a sequence's maps come on their one scale already
        m = stretch(m, display.percentile)
    shape = _display_shape(*m.shape[1:3], display.size)
    return np.clip(_resize(m, shape, cv2.INTER_NEAREST if display.raw else cv2.INTER_CUBIC), 0, 1)


def upsampled_images(images: np.ndarray, display: Display = Display()) -> np.ndarray:
    """The crops at the display size, bicubic: (N, h, w, 3) uint8 -> (N, H, W, 3) uint8."""
    return _resize(np.asarray(images, np.uint8), _display_shape(*images.shape[1:3], display.size), cv2.INTER_CUBIC)


def dimmed_images(images: np.ndarray, display: Display = Display()) -> np.ndarray:
    """What the map is drawn over: the crops at the display size (greyscale: their luma, Rec. 601), blended
    toward ``GREY`` by ``display.dim``. (N, h, w, 3) uint8 -> (N, H, W, 3) float32 in [0, 255]."""
    base = upsampled_images(images, display).astype(np.float32)
    if display.greyscale:
        base = np.repeat((base @ np.array([0.299, 0.587, 0.114], np.float32))[..., None], 3, axis=-1)
    return base * (1 - display.dim) + GREY * display.dim


def render_saliency(images: np.ndarray, maps: np.ndarray, display: Display = Display()) -> np.ndarray:
    """Saliency drawn the one way this project draws it: (N, h, w, 3) uint8 RGB, (N, h, w) in [0, 1] ->
    (N, H, W, 3) uint8 RGB at the display size (the longer side ``display.size``).

    Each pixel is the crop (in grey unless ``greyscale`` is off) dimmed
    toward grey (``(1 - dim) * image + dim * GREY``, ``dimmed_images``),
    blended toward the colour map's colour of the drawn value ``v``
    (``display_values``) by ``alpha * v``: a map of zeros leaves the dimmed
    crop, a value of 1 gives the colour map's top colour at weight
    ``alpha``. Raw: the colour map of the map alone. Pure: arrays in, a new
    array out.
    """
    images, maps = np.asarray(images), np.asarray(maps)
    if images.ndim != 4 or images.shape[-1] != 3 or images.shape[:3] != maps.shape:
        raise ValueError(f"images {images.shape} (N, H, W, 3) and maps {maps.shape} (N, H, W) differ in size")
    values = display_values(maps, display)
    heat = heatmap(values, display.colormap)
    if display.raw:
        return heat
    dimmed = dimmed_images(images, display)
    weight = (display.alpha * values)[..., None]
    return (dimmed * (1 - weight) + heat.astype(np.float32) * weight).round().clip(0, 255).astype(np.uint8)


def colorbar_figure(display: Display = Display(), width_px: int | None = None):
    """The colour bar of ``render_saliency``: a new matplotlib ``Figure`` (``width_px`` wide, default the
    display size), 0 to 1 drawn as the overlay draws it, over mid grey (a mid-grey crop, dimmed) with the colour
    of value v at weight ``alpha * v`` (so low values are as faint as on the map; raw: the colour map alone),
    labelled with what 1 means and the blur."""
    width = width_px or display.size
    fig = Figure(figsize=(width / 100, 0.66), dpi=100, facecolor="white")
    ax = fig.add_axes((0.05, 0.4, 0.9, 0.24))
    ax.imshow(bar_colours(display)[None], extent=(0, 1, 0, 1), aspect="auto", interpolation="nearest")
    points = 7 * min(1.0, width / 220)  # narrow bars: smaller text, so the label fits
    ax.set_yticks([])
    ax.set_xticks([0, 0.25, 0.5, 0.75, 1], ["0", ".25", ".5", ".75", "1"])
    ax.tick_params(labelsize=points, length=2, pad=1)
    for spine in ax.spines.values():
        spine.set_linewidth(0.5)
    ax.set_title(display.bar_label(), fontsize=points, pad=2)
    return fig


def bar_colours(display: Display = Display(), steps: int = 256) -> np.ndarray:
    """The colour bar's colours at ``steps`` values from 0 to 1: what ``render_saliency`` draws for those values
    over a mid-grey crop. -> (steps, 3) uint8."""
    values = np.linspace(0, 1, steps, dtype=np.float32)[None]  # (1, steps): one map row
    plain = replace(display, size=steps, blur_sigma=0.0, percentile=100.0, scale="sequence")
    grey = np.full((1, 1, steps, 3), GREY, np.uint8)
    return render_saliency(grey, values[None], plain)[0, 0] if not display.raw else heatmap(values, display.colormap)[0]


@functools.lru_cache(maxsize=16)
def _colorbar_pixels(display: Display, width: int) -> np.ndarray:
    fig = colorbar_figure(display, width)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    rgb = np.asarray(canvas.buffer_rgba())[..., :3].copy()
    if rgb.shape[1] != width:  # the figure's size in pixels rounds
        rgb = cv2.resize(rgb, (width, rgb.shape[0]), interpolation=cv2.INTER_AREA)
    rgb.setflags(write=False)
    return rgb


def colorbar_image(display: Display = Display(), width: int | None = None) -> np.ndarray:
    """``colorbar_figure`` as pixels: (h, width, 3) uint8 RGB (read only; drawn once per display and width)."""
    return _colorbar_pixels(display, int(width or display.size))


def _text_strip(lines: list[str], width: int) -> np.ndarray:
    """White (h, width, 3) uint8 with the lines in black, each wrapped at word boundaries to the width."""
    font, scale, line_h = cv2.FONT_HERSHEY_SIMPLEX, 0.38, 14
    wrapped = []
    for line in lines:
        words, current = line.split(" "), ""
        for word in words:
            trial = f"{current} {word}" if current else word
            if current and cv2.getTextSize(trial, font, scale, 1)[0][0] > width - 8:
                wrapped.append(current)
                trial = word
            current = trial
        wrapped.append(current)
    strip = np.full((line_h * len(wrapped) + 4, width, 3), 255, np.uint8)
    for k, line in enumerate(wrapped):
        cv2.putText(strip, line, (4, line_h * (k + 1) - 2), font, scale, (0, 0, 0), 1, cv2.LINE_AA)
    return strip


def saliency_panels(images: np.ndarray, maps: np.ndarray, display: Display = Display(), with_image: bool = True,
                    titles: list[list[str]] | None = None) -> np.ndarray:
    """What every output shows: [crop | ``render_saliency``] (or the rendering alone) over its colour bar.

    (N, h, w, 3) uint8, (N, h, w) [0, 1] -> (N, H', W', 3) uint8 RGB. The
    crop is upsampled like the map (bicubic, to the display size); the colour
    bar (``colorbar_image``) lies under the map. ``titles``: lines of text
    per frame above the panel (the PNGs' and the video's caption).
    """
    shown = render_saliency(images, maps, display)
    n, h, w, _ = shown.shape
    bar = colorbar_image(display, w)
    if with_image:
        gap = np.full((n, h, 4, 3), 255, np.uint8)
        shown = np.concatenate([upsampled_images(images, display), gap, shown], axis=2)
        bar = np.concatenate([np.full((bar.shape[0], w + 4, 3), 255, np.uint8), bar], axis=1)
    panels = np.concatenate([shown, np.broadcast_to(bar, (n, *bar.shape))], axis=1)
    if titles is not None:
        strips = [_text_strip(t, panels.shape[2]) for t in titles]
        tallest = max((s.shape[0] for s in strips), default=0)
        strips = [np.concatenate([s, np.full((tallest - s.shape[0], *s.shape[1:]), 255, np.uint8)]) for s in strips]
        panels = np.concatenate([np.stack(strips), panels], axis=1) if strips else panels
    return np.ascontiguousarray(panels)


def write_video(path: Path, frames: np.ndarray | Iterable[np.ndarray], fps: float = 10.0) -> Path:
    """RGB frames (N, H, W, 3) uint8, or an iterable of (H, W, 3) frames of one size (drawn as they are
    written, so a long sequence is never held whole), as a VP9 WebM (browsers play it; OpenCV here has no H.264
    writer)."""
    frames = iter(frames)
    first = next(frames, None)
    if first is None:
        raise AtLocError(f"{path}: no frames to write")
    h, w = first.shape[:2]
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp.webm")
    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"VP09"), fps, (w, h))
    if not writer.isOpened():
        raise AtLocError(f"{path}: OpenCV cannot write VP9 WebM here")
    try:
        for frame in itertools.chain([first], frames):
            writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))  # OpenCV writes BGR
    finally:
        writer.release()
    tmp.replace(path)
    return path
