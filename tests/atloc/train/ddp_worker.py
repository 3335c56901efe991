"""A training process of a 2-process gloo group, with faults injected on one rank (for test_distributed.py).

Spawned by ``torch.multiprocessing``; each process sets the variables
torchrun would set and calls ``atloc.train.loop.train``. Faults:

- ``fast_clock``: this rank's clock runs 10,000 times fast (so it alone
  believes ``--max-minutes`` has passed);
- ``nan_at_step``: this rank's loss is NaN at that training step (1-based);
- ``bf16_speedup``: what this rank measures for ``--precision auto``.

Every rank reports (``rank<N>.json``) how training ended, the training
samples its loader drew, the precision its steps ran in, and a checksum of its weights at each step, so a
test can check that the ranks split the data and stay in sync.
"""

from __future__ import annotations

import json
import os
import time
import types
from pathlib import Path


def record_training_samples(patch=setattr) -> list[int]:
    """Make PoseDataset record the index of every training sample drawn; returns the (growing) list.

    ``patch``: how to replace the method (``monkeypatch.setattr`` in a test, so it is undone).
    """
    from atloc.data.datasets import PoseDataset

    seen: list[int] = []
    original = PoseDataset.__getitem__

    def recording(self, i):
        if self.train:
            seen.append(int(i))
        return original(self, i)

    patch(PoseDataset, "__getitem__", recording)
    return seen


def run(rank: int, world: int, port: int, cfg_dict: dict, faults: dict, result_dir: str) -> None:
    os.environ.update(RANK=str(rank), WORLD_SIZE=str(world), LOCAL_RANK=str(rank), MASTER_ADDR="127.0.0.1",
                      MASTER_PORT=str(port), OMP_NUM_THREADS="1")
    import torch

    torch.set_num_threads(1)
    from atloc.errors import AtLocError
    from atloc.runs.config import TrainConfig
    from atloc.train import loop

    mine = faults.get(str(rank), {})
    checksums: list[float] = []
    precisions: set[str] = set()
    step_forward = loop.TrainStep.forward

    def recording_forward(self, x, y):
        checksums.append(float(sum(p.detach().double().sum() for p in self.model.parameters())))
        precisions.add(self.precision)
        return step_forward(self, x, y)

    loop.TrainStep.forward = recording_forward
    if mine.get("fast_clock"):
        start = time.perf_counter()
        loop.time = types.SimpleNamespace(perf_counter=lambda: start + (time.perf_counter() - start) * 10_000)
    if mine.get("bf16_speedup"):  # what this rank would measure for --precision auto
        import atloc.precision

        atloc.precision.cpu_precision_timing = lambda: {"speedup": mine["bf16_speedup"]}
    if mine.get("nan_at_step"):
        calls = {"n": 0}
        original = loop.TrainStep.forward

        def poisoned(self, x, y):
            calls["n"] += 1
            terms = original(self, x, y)
            return terms._replace(total=terms.total * float("nan")) if calls["n"] == mine["nan_at_step"] else terms

        loop.TrainStep.forward = poisoned
    seen = record_training_samples()
    outcome: dict = {"rank": rank}
    try:
        row = loop.train(TrainConfig.from_dict(cfg_dict))
        outcome.update(status="done", last_epoch=row.get("epoch"), stopped=row.get("stopped"))
    except AtLocError as exc:
        outcome.update(status="error", error=str(exc))
    outcome.update(samples=seen, checksums=checksums, precisions=sorted(precisions))
    Path(result_dir, f"rank{rank}.json").write_text(json.dumps(outcome))
