"""The distractor share on runs (masks on the crop, the CLI's outputs, real data without masks) and the attention
summaries; the nulls and the bootstrap on hand-made data are in test_distractor_nulls.py."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pandas as pd
import pytest
import torch

import explain.attention as att
import explain.distractors as dis
from atloc.data.synth.annotations import load_annotations
from atloc.errors import AtLocError
from atloc.runs import open_run
from explain.annotations import sequence_annotations
from explain.cache import open_sequence, sequence_features


def test_share_of_a_map_on_the_mask_is_one_and_of_a_uniform_map_the_area():
    rng = np.random.default_rng(0)
    masks = (rng.random((4, 16, 16)) < 0.3).astype(np.float32)
    on_mask = masks * rng.random((4, 16, 16))
    share, area = dis.distractor_share(on_mask, masks)
    np.testing.assert_allclose(share, 1.0)
    share, area = dis.distractor_share(np.ones_like(masks), masks)
    np.testing.assert_allclose(share, masks.mean(axis=(1, 2)))
    np.testing.assert_allclose(dis.share_ratio(share, area), 1.0)
    off = (1 - masks) * rng.random((4, 16, 16))
    assert (dis.distractor_share(off, masks)[0] == 0).all()
    # fractional coverage counts in proportion, an empty map has no share, small areas are left out
    share, _ = dis.distractor_share(np.ones((1, 2, 2)), np.array([[[0.5, 0.0], [0.0, 0.0]]]))
    assert share[0] == pytest.approx(0.125)
    assert np.isnan(dis.distractor_share(np.zeros((1, 2, 2)), np.ones((1, 2, 2)))[0][0])
    assert np.isnan(dis.share_ratio(np.array([0.5]), np.array([0.001]))[0])


def test_crop_masks_follow_the_test_time_geometry(atloc_run):
    run = open_run(atloc_run)
    ref = open_sequence(run, "LOOP1")
    notes = sequence_annotations(ref)
    raw = load_annotations(ref.index.scene_dir / ref.name)
    assert notes.masks.shape == raw["distractor_mask"].shape  # 48x64 render = the stored image size here
    masks = notes.crop_masks(run.config.data.resize, run.config.data.crop_size)
    # the store keeps 48x64 (short side 48), the 32x32 centre crop starts at row 8, column 16
    np.testing.assert_array_equal(masks, raw["distractor_mask"][:, 8:40, 16:48].astype(np.float32))
    half = notes.crop_masks(24, 16)  # half size: 2x2 area averages of the mask, then the centre crop
    down = raw["distractor_mask"].astype(np.float32).reshape(-1, 24, 2, 32, 2).mean(axis=(2, 4))
    np.testing.assert_allclose(half, down[:, 4:20, 8:24], atol=1e-6)


def test_cli_compares_two_runs_and_writes_csv_and_plot(atloc_run, basic_run, capsys):
    code = dis.cli(["--run", str(atloc_run), "--run", str(basic_run), "--no-progress"])
    assert code == 0, capsys.readouterr().err
    folder = atloc_run / "explain" / "distractors"
    summary = pd.read_csv(folder / "summary_gradxinput_t_norm.csv")
    controls = [dis.control_label(r, c) for r in ("atloc", "atloc-basic") for c in dis.CONTROLS]
    assert set(summary["run"]) == {"atloc", "atloc-basic", *controls} and len(summary) == 12  # 2 seqs x 2 runs x 3
    frames = pd.read_csv(folder / "frames_gradxinput_t_norm.csv")
    for label in ("atloc", "atloc-basic"):
        assert {f"{c}_{label}" for c in ("share", "null_permutation", "null_mean_map", "ratio_uniform",
                                         "ratio_permutation", "ratio_mean_map")} <= set(frames.columns)
    # the old number, the mean of the per-frame share / area, is kept as the uniform null's
    loop1 = frames[frames["sequence"].str.startswith("LOOP1")]
    counted = loop1["distractor_area"] >= dis.MIN_AREA
    want = (loop1.loc[counted, "share_atloc"] / loop1.loc[counted, "distractor_area"]).mean()
    row = summary[(summary["run"] == "atloc") & summary["sequence"].str.startswith("LOOP1")].iloc[0]
    assert row["mean_ratio_uniform"] == pytest.approx(want)
    # the ratios are of means over the counted frames, recomputed from the frame CSV, inside their intervals
    for name, null in (("uniform", "distractor_area"), ("permutation", "null_permutation_atloc"),
                       ("mean_map", "null_mean_map_atloc")):
        keep = counted & loop1[null].notna()
        assert row[f"ratio_{name}"] == pytest.approx(loop1.loc[keep, "share_atloc"].sum() / loop1.loc[keep, null].sum())
        assert row[f"ratio_{name}_lo"] <= row[f"ratio_{name}"] <= row[f"ratio_{name}_hi"]
    assert row["verdict"] in (dis.LOOKS_AWAY, dis.LOOKS_AT, dis.NO_EVIDENCE, dis.NOT_SPECIFIC, dis.TOO_SHORT)
    # beside it, its controls: the difference of its ratio and each control's, as their own rows give them
    for control in dis.CONTROLS:
        theirs = summary[(summary["run"] == dis.control_label("atloc", control))
                         & summary["sequence"].str.startswith("LOOP1")].iloc[0]
        for name in ("permutation", "mean_map"):
            key = f"diff_{control}_{name}"
            assert row[key] == pytest.approx(row[f"ratio_{name}"] - theirs[f"ratio_{name}"])
            assert row[f"{key}_lo"] <= row[key] <= row[f"{key}_hi"]
    assert row["block_length"] == loop1["block_length"].iloc[0] >= 1
    found = json.loads((folder / "summary_gradxinput_t_norm.json").read_text())
    assert len(found["summary"]) == 12 and found["level"] == dis.LEVEL
    assert "recomputed" in row["interval_method"] and row["interval_groups"] >= 2  # explain.intervals, nulls rebuilt
    assert found["summary"][0]["ratio_permutation_lo"] == pytest.approx(summary.iloc[0]["ratio_permutation_lo"])
    out = capsys.readouterr().out
    assert out.count("observed / permutation null") == 12 and "LOOP1" in out
    assert (folder / "share_gradxinput_t_norm.png").stat().st_size > 10_000


def test_summary_is_deterministic_and_recomputes_the_nulls(atloc_run):
    run = open_run(atloc_run)
    table = dis.sequence_table([run], "LOOP1")
    a, b = dis.summarise(table, ["atloc"]), dis.summarise(table, ["atloc"])
    pd.testing.assert_frame_equal(a, b)  # the block jackknife draws nothing at random
    assert "recomputed" in a.iloc[0]["interval_method"]  # sequence_table keeps the cross shares for it


def test_real_data_without_masks_is_reported_not_an_error(atloc_run, basic_run, tmp_path, capsys):
    run = open_run(atloc_run)
    copy = tmp_path / "data"
    shutil.copytree(run.data_root, copy)
    for f in copy.rglob("atloc_annotations.npz"):
        f.unlink()
    assert dis.main([atloc_run, basic_run], ["LOOP1"], root=copy, progress=False) is None
    assert "nothing written" in capsys.readouterr().out
    assert not (atloc_run / "explain" / "distractors").exists()


def test_attention_summaries_and_matrices(atloc_run, capsys):
    run = open_run(atloc_run)
    ref = open_sequence(run, "LOOP1")
    table = att.frame_summaries(ref)
    feats = sequence_features(run, ref)
    assert len(table) == len(ref) and table["row_entropy"].between(0, np.log(256) + 1e-9).all()
    rows, mats = att.attention_matrices(ref, [0, 2])
    assert mats.shape == (2, 256, 256)
    np.testing.assert_allclose(mats.sum(axis=-1), 1.0, atol=2e-2)  # stored in float16
    # the per-frame summaries are those of the saved matrices
    p = mats.astype(np.float64)
    entropy = -(p * np.log(np.clip(p, 1e-300, None))).sum(-1).mean(-1)
    np.testing.assert_allclose(table["row_entropy"].to_numpy()[[0, 2]], entropy, atol=2e-2)
    np.testing.assert_allclose(table["row_max"].to_numpy()[[0, 2]], p.max(-1).mean(-1), atol=1e-2)
    assert np.allclose(feats.branch_ratio, table["branch_ratio"])
    out = att.main(atloc_run, ["LOOP1"], frames=[0, 1])
    assert (out / "summary.json").is_file() and len(list(out.glob("*.png"))) == 2
    assert "row entropy" in capsys.readouterr().out


def test_statistics_of_known_matrices():
    from atloc.models.attention import attention_statistics

    uniform = torch.full((1, 256, 256), 1 / 256)
    onehot = torch.eye(256)[None]
    x = torch.ones(2, 4)
    s = attention_statistics(torch.cat([uniform, onehot]), x, torch.stack([x[0] * 1.5, x[1]]))
    np.testing.assert_allclose(s["row_entropy"], [np.log(256), 0], atol=1e-9)
    np.testing.assert_allclose(s["row_max"], [1 / 256, 1])
    np.testing.assert_allclose(s["branch_ratio"], [0.5, 0])


def test_attention_of_a_model_without_it_is_one_line(basic_run, capsys):
    code = att.cli(["--run", str(basic_run)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "has no attention block" in err


def test_attention_frame_out_of_range_lists_the_range(atloc_run):
    ref = open_sequence(open_run(atloc_run), "LOOP1")
    with pytest.raises(AtLocError, match=rf"frame 99 is out of range: .* frames 0..{len(ref) - 1}"):
        att.attention_matrices(ref, [0, 99])
