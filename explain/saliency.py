"""Saliency: which pixels move a chosen output of the model (docs/design.md §7).

Methods (``METHODS``):

- ``gradxinput``: the paper's map, |dy/dx * x| maximised over the colour
  channels (x the normalised input), in one batched backward pass;
- ``saliency``, ``integrated_gradients``, ``smoothgrad``, ``gradcam``:
  captum's Saliency, IntegratedGradients (zero baseline = the training mean
  image, ``internal_batch_size``), NoiseTunnel over Saliency, and
  LayerGradCam on the last ResNet block, upsampled to the input.

Targets (``TARGETS``) are scalars per frame computed from the network
output: the position components and their norm (normalised units, so
relative to the training mean), the log-quaternion components, the rotation
magnitude, and the pose error against the ground truth.

Every map is (N, S, S) in [0, 1], divided by its frame's maximum. Maps are
cached per sequence, method, target and checkpoint (``explain.cache``).
Overlays are drawn on the test-time crop itself (uint8 RGB as stored, so no
un-normalisation and no channel swap: the original release swapped red and
blue and un-normalised with the variance).

    python -m explain.saliency --run runs/demo/atloc --seq LOOP1 --method gradxinput --target t_norm
"""

from __future__ import annotations

import argparse
import contextlib
import logging
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from matplotlib import colormaps
from torch import nn
from tqdm import tqdm

from atloc.console import (OneLineErrorParser, add_progress_argument, add_run_arguments, non_negative_int, positive_int,
                           run_cli)
from atloc.errors import AtLocError
from atloc.runs import open_run
from explain.cache import (SequenceRef, cache_key, check_frames, frame_batches, open_sequence, read_cached,
                           sequence_dir, split_sequences, write_cached)

log = logging.getLogger(__name__)

METHODS = ("gradxinput", "saliency", "integrated_gradients", "smoothgrad", "gradcam")
#: The methods cheap enough for a whole sequence in the demo; the others run on request.
CHEAP_METHODS = ("gradxinput", "saliency", "gradcam")
TARGETS = ("x", "y", "z", "t_norm", "wx", "wy", "wz", "rotation", "pose_error")
TARGET_HELP = {
    "x": "predicted position x (normalised)", "y": "predicted position y", "z": "predicted position z",
    "t_norm": "|t|: distance of the predicted position from the training mean (normalised)",
    "wx": "log-quaternion x", "wy": "log-quaternion y", "wz": "log-quaternion z",
    "rotation": "rotation magnitude |log q|",
    "pose_error": "|t - t_true| + |log q - log q_true| (normalised units, the loss without learned weights)",
}


@dataclass(frozen=True)
class MethodOptions:
    """Settings of the costlier methods (part of the cache key)."""

    ig_steps: int = 32
    smoothgrad_samples: int = 16
    smoothgrad_stdev: float = 0.5  # in normalised input units (about 0.12 of a channel's range)
    internal_batch_size: int = 64


def target_values(outputs: torch.Tensor, target: str, truth: torch.Tensor | None = None) -> torch.Tensor:
    """The scalar ``target`` of each frame. outputs, truth: (B, 6) [t (3), log q (3)] -> (B,)."""
    t, w = outputs[:, :3], outputs[:, 3:]
    simple = {"x": lambda: t[:, 0], "y": lambda: t[:, 1], "z": lambda: t[:, 2], "t_norm": lambda: t.norm(dim=1),
              "wx": lambda: w[:, 0], "wy": lambda: w[:, 1], "wz": lambda: w[:, 2],
              "rotation": lambda: w.norm(dim=1)}
    if target in simple:
        return simple[target]()
    if target == "pose_error":
        if truth is None:
            raise AtLocError("target pose_error needs the ground truth")
        return (t - truth[:, :3]).norm(dim=1) + (w - truth[:, 3:]).norm(dim=1)
    raise AtLocError(f"target {target!r} does not exist; targets: {', '.join(TARGETS)}")


def last_block(model: nn.Module) -> nn.Module:
    """The last ResNet block (``layer4``) of an AtLoc-family model, for GradCAM."""
    inner = getattr(model, "atlocplus", model)
    return inner.feature_extractor.layer4


@contextlib.contextmanager
def frozen_weights(model: nn.Module) -> Iterator[None]:
    """Weights that need no gradient while saliency runs: backward then skips every weight gradient."""
    params = [p for p in model.parameters() if p.requires_grad]
    for p in params:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p in params:
            p.requires_grad_(True)


def normalise_maps(raw: torch.Tensor) -> torch.Tensor:
    """(N, H, W) non-negative -> (N, H, W) in [0, 1], each frame divided by its maximum (all-zero stays 0)."""
    peak = raw.flatten(1).amax(dim=1).clamp_min(torch.finfo(raw.dtype).tiny)
    return (raw / peak[:, None, None]).clamp(0, 1)


def saliency_maps(model: nn.Module, images: torch.Tensor, method: str, target: str,
                  truth: torch.Tensor | None = None, options: MethodOptions = MethodOptions()) -> torch.Tensor:
    """Saliency of ``target`` for a batch of normalised images (B, 3, H, W) -> (B, H, W) in [0, 1].

    ``truth`` (B, 6): normalised ground truth, needed by ``pose_error``.
    """
    check_choice(method, target)  # before any work
    model.eval()
    x = images.detach().float().clone().requires_grad_(True)

    def forward(inp: torch.Tensor, truth_rows: torch.Tensor | None = None) -> torch.Tensor:
        return target_values(model(inp), target, truth_rows)

    with torch.enable_grad(), frozen_weights(model):
        if method == "gradxinput":
            (grad,) = torch.autograd.grad(forward(x, truth).sum(), x)
            raw = (grad * x).abs().amax(dim=1)
        elif method == "gradcam":
            from captum.attr import LayerAttribution, LayerGradCam

            cam = LayerGradCam(forward, last_block(model))
            coarse = cam.attribute(x, additional_forward_args=(truth,), relu_attributions=True)
            raw = LayerAttribution.interpolate(coarse, tuple(x.shape[-2:]), "bilinear")[:, 0].clamp_min(0)
        else:
            raw = captum_attributions(forward, x, method, truth, options).abs().amax(dim=1)
    return normalise_maps(raw.detach())


def captum_attributions(forward: Callable, x: torch.Tensor, method: str, truth: torch.Tensor | None,
                        options: MethodOptions) -> torch.Tensor:
    """Input attributions (B, 3, H, W) of captum's Saliency, IntegratedGradients or SmoothGrad."""
    from captum.attr import IntegratedGradients, NoiseTunnel, Saliency

    extra = (truth,)
    if method == "saliency":
        return Saliency(forward).attribute(x, abs=True, additional_forward_args=extra)
    if method == "integrated_gradients":
        return IntegratedGradients(forward).attribute(x, baselines=torch.zeros_like(x), n_steps=options.ig_steps,
                                                      internal_batch_size=options.internal_batch_size,
                                                      additional_forward_args=extra)
    tunnel = NoiseTunnel(Saliency(forward))
    return tunnel.attribute(x, nt_type="smoothgrad", nt_samples=options.smoothgrad_samples,
                            nt_samples_batch_size=max(1, options.internal_batch_size // len(x)),
                            stdevs=options.smoothgrad_stdev, abs=True, additional_forward_args=extra)


def check_choice(method: str, target: str) -> None:
    if method not in METHODS:
        raise AtLocError(f"method {method!r} does not exist; methods: {', '.join(METHODS)}")
    if target not in TARGETS:
        raise AtLocError(f"target {target!r} does not exist; targets: {', '.join(TARGETS)}")


def compute_sequence_saliency(ref: SequenceRef, method: str, target: str, rows: np.ndarray, batch_size: int,
                              options: MethodOptions, progress: bool) -> dict[str, np.ndarray]:
    model = ref.run.model
    truth_all = ref.dataset.targets
    maps = []
    for chunk, _, x in frame_batches(ref, batch_size, rows, progress, desc=f"{method} {target} {ref.label}"):
        maps.append(saliency_maps(model, x, method, target, truth_all[chunk], options).half().numpy())
    return {"maps": np.concatenate(maps), "rows": rows}


def sequence_saliency(ref: SequenceRef, method: str = "gradxinput", target: str = "t_norm",
                      frames: list[int] | np.ndarray | None = None, batch_size: int = 32,
                      options: MethodOptions = MethodOptions(), overwrite: bool = False,
                      progress: bool = False) -> np.ndarray:
    """Cached saliency maps of a sequence's frames (default all): (N, S, S) float32 in [0, 1].

    Frames asked for in a later call that the cache already holds are not recomputed.
    """
    check_choice(method, target)
    rows = check_frames(ref, frames)
    key = cache_key(ref, kind="saliency", method=method, target=target,
                    options=vars(options) if method in ("integrated_gradients", "smoothgrad") else {})
    path = sequence_dir(ref) / f"saliency_{method}_{target}.npz"
    held = None if overwrite else read_cached(path, key)
    if held is not None and np.isin(rows, held["rows"]).all():
        where = {int(r): i for i, r in enumerate(held["rows"])}
        return held["maps"][[where[int(r)] for r in rows]].astype(np.float32)
    todo = rows if held is None else np.setdiff1d(rows, held["rows"])
    new = compute_sequence_saliency(ref, method, target, todo, batch_size, options, progress)
    if held is not None:  # merge with what was cached, kept in frame order
        all_rows = np.concatenate([held["rows"], new["rows"]])
        order = np.argsort(all_rows, kind="stable")
        new = {"rows": all_rows[order], "maps": np.concatenate([held["maps"], new["maps"]])[order]}
    write_cached(path, key, new)
    where = {int(r): i for i, r in enumerate(new["rows"])}
    return new["maps"][[where[int(r)] for r in rows]].astype(np.float32)


def heatmap(maps: np.ndarray, colormap: str = "jet") -> np.ndarray:
    """(N, H, W) in [0, 1] -> (N, H, W, 3) uint8 RGB through a matplotlib colour map."""
    return (colormaps[colormap](np.clip(maps, 0, 1))[..., :3] * 255).round().astype(np.uint8)


def stretch(maps: np.ndarray, percentile: float = 99.0) -> np.ndarray:
    """For display: each map divided by its ``percentile``-th value and clipped to [0, 1]. (N, H, W) -> (N, H, W).

    Gradient maps are sparse: divided by the maximum, a few pixels reach 1
    and the rest is too faint to see; the stored maps keep the maximum.
    """
    top = np.percentile(maps.reshape(len(maps), -1), percentile, axis=1)
    return np.clip(maps / np.maximum(top, np.finfo(np.float32).tiny)[:, None, None], 0, 1).astype(np.float32)


def overlay(images: np.ndarray, maps: np.ndarray, alpha: float = 0.6, colormap: str = "jet") -> np.ndarray:
    """Saliency drawn over RGB images: (N, H, W, 3) uint8, (N, H, W) [0, 1] -> (N, H, W, 3) uint8 RGB.

    Each pixel blends toward the colour map by ``alpha`` times its saliency, so
    a pixel of zero saliency keeps its colour exactly.
    """
    if images.shape[:3] != maps.shape:
        raise ValueError(f"images {images.shape} and maps {maps.shape} differ in size")
    weight = (alpha * np.clip(maps, 0, 1))[..., None]
    out = images.astype(np.float32) * (1 - weight) + heatmap(maps, colormap).astype(np.float32) * weight
    return out.round().clip(0, 255).astype(np.uint8)


def sequence_images(ref: SequenceRef, rows: np.ndarray) -> np.ndarray:
    """The test-time crops of the given frames: (N, S, S, 3) uint8 RGB."""
    return np.stack([ref.dataset[int(i)]["image"].numpy() for i in rows])


def write_video(path: Path, frames: np.ndarray, fps: float = 10.0) -> Path:
    """RGB frames (N, H, W, 3) uint8 as a VP9 WebM (browsers play it; OpenCV here has no H.264 writer)."""
    n, h, w, _ = frames.shape
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp.webm")
    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"VP09"), fps, (w, h))
    if not writer.isOpened():
        raise AtLocError(f"{path}: OpenCV cannot write VP9 WebM here")
    try:
        for frame in frames:
            writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))  # OpenCV writes BGR
    finally:
        writer.release()
    tmp.replace(path)
    return path


def side_by_side(images: np.ndarray, overlays: np.ndarray, scale: int = 2) -> np.ndarray:
    """[image | overlay] per frame, enlarged ``scale`` times (nearest): (N, sH, 2sW, 3)."""
    pair = np.concatenate([images, overlays], axis=2)
    return pair.repeat(scale, axis=1).repeat(scale, axis=2)


def main(run: Path, seq: str | None = None, method: str = "gradxinput", target: str = "t_norm", frames: list[int] | None = None,
         checkpoint: str = "auto", root: Path | None = None, out: Path | None = None, batch_size: int = 32,
         video: bool = True, pngs: int = 8, overwrite: bool = False, progress: bool = True) -> Path:
    """Saliency of one sequence: cache the maps, write overlay PNGs and a WebM video; returns the output folder."""
    check_choice(method, target)
    opened = open_run(run, checkpoint, root)
    ref = open_sequence(opened, seq or split_sequences(opened, "test")[0])
    rows = check_frames(ref, frames)
    maps = sequence_saliency(ref, method, target, rows, batch_size, overwrite=overwrite, progress=progress)
    images = sequence_images(ref, rows)
    over = overlay(images, stretch(maps))
    out = Path(out) if out is not None else opened.dir.path / "explain" / "saliency" / ref.stem / f"{method}_{target}"
    out.mkdir(parents=True, exist_ok=True)
    shown = rows[np.linspace(0, len(rows) - 1, min(pngs, len(rows))).round().astype(int)] if pngs else []
    where = {int(r): i for i, r in enumerate(rows)}
    for r in tqdm(shown, disable=not progress, desc="overlay PNGs", leave=False):
        pair = side_by_side(images[where[int(r)]][None], over[where[int(r)]][None], scale=4)[0]
        cv2.imwrite(str(out / f"frame_{int(r):05d}.png"), cv2.cvtColor(pair, cv2.COLOR_RGB2BGR))
    print(f"{ref.label}: {method} saliency of {target} on {len(rows)} frames; {len(shown)} overlay PNGs in {out}")
    if video:
        path = write_video(out / "overlay.webm", side_by_side(images, over))
        print(f"video: {path}")
    return out


def build_parser(prog: str = "python -m explain.saliency") -> argparse.ArgumentParser:
    parser = OneLineErrorParser(prog=prog, description=__doc__.splitlines()[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="targets:\n" + "\n".join(f"  {k:11s} {v}" for k, v in TARGET_HELP.items()))
    add_run_arguments(parser)
    parser.add_argument("--seq", default=None, help="sequence or alias (default: the test split's first)")
    parser.add_argument("--method", default="gradxinput", help=f"one of {', '.join(METHODS)}")
    parser.add_argument("--target", default="t_norm", help=f"one of {', '.join(TARGETS)}")
    parser.add_argument("--frames", type=non_negative_int, nargs="+", default=None, help="frame rows (default: all)")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default RUN/explain/saliency/...)")
    parser.add_argument("--batch-size", type=positive_int, default=32)
    parser.add_argument("--video", action=argparse.BooleanOptionalAction, default=True, help="write the WebM video")
    parser.add_argument("--pngs", type=non_negative_int, default=8, help="overlay PNGs to write, spread over the frames")
    parser.add_argument("--overwrite", action="store_true", help="recompute the cached maps")
    add_progress_argument(parser)
    return parser


def cli(argv: list[str] | None = None, prog: str = "python -m explain.saliency") -> int:
    """The command line: exit status 0, or 2 with a one-line error on stderr."""
    return run_cli(main, build_parser(prog), argv)


if __name__ == "__main__":
    raise SystemExit(cli())
