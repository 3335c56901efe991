"""Loading checkpoints written by the original AtLoc release.

The original ``train.py`` saved ``{"epoch", "model_state_dict",
"optim_state_dict", "criterion_state_dict"}`` with ``torch.save``. Our
models keep its key names, so ``model_state_dict`` loads directly with
``load_state_dict``; a ``module.`` prefix left by DataParallel is removed.
Files are read with ``weights_only=True`` (``atloc.models.torch_file``): a checkpoint is data, not code.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import torch
from torch import nn

from atloc.errors import CheckpointError
from atloc.models.build import build_model
from atloc.models.torch_file import read_torch_file


@dataclass
class OriginalCheckpoint:
    model: nn.Module
    name: str
    epoch: int | None
    #: the loss weights (``sax``, ``saq`` and for AtLoc+ ``srx``, ``srq``) as floats
    criterion: dict[str, float] = field(default_factory=dict)
    #: the wrapper the release trained ``model`` in when it is not ``name`` itself: ``atloc-plus`` for an AtLoc+
    #: around the LSTM variant (``PLUS_LSTM``), else None
    trained_as: str | None = None


#: The prefix of an AtLoc+ checkpoint around the LSTM variant (``--model AtLocPlus --lstm True``, which the
#: release allows). This project's AtLoc+ wraps the attention model only; at test time AtLoc+ predicts each
#: frame with the network it wraps (the release's eval.py keeps the middle frame of each tuple), so such a
#: checkpoint loads as that network, ``atloc-lstm``.
PLUS_LSTM = "atlocplus.lstm4dir."


def infer_model_name(state_dict: dict) -> str:
    """Which variant a state dict belongs to, from its key names."""
    keys = list(state_dict)
    if any(k.startswith("atlocplus.") for k in keys):
        return "atloc-plus"
    if any(k.startswith("lstm4dir.") for k in keys):
        return "atloc-lstm"
    if any(k.startswith("att.") for k in keys):
        return "atloc"
    if any(k.startswith("feature_extractor.") for k in keys):
        return "atloc-basic"
    raise CheckpointError("no AtLoc weights (expected keys feature_extractor.*, att.*, fc_xyz.*, ...)")


def _strip_prefix(state: dict, prefix: str = "module.") -> dict:
    if state and all(k.startswith(prefix) for k in state):
        return {k[len(prefix):]: v for k, v in state.items()}
    return state


def load_original_checkpoint(path: str | Path, name: str | None = None,
                             attention_init: str = "paper") -> OriginalCheckpoint:
    """Build the model a checkpoint of the original release holds and load its weights.

    name: the expected model (``MODEL_NAMES``); by default inferred from the keys. An AtLoc+ around the LSTM
    variant loads as ``atloc-lstm`` (``PLUS_LSTM``), and answers to ``atloc-plus`` too.
    attention_init: how the run that wrote the weights started its attention
    (``ATTENTION_INITS``); the weights replace the init, so this only records
    it on the model (``model.attention_init``) and is checked against the model.
    Raises CheckpointError naming the file when it is unreadable, holds no
    ``model_state_dict`` or does not fit the model.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    raw = read_torch_file(path)
    if not isinstance(raw, dict) or "model_state_dict" not in raw:
        raise CheckpointError(f"{path}: no 'model_state_dict' in the checkpoint")
    state = _strip_prefix(raw["model_state_dict"])
    try:
        found = infer_model_name(state)
    except CheckpointError as exc:
        raise CheckpointError(f"{path}: {exc}") from None
    trained_as = None
    if found == "atloc-plus" and any(k.startswith(PLUS_LSTM) for k in state):
        state, found, trained_as = _strip_prefix(state, "atlocplus."), "atloc-lstm", "atloc-plus"
    if name is not None and name not in (found, trained_as):
        held = f"{found!r} model" + (f" (trained inside {trained_as})" if trained_as else "")
        raise CheckpointError(f"{path}: holds a {held}, not {name!r}")
    try:
        model = build_model(found, pretrained=False, attention_init=attention_init)
    except ValueError as exc:
        raise CheckpointError(f"{path}: {exc}") from None
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        detail = " ".join(str(exc).split())[:300]
        raise CheckpointError(f"{path}: weights do not fit {found!r}: {detail}") from None
    criterion = {k: float(v.reshape(-1)[0]) for k, v in _strip_prefix(raw.get("criterion_state_dict") or {}).items()
                 if isinstance(v, torch.Tensor) and v.numel() == 1}
    epoch = raw.get("epoch")
    return OriginalCheckpoint(model, found, int(epoch) if epoch is not None else None, criterion, trained_as)
