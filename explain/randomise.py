"""Model-parameter randomisation for the saliency sanity checks (Adebayo et al., NeurIPS 2018; docs/design.md §7).

A trained network is cut into stages, from the pose heads down to its first
layer: the model protocol's ``randomisation_stages`` (AtLoc: heads,
attention or lstm where the network has one, fc, layer4 .. layer1, conv1).
A randomised copy re-initialises the named stages *as the network's own init
does*: a fresh network of the same family and configuration
(``PoseRegressor.fresh``, built under ``torch.manual_seed(seed)``: for AtLoc
the kaiming-normal convolutions and linears, zero biases, unit batch norms
with fresh running statistics that ``atloc train --pretrained off`` starts
from), and the stage's parameters and buffers are copied from it.
Everything else keeps the trained weights. ``cascade(k)`` is the top k
stages at once (heads, then heads and attention, ...), ``independent(k)`` the
k-th alone. torch's global random state is left as it was.
"""

from __future__ import annotations

import copy
import json
from collections import OrderedDict
from dataclasses import dataclass

import torch
from torch import nn

from atloc.errors import AtLocError

MODES = ("cascade", "independent")
#: The randomisations made by default: the cascade, which the sanity verdict reads (its last step is the network
#: that learnt nothing); ``--modes cascade independent`` adds one stage at a time, doubling the maps to make.
DEFAULT_MODES = ("cascade",)


def check_modes(modes: tuple[str, ...] | list[str] | None) -> tuple[str, ...]:
    """The randomisation modes asked for, in ``MODES`` order (default: the cascade), or a one-line error.

    Examples:
        >>> check_modes(None), check_modes(["independent", "cascade"])
        (('cascade',), ('cascade', 'independent'))
    """
    chosen = tuple(modes or DEFAULT_MODES)
    unknown = [m for m in chosen if m not in MODES]
    if unknown or not chosen:
        raise AtLocError(f"randomisation mode {unknown[0] if unknown else chosen!r}: must be one or more of "
                         f"{', '.join(MODES)}")
    return tuple(m for m in MODES if m in chosen)


@dataclass(frozen=True)
class Randomisation:
    """Which stages are re-initialised and from which seed: part of a randomised map's cache key.

    ``mode`` ``cascade``: the top ``depth`` stages; ``independent``: the ``depth``-th stage alone (1-based).
    """

    mode: str
    depth: int
    seed: int = 0

    def stages(self, names: list[str]) -> list[str]:
        """The stages of ``names`` (a model's, top down) this randomisation re-initialises."""
        if self.mode not in MODES:
            raise AtLocError(f"randomisation mode {self.mode!r} does not exist; modes: {', '.join(MODES)}")
        if not 1 <= self.depth <= len(names):
            raise AtLocError(f"randomisation depth {self.depth}: the model has stages 1..{len(names)} "
                             f"({', '.join(names)})")
        return names[:self.depth] if self.mode == "cascade" else [names[self.depth - 1]]

    def label(self, names: list[str]) -> str:
        """``cascade to layer3`` / ``layer3 alone``: what a figure or table calls it."""
        chosen = self.stages(names)
        return f"cascade to {chosen[-1]}" if self.mode == "cascade" else f"{chosen[0]} alone"


def model_stages(model: nn.Module) -> list[str]:
    """The stages of ``model``, top down (``PoseRegressor.randomisation_stages``): e.g. heads, attention, fc,
    layer4 .. layer1, conv1 for AtLoc."""
    return [stage for stage, _ in model.randomisation_stages()]


def stage_keys(model: nn.Module, stage: str) -> list[str]:
    """The state-dict keys (parameters and buffers) of one stage of ``model``."""
    modules = dict(model.randomisation_stages())[stage]
    wanted = tuple(f"{m}." for m in modules)
    return [k for k in model.state_dict() if k.startswith(wanted)]


def fresh_model(model: nn.Module, seed: int) -> nn.Module:
    """A network of ``model``'s family and configuration initialised as training from scratch does, from ``seed``
    (``PoseRegressor.fresh``: AtLoc's attention init, ``paper`` or ``identity``, is the model's own)."""
    return model.fresh(seed)


#: fresh states by (family, configuration, seed): building and initialising a ResNet34 costs more than the
#: saliency of a few frames, so each is made once (the two most recent kept)
_FRESH: OrderedDict[tuple, dict[str, torch.Tensor]] = OrderedDict()


def _fresh_state(model: nn.Module, seed: int) -> dict[str, torch.Tensor]:
    shapes = tuple((k, tuple(v.shape)) for k, v in model.state_dict().items())
    key = (json.dumps(model.architecture(), sort_keys=True), shapes, seed)
    if key not in _FRESH:
        _FRESH[key] = fresh_model(model, seed).state_dict()
        while len(_FRESH) > 2:
            _FRESH.popitem(last=False)
    return _FRESH[key]


def randomised_copy(model: nn.Module, randomisation: Randomisation) -> nn.Module:
    """A copy of ``model`` (eval mode) with the stages of ``randomisation`` re-initialised; ``model`` untouched."""
    names = model_stages(model)
    chosen = randomisation.stages(names)
    fresh = _fresh_state(model, randomisation.seed)
    out = copy.deepcopy(model)
    state = out.state_dict()  # views of the copy's tensors
    with torch.no_grad():
        for stage in chosen:
            for key in stage_keys(model, stage):
                state[key].copy_(fresh[key])
    return out.eval()


def randomisations(model: nn.Module, seed: int = 0) -> list[Randomisation]:
    """Every cascading randomisation (top down, the last is the fully random network) and every independent one."""
    n = len(model_stages(model))
    return [Randomisation(mode, depth, seed) for mode in MODES for depth in range(1, n + 1)]
