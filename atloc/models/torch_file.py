"""``read_torch_file``: a torch file read as data, never as code, with one line naming the file when it cannot be.

Every checkpoint this workbench opens goes through it: its own runs' (``atloc.runs.checkpoint``), the original
release's (``atloc.models.release_checkpoint``), geomapnet's and MS-Transformer's, and the ImageNet weights.
"""

from __future__ import annotations

import pickle
import re
import warnings
import zipfile
from pathlib import Path

import torch

from atloc.errors import CheckpointError, first_line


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
