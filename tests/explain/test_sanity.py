"""Sanity checks: the verdict's rule on series whose answer is known, every number against the same similarity
computed another way, the cache keyed by the randomisation, the controls, the files and the command line."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from scipy.stats import spearmanr

import explain.control_runs as control_runs
import explain.controls as controls
import explain.sanity as san
import explain.sanity_verdict as verdict
from atloc.errors import AtLocError
from atloc.runs import open_run
from explain.cache import frame_batches, open_sequence
from explain.randomise import Randomisation, check_modes, fresh_model, model_stages, randomised_copy
from explain.saliency_methods import saliency_maps, saliency_method


def _series(mean: float, n: int = 120, sd: float = 0.02, seed: int = 0) -> np.ndarray:
    return mean + sd * np.random.default_rng(seed).standard_normal(n)


def test_a_map_that_depends_on_learning_passes():
    v, _ = verdict.decide(trained_vs_random=_series(0.1), seeds=_series(0.8, seed=1),
                          trained_vs_input=_series(0.3, seed=2), random_vs_input=_series(0.5, seed=3))
    assert v.verdict == verdict.PASSES


def test_a_map_as_close_to_the_random_models_as_to_another_seed_fails():
    v, tests = verdict.decide(_series(0.7), _series(0.7, seed=1), _series(0.3, seed=2), _series(0.5, seed=3))
    assert v.verdict == verdict.FAILS and "no farther from the fully randomised" in v.reason
    assert tests["seeds_minus_random"].lo < 0 < tests["seeds_minus_random"].hi


def test_a_map_closer_to_the_input_than_the_random_models_map_fails():
    v, _ = verdict.decide(_series(0.1), _series(0.8, seed=1), _series(0.6, seed=2), _series(0.4, seed=3))
    assert v.verdict == verdict.FAILS and "closer to the input alone" in v.reason
    assert "randomised" not in v.reason.split(";")[0][:20]


def test_the_permuted_pose_model_counts_when_present():
    args = (_series(0.1), _series(0.8, seed=1), _series(0.3, seed=2), _series(0.5, seed=3))
    assert verdict.decide(*args, trained_vs_permuted=_series(0.2, seed=4))[0].verdict == verdict.PASSES
    v, _ = verdict.decide(*args, trained_vs_permuted=_series(0.8, seed=4))
    assert v.verdict == verdict.FAILS and "permuted-pose" in v.reason


def test_without_a_second_seed_nothing_passes():
    v, _ = verdict.decide(_series(0.1), None, _series(0.3), _series(0.5))
    assert v.verdict == verdict.FAILS and "--train-controls" in v.reason


def test_too_few_frames_give_no_verdict():
    v, _ = verdict.decide(_series(0.1, n=3), _series(0.8, n=3), _series(0.3, n=3), _series(0.5, n=3))
    assert v.verdict == verdict.TOO_SHORT and v.reason


def _direct_maps(model, ref, rows, method="gradxinput", target="t_norm"):
    (_, _, x), = frame_batches(ref, len(rows), rows)
    return saliency_maps(model, x, method, target, ref.dataset.targets[rows]).numpy()


def test_every_similarity_is_the_one_computed_from_maps_made_directly(atloc_run):
    run = open_run(atloc_run)
    ref = open_sequence(run, "LOOP1")
    rows = np.arange(6)
    table, maps = san.sanity_table(ref, saliency_method("gradxinput"), "t_norm", rows, seed_ref=ref,
                                   permuted_ref=None, seed=2, modes=("cascade", "independent"))
    stages = model_stages(run.model)
    # a stage randomised: the maps of the copy made by hand, their Spearman correlation with the trained maps
    trained = _direct_maps(run.model, ref, rows)
    for r in (Randomisation("cascade", 3, 2), Randomisation("independent", 5, 2)):
        mine = _direct_maps(randomised_copy(run.model, r), ref, rows)
        np.testing.assert_allclose(maps[controls.variant_name(r)].absolute, mine, atol=2e-3)  # stored in fp16
        got = table[(table["comparison"] == controls.variant_name(r)) & (table["measure"] == "spearman")]
        want = [spearmanr(a.ravel(), b.ravel()).statistic for a, b in zip(maps["trained"].absolute,
                                                                          maps[controls.variant_name(r)].absolute)]
        np.testing.assert_allclose(got.sort_values("frame")["similarity"], want, atol=1e-9)
    # the full cascade is the fresh network of the seed: a network that learnt nothing
    full = _direct_maps(fresh_model(run.model, 2).eval(), ref, rows)
    np.testing.assert_allclose(maps[controls.variant_name(Randomisation("cascade", len(stages), 2))].absolute, full,
                               atol=2e-3)
    assert not np.allclose(full, trained, atol=0.05)
    # the same run as its own second seed: identical maps, similarity exactly 1 on every measure
    seeds = table[table["comparison"] == "seed"]
    assert set(seeds["measure"]) == {"spearman", "spearman_signed", "ssim", "hog"}
    np.testing.assert_allclose(seeds["similarity"], 1.0, atol=1e-9)
    # the input-alone map is |x| max over channels, no model
    (_, _, x), = frame_batches(ref, len(rows), rows)
    want = x.abs().amax(1) / x.abs().amax(1).flatten(1).amax(1)[:, None, None]
    np.testing.assert_allclose(maps["input"].absolute, want.numpy(), atol=1e-6)


def test_maps_are_cached_per_randomisation_and_its_seed(atloc_run, monkeypatch):
    ref = open_sequence(open_run(atloc_run), "LOOP1")
    calls = []
    real = controls.compute_maps
    monkeypatch.setattr(controls, "compute_maps", lambda ref, model, *a: calls.append(a[:1]) or real(ref, model, *a))
    rows = np.arange(4)
    gradient = saliency_method("saliency")
    a = controls.model_maps(ref, gradient, "x", rows, Randomisation("cascade", 2, 0))
    b = controls.model_maps(ref, gradient, "x", rows, Randomisation("cascade", 2, 0))
    assert len(calls) == 1 and np.array_equal(a.absolute, b.absolute) and a.signed is not None
    controls.model_maps(ref, gradient, "x", rows, Randomisation("cascade", 2, 1))  # another seed
    controls.model_maps(ref, gradient, "x", rows, Randomisation("independent", 2, 0))  # another stage set
    controls.model_maps(ref, gradient, "x", rows[:2], Randomisation("cascade", 2, 0))  # other frames
    assert len(calls) == 4
    key = controls.sanity_key(ref, gradient, "x", rows, Randomisation("independent", 3, 5))
    assert key["randomisation"] == {"mode": "independent", "depth": 3, "seed": 5, "stages": ["fc"]}


def test_main_writes_the_tables_figures_and_a_verdict_the_app_reads(atloc_run, capsys):
    out = san.main(atloc_run, "LOOP1", method=["gradxinput", "gradcam"], target=["x"], frames=list(range(8)),
                   seed_run=atloc_run, progress=False)
    printed = capsys.readouterr().out
    assert "LOOP1" in printed and "gradxinput of x (8 frames)" in printed
    for stem in ("gradxinput_x", "gradcam_x"):
        frames = pd.read_csv(out / f"frames_{stem}.csv")
        assert {"frame", "comparison", "mode", "depth", "label", "measure", "similarity"} <= set(frames.columns)
        assert set(frames["frame"]) == set(range(8))
        summary = json.loads((out / f"summary_{stem}.json").read_text())
        assert summary["verdict"] in (verdict.PASSES, verdict.FAILS, verdict.TOO_SHORT) and summary["reason"]
        assert summary["stages"] == ["heads", "attention", "fc", "layer4", "layer3", "layer2", "layer1", "conv1"]
        assert (out / f"sanity_{stem}.png").stat().st_size > 10_000
        assert (out / f"examples_{stem}.png").stat().st_size > 5_000
    assert "spearman_signed" in set(pd.read_csv(out / "frames_gradxinput_x.csv")["measure"])
    # by default the cascade alone: the verdict's randomisation, one map per stage, none one stage at a time
    cascade = pd.read_csv(out / "frames_gradxinput_x.csv")
    assert set(cascade["mode"]) == {"cascade", "reference"} and summary["modes"] == ["cascade"]
    assert cascade[cascade["mode"] == "cascade"]["depth"].nunique() == 8
    assert "spearman_signed" not in set(pd.read_csv(out / "frames_gradcam_x.csv")["measure"])  # no sign
    run = open_run(atloc_run)
    said = san.read_verdict(run, "LOOP1", "gradxinput", "x")
    assert said["verdict"] == json.loads((out / "summary_gradxinput_x.json").read_text())["verdict"]
    assert san.read_verdict(run, "LOOP1", "saliency", "x") is None  # not run for that method
    caption = san.verdict_caption(run, "LOOP1", "gradxinput", "x")
    assert caption.startswith(f"sanity check of gradxinput of x on {said['sequence']}: {said['verdict']} — ")
    assert "not run for this checkpoint" in san.verdict_caption(run, "LOOP1", "saliency", "x")


def test_the_command_line_and_its_one_line_errors(atloc_run, capsys):
    from atloc.cli import main as atloc_main

    assert atloc_main(["explain", "sanity", "--run", str(atloc_run), "--seq", "LOOP1", "--frames", "0", "1", "2",
                       "--examples", "0", "--no-progress"]) == 0
    assert "gradxinput of t_norm (3 frames): fails — no second trained seed" in capsys.readouterr().out
    assert atloc_main(["explain", "sanity", "--run", str(atloc_run), "--frames", "0", "1", "--examples", "0",
                       "--modes", "independent", "cascade", "--no-progress"]) == 0
    capsys.readouterr()
    (written,) = (atloc_run / "explain" / "sanity").glob("*/frames_gradxinput_t_norm.csv")
    both = pd.read_csv(written)
    assert set(both["mode"]) == {"cascade", "independent", "reference"}
    with pytest.raises(AtLocError, match="randomisation mode 'sideways'"):
        check_modes(["sideways"])
    assert atloc_main(["explain", "sanity", "--run", str(atloc_run), "--method", "nope"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "method 'nope' does not exist" in err[0]
    assert atloc_main(["explain", "sanity", "--run", str(atloc_run), "--seed-run", str(atloc_run / "nothing")]) == 2
    assert "nothing" in capsys.readouterr().err


def test_controls_are_trained_with_the_runs_config_and_found_again(atloc_run, monkeypatch):
    run = open_run(atloc_run)
    cfgs = control_runs.control_configs(run)
    assert set(cfgs) == {"seed-1", "permuted-poses"}
    assert cfgs["seed-1"].seed == run.config.seed + 1 and cfgs["seed-1"].data.permute_poses is None
    assert cfgs["permuted-poses"].data.permute_poses == run.config.seed
    assert cfgs["permuted-poses"].seed == run.config.seed and cfgs["permuted-poses"].optim == run.config.optim
    trained = []
    monkeypatch.setattr("atloc.train.concurrent.train_runs", lambda todo, progress: trained.extend(todo))
    control_runs.train_missing_controls(run, progress=False)
    assert sorted(c.out.name for c in trained) == ["permuted-poses", "seed-1"]
    assert all(c.out.parent == atloc_run / "explain" / "sanity" / "controls" for c in trained)
