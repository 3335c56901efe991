"""SIGKILL at random points of ``atloc train``, then ``--resume``: the run completes as an uninterrupted one would,
and no torn checkpoint or metrics line is ever visible in between."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time

import pytest
import torch

from atloc.cli import main
from atloc.precision import resolve_precision
from atloc.runs import RunDir
from tests.helpers import RESUME_ATOL, tiny_args

#: Kills per run in CI; ``ATLOC_FAULT_KILLS=20 ATLOC_FAULT_EPOCHS=12`` runs more by hand (README).
KILLS = int(os.environ.get("ATLOC_FAULT_KILLS", "3"))
FLAGS = ["--epochs", os.environ.get("ATLOC_FAULT_EPOCHS", "5"), "--schedule", "cosine", "--warmup-epochs", "1", "--seed", "11"]


def _visible_state_is_whole(run: RunDir) -> int:
    """Every checkpoint there loads, metrics.jsonl parses (a torn last line aside); returns last.pt's epoch + 1."""
    done = 0
    if run.last.is_file():
        done = torch.load(run.last, weights_only=True)["epoch"] + 1
    if run.best.is_file():
        torch.load(run.best, weights_only=True)
    if run.metrics_log.is_file():
        lines = run.metrics_log.read_text().splitlines()
        for line in lines[:-1]:
            json.loads(line)
    assert not list(run.path.glob("*.tmp*")), "a temporary file is visible in the run folder"
    return done


def holds_lock(proc: subprocess.Popen, run: RunDir, timeout_s: float = 60.0) -> None:
    """Wait until ``proc`` has the run's ``.lock`` open (or has ended)."""
    deadline = time.monotonic() + timeout_s
    lock = str(run.path / ".lock")
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            if any(os.readlink(f"/proc/{proc.pid}/fd/{fd}") == lock for fd in os.listdir(f"/proc/{proc.pid}/fd")):
                return
        except OSError:  # a descriptor closed while reading
            pass
        time.sleep(0.05)


@pytest.mark.slow
def test_random_kills_then_resume_match_an_uninterrupted_run(tiny_street, cache_dir, tmp_path):
    full, killed = RunDir(tmp_path / "full"), RunDir(tmp_path / "killed")
    # the precision this machine's `auto` chose, for both runs: a restart from scratch (every kill before the
    # first checkpoint) measures again, and under load it may choose the other and train other weights
    flags = [*FLAGS, "--precision", resolve_precision("auto", "cpu")]
    assert main(tiny_args(tiny_street, full.path, cache_dir, *flags)) == 0
    rng = random.Random(int(os.environ.get("ATLOC_FAULT_SEED", "0")))
    env = {**os.environ, "OMP_NUM_THREADS": str(torch.get_num_threads())}
    first = [sys.executable, "-m", "atloc", *tiny_args(tiny_street, killed.path, cache_dir, *flags)]
    again = [sys.executable, "-m", "atloc", "train", "--out", str(killed.path), "--resume", "--no-progress"]
    kills, progress = 0, []
    while kills < KILLS:
        cmd = again if killed.last.is_file() else first
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        # the imports take seconds and a kill there tests nothing: wait until the trainer holds the run's lock
        # (everything it writes comes after), then kill anywhere in the next few epochs and their checkpoints
        holds_lock(proc, killed)
        time.sleep(rng.uniform(0.0, 4.0))
        if proc.poll() is not None:  # finished before the kill: start over to spend the remaining kills
            assert proc.returncode == 0
            break
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        kills += 1
        progress.append(_visible_state_is_whole(killed))
    finish = subprocess.run(again if killed.last.is_file() else first, env=env, capture_output=True, text=True)
    assert finish.returncode == 0, finish.stderr[-2000:]
    print(f"{kills} kills, epochs done after each: {progress}")
    assert kills >= 1 and progress == sorted(progress)  # killed at least once; never went backwards
    a, b = torch.load(full.last, weights_only=True), torch.load(killed.last, weights_only=True)
    epochs = int(FLAGS[1])
    assert a["epoch"] == b["epoch"] == epochs - 1
    for k, v in a["model_state_dict"].items():
        torch.testing.assert_close(b["model_state_dict"][k], v, atol=RESUME_ATOL, rtol=0, msg=k)
    la, lb = full.read_metrics_log(), killed.read_metrics_log()
    assert [r["epoch"] for r in lb] == list(range(1, epochs + 1))
    for ra, rb in zip(la, lb):
        assert rb["loss"] == pytest.approx(ra["loss"], rel=1e-5)
        assert rb["val"]["median_t_m"] == pytest.approx(ra["val"]["median_t_m"], rel=1e-4)
    assert not list(killed.checkpoints.glob(".*.tmp*"))  # what a kill left was cleared by the next start


def test_the_metrics_log_is_made_whole_for_a_resume(tmp_path):
    """The three states a kill can leave metrics.jsonl in, against the checkpoint of epoch 2."""
    run = RunDir(tmp_path)
    rows = [{"epoch": e, "loss": 1.0 / e} for e in (1, 2, 3)]
    # a torn last line (killed while logging) and a row past the checkpoint
    run.metrics_log.write_text("".join(json.dumps(r) + "\n" for r in rows) + '{"epoch": 4, "lo')
    assert [r["epoch"] for r in run.read_metrics_log()] == [1, 2, 3]
    run.keep_metrics_through(2, rows[1])
    assert [r["epoch"] for r in run.read_metrics_log()] == [1, 2]
    assert run.metrics_log.read_text().endswith("}\n")
    # the checkpoint's own row missing (killed after last.pt, before logging): put back from the checkpoint
    run.metrics_log.write_text(json.dumps(rows[0]) + "\n")
    run.keep_metrics_through(2, rows[1])
    assert run.read_metrics_log() == rows[:2]
    # already whole: left alone (not even rewritten)
    before = run.metrics_log.stat().st_mtime_ns
    run.keep_metrics_through(2, rows[1])
    assert run.metrics_log.stat().st_mtime_ns == before
    # a torn line anywhere but last is damage, said with the line number
    run.metrics_log.write_text('{"epoch": 1, "lo\n' + json.dumps(rows[1]) + "\n")
    from atloc.errors import AtLocError
    with pytest.raises(AtLocError, match="metrics.jsonl: line 1 is not JSON"):
        run.read_metrics_log()
