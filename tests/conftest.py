"""Fixtures shared by every test package: a tiny generated street scene and runs trained on it once.

Training ResNet34 is most of the suite's time, so a run that several tests
only read is trained once per session (``trained_run``); tests that change a
run copy it first (``copy_run``). The real RobotCar LOOP files, where they
are, come from ``real_robotcar_root`` / ``real_loop``. Helpers that are not
fixtures are in tests/helpers.py.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
from pathlib import Path

import pytest

from tests.helpers import REAL_LOOP_TRAIN, REAL_ROBOTCAR, link_copy, tiny_config

_SESSION_CACHE: list[str] = []
#: the session's own ``__main__`` (pytest's), put back around every test: see ``_main_module_is_pytests``
_MAIN_MODULE = sys.modules["__main__"]


def pytest_configure(config):
    """Caches the code writes by default (image stores, the precision timing) go to a folder of this session,
    never the user's ~/.cache; test subprocesses inherit it. Removed when the session ends."""
    if "ATLOC_CACHE_DIR" not in os.environ:
        _SESSION_CACHE.append(tempfile.mkdtemp(prefix="atloc-test-cache-"))
        os.environ["ATLOC_CACHE_DIR"] = _SESSION_CACHE[0]


def pytest_unconfigure(config):
    for folder in _SESSION_CACHE:
        shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture(autouse=True)
def _main_module_is_pytests():
    """Streamlit's AppTest runs app/main.py as ``__main__`` and leaves it there. A process spawned after it
    (``atloc eval``'s side process, ``atloc.train.concurrent``'s trainers) imports the parent's ``__main__`` as
    ``__mp_main__``: the whole app, streamlit and torch included, seconds of every later spawn (7 s against
    0.5 s for one ``side_executor``, measured on the suite's Xeon)."""
    sys.modules["__main__"] = _MAIN_MODULE
    yield
    sys.modules["__main__"] = _MAIN_MODULE


@pytest.fixture(scope="session")
def tiny_street(tmp_path_factory) -> Path:
    """A tiny embedded street scene (64x48, 16 training frames per sequence), generated once."""
    from atloc.data.synth.street import main as synth_street

    root = tmp_path_factory.mktemp("street")
    synth_street(out=root, frames=16, width=64, height=48, seed=3)
    return root


@pytest.fixture(scope="session")
def cache_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.getbasetemp() / "image-cache"


@pytest.fixture(scope="session")
def trained_run(tiny_street, cache_dir, tmp_path_factory) -> Path:
    """An ``atloc`` run of 2 epochs on the tiny street (held-out validation, best.pt and last.pt). Read only."""
    from atloc.train.loop import train

    out = tmp_path_factory.mktemp("trained") / "atloc"
    train(tiny_config(tiny_street, out, cache_dir))
    return out


@pytest.fixture(scope="session")
def trained_basic_run(tiny_street, cache_dir, tmp_path_factory) -> Path:
    """An ``atloc-basic`` run of 1 epoch on the tiny street. Read only."""
    from atloc.train.loop import train

    out = tmp_path_factory.mktemp("trained") / "atloc-basic"
    train(tiny_config(tiny_street, out, cache_dir, epochs=1, model="atloc-basic"))
    return out


@pytest.fixture
def copy_run(tmp_path):
    """``copy_run(run) -> Path``: a private copy of a session run that a test may change (``link_copy``)."""
    def copy(run: Path) -> Path:
        return link_copy(run, tmp_path / f"copy-{run.name}")

    return copy


@pytest.fixture(scope="session")
def real_robotcar_root() -> Path:
    """The real RobotCar root (``loop/`` with LOOP's training sequences), or a skip saying where they were looked for."""
    missing = [s for s in REAL_LOOP_TRAIN if not (REAL_ROBOTCAR / "loop" / s / "gps" / "ins.csv").is_file()]
    if missing:
        pytest.skip(f"real RobotCar LOOP files not found under {REAL_ROBOTCAR / 'loop'} (expected <repo>/../shared/data)")
    return REAL_ROBOTCAR


@pytest.fixture(scope="session")
def real_loop(real_robotcar_root) -> Path:
    """The real LOOP scene folder (``real_robotcar_root / "loop"``), as the viewers take it."""
    return real_robotcar_root / "loop"
