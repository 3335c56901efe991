"""Servers the workbench starts as other programs (``rerun --serve-web``, ``streamlit run``): run until stopped.

Such a program may itself be a wrapper that starts the real server as its
child (the ``rerun`` command does): stopping only the process we started
would leave the server running, unseen. So it runs in a process group of its
own, and stopping stops the whole group.
"""

from __future__ import annotations

import os
import signal
import subprocess


def stop_process_group(proc: subprocess.Popen, timeout: float = 10.0) -> int:
    """SIGTERM to ``proc``'s process group (started with ``start_new_session``), SIGKILL after ``timeout``;
    returns its exit status."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:  # the whole group is gone already
            break
        try:
            return proc.wait(timeout)
        except subprocess.TimeoutExpired:
            continue
    return proc.wait()


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def run_until_stopped(cmd: list[str]) -> int:
    """Run ``cmd`` in its own process group until it exits, or until Ctrl-C or SIGTERM reach this process, which
    then stop the whole group. Returns the exit status (130 when interrupted). Call from the main thread."""
    proc = subprocess.Popen(cmd, start_new_session=True)
    previous = signal.signal(signal.SIGTERM, _interrupt)  # a supervisor's SIGTERM stops it as Ctrl-C does
    try:
        return proc.wait()
    except KeyboardInterrupt:
        stop_process_group(proc)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
        if proc.poll() is None:
            stop_process_group(proc)
