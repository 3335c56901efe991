"""atloc train / eval end to end on a tiny generated street; resume; seeds; the schedule; bad input."""

import json
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from atloc.cli import main
from atloc.precision import resolve_precision
from atloc.runs import RunDir, TrainConfig
from atloc.runs.predictions import read_predictions_csv
from atloc.runs.checkpoint import save_checkpoint
from atloc.train.loop import TrainStep, TrainingError, lr_factor, train

from tests.atloc.train.ddp_worker import record_training_samples
from tests.helpers import RESUME_ATOL, TIMING_KEYS, free_port, tiny_args, tiny_config


@pytest.mark.slow
def test_train_and_eval_end_to_end(tiny_street, cache_dir, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(tiny_args(tiny_street, out, cache_dir)) == 0
    run = RunDir(out)
    for path in (run.config, run.stats, run.last, run.best, run.metrics_log):
        assert path.is_file(), path
    rows = run.read_metrics_log()
    assert [r["epoch"] for r in rows] == [1, 2]
    for r in rows:
        assert {"loss", "t_abs", "q_abs", "beta", "gamma", "lr", "images", "images_per_s", "epoch_s", "wall_s",
                "precision"} <= set(r)
        assert {"median_t_m", "mean_t_m", "median_r_deg", "mean_r_deg", "source"} <= set(r["val"])
    assert rows[0]["gamma"] != -3.0  # the loss weights are learned
    cfg = TrainConfig.load(run.config)
    assert cfg.optim.epochs == 2 and cfg.data.crop_size == 32 and cfg.model == "atloc"
    stats = json.loads(run.stats.read_text())
    assert len(stats["pose"]["t_mean"]) == 3 and stats["pose"]["t_mean"][0] > 5e6  # UTM northing
    assert len(stats["image"]["std"]) == 3

    capsys.readouterr()
    assert main(["eval", str(out), "--seq", "LOOP1", "--workers", "0", "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "overall" in printed and "median" in printed and "best.pt" in printed
    metrics = json.loads(run.metrics.read_text())
    (seq_name, seq), = metrics["sequences"].items()
    assert seq["alias"] == "LOOP1" and metrics["checkpoint"] == str(run.best)
    for key in ("frames", "median_t_m", "mean_t_m", "median_r_deg", "mean_r_deg", "baseline_median_t_m"):
        assert seq[key] is not None and metrics["overall"][key] is not None
    # tables, titles and file names carry the alias beside the folder name
    assert seq["label"] == f"LOOP1 ({seq_name})" and f"LOOP1 ({seq_name})" in printed
    csv = read_predictions_csv(run.predictions_csv(f"LOOP1_{seq_name}"))
    assert len(csv["timestamp"]) == seq["frames"]
    assert np.median(csv["t_error_m"]) == pytest.approx(seq["median_t_m"], rel=1e-5)
    assert np.all(np.diff(csv["timestamp"]) > 0)
    assert run.trajectory_plot(f"LOOP1_{seq_name}").stat().st_size > 10_000


def test_checkpoints_load_with_weights_only(trained_run):
    ck = torch.load(RunDir(trained_run).last, weights_only=True)
    assert ck["epoch"] == 1 and ck["model_name"] == "atloc"
    assert "att.g.weight" in ck["model_state_dict"] and set(ck["criterion_state_dict"]) == {"beta", "gamma"}
    # the original-release loader reads our checkpoints too
    from atloc.models import load_original_checkpoint
    assert load_original_checkpoint(RunDir(trained_run).last).name == "atloc"


# ---------------------------------------------------------------- the schedule


def test_lr_factor_warmup_then_cosine():
    total, warm = 100, 10
    assert [lr_factor("cosine", s, total, warm) for s in (0, 4, 9)] == pytest.approx([0.1, 0.5, 1.0])
    assert lr_factor("cosine", 10, total, warm) == pytest.approx(1.0)
    assert lr_factor("cosine", 55, total, warm) == pytest.approx(0.5)  # half-way through the decay
    assert lr_factor("cosine", 99, total, warm) == pytest.approx(0.5 * (1 + math.cos(math.pi * 89 / 90)))
    assert lr_factor("cosine", 150, total, warm) == pytest.approx(0.0)  # never negative past the end
    assert lr_factor("none", 4, total, warm) == pytest.approx(0.5) and lr_factor("none", 50, total, warm) == 1.0
    assert lr_factor("none", 3, total, 0) == 1.0
    with pytest.raises(ValueError):
        lr_factor("step", 0, total, 0)


def test_the_fused_adam_training_uses_makes_the_update_of_the_plain_one():
    """``make_optimizer``'s fused kernel against Adam's per-parameter loop, fed the same gradients at every step
    (two groups, weight decay on one): the same parameters after several steps, to float rounding. (Trained
    on their own gradients the two drift apart within steps, as any rounding change does: Adam turns a gradient
    that is zero but for rounding into a step of the full learning rate.)"""
    from atloc.losses import build_criterion
    from atloc.models import build_model
    from atloc.train.loop import make_optimizer

    torch.manual_seed(0)
    model, criterion = build_model("atloc", pretrained=False, dropout=0.0).train(), build_criterion("atloc")
    params = [*model.parameters(), *criterion.parameters()]
    start = [p.detach().clone() for p in params]
    twins = [p.detach().clone().requires_grad_() for p in params]
    n_model = len(list(model.parameters()))

    def groups(ps):
        return [{"params": ps[:n_model], "weight_decay": 1e-4}, {"params": ps[n_model:], "weight_decay": 0.0}]

    fused = make_optimizer(groups(params), 1e-3, torch.device("cpu"))
    plain = torch.optim.Adam(groups(twins), lr=1e-3)
    assert fused.defaults["fused"] and not plain.defaults["fused"]
    g = torch.Generator().manual_seed(1)
    for _ in range(5):
        x, y = torch.randn(4, 3, 32, 32, generator=g), torch.randn(4, 6, generator=g)
        fused.zero_grad()
        criterion(model(x), y).total.backward()
        for p, twin in zip(params, twins):
            twin.grad = p.grad.clone()
        fused.step()
        plain.step()
        assert max((p - t).abs().max().item() for p, t in zip(params, twins)) < 1e-6
    assert max((p - s).abs().max().item() for p, s in zip(params, start)) > 1e-3  # and they did move


# ---------------------------------------------------------------- resume and seeds

# Resume must continue exactly, within RESUME_ATOL (tests/helpers.py).


def _kill_after_first_epoch(args: list[str], run: RunDir) -> None:
    """Run ``atloc`` + args in a subprocess and SIGKILL it once its first epoch is logged."""
    proc = subprocess.Popen([sys.executable, "-m", "atloc", *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, env={**os.environ, "OMP_NUM_THREADS": str(torch.get_num_threads())})
    deadline = time.monotonic() + 240
    while len(run.read_metrics_log()) < 1:
        if proc.poll() is not None:
            pytest.fail(f"training ended before its first epoch: {proc.stderr.read().decode()[-2000:]}")
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail("no epoch logged in time")
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()


@pytest.mark.slow
def test_a_killed_cosine_run_resumed_with_only_out_and_epochs_matches_an_uninterrupted_one(
        tiny_street, cache_dir, tmp_path):
    # the precision this machine's `auto` chose, for both runs: the killed run's process measures again, and
    # under load it may choose the other and train other weights (the likely cause of a mismatch CI saw)
    flags = ["--epochs", "3", "--schedule", "cosine", "--warmup-epochs", "1", "--seed", "5",
             "--precision", resolve_precision("auto", "cpu")]
    full, split = RunDir(tmp_path / "full"), RunDir(tmp_path / "split")
    assert main(tiny_args(tiny_street, full.path, cache_dir, *flags)) == 0
    _kill_after_first_epoch(tiny_args(tiny_street, split.path, cache_dir, *flags), split)
    assert torch.load(split.last, weights_only=True)["epoch"] in (0, 1)  # killed during epoch 2 (or just after)
    # the resumed run keeps its config: schedule, warm-up, seed, data all come from config.json
    assert main(["train", "--out", str(split.path), "--resume", "--epochs", "3", "--no-progress"]) == 0
    a, b = torch.load(full.last, weights_only=True), torch.load(split.last, weights_only=True)
    assert a["epoch"] == b["epoch"] == 2
    for k, v in a["model_state_dict"].items():
        torch.testing.assert_close(b["model_state_dict"][k], v, atol=RESUME_ATOL, rtol=0, msg=k)
    for k, v in a["criterion_state_dict"].items():
        torch.testing.assert_close(b["criterion_state_dict"][k], v, atol=RESUME_ATOL, rtol=0)
    la, lb = full.read_metrics_log(), split.read_metrics_log()
    assert [r["epoch"] for r in lb] == [1, 2, 3]
    assert {r["precision"] for r in la} == {r["precision"] for r in lb} == {flags[-1]}
    assert [r["lr"] for r in lb] == pytest.approx([r["lr"] for r in la], rel=1e-9)
    assert la[0]["lr"] > la[1]["lr"] > la[2]["lr"] == pytest.approx(0.0, abs=1e-12)  # warm-up, then cosine to 0
    assert lb[-1]["val"]["median_t_m"] == pytest.approx(la[-1]["val"]["median_t_m"], rel=1e-4)
    # best.pt: the same epoch, the same weights
    ba, bb = torch.load(full.best, weights_only=True), torch.load(split.best, weights_only=True)
    assert ba["epoch"] == bb["epoch"] and ba["best_median_t_m"] == pytest.approx(bb["best_median_t_m"], rel=1e-4)
    for k, v in ba["model_state_dict"].items():
        torch.testing.assert_close(bb["model_state_dict"][k], v, atol=RESUME_ATOL, rtol=0, msg=k)
    assert TrainConfig.load(split.config).optim.schedule == "cosine"


def test_the_best_score_survives_a_resume(trained_run, copy_run):
    """A resumed run must keep comparing against the best validation so far, not start again from infinity."""
    run = RunDir(copy_run(trained_run))
    ck = torch.load(run.last, weights_only=True)
    save_checkpoint(run.last, {**ck, "best_median_t_m": 1e-9})  # a best no later epoch can beat
    best_before = run.best.read_bytes()
    assert main(["train", "--out", str(run.path), "--resume", "--epochs", "3", "--no-progress"]) == 0
    assert run.read_metrics_log()[-1]["epoch"] == 3
    assert run.best.read_bytes() == best_before
    assert torch.load(run.last, weights_only=True)["best_median_t_m"] == 1e-9


@pytest.mark.slow
def test_the_same_seed_gives_the_same_weights_and_metrics_another_seed_others(tiny_street, cache_dir, tmp_path, monkeypatch):
    drawn = record_training_samples(monkeypatch.setattr)


    def run(name, seed):
        drawn.clear()
        train(tiny_config(tiny_street, tmp_path / name, cache_dir, epochs=1, seed=seed))
        rows = [{k: v for k, v in r.items() if k not in TIMING_KEYS} for r in RunDir(tmp_path / name).read_metrics_log()]
        return torch.load(RunDir(tmp_path / name).last, weights_only=True)["model_state_dict"], list(drawn), rows

    (a, order_a, rows_a), (b, order_b, rows_b), (c, order_c, rows_c) = run("a", 0), run("b", 0), run("c", 1)
    for k in a:
        torch.testing.assert_close(a[k], b[k], atol=0, rtol=0, msg=k)
    assert order_a == order_b
    # the same metrics to the last digit: loss terms, loss weights, validation errors, attention diagnostics
    assert rows_a == rows_b and rows_a != rows_c and "val" in rows_a[0] and "attention" in rows_a[0]
    assert max((a[k].float() - c[k].float()).abs().max().item() for k in a) > 1e-3
    # the seed drives the data order too, not only the initial weights
    assert len(order_a) == len(order_c) > 0 and order_a != order_c


@pytest.mark.slow
def test_a_resumed_auto_run_keeps_the_precision_it_trained_with(tiny_street, cache_dir, tmp_path, monkeypatch):
    """``--precision auto`` is measured; a resume on a machine that now measures otherwise must not switch."""
    import atloc.precision

    out = tmp_path / "run"
    monkeypatch.setattr(atloc.precision, "cpu_precision_timing", lambda: {"speedup": 3.0})  # bf16 wins
    train(tiny_config(tiny_street, out, cache_dir, epochs=1, precision="auto"))
    monkeypatch.setattr(atloc.precision, "cpu_precision_timing", lambda: {"speedup": 0.5})  # now fp32 would
    train(tiny_config(tiny_street, out, cache_dir, epochs=2, precision="auto", resume=True))
    assert [r["precision"] for r in RunDir(out).read_metrics_log()] == ["bf16", "bf16"]
    # an explicit flag still decides
    train(tiny_config(tiny_street, out, cache_dir, epochs=3, precision="fp32", resume=True))
    assert RunDir(out).read_metrics_log()[-1]["precision"] == "fp32"


@pytest.mark.slow
def test_a_zero_time_cap_stops_after_the_first_epoch(tiny_street, cache_dir, tmp_path):
    row = train(tiny_config(tiny_street, tmp_path / "run", cache_dir, epochs=3, max_minutes=1e-9))
    assert row["epoch"] == 1 and row["stopped"] == "max_minutes" and "val" in row
    assert [r["epoch"] for r in RunDir(tmp_path / "run").read_metrics_log()] == [1]


@pytest.mark.slow
def test_atloc_plus_trains_on_tuples(tiny_street, cache_dir, tmp_path):
    row = train(tiny_config(tiny_street, tmp_path / "plus", cache_dir, epochs=1, model="atloc-plus",
                            batch_size=4, relative="pose"))
    assert {"t_rel", "q_rel", "beta_rel", "gamma_rel"} <= set(row)
    assert row["val"]["frames"] > 0


def test_nan_loss_stops_and_keeps_the_last_good_checkpoint(trained_run, copy_run, monkeypatch):
    out = copy_run(trained_run)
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
    cfg = TrainConfig.load(RunDir(out).config)
    cfg.out, cfg.resume, cfg.optim.epochs = out, True, 4
    with pytest.raises(TrainingError, match=r"epoch 3, batch 3.*last.pt \(epoch 2\)"):
        train(cfg)
    assert RunDir(out).last.read_bytes() == good


# ---------------------------------------------------------------- bad input


def test_bad_root_fails_before_training(tmp_path, cache_dir, capsys):
    (tmp_path / "empty").mkdir()
    out = tmp_path / "run"
    assert main(tiny_args(tmp_path / "empty", out, cache_dir)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "error:" in err and "Traceback" not in err
    assert not RunDir(out).last.exists()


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


def test_permuted_poses_reach_the_training_set_only_and_keep_every_pose(tiny_street, cache_dir, tmp_path):
    from atloc.data.image_store import ImageStore
    from atloc.runs.data import compute_run_stats, make_dataset, open_split

    cfg = tiny_config(tiny_street, tmp_path / "run", cache_dir, permute_poses=3)
    index = open_split(cfg.data, "train")
    store = ImageStore.for_index(index, cfg.data.resize, cache_dir, progress=False)
    stats = compute_run_stats(index, store)
    real = make_dataset(index, store, stats, cfg.data, train=False).targets
    shuffled = make_dataset(index, store, stats, cfg.data, train=True).targets
    assert not torch.equal(shuffled, real)
    # a permutation of the frames' own poses: the same rows, each once
    order = [int(torch.nonzero((real == row).all(dim=1))[0]) for row in shuffled]
    assert sorted(order) == list(range(len(real)))
    assert sum(o != i for i, o in enumerate(order)) > len(real) // 2
    state = torch.get_rng_state()
    again = make_dataset(index, store, stats, cfg.data, train=True).targets
    assert torch.equal(again, shuffled) and torch.equal(torch.get_rng_state(), state)
    cfg.data.permute_poses = 4
    assert not torch.equal(make_dataset(index, store, stats, cfg.data, train=True).targets, shuffled)


def test_unwritable_run_dir(tiny_street, tmp_path, cache_dir, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert main(tiny_args(tiny_street, blocker / "run", cache_dir)) == 2
    err = capsys.readouterr().err
    assert "not writable" in err and err.count("\n") == 1


def test_existing_run_needs_resume_and_other_model_checkpoint_is_refused(tiny_street, cache_dir, trained_run,
                                                                       copy_run, capsys):
    out = copy_run(trained_run)
    before = RunDir(out).last.read_bytes()
    assert main(tiny_args(tiny_street, out, cache_dir)) == 2
    assert "--resume" in capsys.readouterr().err
    assert RunDir(out).last.read_bytes() == before
    # a checkpoint of another model in the run's place (written directly: no training needed)
    foreign = torch.load(RunDir(out).last, weights_only=True)
    save_checkpoint(RunDir(out).last, {**foreign, "model_name": "atloc-basic"})
    assert main(["train", "--out", str(out), "--resume", "--epochs", "3", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "'atloc-basic' model" in err and "'atloc'" in err and err.count("\n") == 1


def test_eval_of_a_folder_that_is_not_a_run(tmp_path, capsys):
    assert main(["eval", str(tmp_path)]) == 2
    assert "config.json" in capsys.readouterr().err


@pytest.mark.slow
def test_two_processes_with_torchrun(tiny_street, cache_dir, tmp_path):
    out = tmp_path / "ddp"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port",
           str(free_port()), "-m", "atloc", *tiny_args(tiny_street, out, cache_dir, "--epochs", "1")]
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
