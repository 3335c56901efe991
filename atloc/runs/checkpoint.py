"""Run checkpoints: written atomically, readable with ``torch.load(weights_only=True)``.

A checkpoint holds only tensors, numbers, strings, lists and dicts, so it
loads without unpickling code. Key names extend the original release's
(``model_state_dict``, ``optim_state_dict``, ``criterion_state_dict``,
``epoch``), so ``atloc.models.load_original_checkpoint`` reads ours too.

Two kinds (``kind``):

- ``resume`` (``last.pt``): everything training needs to continue exactly:
  weights, loss weights, optimiser and scheduler state, the best score so
  far (the random generators are reseeded every epoch, so none is kept). About 3x the weights (Adam keeps two moments per weight).
- ``inference`` (``best.pt``): what prediction needs: weights, loss weights,
  the run's config and normalisation statistics. About the size of the
  weights.
"""

from __future__ import annotations

from pathlib import Path

import torch

from atloc.errors import CheckpointError, first_line
from atloc.fileio import atomic_path
from atloc.models.torch_file import read_torch_file

FORMAT = "atloc-run-checkpoint/1"
#: What an inference checkpoint keeps of a resume checkpoint.
INFERENCE_KEYS = ("epoch", "model_name", "model_state_dict", "criterion_state_dict", "best_median_t_m", "config",
                  "stats", "architecture")


def save_checkpoint(path: Path, payload: dict) -> None:
    """Write ``payload`` to ``path`` through a temporary file and a rename: never a half-written file.

    A write that fails part-way (a full disk, a file-size limit) raises CheckpointError naming the file;
    the temporary file is removed and the previous checkpoint at ``path`` is left as it was.
    """
    try:
        with atomic_path(path) as tmp:
            torch.save({"format": FORMAT, **payload}, tmp)
    except (OSError, RuntimeError) as exc:  # torch's zip writer reports a failed write as RuntimeError

        kept = "the previous one is intact" if Path(path).is_file() else "no earlier one"
        raise CheckpointError(f"{path}: cannot write the checkpoint ({first_line(exc)}); {kept}; free space and "
                              f"run again with --resume") from None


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
    ck = read_torch_file(path, "a checkpoint", mmap=not for_resume)  # its weights only: the rest stays unread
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

