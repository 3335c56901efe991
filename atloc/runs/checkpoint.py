"""Run checkpoints: written atomically, readable with ``torch.load(weights_only=True)``.

A checkpoint holds only tensors, numbers, strings, lists and dicts, so it
loads without unpickling code. Key names extend the original release's
(``model_state_dict``, ``optim_state_dict``, ``criterion_state_dict``,
``epoch``), so ``atloc.models.load_original_checkpoint`` reads ours too.

Two kinds (``kind``):

- ``resume`` (``last.pt``): everything training needs to continue exactly:
  weights, loss weights, optimiser and scheduler state, RNG states, the best
  score so far. About 3x the weights (Adam keeps two moments per weight).
- ``inference`` (``best.pt``): what prediction needs: weights, loss weights,
  the run's config and normalisation statistics. About the size of the
  weights.
"""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import torch

from atloc.errors import CheckpointError
from atloc.fileio import atomic_path
from atloc.models.checkpoint import read_torch_file

FORMAT = "atloc-run-checkpoint/1"
#: What an inference checkpoint keeps of a resume checkpoint.
INFERENCE_KEYS = ("epoch", "model_name", "model_state_dict", "criterion_state_dict", "best_median_t_m", "config",
                  "stats")


def rng_state() -> dict:
    """Every RNG the training touches, as weights_only-loadable values."""
    np_state = np.random.get_state()
    state = {
        "torch": torch.get_rng_state(),
        "python": list(random.getstate()[1]) + [random.getstate()[2] or 0],
        "python_version": random.getstate()[0],
        "numpy": {"keys": torch.from_numpy(np_state[1].astype(np.int64)), "pos": int(np_state[2]),
                  "has_gauss": int(np_state[3]), "cached_gaussian": float(np_state[4])},
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    py = state["python"]
    random.setstate((state["python_version"], tuple(py[:-1]), py[-1] if py[-1] else None))
    n = state["numpy"]
    np.random.set_state(("MT19937", n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"],
                         n["cached_gaussian"]))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def save_checkpoint(path: Path, payload: dict) -> None:
    """Write ``payload`` to ``path`` through a temporary file and a rename: never a half-written file."""
    with atomic_path(path) as tmp:
        torch.save({"format": FORMAT, **payload}, tmp)


def inference_payload(payload: dict) -> dict:
    """The ``inference`` checkpoint of a ``resume`` payload: no optimiser, scheduler or RNG state."""
    return {**{k: payload[k] for k in INFERENCE_KEYS if k in payload}, "kind": "inference"}


def load_checkpoint(path: Path, model_name: str | None = None, for_resume: bool = False) -> dict:
    """Read a run checkpoint (weights_only). Raises CheckpointError naming the file.

    ``for_resume``: the checkpoint must carry the optimiser state (a ``resume`` checkpoint).
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint")
    ck = read_torch_file(path, "a checkpoint")
    if not isinstance(ck, dict) or ck.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not an atloc run checkpoint (format {FORMAT})")
    if model_name is not None and ck.get("model_name") != model_name:
        raise CheckpointError(f"{path}: holds a {ck.get('model_name')!r} model, the run trains {model_name!r}")
    missing = [k for k in ("epoch", "model_state_dict") if k not in ck]
    if missing:
        raise CheckpointError(f"{path}: checkpoint lacks {', '.join(missing)}")
    if for_resume and "optim_state_dict" not in ck:
        raise CheckpointError(f"{path}: an inference checkpoint (no optimiser state); resuming needs last.pt")
    return ck

