"""Two training processes over gloo: the data is split, the weights stay in sync, stop decisions are shared."""

import json
import time

import pytest
import torch.multiprocessing as mp

from atloc.runs import RunDir

from tests.atloc.train import ddp_worker
from tests.helpers import free_port, tiny_config

pytestmark = pytest.mark.slow

TIMEOUT_S = 240


def run_two(cfg, tmp_path, faults: dict | None = None) -> list[dict]:
    """Train ``cfg`` on 2 gloo processes; the reports of both ranks. Fails (not hangs) if they deadlock."""
    results = tmp_path / "results"
    results.mkdir()
    ctx = mp.start_processes(ddp_worker.run, args=(2, free_port(), cfg.to_dict(), faults or {}, str(results)),
                             nprocs=2, join=False, start_method="spawn")
    deadline = time.monotonic() + TIMEOUT_S
    while not ctx.join(timeout=1):
        if time.monotonic() > deadline:
            for p in ctx.processes:
                p.kill()
            pytest.fail(f"the two ranks did not finish in {TIMEOUT_S} s: one waits for the other")
    return [json.loads((results / f"rank{r}.json").read_text()) for r in range(2)]


def test_ranks_split_the_data_and_end_with_identical_weights(tiny_street, cache_dir, tmp_path):
    cfg = tiny_config(tiny_street, tmp_path / "ddp", cache_dir, epochs=2, batch_size=8)
    a, b = run_two(cfg, tmp_path)
    assert a["status"] == b["status"] == "done" and a["last_epoch"] == b["last_epoch"] == 2
    # the same weights before every step (DistributedDataParallel averages the gradients)
    assert len(a["checksums"]) == len(b["checksums"]) > 4
    assert a["checksums"] == pytest.approx(b["checksums"], rel=1e-9, abs=1e-9)
    assert a["checksums"][0] != a["checksums"][-1]  # and they did train
    # each rank drew about half of every epoch, and no sample twice per epoch across ranks
    per_epoch = len(a["samples"]) // 2
    assert len(a["samples"]) == len(b["samples"])
    for e in range(2):
        ea = a["samples"][e * per_epoch:(e + 1) * per_epoch]
        eb = b["samples"][e * per_epoch:(e + 1) * per_epoch]
        assert not set(ea) & set(eb)
    rows = RunDir(cfg.out).read_metrics_log()
    assert len(rows) == 2 and rows[0]["images"] == 2 * per_epoch  # both ranks' images counted once


def test_rank_zero_decides_the_time_limit(tiny_street, cache_dir, tmp_path):
    cfg = tiny_config(tiny_street, tmp_path / "ddp", cache_dir, epochs=3, max_minutes=5.0)
    # only rank 1 believes the time is up: rank 0's clock decides, both train all epochs
    a, b = run_two(cfg, tmp_path, {"1": {"fast_clock": True}})
    assert (a["status"], a["last_epoch"], b["status"], b["last_epoch"]) == ("done", 3, "done", 3)
    assert a["stopped"] is None and b["stopped"] is None


def test_rank_zero_clock_stops_both(tiny_street, cache_dir, tmp_path):
    cfg = tiny_config(tiny_street, tmp_path / "ddp", cache_dir, epochs=3, max_minutes=5.0)
    a, b = run_two(cfg, tmp_path, {"0": {"fast_clock": True}})
    assert (a["last_epoch"], b["last_epoch"]) == (1, 1)
    assert a["stopped"] == b["stopped"] == "max_minutes"
    assert [r["epoch"] for r in RunDir(cfg.out).read_metrics_log()] == [1]


def test_rank_zero_decides_the_precision(tiny_street, cache_dir, tmp_path):
    """--precision auto measured on each rank could differ under load; rank 0's choice holds for both."""
    cfg = tiny_config(tiny_street, tmp_path / "ddp", cache_dir, epochs=1, precision="auto")
    a, b = run_two(cfg, tmp_path, {"0": {"bf16_speedup": 3.0}, "1": {"bf16_speedup": 0.5}})
    assert a["status"] == b["status"] == "done"
    assert a["precisions"] == b["precisions"] == ["bf16"]
    assert RunDir(cfg.out).read_metrics_log()[0]["precision"] == "bf16"


def test_a_non_finite_loss_on_one_rank_stops_every_rank(tiny_street, cache_dir, tmp_path):
    cfg = tiny_config(tiny_street, tmp_path / "ddp", cache_dir, epochs=2)
    a, b = run_two(cfg, tmp_path, {"1": {"nan_at_step": 2}})
    assert a["status"] == b["status"] == "error"
    assert "non-finite loss at epoch 1, batch 2" in a["error"] and "non-finite loss" in b["error"]
