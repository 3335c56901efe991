"""The distractor share on runs (masks on the crop, the CLI's outputs, real data without masks) and the attention
summaries; the nulls and the bootstrap on hand-made data are in test_distractor_nulls.py."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pandas as pd
import pytest
import torch
from scipy import stats

import explain.attention as att
import explain.distractor_stats as dstats
import explain.distractor_tables as tables
import explain.distractors as dis
import explain.intervals as intervals
from atloc.data.synth.annotations import load_annotations
from atloc.errors import AtLocError
from atloc.runs import open_run
from explain.annotations import sequence_annotations
from explain.cache import open_sequence, sequence_features


def test_share_of_a_map_on_the_mask_is_one_and_of_a_uniform_map_the_area():
    rng = np.random.default_rng(0)
    masks = (rng.random((4, 16, 16)) < 0.3).astype(np.float32)
    on_mask = masks * rng.random((4, 16, 16))
    share, area = dstats.distractor_share(on_mask, masks)
    np.testing.assert_allclose(share, 1.0)
    share, area = dstats.distractor_share(np.ones_like(masks), masks)
    np.testing.assert_allclose(share, masks.mean(axis=(1, 2)))
    np.testing.assert_allclose(dstats.share_ratio(share, area), 1.0)
    off = (1 - masks) * rng.random((4, 16, 16))
    assert (dstats.distractor_share(off, masks)[0] == 0).all()
    # fractional coverage counts in proportion, an empty map has no share, small areas are left out
    share, _ = dstats.distractor_share(np.ones((1, 2, 2)), np.array([[[0.5, 0.0], [0.0, 0.0]]]))
    assert share[0] == pytest.approx(0.125)
    assert np.isnan(dstats.distractor_share(np.zeros((1, 2, 2)), np.ones((1, 2, 2)))[0][0])
    assert np.isnan(dstats.share_ratio(np.array([0.5]), np.array([0.001]))[0])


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


def _edit_data_config(run_dir, **changes) -> None:
    """Set fields of a run copy's ``config.json`` ``data`` section (its test-time resize and crop)."""
    path = run_dir / "config.json"
    config = json.loads(path.read_text())
    config["data"].update(changes)
    path.write_text(json.dumps(config, indent=2))


def _gradxinput_maps(run, seq: str) -> np.ndarray:
    """|d|t|/dx * x| maximised over channels, written out here with torch autograd, frame by frame: the maps the
    summary's shares are of, made without explain.saliency (their scale does not matter to a share)."""
    ref = open_sequence(run, seq)
    stats = run.stats.image
    mean = torch.as_tensor(np.asarray(stats.mean, np.float32)).view(3, 1, 1)
    std = torch.as_tensor(np.asarray(stats.std, np.float32)).view(3, 1, 1)
    run.model.eval()
    maps = []
    for i in range(len(ref)):
        x = ((ref.dataset[i]["image"].permute(2, 0, 1).float() / 255 - mean) / std)[None].requires_grad_(True)
        out = run.model(x)
        (grad,) = torch.autograd.grad(out[:, :3].norm(dim=1).sum(), x)
        maps.append((grad * x).abs().amax(dim=1)[0].detach().numpy())
    return np.stack(maps)


def test_cli_compares_two_runs_of_other_crops_with_each_runs_own_masks(atloc_run, basic_run, capsys):
    # the second run sees more of the image (a 40x40 crop, where the first sees the centre 32x32 of the 48x64
    # store): its masks cover other pixels, so its share, area and counted frames must come from its own masks,
    # not the first run's
    _edit_data_config(basic_run, crop_size=40)
    min_area = 0.05  # where the two crops count other frames of LOOP1 (11 and 9 of 12)
    code = dis.COMMAND.cli(["--run", str(atloc_run), "--run", str(basic_run), "--min-area", str(min_area),
                            "--no-progress"])
    assert code == 0, capsys.readouterr().err
    folder = atloc_run / "explain" / "distractors"
    summary = pd.read_csv(folder / "summary_gradxinput_t_norm.csv")
    controls = [tables.control_label(r, c) for r in ("atloc", "atloc-basic") for c in tables.CONTROLS]
    assert set(summary["run"]) == {"atloc", "atloc-basic", *controls} and len(summary) == 12  # 2 seqs x 2 runs x 3
    # the answer, computed another way: the masks cut from the raw annotations by hand (48x64 store: the 32x32
    # centre crop at row 8, column 16; the 40x40 one at row 4, column 12), the maps from torch autograd
    # (_gradxinput_maps)
    crops = {"atloc": lambda m: m[:, 8:40, 16:48], "atloc-basic": lambda m: m[:, 4:44, 12:52]}
    checked, first_crop_differs = 0, []
    for seq in ("LOOP1", "LOOP2"):
        ref = open_sequence(open_run(atloc_run), seq)
        raw = load_annotations(ref.index.scene_dir / ref.name)["distractor_mask"].astype(np.float64)
        for label, run_dir in (("atloc", atloc_run), ("atloc-basic", basic_run)):
            run = open_run(run_dir)
            masks = crops[label](raw)
            maps = _gradxinput_maps(run, seq).astype(np.float64)
            assert maps.shape == masks.shape
            area = masks.mean(axis=(1, 2))
            share = (maps * masks).sum(axis=(1, 2)) / maps.sum(axis=(1, 2))
            counted = area >= min_area
            row = summary[(summary["run"] == label) & summary["sequence"].str.startswith(seq)].iloc[0]
            assert row["frames"] == counted.sum()
            assert row["mean_area"] == pytest.approx(area[counted].mean(), rel=1e-6)
            assert row["ratio_uniform"] == pytest.approx(share[counted].sum() / area[counted].sum(), rel=2e-3)
            assert row["mean_share"] == pytest.approx(share[counted].mean(), rel=2e-3)
            assert row["mean_ratio_uniform"] == pytest.approx((share[counted] / area[counted]).mean(), rel=2e-3)
            checked += 1
        # the first run's crop of the masks counts other frames than the second run's: the check above tells them apart
        first, second = (crops[label](raw).mean(axis=(1, 2)) for label in ("atloc", "atloc-basic"))
        first_crop_differs.append(((first >= min_area) != (second >= min_area)).any())
    assert checked == 4 and any(first_crop_differs)
    frames = pd.read_csv(folder / "frames_gradxinput_t_norm.csv")
    assert {f"{c}_{label}" for label in ("atloc", "atloc-basic")
            for c in ("distractor_area", "share", "null_permutation", "null_mean_map", "ratio_uniform",
                      "ratio_permutation", "ratio_mean_map")} <= set(frames.columns)
    # beside each run, its controls: the difference of its ratio and each control's, as their own rows give them
    row = summary[(summary["run"] == "atloc") & summary["sequence"].str.startswith("LOOP1")].iloc[0]
    for control in tables.CONTROLS:
        theirs = summary[(summary["run"] == tables.control_label("atloc", control))
                         & summary["sequence"].str.startswith("LOOP1")].iloc[0]
        for name in ("permutation", "mean_map"):
            key = f"diff_{control}_{name}"
            assert row[key] == pytest.approx(row[f"ratio_{name}"] - theirs[f"ratio_{name}"])
            assert row[f"{key}_lo"] <= row[key] <= row[f"{key}_hi"]
    found = json.loads((folder / "summary_gradxinput_t_norm.json").read_text())
    assert len(found["summary"]) == 12 and found["level"] == intervals.LEVEL
    assert "recomputed" in row["interval_method"] and row["interval_groups"] >= 2  # explain.intervals, nulls rebuilt
    assert found["summary"][0]["ratio_permutation_lo"] == pytest.approx(summary.iloc[0]["ratio_permutation_lo"])
    out = capsys.readouterr().out
    assert out.count("observed / permutation null") == 12 and "LOOP1" in out
    assert (folder / "share_gradxinput_t_norm.png").stat().st_size > 10_000


def _ratios_by_hand(maps: np.ndarray, masks: np.ndarray, frames: np.ndarray, gap: int) -> dict[str, float]:
    """sum(o) / sum(null) of the frames ``frames`` (all counted), each null from those frames alone, written out
    frame by frame from the module docstring's formulas (no explain.distractors code)."""
    unit = [maps[i] / maps[i].sum() for i in frames]
    area = {i: masks[i].mean() for i in frames}
    observed, permutation, mean_map = [], [], []
    for k, i in enumerate(frames):
        far = [(m, j) for m, j in enumerate(frames) if abs(i - j) >= gap]
        observed.append((unit[k] * masks[i]).sum())
        permutation.append(area[i] * sum((unit[k] * masks[j]).sum() for _, j in far) / sum(area[j] for _, j in far))
        mean_map.append(np.mean([(unit[m] * masks[i]).sum() for m, _ in far]))
    uniform = [area[i] for i in frames]
    return {name: float(np.sum(observed) / np.sum(null)) for name, null in
            (("uniform", uniform), ("permutation", permutation), ("mean_map", mean_map))}


def test_summary_values_equal_a_computation_by_hand_and_do_not_move(atloc_run):
    run = open_run(atloc_run)
    table = dis.sequence_table([run], "LOOP1", with_controls=False)
    a, b = tables.summarise(table, ["atloc"]), tables.summarise(table, ["atloc"])
    pd.testing.assert_frame_equal(a, b)  # the block jackknife draws nothing at random
    row = a.iloc[0]
    assert "recomputed" in row["interval_method"]  # sequence_table keeps the cross shares for it
    # the answer from maps and masks made here (autograd; the raw masks cut to the 32x32 centre crop)
    ref = open_sequence(run, "LOOP1")
    masks = load_annotations(ref.index.scene_dir / ref.name)["distractor_mask"][:, 8:40, 16:48].astype(np.float64)
    maps = _gradxinput_maps(run, "LOOP1").astype(np.float64)
    counted = np.flatnonzero(masks.mean(axis=(1, 2)) >= dstats.MIN_AREA)
    assert row["frames"] == len(counted) == len(ref)  # every frame of this tiny LOOP1 has distractors
    gap = int(row["block_length"])
    assert gap == dstats.block_length(masks.mean(axis=(1, 2)), (maps * masks).sum(axis=(1, 2)) / maps.sum(axis=(1, 2)))
    whole = _ratios_by_hand(maps, masks, counted, gap)
    # the block jackknife by hand: the counted frames in interval_groups consecutive groups of (nearly) equal size,
    # each left out in turn with the nulls recomputed from the rest, Student's t with groups - 1 degrees of freedom
    groups = int(row["interval_groups"])
    assert groups >= 2
    left_out = [_ratios_by_hand(maps, masks, np.setdiff1d(counted, part), gap)
                for part in np.array_split(counted, groups)]
    t = float(stats.t.ppf((1 + intervals.LEVEL) / 2, groups - 1))
    for name in dstats.NULLS:
        values = np.array([r[name] for r in left_out])
        half = t * np.sqrt((groups - 1) / groups * ((values - values.mean()) ** 2).sum())
        assert row[f"ratio_{name}"] == pytest.approx(whole[name], rel=2e-3), name
        assert row[f"ratio_{name}_lo"] == pytest.approx(whole[name] - half, rel=2e-3, abs=2e-3), name
        assert row[f"ratio_{name}_hi"] == pytest.approx(whole[name] + half, rel=2e-3, abs=2e-3), name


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
    code = att.COMMAND.cli(["--run", str(basic_run)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "has no attention" in err


def test_attention_frame_out_of_range_lists_the_range(atloc_run):
    ref = open_sequence(open_run(atloc_run), "LOOP1")
    with pytest.raises(AtLocError, match=rf"frame 99 is out of range: .* frames 0..{len(ref) - 1}"):
        att.attention_matrices(ref, [0, 99])
