"""Fixtures shared by every test package: a tiny generated street scene and runs trained on it once.

Training ResNet34 is most of the suite's time, so a run that several tests
only read is trained once per session (``trained_run``); tests that change a
run copy it first (``copy_run``).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest

from atloc.runs.config import TrainConfig


_SESSION_CACHE: list[str] = []


def pytest_configure(config):
    """Caches the code writes by default (image stores, the precision timing) go to a folder of this session,
    never the user's ~/.cache; test subprocesses inherit it. Removed when the session ends."""
    if "ATLOC_CACHE_DIR" not in os.environ:
        _SESSION_CACHE.append(tempfile.mkdtemp(prefix="atloc-test-cache-"))
        os.environ["ATLOC_CACHE_DIR"] = _SESSION_CACHE[0]


def pytest_unconfigure(config):
    for folder in _SESSION_CACHE:
        shutil.rmtree(folder, ignore_errors=True)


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


def tiny_args(root: Path, out: Path, cache: Path, *extra: str) -> list[str]:
    """``atloc train`` flags for a run of a few steps on the tiny street."""
    return ["train", "--dataset", "robotcar", "--root", str(root), "--scene", "street", "--out", str(out),
            "--epochs", "2", "--batch-size", "8", "--resize", "48", "--crop-size", "32", "--lr", "1e-3",
            "--pretrained", "off", "--workers", "0", "--cache-dir", str(cache), "--no-progress", *extra]


def tiny_config(root: Path, out: Path, cache: Path, **overrides) -> TrainConfig:
    """The TrainConfig of ``tiny_args``; ``overrides`` set fields of the config, its data or its optimiser."""
    cfg = TrainConfig(out=out, pretrained="off", progress=False)
    cfg.data.dataset, cfg.data.root, cfg.data.scene = "robotcar", root, "street"
    cfg.data.resize, cfg.data.crop_size, cfg.data.workers, cfg.data.cache_dir = 48, 32, 0, cache
    cfg.optim.epochs, cfg.optim.batch_size, cfg.optim.lr = 2, 8, 1e-3
    for k, v in overrides.items():
        target = cfg.optim if hasattr(cfg.optim, k) else cfg.data if hasattr(cfg.data, k) else cfg
        if not hasattr(target, k):
            raise AttributeError(f"no config field {k!r}")
        setattr(target, k, v)
    return cfg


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


def link_copy(run: Path, dst: Path, ignore=None) -> Path:
    """A private copy of run folder ``run`` at ``dst`` that a test may change.

    Checkpoints (``*.pt``) are hard links to the original's (a copy would be
    ~400 MB per run): the code never writes into a checkpoint, it replaces one
    by rename, so the original stays as it was; a test that changes a
    checkpoint must do the same (``atloc.fileio.atomic_path``). Everything
    else is copied. ``ignore``: as for ``shutil.copytree``.
    """
    def copy(src: str, target: str) -> str:
        if src.endswith(".pt"):
            try:
                os.link(src, target)
                return target
            except OSError:  # another file system
                pass
        return shutil.copy2(src, target)

    shutil.copytree(run, dst, copy_function=copy, ignore=ignore)
    return dst


@pytest.fixture
def copy_run(tmp_path):
    """``copy_run(run) -> Path``: a private copy of a session run that a test may change (``link_copy``)."""
    def copy(run: Path) -> Path:
        return link_copy(run, tmp_path / f"copy-{run.name}")

    return copy
