from pathlib import Path

import pytest

from atloc.train.config import TrainConfig


@pytest.fixture(scope="session")
def tiny_street(tmp_path_factory) -> Path:
    """A tiny embedded street scene (64x48, 16 training frames per sequence), generated once."""
    from atloc.data.synth.street import main as synth_street

    root = tmp_path_factory.mktemp("street")
    synth_street(out=root, frames=16, width=64, height=48, seed=3)
    return root


@pytest.fixture
def cache_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.getbasetemp() / "image-cache"


def tiny_args(root: Path, out: Path, cache: Path, *extra: str) -> list[str]:
    """``atloc train`` flags for a run of a few steps on the tiny street."""
    return ["train", "--dataset", "robotcar", "--root", str(root), "--scene", "street", "--out", str(out),
            "--epochs", "2", "--batch-size", "8", "--resize", "48", "--crop-size", "32", "--lr", "1e-3",
            "--pretrained", "off", "--workers", "0", "--cache-dir", str(cache), "--no-progress", *extra]


def tiny_config(root: Path, out: Path, cache: Path, **overrides) -> TrainConfig:
    cfg = TrainConfig(out=out, pretrained="off", progress=False)
    cfg.data.dataset, cfg.data.root, cfg.data.scene = "robotcar", root, "street"
    cfg.data.resize, cfg.data.crop_size, cfg.data.workers, cfg.data.cache_dir = 48, 32, 0, cache
    cfg.optim.epochs, cfg.optim.batch_size, cfg.optim.lr = 2, 8, 1e-3
    for k, v in overrides.items():
        target = cfg.optim if hasattr(cfg.optim, k) else cfg.data if hasattr(cfg.data, k) else cfg
        setattr(target, k, v)
    return cfg
