"""Atomic writes: a file is either its old content or its complete new content, never half written."""

from __future__ import annotations

import contextlib
import functools
import glob
import hashlib
import json
import math
import os
import socket
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` if the block succeeds, else delete it.

    The temporary name keeps ``path``'s suffix, so writers that infer the
    format from it (``np.savez``, ``savefig``) behave as for ``path``. It also
    names this host and process (``.<stem>.<host>-<pid>.tmp<suffix>``): two
    processes writing the same file each write their own and the last rename
    wins, and the temporaries a killed writer left are removed by the next
    writer of that file (``remove_dead_temporaries``).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_dead_temporaries(path)
    tmp = path.with_name(f".{path.stem}.{_HOST}-{os.getpid()}.tmp{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


_HOST = socket.gethostname().replace("/", "_") or "localhost"


def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True


def remove_dead_temporaries(path: str | Path) -> list[Path]:
    """Delete the temporaries of ``path`` that ``atomic_path`` left in a process of this host that is gone.

    A writer killed mid-write (SIGKILL, power loss) never reaches its
    ``finally``; its half-written temporary is invisible to readers (they
    open ``path`` only) but can be large (an image store). Temporaries of
    live processes and of other hosts (a shared cache folder) are kept.
    Returns what was removed.
    """
    path = Path(path)
    head, tail = f".{path.stem}.", f".tmp{path.suffix}"
    removed = []
    for tmp in path.parent.glob(f"{glob.escape(head)}*{glob.escape(tail)}"):
        tag = tmp.name[len(head):len(tmp.name) - len(tail)]
        host, _, pid = tag.rpartition("-")
        if not pid.isdigit() or (host or _HOST) != _HOST or _process_alive(int(pid)):
            continue
        tmp.unlink(missing_ok=True)
        removed.append(tmp)
    return removed


def write_text_atomic(path: str | Path, text: str) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_json_atomic(path: str | Path, obj, sort_keys: bool = False) -> Path:
    """``obj`` as indented JSON with a final newline; NaN and infinities are written as null (``json_safe``)."""
    return write_text_atomic(path, json.dumps(json_safe(obj), indent=2, sort_keys=sort_keys) + "\n")


def json_safe(obj):
    """``obj`` with every non-finite float (NaN, inf) as None, recursively through dicts, lists and tuples, and
    NumPy scalars as Python's: JSON has no NaN (``json.dumps`` would write a token other readers refuse)."""
    if type(obj).__module__ == "numpy" and getattr(obj, "ndim", None) == 0:  # a NumPy scalar (NumPy not imported here)
        obj = obj.item()
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj


def file_digest(path: str | Path, length: int = 16) -> str:
    """Hex SHA-256 of a file's bytes (first ``length`` digits): the key of results computed from it."""
    h = hashlib.sha256()
    with Path(path).open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:length]


class FileChanged(OSError):
    """A file was written while it was being read."""


def file_identity(path: str | Path) -> tuple[int, ...]:
    """What changes whenever a file's bytes do: its size, modification and change times (ns), inode and device.
    A file rewritten in place with its old size and mtime has a new ctime; one replaced by a rename, a new inode."""
    st = os.stat(path)
    return st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino, st.st_dev


def content_digest(path: str | Path) -> str:
    """``file_digest`` of ``path``, hashed once per version of the file (``file_identity``) in this process.

    Raises ``FileChanged`` when the file's identity differs after the hash from before it (it was written while
    being read): the digest would belong to no version of it."""
    where = str(Path(path).absolute())
    return _version_digest(where, file_identity(where))


@functools.lru_cache(maxsize=256)
def _version_digest(path: str, identity: tuple[int, ...]) -> str:
    """``file_digest`` of the version ``identity`` of ``path`` (an exception is not remembered)."""
    digest = file_digest(path)
    if file_identity(path) != identity:
        raise FileChanged(f"{path}: written while it was being read")
    return digest


def default_cache_dir() -> Path:
    """``$ATLOC_CACHE_DIR``, else ``$XDG_CACHE_HOME/atloc`` (``~/.cache/atloc``): image stores, machine timings."""
    if os.environ.get("ATLOC_CACHE_DIR"):
        return Path(os.environ["ATLOC_CACHE_DIR"])
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "atloc"
