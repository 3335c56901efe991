"""Runs trained at once in child processes: the same runs ``train`` writes here, failures named, threads split."""

import dataclasses

import pytest
import torch

from atloc.runs import RunDir
from atloc.train.concurrent import ConcurrentTrainingError, runs_at_once, split_threads, train_concurrently
from atloc.train.loop import train

from tests.helpers import TIMING_KEYS, tiny_config


def _rows(run: RunDir) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in TIMING_KEYS} for r in run.read_metrics_log()]


def test_threads_are_split_and_a_gpu_trains_one_at_a_time():
    assert split_threads(2, threads=2) == 1 and split_threads(2, threads=16) == 8
    assert split_threads(3, threads=2) == 1 and split_threads(1, threads=4) == 4
    assert runs_at_once("cpu", threads=2) == 2 and runs_at_once("cpu", threads=1) == 1
    assert runs_at_once("cpu", threads=16, most=3) == 3 and runs_at_once("cuda", threads=16) == 1


@pytest.mark.slow
def test_runs_trained_at_once_equal_runs_trained_here_with_the_same_threads(tiny_street, cache_dir, tmp_path):
    # fp32 named: "auto" is a timing each process may take anew (the cache is keyed by the thread count), and on a
    # CPU where bf16 is near the threshold (AMX under load) two timings can choose differently
    cfgs = [tiny_config(tiny_street, tmp_path / f"child-s{seed}", cache_dir, epochs=1, seed=seed, precision="fp32")
            for seed in (0, 1)]
    train_concurrently(cfgs, processes=2, progress=False)
    # the first config trained in this process with the threads each child had (the cores split in two)
    before = torch.get_num_threads()
    torch.set_num_threads(split_threads(2))
    try:
        train(dataclasses.replace(cfgs[0], out=tmp_path / "here"))
    finally:
        torch.set_num_threads(before)
    child, here = RunDir(cfgs[0].out), RunDir(tmp_path / "here")
    a = torch.load(child.last, weights_only=True)["model_state_dict"]
    b = torch.load(here.last, weights_only=True)["model_state_dict"]
    for k in a:
        torch.testing.assert_close(a[k], b[k], atol=0, rtol=0, msg=k)
    assert _rows(child) == _rows(here) and not child.path.joinpath(".lock").exists()
    assert {r["threads"] for r in _rows(child)} == {split_threads(2)}
    # the two seeds really are two runs
    a, b = (torch.load(RunDir(c.out).last, weights_only=True)["model_state_dict"] for c in cfgs)
    assert max((a[k].float() - b[k].float()).abs().max().item() for k in a) > 1e-3


@pytest.mark.slow
def test_a_failing_run_is_named_and_stops_the_others(tiny_street, cache_dir, tmp_path):
    good = tiny_config(tiny_street, tmp_path / "good", cache_dir, epochs=50)
    bad = tiny_config(tmp_path / "no-such-root", tmp_path / "bad", cache_dir, epochs=1)
    with pytest.raises(ConcurrentTrainingError) as err:
        train_concurrently([good, bad], processes=2, progress=False)
    message = str(err.value)
    assert str(bad.out) in message and "no-such-root" in message and "\n" not in message
    # the good run was stopped long before its 50 epochs, and can be resumed from what it wrote
    rows = RunDir(good.out).read_metrics_log() if RunDir(good.out).metrics_log.is_file() else []
    assert len(rows) < 50
