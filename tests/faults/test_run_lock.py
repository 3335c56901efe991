"""Two writers: a second trainer into a run in use is refused naming the lock; a killed holder's lock is taken over."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from atloc.cli import main
from atloc.runs import RunDir
from atloc.runs.lock import LOCK_NAME, RunLockedError, run_lock
from tests.helpers import tiny_args


def _snapshot(run) -> dict:
    return {p.name: (p.stat().st_mtime_ns, p.stat().st_size) for p in run.rglob("*") if p.is_file()
            and p.name != LOCK_NAME}


def test_a_second_trainer_is_refused_and_changes_nothing(trained_run, copy_run, capsys):
    run = copy_run(trained_run)
    before = _snapshot(run)
    with run_lock(run):
        assert main(["train", "--out", str(run), "--resume", "--epochs", "3", "--no-progress"]) == 2
        holder = json.loads((run / LOCK_NAME).read_text())
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(run / LOCK_NAME) in err[0] and f"pid {os.getpid()}" in err[0]
    assert holder["pid"] == os.getpid() and holder["what"] == "atloc train"
    assert _snapshot(run) == before
    # released and removed: the run is as it was, and the lock can be taken again
    assert not (run / LOCK_NAME).exists()
    with run_lock(run):
        pass
    assert not (run / LOCK_NAME).exists()


def test_the_lock_is_exclusive_within_one_process_too(tmp_path):
    with run_lock(tmp_path):
        with pytest.raises(RunLockedError, match=r"\.lock: run directory in use by pid"):
            with run_lock(tmp_path):
                pass


def test_a_stale_lock_of_a_dead_process_is_taken_over(tmp_path, caplog):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    import socket
    (tmp_path / LOCK_NAME).write_text(json.dumps({"pid": dead.pid, "host": socket.gethostname(),
                                                  "what": "atloc train", "started": "earlier"}))
    with caplog.at_level("WARNING", logger="atloc.runs.lock"), run_lock(tmp_path):
        assert json.loads((tmp_path / LOCK_NAME).read_text())["pid"] == os.getpid()
    assert f"stale lock of pid {dead.pid}" in caplog.text


@pytest.mark.slow
def test_two_processes_then_sigkill_then_resume(tiny_street, cache_dir, tmp_path):
    out = tmp_path / "run"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    first = subprocess.Popen([sys.executable, "-m", "atloc", *tiny_args(tiny_street, out, cache_dir, "--epochs", "40")],
                             env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        lock = out / LOCK_NAME
        deadline = time.time() + 120
        while time.time() < deadline and not (lock.is_file() and lock.read_text()):
            time.sleep(0.2)
        assert json.loads(lock.read_text())["pid"] == first.pid
        second = subprocess.run([sys.executable, "-m", "atloc", *tiny_args(tiny_street, out, cache_dir)],
                                env=env, capture_output=True, text=True)
        assert second.returncode == 2 and "Traceback" not in second.stderr
        assert f"run directory in use by pid {first.pid}" in second.stderr
        # wait for a checkpoint, then kill the holder outright: the kernel drops its lock
        deadline = time.time() + 120
        while time.time() < deadline and not RunDir(out).last.is_file():
            time.sleep(0.2)
    finally:
        first.send_signal(signal.SIGKILL)
        first.wait()
    resumed = subprocess.run([sys.executable, "-m", "atloc", "train", "--out", str(out), "--resume", "--epochs", "2",
                              "--no-progress"], env=env, capture_output=True, text=True)
    assert resumed.returncode == 0, resumed.stderr[-1000:]
    assert f"stale lock of pid {first.pid}" in resumed.stderr
