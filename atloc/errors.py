"""The project's exception types.

Every error caused by bad input (a file, a value, a name) is an ``AtLocError``
with a one-line message naming the file (and line) or value. The CLI prints
that line and exits non-zero without a traceback.
"""

from __future__ import annotations

from pathlib import Path


class AtLocError(Exception):
    """Bad input to the project: the message is one line naming the culprit."""


class DatasetError(AtLocError):
    """A dataset on disk is missing, malformed or inconsistent."""

    def __init__(self, message: str, path: str | Path | None = None, line: int | None = None):
        where = ""
        if path is not None:
            where = f"{path}:{line}: " if line is not None else f"{path}: "
        super().__init__(f"{where}{message}")
        self.path = None if path is None else Path(path)
        self.line = line


class NoSuchSequence(DatasetError):
    """A sequence named (by ``--seq``, an alias or a published split) that the scene does not hold."""


class CheckpointError(AtLocError):
    """A checkpoint file cannot be loaded into the requested model."""


def first_line(exc: BaseException) -> str:
    """The first line of an exception's message, or its type name when the message is empty."""
    lines = str(exc).strip().splitlines()
    return lines[0] if lines else type(exc).__name__


def os_error_line(exc: OSError) -> str:
    """An OSError as one line naming its file(s): ``/runs/x/out.png: Permission denied``."""
    what = exc.strerror or first_line(exc)
    names = [str(n) for n in (exc.filename, exc.filename2) if n is not None]
    return f"{' -> '.join(names)}: {what}" if names else what
