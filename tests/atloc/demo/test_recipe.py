"""The demo's training configuration is the recipe docs/demo.md documents, value for value."""

import re
from pathlib import Path

import pytest

from atloc.demo.config import DemoConfig
from atloc.demo.recipe import train_config

DOC = Path(__file__).resolve().parents[3] / "docs" / "demo.md"


def documented_recipe() -> dict[str, str]:
    """The ``| setting | value | why |`` rows between the recipe markers of docs/demo.md."""
    text = DOC.read_text()
    block = re.search(r"<!-- recipe -->(.*?)<!-- /recipe -->", text, re.S)
    assert block, f"{DOC}: no <!-- recipe --> table"
    rows = {}
    for line in block.group(1).splitlines():
        cells = [c.strip().strip("`") for c in line.strip().strip("|").split("|")]
        if len(cells) >= 2 and cells[0] and not set(cells[0]) <= {"-"} and cells[0] != "setting":
            rows[cells[0]] = cells[1]
    return rows


def actual(cfg) -> dict[str, object]:
    d, o = cfg.data, cfg.optim
    return {
        "pretrained": cfg.pretrained, "dropout": cfg.dropout, "beta": cfg.beta, "gamma": cfg.gamma,
        "attention_init": cfg.attention_init,
        "optimizer": "Adam", "lr": o.lr, "schedule": o.schedule, "warmup_epochs": o.warmup_epochs,
        "weight_decay": o.weight_decay, "batch_size": o.batch_size, "resize": d.resize, "crop_size": d.crop_size,
        "random_crop": d.random_crop, "jitter": d.jitter,
        "jitter_brightness": d.jitter_brightness, "jitter_contrast": d.jitter_contrast,
        "jitter_saturation": d.jitter_saturation, "jitter_hue": d.jitter_hue, "workers": d.workers,
        "val_fraction": d.val_fraction, "max_minutes": cfg.max_minutes,
    }


def _parse(text: str):
    low = text.lower()
    if low in ("on", "yes", "true"):
        return True
    if low in ("off", "no", "false"):
        return False
    if low in ("none", "-"):
        return None
    try:
        return float(text)
    except ValueError:
        return text


def test_the_demo_trains_the_documented_recipe():
    doc = documented_recipe()
    cfg = train_config(DemoConfig(), "atloc", epochs=7)
    got = actual(cfg)
    assert set(doc) == set(got), f"documented {sorted(doc)} vs configured {sorted(got)}"
    for key, text in doc.items():
        want, have = _parse(text), got[key]
        if key == "pretrained":
            assert have == "off" and want is False, (key, text, have)
        elif isinstance(want, float) and not isinstance(have, bool):
            assert have == pytest.approx(want), (key, text, have)
        else:
            assert have == want, (key, text, have)


def test_the_demo_passes_its_seed_precision_and_epochs_on():
    cfg = train_config(DemoConfig(seed=3, precision="fp32"), "atloc-basic", epochs=5)
    assert (cfg.seed, cfg.precision, cfg.optim.epochs, cfg.model) == (3, "fp32", 5, "atloc-basic")
    assert cfg.attention_init == "paper"  # no attention to start; AtLoc's is the recipe's
    assert train_config(DemoConfig(), "atloc", epochs=5).attention_init == "identity"
    assert cfg.data.dataset == "robotcar" and cfg.data.scene == "street"
    cfg.validate()
