"""Model-parameter randomisation for the saliency sanity checks (Adebayo et al., NeurIPS 2018; docs/design.md §7).

A trained AtLoc-family network is cut into stages, from the pose heads down
to conv1 (``STAGES``; a stage the model lacks, such as the attention block of
``atloc-basic``, is left out). A randomised copy re-initialises the named
stages *as the model's own init does*: a fresh network of the same family is
built with ``pretrained=False`` under ``torch.manual_seed(seed)`` (so its
kaiming-normal convolutions and linears, zero biases, unit batch norms with
fresh running statistics are exactly those ``atloc train --pretrained off``
starts from), and the stage's parameters and buffers are copied from it.
Everything else keeps the trained weights. ``cascade(k)`` is the top k
stages at once (heads, then heads and attention, ...), ``independent(k)`` the
k-th alone. torch's global random state is left as it was.
"""

from __future__ import annotations

import copy
import functools
from dataclasses import dataclass

import torch
from torch import nn

from atloc.errors import AtLocError
from atloc.models import ATTENTION_MODELS, build_model, model_name_of

#: The stages, top (the output) down, and the modules of each, named inside ``AtLoc`` (AtLoc+ nests them in
#: ``atlocplus``). ``attention`` and ``lstm`` exist in the models that have that block only.
STAGES: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("heads", ("fc_xyz", "fc_wpqr")),
    ("attention", ("att",)),
    ("lstm", ("lstm4dir",)),
    ("fc", ("feature_extractor.fc",)),
    ("layer4", ("feature_extractor.layer4",)),
    ("layer3", ("feature_extractor.layer3",)),
    ("layer2", ("feature_extractor.layer2",)),
    ("layer1", ("feature_extractor.layer1",)),
    ("conv1", ("feature_extractor.conv1", "feature_extractor.bn1")),
)
MODES = ("cascade", "independent")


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


def _prefix(model: nn.Module) -> str:
    return "atlocplus." if hasattr(model, "atlocplus") else ""


def model_stages(model: nn.Module) -> list[str]:
    """The ``STAGES`` this model has, top down: e.g. heads, attention, fc, layer4 .. layer1, conv1 for AtLoc."""
    names = {name for name, _ in model.named_modules()}
    prefix = _prefix(model)
    return [stage for stage, modules in STAGES if all(prefix + m in names for m in modules)]


def stage_keys(model: nn.Module, stage: str) -> list[str]:
    """The state-dict keys (parameters and buffers) of one stage of ``model``."""
    modules = dict(STAGES)[stage]
    prefix = _prefix(model)
    wanted = tuple(f"{prefix}{m}." for m in modules)
    return [k for k in model.state_dict() if k.startswith(wanted)]


def fresh_model(model: nn.Module, seed: int) -> nn.Module:
    """A network of ``model``'s family initialised as training from scratch does, from ``seed``.

    The attention block's init (``paper`` / ``identity``) is the model's own (``attention_init``).
    """
    return _fresh(*_family(model), seed)


def _family(model: nn.Module) -> tuple[str, str | None]:
    """(model name, attention init or None for a model without attention): what a fresh copy is built from."""
    name = model_name_of(model)
    return name, getattr(model, "atlocplus", model).attention_init if name in ATTENTION_MODELS else None


@functools.lru_cache(maxsize=2)
def _fresh_state(name: str, attention_init: str | None, seed: int) -> dict[str, torch.Tensor]:
    # building (and initialising) a ResNet34 costs more than the saliency of a few frames: once per seed
    return _fresh(name, attention_init, seed).state_dict()


def _fresh(name: str, attention_init: str | None, seed: int) -> nn.Module:
    kwargs = {"attention_init": attention_init} if attention_init is not None else {}
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return build_model(name, pretrained=False, **kwargs)


def randomised_copy(model: nn.Module, randomisation: Randomisation) -> nn.Module:
    """A copy of ``model`` (eval mode) with the stages of ``randomisation`` re-initialised; ``model`` untouched."""
    names = model_stages(model)
    chosen = randomisation.stages(names)
    fresh = _fresh_state(*_family(model), randomisation.seed)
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
