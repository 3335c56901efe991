"""Errors by condition: bins of a toy set with a known answer, quantile edges, speed, the CLI, real data."""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pandas as pd
import pytest

from atloc.errors import AtLocError
from atloc.runs import open_run
from explain import robustness as rob
from explain.annotations import sequence_annotations
from explain.cache import open_sequence, sequence_features
from explain.saliency import sequence_images


def test_bins_of_a_toy_set():
    # 8 frames; errors chosen so each bin's median and mean are known
    values = np.array([0.00, 0.02, 0.06, 0.07, 0.08, 0.3, 0.5, np.nan])
    a = {"t_error_m": np.array([1.0, 3.0, 10.0, 20.0, 60.0, 5.0, 7.0, 99.0])}
    b = {"t_error_m": np.array([2.0, 2.0, 1.0, 1.0, 1.0, 4.0, 4.0, 99.0])}
    table = rob.bin_errors(values, {"a": a, "b": b}, rob.Condition("x", (0.0, 0.05, 0.2, math.inf)))
    got = table.set_index(["bin", "run"])
    assert list(dict.fromkeys(table["bin"])) == ["[0, 0.05)", "[0.05, 0.2)", "[0.2, inf)"]
    assert list(table.drop_duplicates("bin")["frames"]) == [2, 3, 2]  # the NaN frame is in no bin
    assert got.loc[("[0, 0.05)", "a"), "median_t_error_m"] == 2.0
    assert got.loc[("[0.05, 0.2)", "a"), "median_t_error_m"] == 20.0
    assert got.loc[("[0.05, 0.2)", "a"), "mean_t_error_m"] == pytest.approx(30.0)
    assert got.loc[("[0.2, inf)", "b"), "mean_t_error_m"] == 4.0
    # an edge value falls in the bin it opens
    edge = rob.bin_errors(np.array([0.05]), {"a": {"t_error_m": np.array([1.0])}},
                          rob.Condition("x", (0.0, 0.05, 1.0)))
    assert list(edge["frames"]) == [0, 1]
    # an empty bin is reported with NaN, not dropped
    assert math.isnan(edge.iloc[0]["median_t_error_m"])


def test_quantile_bins_hold_equal_counts_and_every_value():
    values = np.arange(100, dtype=float)
    edges = rob.bin_edges(values, rob.Condition("x", quantiles=4))
    table = rob.bin_errors(values, {"a": {"t_error_m": values}}, rob.Condition("x", quantiles=4))
    assert len(edges) == 5 and list(table["frames"]) == [25, 25, 25, 25]
    # constant values: one bin with all of them
    flat = rob.bin_errors(np.ones(7), {"a": {"t_error_m": np.ones(7)}}, rob.Condition("x", quantiles=4))
    assert list(flat["frames"]) == [7]


def test_labelled_bins():
    glare = rob.ANNOTATED["glare_strength"]
    table = rob.bin_errors(np.array([0.0, 0.0, 0.1, 0.5]), {"a": {"t_error_m": np.arange(4.0)}}, glare)
    assert list(table["bin"]) == ["none", "weak (< 0.2)", "strong (>= 0.2)"] and list(table["frames"]) == [2, 1, 1]


def test_speed_from_robotcar_timestamps(atloc_run):
    run = open_run(atloc_run)
    ref = open_sequence(run, "LOOP1")
    t = sequence_features(run, ref).t_true
    speed, unit = rob.frame_speed(ref, t)
    assert unit == "m/s" and speed.shape == (len(ref),)
    ts = ref.index.sequences[0].frame_ids / 1e6
    # between frames 3 and 4, recomputed by hand: the mean of the steps either side of frame 4
    steps = [np.linalg.norm(t[i + 1] - t[i]) / (ts[i + 1] - ts[i]) for i in (3, 4)]
    assert speed[4] == pytest.approx(np.mean(steps))


def test_cli_on_two_runs(atloc_run, basic_run, tmp_path, capsys):
    out = rob.main([atloc_run, basic_run], ["LOOP1", "LOOP2"], out=tmp_path / "rob")
    bins = pd.read_csv(next(out.glob("bins_*.csv")))
    frames = pd.read_csv(next(out.glob("frames_*.csv")))
    assert {"distractor_fraction", "light_level", "exposure", "crop_brightness", "glare_strength", "glare_crop",
            "route_position_m", "speed"} <= set(bins["condition"])
    assert set(bins["run"]) == {"atloc", "atloc-basic"}
    # every condition's bins count every frame once
    for condition, part in bins.groupby("condition"):
        assert part.drop_duplicates("bin")["frames"].sum() == len(frames), condition
    # a bin's median is that of the per-frame errors recomputed from the cache
    run = open_run(atloc_run)
    errors = np.concatenate([sequence_features(run, s).t_error_m for s in ("LOOP1", "LOOP2")])
    np.testing.assert_allclose(frames["t_error_m_atloc"], errors)
    row = bins[(bins["condition"] == "distractor_fraction") & (bins["run"] == "atloc") & (bins["frames"] > 0)].iloc[0]
    pick = (frames["distractor_fraction"] >= row["lo"]) & (frames["distractor_fraction"] < row["hi"])
    assert row["median_t_error_m"] == pytest.approx(np.median(errors[pick]))
    found = json.loads(next(out.glob("bins_*.json")).read_text())
    assert found["runs"] == ["atloc", "atloc-basic"]
    # each condition says whether it is of the crop the network sees or of the whole render
    want = {"distractor_fraction": "crop", "crop_brightness": "crop", "glare_crop": "crop", "light_level": "render",
            "exposure": "render", "glare_strength": "render", "route_position_m": "pose", "speed": "pose"}
    assert found["sources"] == want
    assert dict(bins.drop_duplicates("condition")[["condition", "source"]].to_numpy()) == want
    assert next(out.glob("bins_*.png")).stat().st_size > 10_000
    assert "wrote frames" in capsys.readouterr().out


def test_distractor_fraction_is_the_crops(atloc_run):
    run = open_run(atloc_run)
    table, _, _ = rob.frame_table([run], ["LOOP1", "LOOP2"])
    for seq in ("LOOP1", "LOOP2"):
        ref = open_sequence(run, seq)
        notes = sequence_annotations(ref)
        part = table[table["sequence"] == ref.label]
        masks = notes.crop_masks(run.config.data.resize, run.config.data.crop_size)
        np.testing.assert_allclose(part["distractor_fraction"], masks.mean(axis=(1, 2)), atol=1e-7)
        render = notes.values["distractor_fraction"]
        np.testing.assert_allclose(part["distractor_fraction_render"], render)
        assert np.abs(render - masks.mean(axis=(1, 2))).max() > 0.01  # the two differ on these frames
        # the crop's brightness is that of the crops the network sees
        crops = sequence_images(ref, np.arange(len(ref))).astype(np.float64)
        np.testing.assert_allclose(part["crop_brightness"], crops.mean(axis=(1, 2, 3)) / 255)
    assert "distractor_fraction_render" not in rob.CONDITIONS  # kept for comparison, not binned


def test_real_data_is_binned_by_place_and_speed(atloc_run, tmp_path, capsys):
    run = open_run(atloc_run)
    copy = tmp_path / "data"
    shutil.copytree(run.data_root, copy)
    for f in copy.rglob("atloc_annotations.npz"):
        f.unlink()
    out = rob.main([atloc_run], ["LOOP1"], root=copy, out=tmp_path / "real")
    bins = pd.read_csv(next(out.glob("bins_*.csv")))
    assert set(bins["condition"]) == {"route_position_m", "speed"}
    assert "no annotations (real data)" in capsys.readouterr().out


def test_runs_of_other_frames_are_refused(atloc_run, tmp_path):
    with pytest.raises(AtLocError, match="sequence 'NOPE' is not in"):
        rob.main([atloc_run], ["NOPE"], out=tmp_path / "x")
