"""A second process for the work of ``atloc eval`` that needs no torch: the trajectory plots.

``import torch`` keeps one core busy for seconds and the forward passes keep
every core busy after it (docs/benchmarks.md); matplotlib's import and the first figure's
font loading are single-threaded too. (The checkpoint's SHA-256 was hashed here too, until it had to be
of the very bytes the weights were loaded from: ``open_run`` hashes them as it loads.) Started
before torch is imported, a side process (``concurrent.futures``' process
pool, one worker, spawned so it never inherits torch's threads) does that work
on the core the import leaves idle, and the caller waits only for what is not
done by the time it needs it.

``InlineExecutor`` runs the same calls in the calling process, for callers that
have imported torch already (the demo, the studies, tests): one code path
either way, ``submit(fn, ...)`` returning a ``Future``.
"""

from __future__ import annotations

import atexit
import gc
import io
import logging
import multiprocessing
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

from atloc.errors import AtLocError, first_line

log = logging.getLogger(__name__)


class InlineExecutor(Executor):
    """An ``Executor`` that runs each call at ``submit``, in the caller's process and thread."""

    def submit(self, fn, /, *args, **kwargs) -> Future:
        future: Future = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except Exception as exc:  # noqa: BLE001 - the Future carries it to result(), as a pool's would
            future.set_exception(exc)
        return future


def _warm_up() -> None:
    """matplotlib's import and its first figure (the font cache): the side process's start-up work.

    Its exit skips the garbage collection of what it imported, as ``atloc.command.exit_process`` does
    (the worker process ends through ``sys.exit``, which runs atexit handlers first)."""
    from matplotlib.figure import Figure

    atexit.register(gc.freeze)
    figure = Figure(figsize=(1, 1))
    figure.subplots().set_title("warm")
    figure.savefig(io.BytesIO(), format="png")


def side_executor() -> Executor:
    """A one-worker process pool, its worker already starting (and importing matplotlib); an
    ``InlineExecutor`` where this system cannot make one (no semaphores, no process spawning).

    Use it as a context manager (``with side_executor() as side:``) so the worker is shut down.
    """
    try:
        pool = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"))
        pool.submit(_warm_up)  # a pool spawns its worker at the first submit
    except (OSError, NotImplementedError, ImportError) as exc:
        log.debug("no side process (%s): plotting in this one", first_line(exc))
        return InlineExecutor()
    return pool


def result_of(future: Future, what: str):
    """``future.result()``; a side process that died becomes one line naming ``what`` it was doing."""
    try:
        return future.result()
    except BrokenProcessPool as exc:
        raise AtLocError(f"{what}: the side process stopped ({first_line(exc)})") from None
