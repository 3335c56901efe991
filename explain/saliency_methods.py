"""The saliency methods, one class each with ``attribute()`` (captum's habit), and the one registry to choose from.

Methods (``SALIENCY_METHODS``, name -> class; ``saliency_method(name)`` gives one):

- ``gradxinput`` (``GradientXInput``): the paper's map, |dy/dx * x| maximised
  over the colour channels (x the normalised input), in one batched backward pass;
- ``saliency`` (``Gradient``): captum's Saliency, the signed gradient;
- ``integrated_gradients`` (``IntegratedGradients``): captum's, zero baseline
  in normalised units (every pixel the training images' per-channel mean
  colour, not a mean image), its steps in passes of ``pass_images`` images, a
  frame's steps in one captum call; each frame's completeness, the
  attributions' sum minus F(x) - F(0), kept beside its map (``completeness``);
- ``smoothgrad`` (``SmoothGrad``): captum's NoiseTunnel over Saliency, its noise
  seeded per frame by ``MethodOptions.seed`` and the frame's row in its
  sequence (``explain.method_options.torch_seed``: the same frame and seed
  give the same map in any batch, two frames other noise);
- ``gradcam`` (``GradCam``): captum's LayerGradCam upsampled to the input, on
  the layer ``explain.gradcam_layer.gradcam_layer`` picks for the crop;
- ``release`` (``Release``): the original AtLoc release's map (its
  ``tools/saliency_map.py``): the gradient of the mean of the six normalised
  outputs (``pose.mean()``) times the normalised input, |.| maximised over the
  channels, min-max normalised per frame. Its target is fixed
  (``RELEASE_TARGET``); another target is an error rather than silently
  ignored, so a map is never filed under a target it was not computed for.

Every map is (N, S, S) in [0, 1], divided by its frame's maximum (``release``:
min-max, as the release, so its minimum is 0). What a caller asks of a method
is the class's: its name, whether it is cheap, has a sign, takes a target,
runs on a layer, keeps its completeness; its label, caption and cache-key
options; its maps from its attributions and back. Nothing outside this
module compares a method's name: the flags stay strings, and the registry
turns them into objects at the edge.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np
import torch
from torch import nn

from atloc.errors import AtLocError
from atloc.runs import Run
from explain.gradcam_layer import CamLayer, gradcam_layer
from explain.map_normalisation import min_max_maps, normalise_maps, signed_maps
from explain.method_options import SMOOTHGRAD_STREAM, MethodOptions, pass_images, seeded, torch_seed
from explain.saliency_targets import RELEASE_TARGET, check_target, target_values

Rows = np.ndarray | list[int] | None


def captum_attr():
    """``captum.attr``, imported when a method first needs it: 0.55 s on top of what the saliency modules import
    (scripts/import_costs.py), which gradient x input, the default, and the readers of cached maps never need."""
    import captum.attr

    return captum.attr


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


@dataclass(frozen=True)
class SaliencyMethod:
    """One saliency method. ``attribute`` gives its attributions; the class attributes say what callers ask of it.

    Subclasses set ``name`` and implement ``_attribute``; the instances hold nothing (two are equal when their
    classes are), the settings being ``MethodOptions``.
    """

    #: the name the flags, files and cache keys use
    name: ClassVar[str] = ""
    #: cheap enough for a whole sequence in the demo; the others run on request
    cheap: ClassVar[bool] = False
    #: its attributions have a sign: its signed map (the channel sum) exists beside the absolute one
    signed: ClassVar[bool] = False
    #: a target of its own (``release``'s), which it refuses to change; None: it takes one of ``TARGETS``
    fixed_target: ClassVar[str | None] = None
    #: runs on one of the network's spatial layers (``layer``)
    uses_layer: ClassVar[bool] = False
    #: keeps each frame's completeness beside its map (``frame_arrays``)
    keeps_completeness: ClassVar[bool] = False

    @property
    def takes_target(self) -> bool:
        """Whether a user chooses its target (every method but the release's)."""
        return self.fixed_target is None

    def check_target(self, target: str | None) -> str:
        """The target this method computes for ``target`` (None: its default), or a one-line error."""
        return check_target(target)

    def attribute(self, model: nn.Module, images: torch.Tensor, target: str | None = None,
                  truth: torch.Tensor | None = None, options: MethodOptions = MethodOptions(),
                  rows: Rows = None) -> torch.Tensor:
        """The attributions of ``target`` before any |.| over channels: images (B, 3, H, W) normalised ->
        (B, 3, H, W), signed for a ``signed`` method, non-negative otherwise; Grad-CAM's is (B, 1, H, W).

        ``truth`` (B, 6): normalised ground truth, needed by ``pose_error``. ``rows`` (B,): each image's row in
        its sequence, which seeds SmoothGrad's noise (None: copies of one frame, all drawing row 0's). The model
        runs in eval mode with its weights frozen; its weights keep requiring gradients afterwards.
        """
        target = self.check_target(target)  # before any work
        model.eval()
        x = images.detach().float().clone().requires_grad_(True)

        def forward(inp: torch.Tensor, truth_rows: torch.Tensor | None = None) -> torch.Tensor:
            return target_values(model(inp), target, truth_rows)

        with torch.enable_grad(), frozen_weights(model):
            attr = self._attribute(model, forward, x, truth, options, rows)
        return attr.detach()

    def _attribute(self, model: nn.Module, forward: Callable, x: torch.Tensor, truth: torch.Tensor | None,
                   options: MethodOptions, rows: Rows) -> torch.Tensor:
        raise NotImplementedError

    def maps(self, model: nn.Module, images: torch.Tensor, target: str | None = None,
             truth: torch.Tensor | None = None, options: MethodOptions = MethodOptions(),
             rows: Rows = None) -> torch.Tensor:
        """The absolute maps of ``attribute``: (B, 3, H, W) -> (B, H, W) in [0, 1]."""
        return self.absolute_maps(self.attribute(model, images, target, truth, options, rows))

    def absolute_maps(self, attr: torch.Tensor) -> torch.Tensor:
        """(B, C, H, W) attributions -> (B, H, W) in [0, 1]: |.| maximised over channels, normalised per frame."""
        return normalise_maps(attr.abs().amax(dim=1))

    def signed_maps(self, attr: torch.Tensor) -> torch.Tensor | None:
        """(B, C, H, W) -> (B, H, W) in [-1, 1] (``signed_maps``) for a method with a sign, else None."""
        return signed_maps(attr) if self.signed else None

    def raw_maps(self, maps: np.ndarray, raw_min: np.ndarray, raw_max: np.ndarray) -> np.ndarray:
        """Stored maps (N, S, S) back in the method's units, given each frame's least and largest |attribution|
        (N,): the inverse of ``absolute_maps``."""
        return (maps * raw_max[:, None, None]).astype(np.float32)

    def frame_arrays(self, model: nn.Module, x: torch.Tensor, attr: torch.Tensor, target: str,
                     truth: torch.Tensor | None) -> dict[str, torch.Tensor]:
        """Per-frame arrays the method keeps beside its maps (name -> (B,)); none but integrated gradients'."""
        return {}

    def layer(self, source: nn.Module | Run, crop: int) -> CamLayer | None:
        """The spatial layer the method runs on at this crop (``uses_layer``), else None."""
        return None

    def label(self, source: nn.Module | Run, crop: int) -> str:
        """The method as output folders name it (``gradcam@layer2`` for Grad-CAM at this crop)."""
        return self.name

    def caption(self, target: str | None, source: nn.Module | Run, crop: int,
                options: MethodOptions = MethodOptions()) -> str:
        """``gradxinput of t_norm``; what captions and the printed line say a map is."""
        return f"{self.name} of {self.check_target(target)}"

    def key_options(self, options: MethodOptions, source: nn.Module | Run, crop: int) -> dict:
        """What the method's maps depend on beyond method and target, for the cache key; nothing by default."""
        return {}

    def metadata(self, source: nn.Module | Run, crop: int) -> dict:
        """What ``saliency.json`` records of the method beyond its name and options."""
        return {}


class _CostlyMethod(SaliencyMethod):
    """A method whose maps depend on ``MethodOptions`` (steps, samples, noise, seed): all of them in its key."""

    def key_options(self, options: MethodOptions, source: nn.Module | Run, crop: int) -> dict:
        # the pass size changes speed and memory, not the maps (float rounding, far below the fp16 they are stored in)
        return vars(replace(options, internal_batch_size=None))


class GradientXInput(SaliencyMethod):
    """The paper's map: the gradient of the target times the input, one batched backward pass."""

    name = "gradxinput"
    cheap = True
    signed = True

    def _attribute(self, model, forward, x, truth, options, rows):
        (grad,) = torch.autograd.grad(forward(x, truth).sum(), x)
        return grad * x


class Gradient(SaliencyMethod):
    """captum's Saliency: the signed gradient of the target."""

    name = "saliency"
    cheap = True
    signed = True

    def _attribute(self, model, forward, x, truth, options, rows):
        return captum_attr().Saliency(forward).attribute(x, abs=False, additional_forward_args=(truth,))


@torch.no_grad()
def completeness(model: nn.Module, x: torch.Tensor, attr: torch.Tensor, target: str,
                 truth: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Integrated gradients' completeness of each frame, against the zero baseline: (F(x) - F(0), the sum of the
    attributions (B, 3, H, W) minus it), each (B,) float64. F is the target of the model's output."""
    model.eval()
    gap = (target_values(model(x.float()), target, truth) -
           target_values(model(torch.zeros_like(x, dtype=torch.float32)), target, truth)).double()
    return gap, attr.double().flatten(1).sum(dim=1) - gap


class IntegratedGradients(_CostlyMethod):
    """captum's IntegratedGradients (zero baseline, ``options.ig_steps`` steps, Gauss-Legendre), its
    forward+backward passes of ``pass_images`` images each.

    captum runs ``internal_batch_size // frames`` steps of every frame of a call in one pass (at least one), so
    one call over a whole batch makes passes of ``internal_batch_size`` images or more (64, 4 frames of 256x256:
    3.7 GB resident; 100 frames: passes of 100 images). So each call here gets as many frames as fill one pass
    with all their steps (``pass // steps``, at least one), and a frame with more steps than a pass takes its
    steps a pass at a time: no pass holds more than ``pass_images`` images and, for the default 32 steps, each
    holds exactly that many (16 of 256x256: two passes a frame; 8 frames of 64x64 in one). The terms summed are
    the same, so the maps are captum's plain call's to float rounding, whatever the batch a frame came in.
    """

    name = "integrated_gradients"
    signed = True
    keeps_completeness = True

    def _attribute(self, model, forward, x, truth, options, rows):
        per_pass = pass_images(options, *x.shape[-2:])
        frames_per_call = max(1, per_pass // options.ig_steps)
        explainer = captum_attr().IntegratedGradients(forward)
        parts = []
        for start in range(0, len(x), frames_per_call):
            frames = x[start:start + frames_per_call].detach()
            truth_rows = None if truth is None else truth[start:start + frames_per_call]
            parts.append(explainer.attribute(frames, baselines=torch.zeros_like(frames), n_steps=options.ig_steps,
                                             internal_batch_size=per_pass, additional_forward_args=(truth_rows,)))
        return torch.cat(parts)

    def frame_arrays(self, model, x, attr, target, truth):
        """``ig_gap``, the target's change from the baseline to the frame, F(x) - F(0), and ``ig_delta``, the
        attributions' sum minus that change (captum's convergence delta: 0 for an exact integral)."""
        gap, delta = completeness(model, x, attr, target, truth)
        return {"ig_gap": gap, "ig_delta": delta}


class SmoothGrad(_CostlyMethod):
    """captum's NoiseTunnel over Saliency: the mean of |gradient| over noisy copies, seeded per frame by its row.

    One frame at a time with its noise seeded by (seed, its row): a frame's map depends on the frame, its row and
    the seed alone (not on the batch it came in, nor on torch's global random state, which is left as it was), and
    each frame has noise of its own, so the noise left in the maps differs from frame to frame.
    """

    name = "smoothgrad"

    def _attribute(self, model, forward, x, truth, options, rows):
        rows = np.zeros(len(x), np.int64) if rows is None else np.asarray(rows, np.int64).reshape(-1)
        if len(rows) != len(x):
            raise AtLocError(f"SmoothGrad: {len(rows)} rows for {len(x)} images")
        ca = captum_attr()
        tunnel = ca.NoiseTunnel(ca.Saliency(forward))
        maps = []
        for i in range(len(x)):
            with seeded(torch_seed(options.seed, int(rows[i]), SMOOTHGRAD_STREAM), x.device):
                maps.append(tunnel.attribute(
                    x[i:i + 1].detach(), nt_type="smoothgrad", nt_samples=options.smoothgrad_samples,
                    nt_samples_batch_size=min(options.smoothgrad_samples, pass_images(options, *x.shape[-2:])),
                    stdevs=options.smoothgrad_stdev, abs=True,
                    additional_forward_args=(None if truth is None else truth[i:i + 1],)))
        return torch.cat(maps)

    def caption(self, target, source, crop, options=MethodOptions()):
        return super().caption(target, source, crop, options) + f", seed {options.seed}"


class GradCam(SaliencyMethod):
    """captum's LayerGradCam on the layer ``gradcam_layer`` picks, upsampled bilinearly to the input."""

    name = "gradcam"
    cheap = True
    uses_layer = True

    def _attribute(self, model, forward, x, truth, options, rows):
        ca = captum_attr()
        layer = gradcam_layer(model, *x.shape[-2:])
        cam = ca.LayerGradCam(forward, model.spatial_layers()[layer.name])
        coarse = cam.attribute(x, additional_forward_args=(truth,), relu_attributions=True)
        return ca.LayerAttribution.interpolate(coarse, tuple(x.shape[-2:]), "bilinear").clamp_min(0)

    def layer(self, source, crop):
        return gradcam_layer(source, crop, crop)

    def label(self, source, crop):
        return f"{self.name}@{self.layer(source, crop).name}"

    def caption(self, target, source, crop, options=MethodOptions()):
        return super().caption(target, source, crop, options) + f" on {self.layer(source, crop).describe()}"

    def key_options(self, options, source, crop):
        return {"layer": self.layer(source, crop).name}

    def metadata(self, source, crop):
        layer = self.layer(source, crop)
        return {"gradcam_layer": {"name": layer.name, "size": list(layer.size), "fallback": layer.fallback}}


class Release(SaliencyMethod):
    """The original release's map: |d mean(outputs) / dx * x|, max over channels, min-max per frame.

    The release ran pose.mean().backward() one frame at a time. Here each frame's scalar is the mean of its own six
    outputs and captum's InputXGradient differentiates their sum over the batch, so frame b's gradient comes from b's
    outputs alone (the model mixes no frames in eval mode): the per-frame map, batched.
    """

    name = "release"
    cheap = True
    fixed_target = RELEASE_TARGET

    def check_target(self, target):
        if target not in (None, RELEASE_TARGET):
            raise AtLocError(f"method release has a fixed target, the mean of the six outputs ({RELEASE_TARGET}, "
                             f"the release's pose.mean()); leave out target {target!r}")
        return RELEASE_TARGET

    def _attribute(self, model, forward, x, truth, options, rows):
        return captum_attr().InputXGradient(forward).attribute(x, additional_forward_args=(truth,))

    def absolute_maps(self, attr):
        return min_max_maps(attr.abs().amax(dim=1))

    def raw_maps(self, maps, raw_min, raw_max):
        return (maps * (raw_max - raw_min)[:, None, None] + raw_min[:, None, None]).astype(np.float32)

    def caption(self, target, source, crop, options=MethodOptions()):
        return super().caption(target, source, crop, options) + ", min-max per frame"


# ------------------------------------------------------------------------------------------------- the registry

#: Every method by name, in the order the flags' help and the app list them: the one place methods are chosen from.
SALIENCY_METHODS: dict[str, type[SaliencyMethod]] = {
    cls.name: cls for cls in (GradientXInput, Gradient, IntegratedGradients, SmoothGrad, GradCam, Release)}
METHODS = tuple(SALIENCY_METHODS)
#: The methods cheap enough for a whole sequence in the demo; the others run on request.
CHEAP_METHODS = tuple(name for name, cls in SALIENCY_METHODS.items() if cls.cheap)
#: The methods whose attributions have a sign (the gradient, gradient x input, integrated gradients): their signed
#: map is the sum over the colour channels. The others are non-negative by construction (Grad-CAM's ReLU,
#: SmoothGrad's |.| of each noisy sample, the release's |.|), so only their absolute map exists.
SIGNED_METHODS = tuple(name for name, cls in SALIENCY_METHODS.items() if cls.signed)


def saliency_method(method: str | SaliencyMethod) -> SaliencyMethod:
    """The method named ``method`` (a method given is returned as it is), or a one-line error naming the methods.

    Examples:
        >>> saliency_method("gradcam").uses_layer, saliency_method("release").fixed_target
        (True, 'output_mean')
        >>> saliency_method("saliency") == saliency_method("saliency") != saliency_method("gradxinput")
        True
    """
    if isinstance(method, SaliencyMethod):
        return method
    if method not in SALIENCY_METHODS:
        raise AtLocError(f"method {method!r} does not exist; methods: {', '.join(METHODS)}")
    return SALIENCY_METHODS[method]()


# ------------------------------------------------------------------------- by name, for the callers that hold one


def check_choice(method: str | SaliencyMethod, target: str | None) -> str:
    """The target ``method`` computes, or a one-line error: ``release`` has its own (``RELEASE_TARGET``) and
    refuses any other; the others take one of ``TARGETS``, ``DEFAULT_TARGET`` when None."""
    return saliency_method(method).check_target(target)


def method_caption(method: str | SaliencyMethod, target: str | None, source: nn.Module | Run, crop: int,
                   options: MethodOptions = MethodOptions()) -> str:
    """``gradxinput of t_norm``; Grad-CAM names its layer (``gradcam of t_norm on layer2 (8x8)``), SmoothGrad
    its seed, the release's map its normalisation: what captions and the printed line say a map is."""
    return saliency_method(method).caption(target, source, crop, options)


def attributions(model: nn.Module, images: torch.Tensor, method: str | SaliencyMethod, target: str | None,
                 truth: torch.Tensor | None = None, options: MethodOptions = MethodOptions(),
                 rows: Rows = None) -> torch.Tensor:
    """``saliency_method(method).attribute(...)``: (B, 3, H, W) -> (B, 3, H, W) (Grad-CAM's (B, 1, H, W))."""
    return saliency_method(method).attribute(model, images, target, truth, options, rows)



def saliency_maps(model: nn.Module, images: torch.Tensor, method: str | SaliencyMethod, target: str | None,
                  truth: torch.Tensor | None = None, options: MethodOptions = MethodOptions(),
                  rows: Rows = None) -> torch.Tensor:
    """Saliency of ``target`` for a batch of normalised images (B, 3, H, W) -> (B, H, W) in [0, 1].

    ``target`` None: the method's default (``release``'s own, t_norm for the others). Each frame divided by its
    maximum; ``release`` min-max. ``truth`` and ``rows`` as ``SaliencyMethod.attribute``.
    """
    return saliency_method(method).maps(model, images, target, truth, options, rows)


def raw_saliency_maps(model: nn.Module, images: torch.Tensor, method: str | SaliencyMethod, target: str | None,
                      truth: torch.Tensor | None = None, options: MethodOptions = MethodOptions(),
                      rows: Rows = None) -> torch.Tensor:
    """``saliency_maps`` before the per-frame normalisation: (B, H, W), non-negative, in the method's own units
    (so a test can see the scale, which the normalisation removes)."""
    return saliency_method(method).attribute(model, images, target, truth, options, rows).abs().amax(dim=1)
