"""Loading checkpoints written by the original AtLoc release.

The original ``train.py`` saved ``{"epoch", "model_state_dict",
"optim_state_dict", "criterion_state_dict"}`` with ``torch.save``. Our
models keep its key names, so ``model_state_dict`` loads directly with
``load_state_dict``; a ``module.`` prefix left by DataParallel is removed.
Files are read with ``weights_only=True``: a checkpoint is data, not code.
"""

from __future__ import annotations

import pickle
import re
import warnings
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import torch
from torch import nn

from atloc.errors import CheckpointError, first_line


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


def read_torch_file(path: Path, what: str = "a torch checkpoint", mmap: bool = False) -> object:
    """``torch.load`` on the CPU with ``weights_only=True``: a checkpoint is data, not code.

    ``mmap``: map the file's tensors instead of reading them (copy-on-write; the zip format torch.save
    writes since torch 1.6; an older file is read whole), so tensors never touched are never read: the
    optimiser state of a ``last.pt`` opened for its weights.

    A file whose pickle refers to code (a class, a function such as
    ``os.system``) is refused before anything in it runs: CheckpointError
    ``<path>: not loaded: holds Python objects beyond tensors (<the global>)``;
    never torch's hint to retry with ``weights_only=False``. Any other
    failure becomes ``<path>: cannot read as <what> (<first line of the cause>)``.
    """
    try:
        with warnings.catch_warnings():  # a foreign pickle's protocol warning: the error below says it all
            warnings.filterwarnings("ignore", message="Detected pickle protocol")
            return torch.load(path, map_location="cpu", weights_only=True, mmap=mmap and zipfile.is_zipfile(path))
    except pickle.UnpicklingError as exc:
        text = str(exc)
        if "Unsupported operand" in text:  # not a pickle torch.save wrote (raw pickle, other bytes)
            raise CheckpointError(f"{path}: cannot read as {what} (not a file torch.save wrote)") from None
        if "Weights only load failed" in text:
            found = re.search(r"(?:unsupported|Unsupported) (?:GLOBAL|global:?) ?(?:GLOBAL )?([\w.]+)", text)
            detail = f" ({found.group(1)})" if found else ""
            raise CheckpointError(f"{path}: not loaded: holds Python objects beyond tensors{detail}") from None
        raise CheckpointError(f"{path}: cannot read as {what} ({first_line(exc)})") from None
    except Exception as exc:
        # torch.save writes a zip (a pickle in older releases); other bytes fail with KeyError(101), EOFError...
        cause = first_line(exc) if zipfile.is_zipfile(path) else "not a file torch.save wrote"
        raise CheckpointError(f"{path}: cannot read as {what} ({cause})") from None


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
    from atloc.models import build_model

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
