"""``build_model(name)``: every family this workbench builds, by name; what each name is; the sizes of a family's
layers without its weights."""

from __future__ import annotations

import functools
from contextlib import nullcontext

from torch import nn

from atloc.models.attention import ATTENTION_INITS
from atloc.models.atloc import AtLoc, AtLocPlus
from atloc.models.backbone import Pretrained
from atloc.models.ms_regressor import MSTransformerRegressor
from atloc.models.ms_transformer import MSTransformerConfig
from atloc.models.uninitialised import without_weight_init

#: name -> what it is (docs/design.md §2)
MODEL_NAMES: dict[str, str] = {
    "atloc": "ResNet34 + non-local self-attention (AtLoc)",
    "atloc-basic": "ResNet34 without attention (PoseNet+ / MapNet's PoseNet)",
    "atloc-lstm": "ResNet34 + four-directional LSTM (the paper's ablation)",
    "atloc-plus": "AtLoc applied per frame of a tuple, trained with temporal constraints (AtLoc+)",
    "posenet": "geomapnet's PoseNet (ResNet34, 2048-d feature, log-quaternion heads), imported (atloc import)",
    "mapnet": "geomapnet's MapNet / MapNet++: its PoseNet trained with relative-pose constraints, imported",
    "ms-transformer": "MS-Transformer (EfficientNet-B0, position and orientation transformers over its spatial "
                      "maps, scene queries, quaternion heads), imported",
}
#: The families this project trains (``atloc train --model``); the others are imported (``atloc import``).
TRAINABLE_MODELS = ("atloc", "atloc-basic", "atloc-lstm", "atloc-plus")


#: The models with an attention block (and so an ``attention_init``).
ATTENTION_MODELS = ("atloc", "atloc-plus")


def build_model(name: str, pretrained: Pretrained = "auto", dropout: float = 0.5,
                attention_init: str = "paper", init_weights: bool = True, architecture: dict | None = None) -> nn.Module:
    """Build one of ``MODEL_NAMES``.

    pretrained: ``"auto"`` loads ImageNet weights from the torch hub cache if
    present, otherwise random init with one warning; ``True`` requires the
    file; ``False`` never looks.
    attention_init: ``ATTENTION_INITS`` (``atloc``, ``atloc-plus``): ``"paper"``
    as the release, ``"identity"`` with the block's output projection zeroed.
    init_weights: False leaves the parameters uninitialised (``atloc.models.uninitialised``), for a
    model whose weights are loaded next (with ``pretrained=False``).
    architecture: an imported family's settings (``PoseRegressor.architecture()``, kept in its run's checkpoint:
    MS-Transformer's sizes and scene); None: the family's defaults.
    """
    if not init_weights and pretrained is not False:
        raise ValueError("init_weights=False is for weights loaded after building: pass pretrained=False")
    with nullcontext() if init_weights else without_weight_init():
        return _build(name, pretrained, dropout, attention_init, architecture or {})


def _build(name: str, pretrained: Pretrained, dropout: float, attention_init: str, architecture: dict) -> nn.Module:
    if attention_init not in ATTENTION_INITS:
        raise ValueError(f"unknown attention_init {attention_init!r}; valid: {', '.join(ATTENTION_INITS)}")
    if attention_init != "paper" and name not in ATTENTION_MODELS:
        raise ValueError(f"attention_init {attention_init!r} applies to {', '.join(ATTENTION_MODELS)} only, "
                         f"not {name!r}")
    if name == "atloc":
        return AtLoc("attention", pretrained, dropout, attention_init=attention_init)
    if name == "atloc-basic":
        return AtLoc("none", pretrained, dropout)
    if name == "atloc-lstm":
        return AtLoc("lstm", pretrained, dropout)
    if name == "atloc-plus":
        return AtLocPlus(pretrained, dropout, attention_init=attention_init)
    if name in ("posenet", "mapnet"):
        # geomapnet's PoseNet is this network key for key (models/posenet.py: ResNet34, avgpool -> 512 -> 2048,
        # ReLU, dropout, fc_xyz, fc_wpqr; kaiming init of the new layers); MapNet predicts each frame with it
        return AtLoc("none", pretrained, dropout, family=name)
    if name == "ms-transformer":
        # its backbone's ImageNet weights are the original's own file (not here): built at random init
        settings = {k: v for k, v in architecture.items() if k not in ("family", "scene")}
        return MSTransformerRegressor(MSTransformerConfig(**settings), scene=int(architecture.get("scene", 0)))
    raise ValueError(f"unknown model {name!r}; valid: {', '.join(MODEL_NAMES)}")


def model_name_of(model: nn.Module) -> str:
    """The ``MODEL_NAMES`` key a built model answers to (its ``family``)."""
    family = getattr(model, "family", None)
    if family not in MODEL_NAMES:
        raise TypeError(f"not a network of this workbench: {type(model).__name__}")
    return family


@functools.lru_cache(maxsize=64)
def _layer_sizes(name: str, height: int, width: int) -> tuple[tuple[str, tuple[int, int]], ...]:
    return tuple(build_model(name, pretrained=False, init_weights=False).layer_sizes(height, width).items())


def family_layer_sizes(name: str, height: int, width: int) -> dict[str, tuple[int, int]]:
    """``PoseRegressor.layer_sizes`` of a family without its weights (a run opened without its model)."""
    return dict(_layer_sizes(name, height, width))
