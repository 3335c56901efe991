"""Several runs trained at once, one process each, the CPU's threads split between them.

At the demo's shapes a ResNet34 training step keeps two CPU cores poorly busy
(layer4's convolutions run on 2x2 maps, their backward passes at a fraction
of the matmul rate): two processes with one thread each train more images per
second together than one process with both threads
(``benchmarks/train_levers.py``, ``pair``; docs/demo.md). ``atloc demo``
trains its two models this way, and the accuracy study its runs. On a GPU,
or with a single CPU thread, the runs are trained one after another in this
process instead.

Each child is a fresh interpreter (``spawn``): it sets its thread count before
torch does any work, trains with ``atloc.train.loop.train`` (so a run trained
here is the run ``atloc train`` would write, its lock, checkpoints and resume
included) and reports its images to one progress bar here. A child that fails
stops the others; its error is raised here as one line naming the run.
Results depend on the thread count only at floating-point rounding.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import queue
import time
from collections.abc import Sequence

import torch
from tqdm import tqdm

from atloc.errors import AtLocError
from atloc.precision import default_device
from atloc.runs.config import TrainConfig
from atloc.train.loop import train

log = logging.getLogger(__name__)

#: Seconds between looks at the children (progress and exits).
POLL_S = 0.5


class ConcurrentTrainingError(AtLocError):
    """A run trained in a child process failed; the message names the run and says why."""


def split_threads(runs: int, threads: int | None = None) -> int:
    """Threads each of ``runs`` concurrent runs gets out of ``threads`` (default: torch's), at least one."""
    return max(1, _threads(threads) // max(1, runs))


def runs_at_once(device_type: str, threads: int | None = None, most: int = 2) -> int:
    """How many runs to train at once here: up to ``most`` on a CPU with a thread for each, else one."""
    return max(1, min(most, _threads(threads))) if device_type == "cpu" else 1


def _threads(threads: int | None) -> int:
    return threads if threads is not None else torch.get_num_threads()


def _child(cfg: TrainConfig, threads: int, progress, errors, log_level: int) -> None:
    """Entry point of one child: train ``cfg`` with ``threads`` threads, reporting into ``progress``."""
    torch.set_num_threads(threads)
    logging.basicConfig(level=log_level, format=f"{cfg.out.name}: %(message)s")

    def report(done: int, total: int) -> None:
        progress[0], progress[1] = done, total

    try:
        train(cfg, on_progress=report)
    except KeyboardInterrupt:
        raise SystemExit(130)
    except AtLocError as exc:
        errors.put(str(exc))
        raise SystemExit(2)
    except Exception as exc:  # an unexpected failure: its traceback is on the child's stderr
        errors.put(f"{type(exc).__name__}: {exc}")
        raise


def train_concurrently(cfgs: Sequence[TrainConfig], processes: int = 2, progress: bool = True,
                       desc: str = "training") -> None:
    """Train every config, ``processes`` at a time (each in its own process with its share of the threads).

    Configs are trained as given (a resumed one with ``resume`` set). Returns
    when all finished; raises ``ConcurrentTrainingError`` naming the first run
    that failed, after stopping the others (each keeps its last checkpoint and
    resumes from it). Ctrl-C stops every child and is raised here.
    """
    cfgs = list(cfgs)
    if not cfgs:
        return
    processes = max(1, min(processes, len(cfgs)))
    # one share for every child, even the last of an odd number that may end up training alone: a run's
    # thread count changes its float reductions, and it must not depend on when the others finish
    threads = split_threads(processes)
    ctx = mp.get_context("spawn")
    level = logging.getLogger().getEffectiveLevel()
    pending = list(enumerate(cfgs))
    running: dict[int, tuple[mp.process.BaseProcess, object, object]] = {}
    finished: dict[int, int] = {}  # images each finished run trained
    log.info("training %d run(s), %d at a time with %d thread(s) each", len(cfgs), processes, threads)
    bar = tqdm(total=None, disable=not progress, desc=desc, unit="img", smoothing=0.05)
    try:
        while pending or running:
            while pending and len(running) < processes:
                i, cfg = pending.pop(0)
                shared, errors = ctx.Array("q", 2, lock=False), ctx.Queue()
                child = ctx.Process(target=_child, args=(cfg, threads, shared, errors, level),
                                    name=f"atloc-train-{cfg.out.name}")
                child.start()
                running[i] = (child, shared, errors)
            time.sleep(POLL_S)
            for i, (child, shared, errors) in list(running.items()):
                if child.exitcode is None:
                    continue
                del running[i]
                if child.exitcode != 0:
                    raise ConcurrentTrainingError(f"training {cfgs[i].out} failed: "
                                                  f"{_reason(child.exitcode, errors)}")
                finished[i] = shared[0]
            _update(bar, finished, {i: r[1] for i, r in running.items()}, len(pending))
    except BaseException:
        for child, _, _ in running.values():
            child.terminate()
        raise
    finally:
        for child, _, _ in running.values():
            child.join()
        bar.close()


def _reason(exitcode: int, errors) -> str:
    try:
        return errors.get(timeout=1.0)
    except queue.Empty:
        if exitcode < 0:
            return f"its process was killed by signal {-exitcode}"
        return f"its process exited with status {exitcode} (its output above says why)"


def _update(bar: tqdm, finished: dict[int, int], running: dict[int, object], waiting: int) -> None:
    """The bar's total: what the finished runs trained, the running ones' totals, and (once a total is known)
    as much again for each run still waiting; its position: what has been trained."""
    done = sum(finished.values()) + sum(s[0] for s in running.values())
    totals = [s[1] for s in running.values() if s[1]]
    total = sum(finished.values()) + sum(totals) + (waiting * max(totals) if totals else 0)
    if totals and bar.total != total:
        bar.total = total
    bar.n = done
    bar.refresh()


def train_runs(cfgs: Sequence[TrainConfig], progress: bool = True, processes: int | None = None) -> int:
    """Train each config, at once where ``runs_at_once`` says so (default device), else one after another in
    this process. Returns how many ran at once."""
    cfgs = list(cfgs)
    processes = processes if processes is not None else runs_at_once(default_device().type)
    if processes > 1 and len(cfgs) > 1:
        train_concurrently(cfgs, processes, progress)
        return min(processes, len(cfgs))
    for cfg in cfgs:
        cfg.progress = progress
        train(cfg)
    return 1
