"""Servers answer on this machine only unless told otherwise: the app as the README starts it (``atloc app``,
``streamlit run app/main.py`` from the repository), Rerun's web
viewer behind ``views.rerun_view --serve`` (viser: tests/views/test_viser_view.py; the app's viser scene:
tests/app/test_app.py)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import psutil
import pytest

from app.runs import reachable_from_other_machines

from tests.helpers import free_port

REPO = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.slow


@pytest.fixture(autouse=True)
def _children_can_be_interrupted():
    """Ctrl-C reaches the servers started here whatever started the suite. A background job of a shell without
    job control (``cmd &`` in a script) runs with SIGINT ignored, and an ignored signal stays ignored across fork
    and exec: the server's Python then never sees the test's SIGINT and waits on its viewer for ever. A handled
    signal is reset to the default at exec, so this process handles it while the tests run."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def _listening(pid: int) -> set[tuple[str, int]]:
    """(address, port) of every listening TCP socket of a process and its children."""
    procs = [psutil.Process(pid), *psutil.Process(pid).children(recursive=True)]
    out = set()
    for p in procs:
        try:
            out |= {(c.laddr.ip, c.laddr.port) for c in p.net_connections(kind="tcp") if c.status == psutil.CONN_LISTEN}
        except psutil.NoSuchProcess:
            pass
    return out


def _answers(url: str, timeout: float = 90) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            with urllib.request.urlopen(url, timeout=2) as r:
                return r.status == 200
        except OSError:
            time.sleep(0.5)
    return False


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _stop_and_check_all_gone(proc: subprocess.Popen, stop: signal.Signals, descendants: list) -> None:
    """Send ``stop`` to ``proc``: it must exit, and every process it had started must be gone too."""
    proc.send_signal(stop)
    proc.wait(timeout=30)
    gone, alive = psutil.wait_procs(descendants, timeout=15)
    assert alive == [], f"still running after {stop.name}: {[p.cmdline() for p in alive]}"


def _kill_all(proc: subprocess.Popen, descendants: list) -> None:
    """Never leave a server behind, whatever failed."""
    for child in descendants:
        try:
            child.kill()
        except psutil.NoSuchProcess:
            pass
    _stop(proc)


def test_the_app_started_as_the_readme_says_listens_on_127_0_0_1_only(tmp_path):
    """``streamlit run app/main.py`` from the repository, no address flag: its .streamlit/config.toml binds
    127.0.0.1 (streamlit alone would listen on every interface)."""
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "streamlit", "run", "app/main.py", "--server.headless", "true",
                             "--server.port", str(port), "--", "--runs", str(tmp_path)],
                            cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        assert _answers(f"http://127.0.0.1:{port}/_stcore/health")
        assert {a for a, p in _listening(proc.pid) if p == port} == {"127.0.0.1"}
    finally:
        _stop(proc)


def test_atloc_app_from_any_folder_listens_on_127_0_0_1_and_stops_whole(tmp_path):
    """``atloc app`` passes the address itself (no config file where it is started) and SIGTERM stops streamlit."""
    port = free_port()
    proc = subprocess.Popen(["atloc", "app", "--runs", str(tmp_path), "--port", str(port), "--no-browser"],
                            cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    descendants = []
    try:
        assert _answers(f"http://127.0.0.1:{port}/_stcore/health")
        descendants = psutil.Process(proc.pid).children(recursive=True)
        assert {a for a, p in _listening(proc.pid) if p == port} == {"127.0.0.1"}
        _stop_and_check_all_gone(proc, signal.SIGTERM, descendants)
    finally:
        _kill_all(proc, descendants)


@pytest.mark.parametrize("address, reachable", [
    (None, True), ("", True), ("0.0.0.0", True), ("::", True), ("192.168.1.7", True),
    ("127.0.0.1", False), ("127.0.1.1", False), ("localhost", False), ("::1", False),
])
def test_the_app_warns_when_other_machines_can_reach_it(address, reachable):
    assert reachable_from_other_machines(address) is reachable


@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_rerun_serve_binds_127_0_0_1_and_stops_whole(evaluated_run, tmp_path, stop):
    """``views.rerun_view --serve`` listens on 127.0.0.1 only, and Ctrl-C or a SIGTERM stops the viewer it
    started too (``rerun`` is a wrapper around the viewer binary: stopping the wrapper alone left a busy server)."""
    port, web_port = free_port(), free_port()
    proc = subprocess.Popen([sys.executable, "-m", "views.rerun_view", "--run", str(evaluated_run), "--seq", "LOOP1",
                             "--save", str(tmp_path / "loop1.rrd"), "--serve", "--port", str(port), "--web-port",
                             str(web_port), "--no-progress"],
                            cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env={**os.environ, "RERUN_ANALYTICS": "off"})
    descendants = []
    try:
        assert _answers(f"http://127.0.0.1:{web_port}/")
        sockets = _listening(proc.pid)
        descendants = psutil.Process(proc.pid).children(recursive=True)
        assert {p for _, p in sockets} >= {port, web_port}
        assert {a for a, _ in sockets} == {"127.0.0.1"}, sockets
        _stop_and_check_all_gone(proc, stop, descendants)
    finally:
        _kill_all(proc, descendants)
