"""atloc train / eval end to end on a tiny generated street; resume; checkpoints; bad input."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from atloc.cli import main
from atloc.evaluate import read_predictions_csv
from atloc.runs import RunDir
from atloc.runs.config import TrainConfig
from atloc.train.loop import TrainStep, TrainingError, train

from tests.conftest import tiny_args, tiny_config


def test_train_and_eval_end_to_end(tiny_street, cache_dir, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(tiny_args(tiny_street, out, cache_dir)) == 0
    run = RunDir(out)
    for path in (run.config, run.stats, run.last, run.best, run.metrics_log):
        assert path.is_file(), path
    rows = run.read_metrics_log()
    assert [r["epoch"] for r in rows] == [1, 2]
    for r in rows:
        assert {"loss", "t_abs", "q_abs", "beta", "gamma", "lr", "images_per_s", "epoch_s", "wall_s"} <= set(r)
        assert {"median_t_m", "mean_t_m", "median_r_deg", "mean_r_deg"} <= set(r["val"])
    assert rows[0]["gamma"] != -3.0  # the loss weights are learned
    cfg = TrainConfig.load(run.config)
    assert cfg.optim.epochs == 2 and cfg.data.crop_size == 32 and cfg.model == "atloc"
    stats = json.loads(run.stats.read_text())
    assert len(stats["pose"]["t_mean"]) == 3 and stats["pose"]["t_mean"][0] > 5e6  # UTM northing
    assert len(stats["image"]["std"]) == 3

    capsys.readouterr()
    assert main(["eval", str(out), "--seq", "LOOP1", "--workers", "0", "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "overall" in printed and "median" in printed
    metrics = json.loads(run.metrics.read_text())
    (seq_name, seq), = metrics["sequences"].items()
    assert seq["alias"] == "LOOP1"
    for key in ("frames", "median_t_m", "mean_t_m", "median_r_deg", "mean_r_deg", "baseline_median_t_m"):
        assert seq[key] is not None and metrics["overall"][key] is not None
    # tables, titles and file names carry the alias beside the folder name
    assert seq["label"] == f"LOOP1 ({seq_name})" and f"LOOP1 ({seq_name})" in printed
    csv = read_predictions_csv(run.predictions_csv(f"LOOP1_{seq_name}"))
    assert len(csv["timestamp"]) == seq["frames"]
    assert np.median(csv["t_error_m"]) == pytest.approx(seq["median_t_m"], rel=1e-5)
    assert np.all(np.diff(csv["timestamp"]) > 0)
    assert run.trajectory_plot(f"LOOP1_{seq_name}").stat().st_size > 10_000


def test_checkpoints_load_with_weights_only(tiny_street, cache_dir, tmp_path):
    out = tmp_path / "run"
    train(tiny_config(tiny_street, out, cache_dir, epochs=1))
    ck = torch.load(RunDir(out).last, weights_only=True)
    assert ck["epoch"] == 0 and ck["model_name"] == "atloc"
    assert "att.g.weight" in ck["model_state_dict"] and set(ck["criterion_state_dict"]) == {"beta", "gamma"}
    # the original-release loader reads our checkpoints too
    from atloc.models import load_original_checkpoint
    assert load_original_checkpoint(RunDir(out).last).name == "atloc"


# Resume must continue exactly: on CPU with the same thread count the weights
# come out bit-identical; the bound allows for a different reduction order.
RESUME_ATOL = 1e-6


def test_resume_matches_an_uninterrupted_run(tiny_street, cache_dir, tmp_path):
    full, split = tmp_path / "full", tmp_path / "split"
    train(tiny_config(tiny_street, full, cache_dir, epochs=2))
    train(tiny_config(tiny_street, split, cache_dir, epochs=1))
    assert main(tiny_args(tiny_street, split, cache_dir, "--resume", "--epochs", "2")) == 0
    a = torch.load(RunDir(full).last, weights_only=True)
    b = torch.load(RunDir(split).last, weights_only=True)
    assert a["epoch"] == b["epoch"] == 1
    for k, v in a["model_state_dict"].items():
        torch.testing.assert_close(b["model_state_dict"][k], v, atol=RESUME_ATOL, rtol=0, msg=k)
    for k, v in a["criterion_state_dict"].items():
        torch.testing.assert_close(b["criterion_state_dict"][k], v, atol=RESUME_ATOL, rtol=0)
    la, lb = RunDir(full).read_metrics_log(), RunDir(split).read_metrics_log()
    assert len(lb) == 2
    assert lb[1]["loss"] == pytest.approx(la[1]["loss"], abs=1e-5)
    assert lb[1]["val"]["median_t_m"] == pytest.approx(la[1]["val"]["median_t_m"], rel=1e-4)


def test_atloc_plus_trains_on_tuples(tiny_street, cache_dir, tmp_path):
    row = train(tiny_config(tiny_street, tmp_path / "plus", cache_dir, epochs=1, model="atloc-plus",
                            batch_size=4))
    assert {"t_rel", "q_rel", "beta_rel", "gamma_rel"} <= set(row)
    assert row["val"]["frames"] > 0


def test_nan_loss_stops_and_keeps_the_last_good_checkpoint(tiny_street, cache_dir, tmp_path, monkeypatch):
    out = tmp_path / "run"
    train(tiny_config(tiny_street, out, cache_dir, epochs=1))
    good = RunDir(out).last.read_bytes()
    calls = {"n": 0}
    original = TrainStep.forward

    def poisoned(self, x, y):
        calls["n"] += 1
        terms = original(self, x, y)
        if calls["n"] == 3:
            return terms._replace(total=terms.total * float("nan"))
        return terms

    monkeypatch.setattr(TrainStep, "forward", poisoned)
    cfg = tiny_config(tiny_street, out, cache_dir, epochs=3, resume=True)
    with pytest.raises(TrainingError, match=r"epoch 2, batch 3.*last.pt \(epoch 1\)"):
        train(cfg)
    assert RunDir(out).last.read_bytes() == good


def test_bad_root_fails_before_training(tmp_path, cache_dir, capsys):
    (tmp_path / "empty").mkdir()
    out = tmp_path / "run"
    assert main(tiny_args(tmp_path / "empty", out, cache_dir)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "error:" in err and "Traceback" not in err
    assert not RunDir(out).last.exists()


def test_bad_jitter_value_fails_before_anything_is_written(tiny_street, tmp_path, cache_dir, capsys):
    out = tmp_path / "run"
    assert main(tiny_args(tiny_street, out, cache_dir, "--jitter", "--jitter-hue", "0.7")) == 2
    err = capsys.readouterr().err
    assert "hue 0.7 is outside [0, 0.5]" in err and err.count("\n") == 1
    assert not RunDir(out).config.exists() and not RunDir(out).last.exists()


def test_jitter_settings_reach_the_training_set_only(tiny_street, cache_dir, tmp_path):
    from atloc.data.image_store import ImageStore
    from atloc.data.transforms import ColorJitter
    from atloc.runs.data import compute_run_stats, make_dataset, open_split

    cfg = tiny_config(tiny_street, tmp_path / "run", cache_dir, jitter=True, jitter_brightness=0.2, jitter_hue=0.0)
    index = open_split(cfg.data, "train")
    store = ImageStore.for_index(index, cfg.data.resize, cache_dir, progress=False)
    stats = compute_run_stats(index, store)
    assert make_dataset(index, store, stats, cfg.data, train=True).jitter == ColorJitter(0.2, 0.7, 0.7, 0.0)
    assert make_dataset(index, store, stats, cfg.data, train=False).jitter is None
    cfg.data.jitter = False
    assert make_dataset(index, store, stats, cfg.data, train=True).jitter is None
    assert make_dataset(index, store, stats, cfg.data, train=True).random_crop
    cfg.data.random_crop = False
    assert not make_dataset(index, store, stats, cfg.data, train=True).random_crop


def test_unwritable_run_dir(tiny_street, tmp_path, cache_dir, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert main(tiny_args(tiny_street, blocker / "run", cache_dir)) == 2
    err = capsys.readouterr().err
    assert "not writable" in err and err.count("\n") == 1


def test_existing_run_needs_resume_and_other_model_checkpoint_is_refused(tiny_street, cache_dir, tmp_path,
                                                                       capsys):
    out = tmp_path / "run"
    train(tiny_config(tiny_street, out, cache_dir, epochs=1))
    assert main(tiny_args(tiny_street, out, cache_dir)) == 2
    assert "--resume" in capsys.readouterr().err
    # a checkpoint of another model in the run's place
    other = tmp_path / "basic"
    train(tiny_config(tiny_street, other, cache_dir, epochs=1, model="atloc-basic"))
    RunDir(out).last.write_bytes(RunDir(other).last.read_bytes())
    assert main(tiny_args(tiny_street, out, cache_dir, "--resume", "--epochs", "2")) == 2
    err = capsys.readouterr().err
    assert "'atloc-basic' model" in err and err.count("\n") == 1


def test_eval_of_a_folder_that_is_not_a_run(tmp_path, capsys):
    assert main(["eval", str(tmp_path)]) == 2
    assert "config.json" in capsys.readouterr().err


def test_two_processes_with_gloo(tiny_street, cache_dir, tmp_path):
    out = tmp_path / "ddp"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port", "29533",
           "-m", "atloc", *tiny_args(tiny_street, out, cache_dir, "--epochs", "1")]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "2 process(es)" in proc.stderr
    rows = RunDir(out).read_metrics_log()
    assert len(rows) == 1  # rank 0 alone writes
    assert rows[0]["val"]["frames"] > 0
    ck = torch.load(RunDir(out).last, weights_only=True)
    assert not any(k.startswith("module.") for k in ck["model_state_dict"])
    # an error found on rank 0 alone (the run exists, no --resume) stops every rank, not only rank 0
    again = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120)
    assert again.returncode != 0 and "--resume" in again.stderr
