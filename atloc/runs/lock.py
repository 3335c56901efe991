"""One trainer per run directory: ``RUN/.lock``, held while ``atloc train`` writes the run.

The lock is an ``flock`` on the file, so the kernel releases it when the
process ends however it ends (a SIGKILL included) and a killed run can be
resumed at once. The file records who holds it (pid, host, start time): a
second trainer is refused with that in the message; a clean exit removes the
file, and one left by a process that is gone is reported as a stale lock
taken over.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import logging
import os
import socket
import time
from collections.abc import Iterator
from pathlib import Path

from atloc.errors import AtLocError

log = logging.getLogger(__name__)

LOCK_NAME = ".lock"


class RunLockedError(AtLocError):
    """Another process is training into this run directory."""


def _holder(text: str) -> dict:
    try:
        found = json.loads(text)
        return found if isinstance(found, dict) else {}
    except ValueError:
        return {}


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


def _open_locked(path: Path) -> int:
    """A descriptor of ``path`` holding its exclusive flock; RunLockedError naming the holder when taken.

    The file is removed when released, so after taking the lock this checks it still is the file at
    ``path`` (a releaser may have unlinked it between our open and our flock) and tries again if not.
    """
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(os.pread(fd, 4096, 0).decode(errors="replace"))
            os.close(fd)
            who = (f"pid {holder.get('pid')} on {holder.get('host')}, {holder.get('what')} since "
                   f"{holder.get('started')}") if holder else "another process"
            raise RunLockedError(f"{path}: run directory in use by {who}; wait for it to finish or train into "
                                 f"another --out") from None
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return fd
        os.close(fd)


@contextlib.contextmanager
def run_lock(run_dir: Path, what: str = "atloc train") -> Iterator[Path]:
    """Hold ``run_dir/.lock`` for the block; RunLockedError naming the lock and its holder when taken.

    The file is removed on release (a clean exit leaves the run as it was); a process killed while holding
    it leaves it with its pid, which the next holder reports as a stale lock taken over.
    """
    path = Path(run_dir) / LOCK_NAME
    fd = _open_locked(path)
    try:
        previous = _holder(os.pread(fd, 4096, 0).decode(errors="replace"))
        if previous.get("pid") and (previous.get("host") != socket.gethostname() or not _alive(previous["pid"])):
            log.warning("%s: stale lock of pid %s (%s, since %s) taken over: that process is gone", path,
                        previous["pid"], previous.get("what"), previous.get("started"))
        mine = json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "what": what,
                           "started": time.strftime("%Y-%m-%d %H:%M:%S")}).encode()
        os.ftruncate(fd, 0)
        os.pwrite(fd, mine, 0)
        try:
            yield path
        finally:
            path.unlink(missing_ok=True)  # while still held: a newcomer then finds no file, or its own new one
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)
