"""The attention diagnostics ``atloc train`` writes to metrics.jsonl, checked against a separate computation."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest
import torch

from atloc.cli import main
from atloc.data.transforms import ImageNormalizer
from atloc.runs import RunDir, open_run
from atloc.runs.config import TrainConfig
from atloc.runs.data import training_and_validation
from atloc.train.loop import DIAGNOSTIC_FRAMES, train
from explain.attention import batch_statistics
from tests.helpers import tiny_args, tiny_config

KEYS = ("row_entropy", "row_max", "branch_ratio")


def _normalised_images(run, index) -> torch.Tensor:
    dataset = run.dataset(index, progress=False)
    images = torch.stack([dataset[i]["image"] for i in range(len(dataset))])
    return ImageNormalizer(run.stats.image)(images)


def test_validation_rows_hold_the_attention_of_the_validation_frames(tiny_street, cache_dir, tmp_path):
    cfg = tiny_config(tiny_street, tmp_path / "run", cache_dir, precision="fp32")
    train(cfg)
    rows = RunDir(cfg.out).read_metrics_log()
    assert "attention_start" in rows[0] and all("attention_start" not in r for r in rows[1:])
    _, val_index = training_and_validation(TrainConfig.load(RunDir(cfg.out).config))
    for r in rows:
        assert r["attention"]["source"] == "validation" and r["attention"]["frames"] == len(val_index)
    # the last row against the same statistics computed from last.pt by the explain layer
    run = open_run(cfg.out, "last")
    expected = batch_statistics(run.model, _normalised_images(run, val_index))
    for k in KEYS:
        assert rows[-1]["attention"][k] == pytest.approx(expected[k], rel=1e-4, abs=1e-6), k
    # step 0 is the network as initialised: rebuilt from the seed, it gives the same numbers
    from atloc.models import build_model
    torch.manual_seed(cfg.seed)
    start = batch_statistics(build_model("atloc", pretrained=False, dropout=cfg.dropout),
                             _normalised_images(run, val_index))
    for k in KEYS:  # (the entropy of near one-hot rows is sensitive to the channels-last rounding of training)
        assert rows[0]["attention_start"][k] == pytest.approx(start[k], rel=2e-3, abs=1e-6), k
    assert rows[0]["attention_start"]["row_max"] > 0.5  # the paper's init starts peaked (near one-hot)


def test_without_validation_every_epoch_reads_a_spread_of_training_frames(tiny_street, cache_dir, tmp_path, caplog):
    caplog.set_level(logging.INFO, logger="atloc.train.loop")
    out = tmp_path / "identity"
    assert main(tiny_args(tiny_street, out, cache_dir, "--val-fraction", "0", "--attention-init", "identity",
                          "--epochs", "2")) == 0
    rows = RunDir(out).read_metrics_log()
    assert TrainConfig.load(RunDir(out).config).attention_init == "identity"
    assert all("val" not in r for r in rows)
    n = min(DIAGNOSTIC_FRAMES, rows[0]["images"])
    for r in rows:
        assert r["attention"]["source"] == f"{r['attention']['frames']} training frames"
        assert 0 < r["attention"]["frames"] <= n
        assert 0 <= r["attention"]["row_entropy"] <= math.log(256) + 1e-9
        assert 1 / 256 - 1e-9 <= r["attention"]["row_max"] <= 1
    # the identity init starts with no branch at all, and training grows one
    assert rows[0]["attention_start"]["branch_ratio"] == 0.0
    assert rows[-1]["attention"]["branch_ratio"] > 0
    # and the summary line says so
    assert "attention entropy" in caplog.text


def test_models_without_attention_record_none(trained_basic_run):
    rows = RunDir(trained_basic_run).read_metrics_log()
    assert rows and all("attention" not in r and "attention_start" not in r for r in rows)


def test_a_resumed_run_keeps_its_init_and_logs_no_second_start(tiny_street, cache_dir, tmp_path):
    out = tmp_path / "resumed"
    assert main(tiny_args(tiny_street, out, cache_dir, "--attention-init", "identity", "--epochs", "1")) == 0
    assert main(["train", "--out", str(out), "--resume", "--epochs", "2", "--no-progress"]) == 0
    rows = RunDir(out).read_metrics_log()
    assert [("attention_start" in r) for r in rows] == [True, False]
    assert open_run(out, "last").model.attention_init == "identity"
    assert np.isfinite(rows[-1]["attention"]["row_entropy"])


def test_identity_init_on_a_model_without_attention_is_one_line(tiny_street, cache_dir, tmp_path, capsys):
    assert main(tiny_args(tiny_street, tmp_path / "basic", cache_dir, "--model", "atloc-basic",
                          "--attention-init", "identity")) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("atloc train: error: --attention-init identity: applies to atloc and atloc-plus")
    assert not (tmp_path / "basic" / "config.json").exists()
