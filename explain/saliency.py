"""Saliency: which pixels move a chosen output of the model (docs/design.md §7).

Methods (``METHODS``):

- ``gradxinput``: the paper's map, |dy/dx * x| maximised over the colour
  channels (x the normalised input), in one batched backward pass;
- ``saliency``, ``integrated_gradients``, ``smoothgrad``, ``gradcam``:
  captum's Saliency, IntegratedGradients (zero baseline in normalised units:
  every pixel the training images' per-channel mean colour, not a mean
  image; its steps in passes of ``pass_images`` images, a frame's steps in
  one captum call: ``integrated_gradients``; each frame's completeness, the
  attributions' sum minus F(x) - F(0), kept beside its map: ``completeness``), NoiseTunnel over Saliency (SmoothGrad,
  its noise seeded per frame by ``MethodOptions.seed`` and the frame's row in
  its sequence, ``torch_seed``: the same frame and seed give the same map in
  any batch, two frames other noise), and LayerGradCam upsampled to the input, on the deepest
  ResNet stage whose map is at least 7x7 for the crop (``gradcam_layer``:
  layer1 at 32x32 crops, layer2 at 64x64, layer4 at 224 and 256; layer4
  at 64x64 is 2x2, a nearly constant map);
- ``release``: the original AtLoc release's map (its ``tools/saliency_map.py``):
  the gradient of the mean of the six normalised outputs (``pose.mean()``)
  times the normalised input, |.| maximised over the channels, min-max
  normalised per frame. Its target is fixed (``RELEASE_TARGET``); another
  target is an error rather than silently ignored, so a map is never filed
  under a target it was not computed for.

Targets (``TARGETS``) are scalars per frame computed from the network
output: the position components and their norm (normalised units: on
RobotCar relative to the training positions' mean and in their std, on
7-Scenes, whose poses are not normalised, the world frame in metres), the
log-quaternion components, the rotation magnitude, and the pose error
against the ground truth (Euclidean norms of the position and log-quaternion
errors, summed). The default, ``t_norm``, is a poor one for a route: around
a loop the mean is the loop's centre, so |t| is the distance from it (the
demo's LOOP1, a route sweeping 352°: 1.40 ± 0.20 std for its 192 true
positions, 1.24 ± 0.35 predicted by the demo's AtLoc) and its gradient is
what moves the prediction towards or away from the centre, not along the
route; on 7-Scenes it is the distance from wherever the world origin lies.
It stays the default because every earlier figure was made with it; for a
claim about what places a frame along a route, ask for the position
components (``x``, ``y``), or ``pose_error`` for what the error depends on.

Every map is (N, S, S) in [0, 1], divided by its frame's maximum (``release``:
min-max, as the release, so its minimum is 0). Maps are
cached per sequence, method, target and checkpoint (``explain.cache``), and
Grad-CAM's layer and the costlier methods' options (the seed among them).

Maps are drawn one way everywhere (``explain.render``: the app's Frames
view, the PNGs and WebM written here, the Rerun recording).

    python -m explain.saliency --run runs/demo/atloc --seq LOOP1 --method gradxinput --target t_norm
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import torch
from torch import nn
from tqdm import tqdm

from atloc.command import (
    OneLineErrorParser,
    add_progress_argument,
    add_run_arguments,
    exit_process,
    non_negative_int,
    positive_int,
    run_cli,
)
from atloc.errors import AtLocError
from atloc.fileio import atomic_path
from atloc.models import describe_family, family_layer_sizes
from atloc.runs import Run, open_run
from explain.cache import (
    SequenceRef,
    check_frames,
    frame_batches,
    open_sequence,
    read_cached,
    sequence_dir,
    split_sequences,
    write_cached,
)
from explain.cache_key import cache_key
from explain.render import SCALES, Display, saliency_panels, sequence_scale, write_video

log = logging.getLogger(__name__)

METHODS = ("gradxinput", "saliency", "integrated_gradients", "smoothgrad", "gradcam", "release")
#: The methods cheap enough for a whole sequence in the demo; the others run on request.
CHEAP_METHODS = ("gradxinput", "saliency", "gradcam", "release")
#: ``release``'s scalar, fixed by the method: the mean of a frame's six normalised outputs (the release's
#: ``pose.mean()`` on a batch of one). Not in ``TARGETS``: the other methods do not take it.
RELEASE_TARGET = "output_mean"
#: The target of the methods that take one, when none is given.
DEFAULT_TARGET = "t_norm"
TARGETS = ("x", "y", "z", "t_norm", "wx", "wy", "wz", "rotation", "pose_error")
TARGET_HELP = {
    "x": "predicted position x (normalised)", "y": "predicted position y", "z": "predicted position z",
    "t_norm": "|t| of the normalised predicted position: on RobotCar its distance from the training positions' "
              "mean in their std (around a loop, from its centre: nearly constant along it), on 7-Scenes (poses "
              "not normalised) from the world origin, in metres",
    "wx": "log-quaternion x", "wy": "log-quaternion y", "wz": "log-quaternion z",
    "rotation": "rotation magnitude |log q|",
    "pose_error": "|t - t_true|_2 + |log q - log q_true|_2 (normalised units; Euclidean norms, where the training "
                  "loss takes L1 distances with learned weights)",
}


#: Pixels in one forward+backward pass of IntegratedGradients and SmoothGrad when ``internal_batch_size`` is None:
#: 16 images at 256x256 (256 at 64x64). At 256x256, weights frozen, a pass of 16 costs per image within about 5%
#: of the best batch measured (32 on two threads; on one, 8 and 16 alike), and integrated gradients then peak
#: 0.9 GB above the model, against 1.6 GB at 32 and 2.9 GB (3.6 GB resident) for the captum call with 64 before
#: (benchmarks/explain_cost.py, a 2-core Xeon under load).
PASS_PIXELS = 16 * 256 * 256


@dataclass(frozen=True)
class MethodOptions:
    """Settings of the costlier methods (part of the cache key, but for ``internal_batch_size``: ``key_options``)."""

    ig_steps: int = 32
    smoothgrad_samples: int = 16
    smoothgrad_stdev: float = 0.5  # in normalised input units (about 0.12 of a channel's range)
    internal_batch_size: int | None = None  # images per forward+backward pass; None: ``PASS_PIXELS`` (``pass_images``)
    seed: int = 0  # SmoothGrad's noise: each frame's draws start from (seed, its row), so a call gives the same maps


def pass_images(options: MethodOptions, height: int, width: int) -> int:
    """Images in one forward+backward pass of IntegratedGradients and SmoothGrad at height x width: the options'
    ``internal_batch_size``, or as many as hold ``PASS_PIXELS`` (at least one)."""
    if options.internal_batch_size is not None:
        if options.internal_batch_size < 1:
            raise AtLocError(f"internal batch size {options.internal_batch_size}: must be at least 1")
        return options.internal_batch_size
    return max(1, PASS_PIXELS // (height * width))


def target_values(outputs: torch.Tensor, target: str, truth: torch.Tensor | None = None) -> torch.Tensor:
    """The scalar ``target`` of each frame. outputs, truth: (B, 6) [t (3), log q (3)] -> (B,)."""
    t, w = outputs[:, :3], outputs[:, 3:]
    simple = {"x": lambda: t[:, 0], "y": lambda: t[:, 1], "z": lambda: t[:, 2], "t_norm": lambda: t.norm(dim=1),
              "wx": lambda: w[:, 0], "wy": lambda: w[:, 1], "wz": lambda: w[:, 2],
              "rotation": lambda: w.norm(dim=1), RELEASE_TARGET: lambda: outputs.mean(dim=1)}
    if target in simple:
        return simple[target]()
    if target == "pose_error":
        if truth is None:
            raise AtLocError("target pose_error needs the ground truth")
        return (t - truth[:, :3]).norm(dim=1) + (w - truth[:, 3:]).norm(dim=1)
    raise AtLocError(f"target {target!r} does not exist; targets: {', '.join(TARGETS)}")


#: Grad-CAM's coarse map needs this many cells on each side to say where in the crop (ResNet's 7x7 at 224 px).
GRADCAM_MIN_SIDE = 7


@dataclass(frozen=True)
class CamLayer:
    """The ResNet stage Grad-CAM runs on, its map's size, and whether it is the layer1 fallback."""

    name: str
    size: tuple[int, int]
    fallback: bool = False

    def describe(self) -> str:
        """``layer2 (8x8)``; the fallback says it is below the rule's 7x7."""
        text = f"{self.name} ({self.size[0]}x{self.size[1]})"
        return text + f", below {GRADCAM_MIN_SIDE}x{GRADCAM_MIN_SIDE}: no layer reaches it" if self.fallback else text


_warned_fallback: set[tuple[str, int, int]] = set()


def layer_sizes(source: nn.Module | Run, height: int, width: int) -> dict[str, tuple[int, int]]:
    """Grad-CAM's candidate layers of a network (or of an opened run's, its model loaded or not), shallow to deep,
    with their maps' sizes at height x width (the model protocol's ``layer_sizes``)."""
    if isinstance(source, Run):
        if source.model is not None:
            source = source.model
        else:
            return family_layer_sizes(source.model_name, height, width)
    return source.layer_sizes(height, width)


def gradcam_layer(source: nn.Module | Run, height: int, width: int) -> CamLayer:
    """The deepest spatial layer of the network whose map is at least ``GRADCAM_MIN_SIDE`` on both sides for this
    input size (``layer_sizes``).

    AtLoc's ResNet stages: 32x32 crops: layer1 (8x8); 64x64: layer2 (8x8;
    layer3 is 4x4, layer4 2x2); 224: layer4 (7x7); 256: layer4 (8x8). Where
    none reaches it (AtLoc: inputs under 25 px, which the model refuses
    anyway) it falls back to the finest layer and says so (a warning, and
    ``CamLayer.describe``).
    """
    sizes = layer_sizes(source, height, width)
    for name in reversed(list(sizes)):
        if min(sizes[name]) >= GRADCAM_MIN_SIDE:
            return CamLayer(name, sizes[name])
    finest = next(iter(sizes))
    family = source.model_name if isinstance(source, Run) else describe_family(source)
    if (family, height, width) not in _warned_fallback:
        _warned_fallback.add((family, height, width))
        log.warning("Grad-CAM at %dx%d: no %s layer's map is %dx%d or more; using %s (%dx%d)", height, width,
                    family, GRADCAM_MIN_SIDE, GRADCAM_MIN_SIDE, finest, *sizes[finest])
    return CamLayer(finest, sizes[finest], fallback=True)


def method_label(method: str, source: nn.Module | Run, crop: int) -> str:
    """The method as outputs name it: ``gradcam@layer2`` for Grad-CAM (its layer at this crop), else the method."""
    return f"gradcam@{gradcam_layer(source, crop, crop).name}" if method == "gradcam" else method


def method_caption(method: str, target: str | None, source: nn.Module | Run, crop: int,
                   options: MethodOptions = MethodOptions()) -> str:
    """``gradxinput of t_norm``; Grad-CAM names its layer (``gradcam of t_norm on layer2 (8x8)``), SmoothGrad
    its seed, the release's map its normalisation: what captions and the printed line say a map is."""
    target = check_choice(method, target)
    text = f"{method} of {target}"
    if method == "gradcam":
        text += f" on {gradcam_layer(source, crop, crop).describe()}"
    if method == "smoothgrad":
        text += f", seed {options.seed}"
    if method == "release":
        text += ", min-max per frame"
    return text


def key_options(method: str, options: MethodOptions, source: nn.Module | Run, crop: int) -> dict:
    """What a method's maps depend on beyond method and target, for the cache key: Grad-CAM's layer at this
    crop, the costlier methods' options (SmoothGrad's seed among them); nothing for the others."""
    if method == "gradcam":
        return {"layer": gradcam_layer(source, crop, crop).name}
    if method in ("integrated_gradients", "smoothgrad"):
        # the pass size changes speed and memory, not the maps (float rounding, far below the fp16 they are stored in)
        options = replace(options, internal_batch_size=None)
        return vars(options)
    return {}


def saliency_key(ref: SequenceRef, method: str, target: str | None,
                 options: MethodOptions = MethodOptions()) -> dict:
    """The cache key of ``ref``'s ``method`` maps of ``target``: the one place it is built, for the writer
    (``sequence_saliency``) and the readers (``views.trajectory``) alike (``explain.cache_key``)."""
    target = check_choice(method, target)
    return cache_key(ref, kind="saliency", method=method, target=target,
                     options=key_options(method, options, ref.run, ref.run.config.data.crop_size))


@contextlib.contextmanager
def seeded(seed: int, device: torch.device) -> Iterator[None]:
    """torch's random numbers start from ``seed`` inside the block; torch's global state is as before after it."""
    devices = [device.index if device.index is not None else torch.cuda.current_device()] \
        if device.type == "cuda" else []
    with torch.random.fork_rng(devices=devices):
        torch.manual_seed(seed)
        yield


def torch_seed(seed: int, row: int, stream: int) -> int:
    """torch's seed for one frame (its row in its sequence) and one use of it: the same seed, row and stream give
    the same draws whatever else is computed, two rows or streams other draws (``explain.faithfulness.frame_rng``'s
    counterpart)."""
    return int(np.random.SeedSequence([seed, int(row), stream]).generate_state(1)[0])


#: ``torch_seed``'s stream of SmoothGrad's noise; explain.faithfulness draws streams 0 and 1 of its own seed, which
#: may equal ``MethodOptions.seed``: another stream keeps its perturbations from repeating SmoothGrad's noise.
SMOOTHGRAD_STREAM = 2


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


def min_max_maps(raw: torch.Tensor) -> torch.Tensor:
    """(N, H, W) -> (N, H, W) in [0, 1]: each frame's (raw - min) / (max - min), the release's normalisation.

    A flat frame (max == min), which the release would turn into NaN (0 / 0), is all 0.
    """
    flat = raw.flatten(1)
    low = flat.amin(dim=1)[:, None, None]
    span = flat.amax(dim=1)[:, None, None] - low
    scaled = (raw - low) / span.clamp_min(torch.finfo(raw.dtype).tiny)
    return torch.where(span > 0, scaled, torch.zeros_like(raw)).clamp(0, 1)


#: The methods whose attributions have a sign (the gradient, gradient x input, integrated gradients): their signed
#: map is the sum over the colour channels. The others are non-negative by construction (Grad-CAM's ReLU,
#: SmoothGrad's |.| of each noisy sample, the release's |.|), so only their absolute map exists.
SIGNED_METHODS = ("gradxinput", "saliency", "integrated_gradients")


def saliency_maps(model: nn.Module, images: torch.Tensor, method: str, target: str | None,
                  truth: torch.Tensor | None = None, options: MethodOptions = MethodOptions(),
                  rows: np.ndarray | list[int] | None = None) -> torch.Tensor:
    """Saliency of ``target`` for a batch of normalised images (B, 3, H, W) -> (B, H, W) in [0, 1].

    ``truth`` (B, 6): normalised ground truth, needed by ``pose_error``. ``target`` None: the method's default
    (``release``'s own, t_norm for the others). Each frame divided by its maximum; ``release`` min-max.
    ``rows`` (B,): each image's row in its sequence, which seeds its SmoothGrad noise (``attributions``).
    """
    return absolute_maps(attributions(model, images, method, target, truth, options, rows), method)


def absolute_maps(attr: torch.Tensor, method: str) -> torch.Tensor:
    """(B, C, H, W) attributions -> (B, H, W) in [0, 1]: |.| maximised over channels, normalised per frame."""
    raw = attr.abs().amax(dim=1)
    return min_max_maps(raw) if method == "release" else normalise_maps(raw)


def signed_maps(attr: torch.Tensor) -> torch.Tensor:
    """(B, C, H, W) signed attributions -> (B, H, W) in [-1, 1]: the channel sum divided by its largest |.|."""
    total = attr.sum(dim=1)
    peak = total.abs().flatten(1).amax(dim=1).clamp_min(torch.finfo(total.dtype).tiny)
    return (total / peak[:, None, None]).clamp(-1, 1)


def saliency_maps_with_sign(model: nn.Module, images: torch.Tensor, method: str, target: str | None,
                            truth: torch.Tensor | None = None, options: MethodOptions = MethodOptions(),
                            rows: np.ndarray | list[int] | None = None) -> tuple[torch.Tensor, torch.Tensor | None]:
    """(absolute maps (B, H, W) in [0, 1] as ``saliency_maps``, signed maps (B, H, W) in [-1, 1] or None for a
    method without a sign), from one computation of the attributions; ``rows`` as ``attributions``."""
    attr = attributions(model, images, method, target, truth, options, rows)
    return absolute_maps(attr, method), signed_maps(attr) if method in SIGNED_METHODS else None


def raw_saliency_maps(model: nn.Module, images: torch.Tensor, method: str, target: str | None,
                      truth: torch.Tensor | None = None, options: MethodOptions = MethodOptions(),
                      rows: np.ndarray | list[int] | None = None) -> torch.Tensor:
    """``saliency_maps`` before the per-frame normalisation: (B, H, W), non-negative, in the method's own units
    (so a test can see the scale, which the normalisation removes); ``rows`` as ``attributions``."""
    return attributions(model, images, method, target, truth, options, rows).abs().amax(dim=1)


def attributions(model: nn.Module, images: torch.Tensor, method: str, target: str | None,
                 truth: torch.Tensor | None = None, options: MethodOptions = MethodOptions(),
                 rows: np.ndarray | list[int] | None = None) -> torch.Tensor:
    """The method's attributions before any |.| over channels: (B, 3, H, W), signed for ``SIGNED_METHODS``
    (the gradient itself for ``saliency``), non-negative otherwise; Grad-CAM's is (B, 1, H, W).

    ``rows`` (B,): each image's row in its sequence. SmoothGrad seeds image b's noise with
    ``torch_seed(options.seed, rows[b], SMOOTHGRAD_STREAM)``, so a frame's map is the same in any batch or frame
    list, and two frames draw other noise. None: the images are copies of one frame (the perturbed inputs of
    ``explain.faithfulness``'s sensitivity), which all draw row 0's noise. The other methods draw nothing."""
    target = check_choice(method, target)  # before any work
    model.eval()
    x = images.detach().float().clone().requires_grad_(True)

    def forward(inp: torch.Tensor, truth_rows: torch.Tensor | None = None) -> torch.Tensor:
        return target_values(model(inp), target, truth_rows)

    with torch.enable_grad(), frozen_weights(model):
        if method == "gradxinput":
            (grad,) = torch.autograd.grad(forward(x, truth).sum(), x)
            attr = grad * x
        elif method == "gradcam":
            from captum.attr import LayerAttribution, LayerGradCam

            layer = gradcam_layer(model, *x.shape[-2:])
            cam = LayerGradCam(forward, model.spatial_layers()[layer.name])
            coarse = cam.attribute(x, additional_forward_args=(truth,), relu_attributions=True)
            attr = LayerAttribution.interpolate(coarse, tuple(x.shape[-2:]), "bilinear").clamp_min(0)
        elif method == "release":
            from captum.attr import InputXGradient

            # The release ran pose.mean().backward() one frame at a time. Here each frame's scalar is the mean of
            # its own six outputs and captum differentiates their sum over the batch, so frame b's gradient comes
            # from b's outputs alone (the model mixes no frames in eval mode): the per-frame map, batched.
            attr = InputXGradient(forward).attribute(x, additional_forward_args=(truth,))
        else:
            attr = captum_attributions(forward, x, method, truth, options, rows)
    return attr.detach()


def captum_attributions(forward: Callable, x: torch.Tensor, method: str, truth: torch.Tensor | None,
                        options: MethodOptions, rows: np.ndarray | list[int] | None = None) -> torch.Tensor:
    """Input attributions (B, 3, H, W) of captum's Saliency (the signed gradient), IntegratedGradients or
    SmoothGrad (the mean of |gradient| over noisy copies, seeded per frame by ``rows``: ``attributions``)."""
    from captum.attr import NoiseTunnel, Saliency

    if method == "saliency":
        return Saliency(forward).attribute(x, abs=False, additional_forward_args=(truth,))
    if method == "integrated_gradients":
        return integrated_gradients(forward, x, truth, options)
    # SmoothGrad, one frame at a time with its noise seeded by (seed, its row): a frame's map depends on the frame,
    # its row and the seed alone (not on the batch it came in, nor on torch's global random state, which is left as
    # it was), and each frame has noise of its own, so the noise left in the maps differs from frame to frame
    rows = np.zeros(len(x), np.int64) if rows is None else np.asarray(rows, np.int64).reshape(-1)
    if len(rows) != len(x):
        raise AtLocError(f"SmoothGrad: {len(rows)} rows for {len(x)} images")
    tunnel = NoiseTunnel(Saliency(forward))
    maps = []
    for i in range(len(x)):
        with seeded(torch_seed(options.seed, int(rows[i]), SMOOTHGRAD_STREAM), x.device):
            maps.append(tunnel.attribute(
                x[i:i + 1].detach(), nt_type="smoothgrad", nt_samples=options.smoothgrad_samples,
                nt_samples_batch_size=min(options.smoothgrad_samples, pass_images(options, *x.shape[-2:])),
                stdevs=options.smoothgrad_stdev, abs=True,
                additional_forward_args=(None if truth is None else truth[i:i + 1],)))
    return torch.cat(maps)


def integrated_gradients(forward: Callable, x: torch.Tensor, truth: torch.Tensor | None,
                         options: MethodOptions) -> torch.Tensor:
    """captum's IntegratedGradients (zero baseline, ``options.ig_steps`` steps, Gauss-Legendre) of (B, 3, H, W),
    its forward+backward passes of ``pass_images`` images each.

    captum runs ``internal_batch_size // frames`` steps of every frame of a call in one pass (at least one), so
    one call over a whole batch makes passes of ``internal_batch_size`` images or more (64, 4 frames of 256x256:
    3.7 GB resident; 100 frames: passes of 100 images). So each call here gets as many frames as fill one pass
    with all their steps (``pass // steps``, at least one), and a frame with more steps than a pass takes its
    steps a pass at a time: no pass holds more than ``pass_images`` images and, for the default 32 steps, each
    holds exactly that many (16 of 256x256: two passes a frame; 8 frames of 64x64 in one). The terms summed are
    the same, so the maps are captum's plain call's to float rounding, whatever the batch a frame came in.
    """
    from captum.attr import IntegratedGradients

    per_pass = pass_images(options, *x.shape[-2:])
    frames_per_call = max(1, per_pass // options.ig_steps)
    explainer = IntegratedGradients(forward)
    parts = []
    for start in range(0, len(x), frames_per_call):
        frames = x[start:start + frames_per_call].detach()
        rows = None if truth is None else truth[start:start + frames_per_call]
        parts.append(explainer.attribute(frames, baselines=torch.zeros_like(frames), n_steps=options.ig_steps,
                                         internal_batch_size=per_pass, additional_forward_args=(rows,)))
    return torch.cat(parts)


def check_choice(method: str, target: str | None) -> str:
    """The target ``method`` computes, or a one-line error: ``release`` has its own (``RELEASE_TARGET``) and
    refuses any other; the others take one of ``TARGETS``, ``DEFAULT_TARGET`` when None."""
    if method not in METHODS:
        raise AtLocError(f"method {method!r} does not exist; methods: {', '.join(METHODS)}")
    if method == "release":
        if target not in (None, RELEASE_TARGET):
            raise AtLocError(f"method release has a fixed target, the mean of the six outputs ({RELEASE_TARGET}, "
                             f"the release's pose.mean()); leave out target {target!r}")
        return RELEASE_TARGET
    if target is None:
        return DEFAULT_TARGET
    if target not in TARGETS:
        raise AtLocError(f"target {target!r} does not exist; targets: {', '.join(TARGETS)}")
    return target


def compute_sequence_saliency(ref: SequenceRef, method: str, target: str, rows: np.ndarray, batch_size: int,
                              options: MethodOptions, progress: bool) -> dict[str, np.ndarray]:
    """The maps of ``rows`` (float16); ``raw_min``, ``raw_max``: each frame's least and largest |attribution| (max
    over channels), what its map was normalised by (so maps can be put back in the method's units and drawn on one
    scale: ``sequence_raw_maps``); and, for integrated gradients, each frame's completeness: ``ig_gap``, the
    target's change from the baseline to the frame, F(x) - F(0), and ``ig_delta``, the attributions' sum minus
    that change (captum's convergence delta: 0 for an exact integral)."""
    model = ref.run.model
    truth_all = ref.dataset.targets
    parts: dict[str, list[np.ndarray]] = {"maps": [], "raw_min": [], "raw_max": [], "ig_gap": [], "ig_delta": []}
    for chunk, _, x in frame_batches(ref, batch_size, rows, progress, desc=f"{method} {target} {ref.label}"):
        truth = truth_all[chunk]
        attr = attributions(model, x, method, target, truth, options, rows=chunk)
        parts["maps"].append(absolute_maps(attr, method).half().numpy())
        raw = attr.abs().amax(dim=1).flatten(1)
        parts["raw_min"].append(raw.amin(dim=1).double().numpy())
        parts["raw_max"].append(raw.amax(dim=1).double().numpy())
        if method == "integrated_gradients":
            gap, delta = completeness(model, x, attr, target, truth)
            parts["ig_gap"].append(gap.numpy())
            parts["ig_delta"].append(delta.numpy())
    return {"rows": rows, **{k: np.concatenate(v) for k, v in parts.items() if v}}


@torch.no_grad()
def completeness(model: nn.Module, x: torch.Tensor, attr: torch.Tensor, target: str,
                 truth: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Integrated gradients' completeness of each frame, against the zero baseline: (F(x) - F(0), the sum of the
    attributions (B, 3, H, W) minus it), each (B,) float64. F is the target of the model's output."""
    model.eval()
    gap = (target_values(model(x.float()), target, truth) -
           target_values(model(torch.zeros_like(x, dtype=torch.float32)), target, truth)).double()
    return gap, attr.double().flatten(1).sum(dim=1) - gap


def sequence_arrays(ref: SequenceRef, method: str = "gradxinput", target: str | None = None,
                    frames: list[int] | np.ndarray | None = None, batch_size: int = 32,
                    options: MethodOptions = MethodOptions(), overwrite: bool = False,
                    progress: bool = False) -> dict[str, np.ndarray]:
    """Every cached per-frame array of a sequence's frames (default all), in their order: ``maps`` (N, S, S)
    float16 in [0, 1] and what ``compute_sequence_saliency`` keeps beside them, read from the cache once.

    ``target`` None: the method's default (``check_choice``). Frames asked for in a later call that the cache
    already holds are not recomputed.
    """
    target = check_choice(method, target)
    rows = check_frames(ref, frames)
    key = saliency_key(ref, method, target, options)
    path = sequence_dir(ref) / f"saliency_{method}_{target}.npz"
    held = None if overwrite else read_cached(path, key)
    if held is None or not np.isin(rows, held["rows"]).all():
        todo = rows if held is None else np.setdiff1d(rows, held["rows"])
        new = compute_sequence_saliency(ref, method, target, todo, batch_size, options, progress)
        if held is not None:  # merge with what was cached, kept in frame order (every per-frame array alike)
            all_rows = np.concatenate([held["rows"], new["rows"]])
            order = np.argsort(all_rows, kind="stable")
            new = {"rows": all_rows[order], **{k: np.concatenate([held[k], new[k]])[order]
                                                for k in new if k != "rows" and k in held}}
        write_cached(path, key, new)
        held = new
    where = {int(r): i for i, r in enumerate(held["rows"])}
    k = [where[int(r)] for r in rows]
    return {name: values[k] for name, values in held.items()}


def sequence_saliency(ref: SequenceRef, method: str = "gradxinput", target: str | None = None,
                      frames: list[int] | np.ndarray | None = None, batch_size: int = 32,
                      options: MethodOptions = MethodOptions(), overwrite: bool = False,
                      progress: bool = False) -> np.ndarray:
    """Cached saliency maps of a sequence's frames (default all): (N, S, S) float32 in [0, 1] (``sequence_arrays``)."""
    return sequence_arrays(ref, method, target, frames, batch_size, options, overwrite, progress)["maps"].astype(
        np.float32)


def completeness_table(arrays: dict[str, np.ndarray]) -> pd.DataFrame:
    """Integrated gradients' completeness per frame from its ``sequence_arrays``: frame, F(x) - F(0), the
    attributions' sum minus it (``completeness``), and that delta relative to |F(x) - F(0)|."""
    gap, delta = arrays["ig_gap"], arrays["ig_delta"]
    with np.errstate(divide="ignore", invalid="ignore"):
        relative = np.abs(delta) / np.abs(gap)
    return pd.DataFrame({"frame": arrays["rows"], "target_gap": gap, "delta": delta, "relative_delta": relative})


def sequence_completeness(ref: SequenceRef, target: str, frames: list[int] | np.ndarray | None = None,
                          options: MethodOptions = MethodOptions(), batch_size: int = 32) -> pd.DataFrame:
    """``completeness_table`` of integrated gradients' maps of ``frames`` (computed where the cache lacks them)."""
    return completeness_table(sequence_arrays(ref, "integrated_gradients", target, frames, batch_size, options))


def raw_maps(arrays: dict[str, np.ndarray], method: str) -> np.ndarray:
    """The maps of ``sequence_arrays`` back in the method's own units, |attribution| max over channels (to float16
    rounding): (N, S, S) float32, comparable across frames (each stored map is divided by its frame's maximum;
    ``release``'s min-max is undone too)."""
    maps, lo, hi = arrays["maps"].astype(np.float32), arrays["raw_min"], arrays["raw_max"]
    if method == "release":
        return (maps * (hi - lo)[:, None, None] + lo[:, None, None]).astype(np.float32)
    return (maps * hi[:, None, None]).astype(np.float32)


def sequence_raw_maps(ref: SequenceRef, method: str, target: str, frames: list[int] | np.ndarray | None = None,
                      options: MethodOptions = MethodOptions(), batch_size: int = 32) -> np.ndarray:
    """``raw_maps`` of the cached maps of ``frames`` (computed where the cache lacks them)."""
    return raw_maps(sequence_arrays(ref, method, target, frames, batch_size, options), method)


def sequence_images(ref: SequenceRef, rows: np.ndarray) -> np.ndarray:
    """The test-time crops of the given frames: (N, S, S, 3) uint8 RGB."""
    return np.stack([ref.dataset[int(i)]["image"].numpy() for i in rows])


def main(run: Path, seq: str | None = None, method: str = "gradxinput", target: str | None = None,
         frames: list[int] | None = None,
         checkpoint: str = "auto", root: Path | None = None, out: Path | None = None, batch_size: int = 32,
         video: bool = True, pngs: int = 8, seed: int = 0, display_size: int = 256, blur: float = 0.0,
         raw: bool = False, scale: str = "frame", overwrite: bool = False, progress: bool = True) -> Path:
    """Saliency of one sequence: cache the maps, write PNGs, a WebM video and ``saliency.json`` (what was drawn and
    how); returns the output folder (``RUN/explain/saliency/<seq>/<method>_<target>``, Grad-CAM as
    ``gradcam@<layer>``); ``target`` None: the method's default. ``scale``: ``frame`` draws each frame on its own
    scale (1 = its 99th percentile), ``sequence`` every frame on one (1 = the 99th percentile of the frames'
    maps in the method's units together), so the frames' colours compare."""
    target = check_choice(method, target)
    display = Display(size=display_size, blur_sigma=blur, raw=raw, scale=scale)
    options = MethodOptions(seed=seed)
    opened = open_run(run, checkpoint, root)
    ref = open_sequence(opened, seq or split_sequences(opened, "test")[0])
    rows = check_frames(ref, frames)
    crop = opened.config.data.crop_size
    arrays = sequence_arrays(ref, method, target, rows, batch_size, options, overwrite, progress)
    maps = arrays["maps"].astype(np.float32)
    images = sequence_images(ref, rows)
    sequence_top = None
    if display.scale == "sequence":  # the maps in the method's units, on one scale for every frame drawn
        maps, sequence_top = sequence_scale(raw_maps(arrays, method), display.percentile)
    name, what = method_label(method, opened, crop), method_caption(method, target, opened, crop, options)
    out = Path(out) if out is not None else opened.dir.path / "explain" / "saliency" / ref.stem / f"{name}_{target}"
    out.mkdir(parents=True, exist_ok=True)
    shown = rows[np.linspace(0, len(rows) - 1, min(pngs, len(rows))).round().astype(int)] if pngs else []
    where = {int(r): i for i, r in enumerate(rows)}
    for r in tqdm(shown, disable=not progress, desc="saliency PNGs", leave=False):
        k = where[int(r)]
        panel = saliency_panels(images[k:k + 1], maps[k:k + 1], display,
                                titles=[[f"{ref.label}, frame {int(r)}: {what}", display.caption()]])[0]
        cv2.imwrite(str(out / f"frame_{int(r):05d}.png"), cv2.cvtColor(panel, cv2.COLOR_RGB2BGR))
    meta = {"sequence": ref.label, "method": method, "target": target, "frames": len(rows),
            "pngs": [int(r) for r in shown],
            "crop": crop, "options": key_options(method, options, opened, crop), "display": vars(display),
            "caption": f"{what}; {display.caption()}", "sequence_scale_top": sequence_top}
    if method == "gradcam":
        layer = gradcam_layer(opened, crop, crop)
        meta["gradcam_layer"] = {"name": layer.name, "size": list(layer.size), "fallback": layer.fallback}
    if method == "integrated_gradients":
        table = completeness_table(arrays)
        with atomic_path(out / "completeness.csv") as tmp:
            table.to_csv(tmp, index=False)
        meta["completeness"] = {
            "reading": "sum of the attributions minus F(x) - F(baseline), per frame (captum's convergence delta); "
                       "0 for an exact path integral: more steps bring it down",
            "steps": options.ig_steps, "median_abs_delta": float(np.median(np.abs(table["delta"]))),
            "median_relative_delta": float(np.nanmedian(table["relative_delta"])),
            "max_relative_delta": float(np.nanmax(table["relative_delta"]))}
        print(f"{ref.label}: integrated gradients' completeness, {options.ig_steps} steps: median |delta| "
              f"{meta['completeness']['median_abs_delta']:.3g} ({meta['completeness']['median_relative_delta']:.1%} "
              f"of |F(x) - F(0)|, at most {meta['completeness']['max_relative_delta']:.1%}); per frame in "
              f"completeness.csv")
    with atomic_path(out / "saliency.json") as tmp:
        tmp.write_text(json.dumps(meta, indent=1) + "\n")
    print(f"{ref.label}: {what} on {len(rows)} frames; {len(shown)} PNGs in {out}")
    if video:
        def panels(chunk: int = 64) -> Iterator[np.ndarray]:  # drawn 64 frames at a time
            for start in range(0, len(rows), chunk):
                part = slice(start, start + chunk)
                yield from saliency_panels(images[part], maps[part], display,
                                           titles=[[f"{ref.label}, frame {int(r)}: {what}"] for r in rows[part]])

        path = write_video(out / "saliency.webm", panels())
        print(f"video: {path}")
    return out


def build_parser(prog: str = "python -m explain.saliency") -> argparse.ArgumentParser:
    parser = OneLineErrorParser(prog=prog, description=__doc__.splitlines()[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="targets:\n" + "\n".join(f"  {k:11s} {v}" for k, v in TARGET_HELP.items())
                                + f"\nmethod release: the original release's map, |d {RELEASE_TARGET} / dx * x| "
                                  "(the mean of the six normalised outputs), max over channels, min-max per frame; "
                                  "no --target")
    add_run_arguments(parser)
    parser.add_argument("--seq", default=None, help="sequence or alias (default: the test split's first)")
    parser.add_argument("--method", default="gradxinput", help=f"one of {', '.join(METHODS)}")
    parser.add_argument("--target", default=None,
                        help=f"one of {', '.join(TARGETS)} (default {DEFAULT_TARGET}); not with --method release, "
                             f"whose target is fixed: {RELEASE_TARGET}, the mean of the six outputs")
    parser.add_argument("--frames", type=int, nargs="+", default=None, help="frame rows (default: all)")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default RUN/explain/saliency/...)")
    parser.add_argument("--batch-size", type=positive_int, default=32)
    parser.add_argument("--video", action=argparse.BooleanOptionalAction, default=True, help="write the WebM video")
    parser.add_argument("--pngs", type=non_negative_int, default=8, help="PNGs to write, spread over the frames")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="SmoothGrad's noise seed (default 0)")
    parser.add_argument("--display-size", type=positive_int, default=256, help="side of the drawn maps in pixels")
    parser.add_argument("--blur", type=float, default=0.0,
                        help="Gaussian blur of the drawn maps, sigma in crop pixels (default 0: none)")
    parser.add_argument("--raw", action="store_true", help="draw the raw map alone instead of over the crop")
    parser.add_argument("--scale", choices=SCALES, default="frame",
                        help="frame: each frame on its own scale (1 = its 99th percentile; frames do not compare); "
                             "sequence: one scale for every frame (default frame)")
    parser.add_argument("--overwrite", action="store_true", help="recompute the cached maps")
    add_progress_argument(parser)
    return parser


def cli(argv: list[str] | None = None, prog: str = "python -m explain.saliency") -> int:
    """The command line: exit status 0, or 2 with a one-line error on stderr."""
    return run_cli(main, build_parser(prog), argv)


if __name__ == "__main__":
    exit_process(cli())
