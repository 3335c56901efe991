"""MS-Transformer's checkpoints (``atloc.models.ms_transformer``): a state dict their ``main.py`` saved
(``torch.save(model.state_dict(), ...)``), read as data, its keys and shapes checked against the network its sizes
describe, and the network built from it.

``ms_transformer_config_from_state_dict`` reads every size but ``nhead`` off a state dict (the attention weights'
shapes do not depend on it; 8 in every released model); ``check_ms_transformer_state_dict`` names the keys that do
not fit; ``load_ms_transformer_state_dict`` reads a file with ``weights_only=True``; ``ms_transformer_from_checkpoint``
builds the network and loads the weights with ``strict=True``.
"""

from __future__ import annotations

import functools
import re
from pathlib import Path
from types import MappingProxyType
from typing import Mapping

import torch

from atloc.errors import AtLocError, CheckpointError
from atloc.models.ms_transformer import MSTransformer, MSTransformerConfig
from atloc.models.torch_file import read_torch_file
from atloc.models.uninitialised import without_weight_init

_LAYER = re.compile(r"^transformer_(t|rot)\.(encoder|decoder)\.layers\.(\d+)\.")


def ms_transformer_config_from_state_dict(state_dict: Mapping[str, torch.Tensor],
                                          nhead: int = 8) -> MSTransformerConfig:
    """Every size of the network a state dict holds (``nhead`` cannot be read off the weights: 8 as released).

    Raises CheckpointError, one line, when the keys are not an MS-Transformer's or a size cannot be read;
    whether every key fits is ``check_ms_transformer_state_dict``'s question.
    """
    keys = list(state_dict)
    if not any(k.startswith("transformer_t.") for k in keys) or "query_embed_t.weight" not in state_dict:
        seen = ", ".join(keys[:3]) or "none"
        raise CheckpointError("not an MS-Transformer checkpoint: no transformer_t.* or query_embed_t.weight "
                              f"(keys start {seen})")
    scenes, d = _shape(state_dict, "query_embed_t.weight", 2)
    ff = _shape(state_dict, "transformer_t.decoder.layers.0.linear1.weight", 2)[0]
    counts = {("t", "encoder"): 0, ("t", "decoder"): 0, ("rot", "encoder"): 0, ("rot", "decoder"): 0}
    for k in keys:
        m = _LAYER.match(k)
        if m:
            where = (m.group(1), m.group(2))
            counts[where] = max(counts[where], int(m.group(3)) + 1)
    if "regressor_head_t.fc_h.weight" in state_dict:
        variant = "ems"
    elif "regressor_head_t.0.fc_h.weight" in state_dict:
        variant = "ms"
    else:
        raise CheckpointError("MS-Transformer checkpoint without regressor_head_t.fc_h.weight (EMS) "
                              "or regressor_head_t.0.fc_h.weight (MS)")
    fc = state_dict.get("backbone.0.body._fc.weight")
    classes = int(fc.shape[0]) if isinstance(fc, torch.Tensor) and fc.ndim == 2 else 1000
    try:
        return MSTransformerConfig(variant=variant, num_scenes=scenes, hidden_dim=d, dim_feedforward=ff, nhead=nhead,
                                   num_t_encoder_layers=counts["t", "encoder"],
                                   num_t_decoder_layers=counts["t", "decoder"],
                                   num_rot_encoder_layers=counts["rot", "encoder"],
                                   num_rot_decoder_layers=counts["rot", "decoder"], backbone_classes=classes)
    except AtLocError as exc:
        raise CheckpointError(f"MS-Transformer checkpoint: sizes do not make a network: {exc}") from None


def _shape(state_dict: Mapping[str, torch.Tensor], key: str, ndim: int) -> tuple[int, ...]:
    value = state_dict.get(key)
    if not isinstance(value, torch.Tensor) or value.ndim != ndim:
        found = "missing" if value is None else f"shape {tuple(getattr(value, 'shape', ()))}"
        raise CheckpointError(f"MS-Transformer checkpoint: {key} is {found}, expected a {ndim}-d tensor")
    return tuple(int(n) for n in value.shape)


@functools.lru_cache(maxsize=8)
def expected_shapes(config: MSTransformerConfig) -> Mapping[str, tuple[int, ...]]:
    """key -> shape of ``MSTransformer(config).state_dict()``, built on the meta device (no memory, no init)."""
    with torch.device("meta"):
        model = MSTransformer(config)
    return MappingProxyType({k: tuple(v.shape) for k, v in model.state_dict().items()})


def check_ms_transformer_state_dict(state_dict: Mapping[str, torch.Tensor], config: MSTransformerConfig) -> None:
    """Raise CheckpointError (one line: the first few missing, unexpected and misshapen keys) unless the state
    dict's keys and shapes are exactly those of ``MSTransformer(config)``."""
    want = expected_shapes(config)
    missing = [k for k in want if k not in state_dict]
    extra = [k for k in state_dict if k not in want]
    shape = {k: tuple(getattr(v, "shape", ())) for k, v in state_dict.items()}
    wrong = [f"{k} {shape[k]} not {want[k]}" for k in want if k in shape and shape[k] != want[k]]
    problems = [f"{len(found)} {what} ({', '.join(found[:3])}{', ...' if len(found) > 3 else ''})"
                for what, found in (("missing", missing), ("unexpected", extra), ("misshapen", wrong)) if found]
    if problems:
        raise CheckpointError(f"keys do not fit an MS-Transformer ({config.variant}, {config.num_scenes} scenes): "
                              + "; ".join(problems))


def load_ms_transformer_state_dict(path: str | Path) -> dict[str, torch.Tensor]:
    """The state dict in a checkpoint their ``main.py`` saved (``torch.save(model.state_dict())``), a
    ``module.`` prefix removed, checked against the network its sizes describe.

    Read with ``weights_only=True`` (``atloc.models.release_checkpoint.read_torch_file``): a file whose pickle holds
    code is refused. Every failure is a one-line CheckpointError naming the file.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    raw = read_torch_file(path, "an MS-Transformer state dict")
    if isinstance(raw, dict) and "model_state_dict" in raw:  # the trainers of the AtLoc release and geomapnet
        raise CheckpointError(f"{path}: not an MS-Transformer checkpoint (a raw state dict): it holds "
                              f"{', '.join(sorted(map(str, raw))[:4])}, as the AtLoc release's and geomapnet's "
                              f"trainers save them; import it with --model of that family")
    if not isinstance(raw, dict) or not all(isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in raw.items()):
        raise CheckpointError(f"{path}: not a state dict (a dict of named tensors), got {type(raw).__name__}")
    state = dict(raw)
    if state and all(k.startswith("module.") for k in state):  # saved from DataParallel
        state = {k[len("module."):]: v for k, v in state.items()}
    try:
        check_ms_transformer_state_dict(state, ms_transformer_config_from_state_dict(state))
    except CheckpointError as exc:
        raise CheckpointError(f"{path}: {exc}") from None
    return state


def ms_transformer_from_checkpoint(path: str | Path, scene: int | None = None, nhead: int = 8) -> MSTransformer:
    """The network a checkpoint of theirs holds, its weights loaded, in eval mode (random init skipped)."""
    state = load_ms_transformer_state_dict(path)
    config = ms_transformer_config_from_state_dict(state, nhead=nhead)
    with without_weight_init():
        model = MSTransformer(config, scene=scene)
    model.load_state_dict(state, strict=True)
    return model.eval()
