"""A write that fails part-way (a file-size limit standing in for a full disk): one clear line, the previous
checkpoint intact, and the run resumable once there is room."""

from __future__ import annotations

import hashlib
import resource
import signal
import subprocess
import sys

import pytest
import torch

from atloc.runs import RunDir


def _limit_file_size(limit: int):
    def apply():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # so a write past the limit fails with EFBIG, not a signal
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, resource.RLIM_INFINITY))
    return apply


def _digest(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.slow
def test_a_checkpoint_that_cannot_be_written(trained_run, copy_run):
    run = RunDir(copy_run(trained_run))
    before, rows = _digest(run.last), len(run.read_metrics_log())
    cmd = [sys.executable, "-m", "atloc", "train", "--out", str(run.path), "--resume", "--epochs", "3",
           "--no-progress"]
    full = subprocess.run(cmd, capture_output=True, text=True, preexec_fn=_limit_file_size(1 << 20))
    assert full.returncode == 2 and "Traceback" not in full.stderr, full.stderr[-2000:]
    error = full.stderr.strip().splitlines()[-1]
    assert error.startswith("atloc train: error: ") and "cannot write the checkpoint" in error
    assert ".pt" in error and "the previous one is intact" in error
    assert _digest(run.last) == before and torch.load(run.last, weights_only=True)["epoch"] == 1
    assert len(run.read_metrics_log()) == rows  # no row for the epoch whose checkpoint failed
    assert not list(run.checkpoints.glob(".*.tmp*"))
    # room again: the same command resumes and finishes
    again = subprocess.run(cmd, capture_output=True, text=True)
    assert again.returncode == 0, again.stderr[-2000:]
    assert torch.load(run.last, weights_only=True)["epoch"] == 2 and len(run.read_metrics_log()) == rows + 1
