"""captum's perturbation metrics of a saliency map, per frame: ``infidelity`` and ``sensitivity_max``.

``infidelity``: the map as the method gives it, |.| maximised over the channels and normalised, broadcast over
the channels; perturbation I ~ N(0, ``INFIDELITY_SIGMA``^2) per input value, ``normalize=True`` (the map scaled
by its best factor). ``sensitivity_max``: the largest relative change of the normalised map over inputs perturbed
uniformly within ``SENSITIVITY_RADIUS`` per value (captum's default perturbation). Each over ``samples``
perturbations seeded per frame (``explain.method_options.torch_seed``, streams 0 and 1).
"""

from __future__ import annotations

import captum.metrics
import numpy as np
import torch
from torch import nn

from explain.method_options import MethodOptions, seeded, torch_seed
from explain.saliency_methods import SaliencyMethod
from explain.saliency_targets import target_values

INFIDELITY_SIGMA = 0.1  # normalised input units: about 2.5% of a channel's range for a std of a quarter of it
SENSITIVITY_RADIUS = 0.02  # captum's default L-infinity radius, normalised input units
PERTURB_SAMPLES = 4


def infidelity_scores(model: nn.Module, x: torch.Tensor, maps: torch.Tensor, target: str, truth: torch.Tensor | None,
                      rows: np.ndarray, seed: int, samples: int = PERTURB_SAMPLES,
                      sigma: float = INFIDELITY_SIGMA) -> np.ndarray:
    """captum's infidelity of each frame's map (B, S, S), broadcast over the channels, against perturbations
    I ~ N(0, sigma^2) of x (B, C, S, S), ``normalize=True``; seeded per frame. -> (B,) float64."""
    def forward(inp: torch.Tensor, truth_rows: torch.Tensor | None) -> torch.Tensor:
        return target_values(model(inp.contiguous(memory_format=torch.channels_last)), target, truth_rows)

    def perturb(inp: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        noise = torch.randn_like(inp) * sigma
        return noise, inp - noise

    model.eval()
    out = []
    with torch.no_grad():
        for i, row in enumerate(rows):
            attr = maps[i:i + 1, None].expand_as(x[i:i + 1]).float()
            with seeded(torch_seed(seed, row, 0), x.device):
                out.append(float(captum.metrics.infidelity(
                    forward, perturb, x[i:i + 1], attr, n_perturb_samples=samples,
                    additional_forward_args=(None if truth is None else truth[i:i + 1],), normalize=True)))
    return np.array(out)


def sensitivity_scores(model: nn.Module, x: torch.Tensor, method: SaliencyMethod, target: str,
                       truth: torch.Tensor | None,
                       rows: np.ndarray, seed: int, options: MethodOptions = MethodOptions(),
                       samples: int = PERTURB_SAMPLES, radius: float = SENSITIVITY_RADIUS) -> np.ndarray:
    """captum's sensitivity_max of the method's normalised map (``SaliencyMethod.maps``, of its ``attribute``) for
    each frame of x (B, C, S, S):
    the largest |map(x + d) - map(x)| / |map(x)| (Frobenius) over d uniform in [-radius, radius]; seeded per frame.
    -> (B,) float64."""
    row = 0

    def explain(inp: torch.Tensor | tuple, additional_forward_args: tuple) -> tuple[torch.Tensor]:
        # captum passes the inputs as a tuple and iterates over what this returns: a tuple of explanations. Every
        # perturbed copy is the frame's: its map draws the frame's own SmoothGrad noise, so only the perturbation
        # differs between the map of x and of x + d
        inp = inp[0] if isinstance(inp, tuple) else inp
        return (method.maps(model, inp, target, additional_forward_args[0], options, rows=np.full(len(inp), row)),)

    out = []
    for i, row in enumerate(rows):
        with seeded(torch_seed(seed, row, 1), x.device):
            out.append(float(captum.metrics.sensitivity_max(
                explain, x[i:i + 1], perturb_radius=radius, n_perturb_samples=samples,
                additional_forward_args=(None if truth is None else truth[i:i + 1],))))
    return np.array(out)
