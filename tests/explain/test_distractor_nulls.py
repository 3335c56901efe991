"""The distractor share's location-matched nulls and their intervals: answers known by hand or computed another way.

No runs: hand-made maps and masks (``share_table``, ``location_nulls``), the
block jackknife that recomputes the nulls without each group (checked frame
pair by frame pair), and the masks brought to the crop at the demo's real
sizes. ``explain.intervals`` itself is tested in test_intervals.py.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pandas as pd
import pytest
from scipy import stats

import explain.distractor_stats as dstats
import explain.distractor_tables as tables
import explain.distractors as dis
import explain.intervals as iv
from atloc.data.image_store import resized_shape
from atloc.data.synth.light import add_flare
from explain.annotations import SequenceAnnotations


def _table(maps: np.ndarray, masks: np.ndarray, min_area: float = dstats.MIN_AREA) -> pd.DataFrame:
    return tables.share_table("S", np.arange(len(maps)), {"m": maps}, {"m": masks}, min_area)


def _nulls_by_loops(maps: np.ndarray, masks: np.ndarray, gap: int,
                    frames: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The two nulls straight from their definitions, one frame pair at a time; ``frames``: the frame numbers."""
    n = len(maps)
    frames = np.arange(n) if frames is None else frames
    area = masks.reshape(n, -1).mean(axis=1)
    unit = [m / m.sum() for m in maps]
    perm, mean_map = np.empty(n), np.empty(n)
    for i in range(n):
        far = [j for j in range(n) if abs(frames[i] - frames[j]) >= gap]
        perm[i] = area[i] * sum(float((unit[i] * masks[j]).sum()) for j in far) / sum(area[j] for j in far)
        average = sum(unit[j] for j in far) / len(far)  # the mean of the far frames' unit-mass maps
        mean_map[i] = float((average * masks[i]).sum() / average.sum())
    return perm, mean_map


def test_nulls_agree_with_their_definitions_computed_frame_by_frame():
    rng = np.random.default_rng(1)
    maps = rng.random((9, 6, 7)) ** 3
    masks = (rng.random((9, 6, 7)) < 0.3) * rng.random((9, 6, 7))
    cross = dstats.cross_shares(maps, masks)
    share, area = dstats.distractor_share(maps, masks)
    np.testing.assert_allclose(np.diag(cross), share)
    for gap in (1, 3):
        perm, mean_map = dstats.location_nulls(cross, area, gap)
        want_perm, want_mean = _nulls_by_loops(maps, masks, gap)
        np.testing.assert_allclose(perm, want_perm)
        np.testing.assert_allclose(mean_map, want_mean)


def test_saliency_away_from_where_distractors_ever_are_has_no_ratio():
    # saliency always in the top half, distractors always in the bottom half: observed 0 and both nulls 0
    rng = np.random.default_rng(2)
    maps = np.zeros((20, 8, 8))
    maps[:, :4] = rng.random((20, 4, 8)) + 0.1
    masks = np.zeros((20, 8, 8))
    masks[:, 4:] = rng.random((20, 4, 8)) < 0.4
    table = _table(maps, masks)
    for col in ("share_m", "null_permutation_m", "null_mean_map_m"):
        np.testing.assert_array_equal(table[col], 0.0)
    assert table["ratio_permutation_m"].isna().all() and table["ratio_mean_map_m"].isna().all()
    assert (table["ratio_uniform_m"] == 0).all()  # the uniform null would call this "looks away"
    row = tables.summarise(table, ["m"]).iloc[0]
    assert math.isnan(row["ratio_permutation"]) and math.isnan(row["ratio_mean_map"])
    assert math.isnan(row["ratio_permutation_lo"]) and row["verdict"] == dstats.NO_EVIDENCE
    assert row["ratio_uniform"] == 0 and row["ratio_uniform_hi"] == 0


def test_uniform_saliency_matches_every_null_and_the_area():
    rng = np.random.default_rng(3)
    masks = (rng.random((15, 10, 12)) < rng.random((15, 1, 1)) * 0.5).astype(np.float64)
    table = _table(np.ones_like(masks), masks)
    for col in ("share_m", "null_permutation_m", "null_mean_map_m"):
        np.testing.assert_allclose(table[col], table["distractor_area"])
    row = tables.summarise(table, ["m"]).iloc[0]
    for name in dstats.NULLS:
        assert row[f"ratio_{name}"] == pytest.approx(1.0)
        assert row[f"ratio_{name}_lo"] == pytest.approx(1.0) and row[f"ratio_{name}_hi"] == pytest.approx(1.0)
    assert row["verdict"] == dstats.NO_EVIDENCE


def test_saliency_on_its_own_distractors_in_places_that_move():
    # 8 frames, the distractor in one quadrant each (cycling), each map on its own mask; gap 1:
    # 1 of the 7 other frames shares the quadrant, so both nulls are 1/7 and both ratios 7
    n, q = 8, np.zeros((4, 8, 8))
    q[0, :4, :4], q[1, :4, 4:], q[2, 4:, :4], q[3, 4:, 4:] = 1, 1, 1, 1
    masks = q[np.arange(n) % 4]
    cross = dstats.cross_shares(masks.copy(), masks)
    perm, mean_map = dstats.location_nulls(cross, masks.mean(axis=(1, 2)), gap=1)
    np.testing.assert_allclose(perm, 1 / 7)
    np.testing.assert_allclose(mean_map, 1 / 7)
    # the frame's own mask as its null would give 1 (nothing learned)
    assert not np.allclose(perm, np.diag(cross))


def test_saliency_following_the_mask_in_one_frame_only():
    # the distractors sit in the same place in every frame; maps are uniform except frame k's, which is its mask
    n, k, gap = 12, 5, 3
    mask = np.zeros((4, 4))
    mask[2:, 1:3] = 1  # a = 4 / 16
    a = 0.25
    masks = np.repeat(mask[None], n, axis=0)
    maps = np.ones((n, 4, 4))
    maps[k] = mask
    cross = dstats.cross_shares(maps, masks)
    perm, mean_map = dstats.location_nulls(cross, masks.mean(axis=(1, 2)), gap)
    share = np.diag(cross)
    assert share[k] == 1 and np.allclose(np.delete(share, k), a)
    # masks alike everywhere: the permutation null is the observed share, frame k included
    np.testing.assert_allclose(perm, share)
    # the mean map holds frame k's map for frames at least `gap` from k: (1 + (F - 1) a) / F there, a elsewhere
    for i in range(n):
        far = [j for j in range(n) if abs(i - j) >= gap]
        want = (1 + (len(far) - 1) * a) / len(far) if k in far else a
        assert mean_map[i] == pytest.approx(want), i
    assert share[k] / mean_map[k] == pytest.approx(4.0)  # frame k looks at its distractors against the usual map


def _summary_of(observed: np.ndarray, perm: np.ndarray, mean_map: np.ndarray, block: int = 5) -> pd.Series:
    """The summary of a table built by hand: no ``NullInputs``, so the per-frame nulls are taken as given."""
    n = len(observed)
    table = pd.DataFrame({"sequence": "S", "frame": np.arange(n), "distractor_area": 0.1, "block_length": block,
                          "share_m": observed, "null_permutation_m": perm, "null_mean_map_m": mean_map,
                          "ratio_uniform_m": observed / 0.1})
    return tables.summarise(table, ["m"]).iloc[0]


def test_verdict_needs_both_location_matched_intervals_on_one_side_of_one():
    rng = np.random.default_rng(4)
    null = 0.1 + 0.02 * rng.random(300)
    noise = 1 + 0.1 * rng.standard_normal(300)
    assert _summary_of(0.5 * null * noise, null, null)["verdict"] == dstats.LOOKS_AWAY
    assert _summary_of(2.0 * null * noise, null, null)["verdict"] == dstats.LOOKS_AT
    assert _summary_of(null * noise, null, null)["verdict"] == dstats.NO_EVIDENCE
    split = _summary_of(0.5 * null * noise, null, 0.5 * null)  # away from one null, as the other
    assert split["verdict_permutation"] == dstats.LOOKS_AWAY and split["verdict_mean_map"] == dstats.NO_EVIDENCE
    assert split["verdict"] == dstats.NO_EVIDENCE
    assert "as given" in split["interval_method"]
    assert dstats.verdict(math.nan, math.nan) == dstats.NO_EVIDENCE
    assert dstats.verdict(math.nan, math.nan, f"{iv.TOO_SHORT}: about 2 independent frames in 40") == iv.TOO_SHORT
    assert dstats.verdict(0.5, 0.9, "") == dstats.LOOKS_AWAY


def test_frames_with_few_distractors_are_not_counted():
    rng = np.random.default_rng(5)
    masks = (rng.random((10, 8, 8)) < 0.3).astype(float)
    masks[3:5] = 0
    masks[4, 0, 0] = 0.25  # 0.4% of the crop
    maps = rng.random((10, 8, 8))
    table = _table(maps, masks)
    assert table.loc[[3, 4], ["ratio_uniform_m", "ratio_permutation_m", "ratio_mean_map_m"]].isna().all().all()
    row = tables.summarise(table, ["m"]).iloc[0]
    keep = table["distractor_area"] >= dstats.MIN_AREA
    assert row["frames"] == 8
    assert row["ratio_permutation"] == pytest.approx(table.loc[keep, "share_m"].sum()
                                                     / table.loc[keep, "null_permutation_m"].sum())


# ------------------------------------------------------------------------------- the intervals of the ratios

def _moving_scene(n: int, rng: np.random.Generator, size: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Maps and masks (n, size, size) whose places drift smoothly over time, the maps leaning toward the masks."""
    steps = np.cumsum(rng.standard_normal((n, 2)) * 0.6, axis=0)
    rows, cols = np.mgrid[:size, :size]
    centre = (size - 1) / 2 + np.clip(steps, -3.5, 3.5)
    masks = ((rows - centre[:, :1, None]) ** 2 + (cols - centre[:, 1:, None]) ** 2 < 6).astype(np.float64)
    maps = rng.random((n, size, size)) ** 2 + 0.6 * masks * rng.random((n, 1, 1))
    return maps, masks


def test_summary_recomputes_the_nulls_without_each_group():
    # the interval by hand: the jackknife groups, each group's frames dropped, both nulls rebuilt from their
    # definitions over the frames left (the gap kept in frame numbers), the t quantile of q - 1 degrees of freedom
    rng = np.random.default_rng(6)
    n = 60
    maps, masks = _moving_scene(n, rng)
    table = _table(maps, masks)
    row = tables.summarise(table, ["m"]).iloc[0]
    gap, q = int(table["block_length"].iloc[0]), int(row["interval_groups"])
    assert q >= 2 and row["interval_reason"] == "" and "recomputed" in row["interval_method"]
    share, area = dstats.distractor_share(maps, masks)
    counted = area >= dstats.MIN_AREA
    labels = iv.group_labels(counted, q)
    for k, name in enumerate(("permutation", "mean_map")):
        left_out = []
        for g in range(q):
            keep = np.flatnonzero(labels != g)
            nulls = _nulls_by_loops(maps[keep], masks[keep], gap, frames=keep)[k]
            kept = counted[keep]
            left_out.append(share[keep][kept].sum() / nulls[kept].sum())
        left_out = np.array(left_out)
        half = stats.t.ppf(0.975, q - 1) * np.sqrt((q - 1) / q * ((left_out - left_out.mean()) ** 2).sum())
        assert row[f"ratio_{name}_lo"] == pytest.approx(row[f"ratio_{name}"] - half)
        assert row[f"ratio_{name}_hi"] == pytest.approx(row[f"ratio_{name}"] + half)
    # with the per-frame nulls held fixed (a table read back without its NullInputs) the interval differs
    fixed = table.copy()
    fixed.attrs = {}
    held = tables.summarise(fixed, ["m"]).iloc[0]
    assert held["ratio_mean_map"] == pytest.approx(row["ratio_mean_map"])
    assert held["ratio_mean_map_hi"] != pytest.approx(row["ratio_mean_map_hi"], rel=1e-6)


def test_influences_are_the_changes_of_the_ratios_without_one_frame():
    rng = np.random.default_rng(7)
    n, gap = 40, 3
    maps, masks = _moving_scene(n, rng)
    cross = dstats.cross_shares(maps, masks)
    area = masks.mean(axis=(1, 2))
    counted = area >= dstats.MIN_AREA
    influences = dstats.null_influences(cross, area, counted, gap)
    share = np.diag(cross)
    full = dict(zip(("permutation", "mean_map"), dstats.location_nulls(cross, area, gap)), uniform=area)
    for name in dstats.NULLS:
        ratio = share[counted].sum() / full[name][counted].sum()
        change = []
        for j in range(n):
            keep = np.delete(np.arange(n), j)
            nulls = dict(zip(("permutation", "mean_map"), dstats.location_nulls(
                cross[np.ix_(keep, keep)], area[keep], gap, frames=keep)), uniform=area[keep])[name]
            kept = counted[keep]
            change.append(share[keep][kept].sum() / nulls[kept].sum() - ratio)
        # dropping frame j moves the ratio by about minus its influence (up to one factor for all frames)
        assert np.corrcoef(change, influences[name])[0, 1] < -0.99, name
    assert np.abs(influences["mean_map"] - influences["uniform"]).max() > 0  # the nulls' own share of it


def test_location_nulls_of_a_subset_keep_the_gap_in_frame_numbers():
    rng = np.random.default_rng(8)
    maps, masks = _moving_scene(16, rng)
    keep = np.array([0, 1, 2, 5, 6, 9, 12, 13, 15])
    cross = dstats.cross_shares(maps, masks)[np.ix_(keep, keep)]
    perm, mean_map = dstats.location_nulls(cross, masks[keep].mean(axis=(1, 2)), 3, frames=keep)
    want_perm, want_mean = _nulls_by_loops(maps[keep], masks[keep], 3, frames=keep)
    np.testing.assert_allclose(perm, want_perm)
    np.testing.assert_allclose(mean_map, want_mean)
    assert not np.allclose(mean_map, _nulls_by_loops(maps[keep], masks[keep], 3)[1])  # positions are not frames


def test_a_sequence_too_short_for_an_interval_says_so_instead_of_a_verdict():
    rng = np.random.default_rng(9)
    maps, masks = _moving_scene(8, rng)
    table = _table(maps, masks)
    row = tables.summarise(table, ["m"]).iloc[0]
    assert row["verdict"] == iv.TOO_SHORT == "too short for an honest interval"
    assert math.isnan(row["ratio_permutation_lo"]) and math.isfinite(row["ratio_permutation"])
    assert row["interval_reason"].startswith(f"permutation null: {iv.TOO_SHORT}: 8 frames")
    line = dis.verdict_lines(tables.summarise(table, ["m"]))[0]
    assert "(no interval)" in line and line.endswith(f"{iv.TOO_SHORT} ({row['interval_reason']})")


def test_null_inputs_stay_with_the_table_without_copies():
    rng = np.random.default_rng(10)
    table = _table(*_moving_scene(20, rng))
    inputs = table.attrs["null_inputs"]
    assert table.iloc[:5].attrs["null_inputs"] is inputs and table.copy().attrs["null_inputs"] is inputs
    assert not inputs.cross["m"].flags.writeable
    both = pd.concat([table, _table(*_moving_scene(20, rng))])  # two sequences: no single set of inputs
    assert "null_inputs" not in both.attrs and len(both) == 40


def _ar1(n: int, phi: float, rng: np.random.Generator) -> np.ndarray:
    e = rng.standard_normal(n)
    x = np.empty(n)
    x[0] = e[0] / np.sqrt(1 - phi ** 2)
    for t in range(1, n):
        x[t] = phi * x[t - 1] + e[t]
    return x


def _first_lag_below_band(x: np.ndarray) -> int:
    """The first lag whose sample autocorrelation sum((x_t - m)(x_{t+k} - m)) / sum((x_t - m)^2) is below
    2 / sqrt(N), summed term by term (no FFT, no np.correlate)."""
    d = x - x.mean()
    power = sum(v * v for v in d)
    for k in range(1, len(x)):
        if sum(d[t] * d[t + k] for t in range(len(x) - k)) / power < 2 / np.sqrt(len(x)):
            return k
    return len(x)


def test_block_length_follows_the_correlation():
    rng = np.random.default_rng(10)
    white, ar = rng.standard_normal(400), _ar1(400, 0.9, rng)
    for series in (white, ar, _ar1(400, 0.5, rng)):
        assert dstats.first_uncorrelated_lag(series) == _first_lag_below_band(series)
    assert dstats.first_uncorrelated_lag(ar) > 10  # 0.9^k falls below 2 / sqrt(400) = 0.1 near k = 22
    assert dstats.first_uncorrelated_lag(np.ones(50)) == 1
    assert dstats.block_length(np.linspace(0, 1, 40)) == 10  # a trend stays correlated: at most N // 4
    short_white, short_ar = rng.standard_normal(100), _ar1(100, 0.9, rng)
    want = min(max(_first_lag_below_band(short_white), _first_lag_below_band(short_ar)), 100 // 4)
    assert dstats.block_length(short_white, short_ar) == want  # the longer of the two, capped


# ------------------------------------------------------------------------ masks on the crop at the demo's sizes

def _area_matrix(src: int, dst: int) -> np.ndarray:
    """(dst, src) weights of area averaging: output pixel i covers [i * src / dst, (i + 1) * src / dst)."""
    scale = src / dst
    out = np.zeros((dst, src))
    for i in range(dst):
        lo, hi = i * scale, (i + 1) * scale
        for k in range(int(np.floor(lo)), int(np.ceil(hi))):
            out[i, k] = max(0.0, min(hi, k + 1) - max(lo, k)) / scale
    return out


def _demo_masks(n: int = 3) -> np.ndarray:
    rng = np.random.default_rng(11)
    masks = np.zeros((n, 120, 160), bool)
    for m in masks:  # a few boxes of odd sizes at odd places, some at the edges the crop leaves out
        for _ in range(6):
            r, c = rng.integers(0, 110), rng.integers(0, 150)
            m[r:r + rng.integers(2, 30), c:c + rng.integers(2, 40)] = True
        m[:, :9] = True
    return masks


def test_crop_masks_at_the_demo_resize_are_area_averages_then_the_centre_crop():
    # the demo renders 160x120, the store resizes the short side to 64 (85x64), the network sees the centre 64x64
    assert resized_shape(120, 160, 64) == (64, 85)
    masks = _demo_masks()
    got = SequenceAnnotations({}, masks).crop_masks(64, 64)
    down = np.einsum("ir,nrc,jc->nij", _area_matrix(120, 64), masks.astype(np.float64), _area_matrix(160, 85))
    want = down[:, :, 10:74]  # (85 - 64) // 2 = 10 columns off the left
    np.testing.assert_allclose(got, want, atol=1e-5)
    np.testing.assert_allclose(got.mean(axis=(1, 2)), want.mean(axis=(1, 2)), atol=1e-6)
    # at these sizes linear interpolation gives other masks, so the test tells the two apart
    linear = np.stack([cv2.resize(m.astype(np.float32), (85, 64), interpolation=cv2.INTER_LINEAR)[:, 10:74]
                       for m in masks])
    assert np.abs(linear - want).max() > 0.1
    # and the crop's share is not the render's
    assert np.abs(got.mean(axis=(1, 2)) - masks.mean(axis=(1, 2))).max() > 0.02


def test_crop_glare_scales_the_strength_by_where_the_flare_falls():
    masks = np.zeros((4, 120, 160), bool)
    strength = np.array([0.0, 0.5, 0.5, 0.5], np.float32)
    xy = np.array([[80, 60], [80, 60], [3, 60], [-400, 60]], np.float32)  # none, centre, left edge, far left
    got = SequenceAnnotations({"glare_strength": strength}, masks, xy).crop_glare(64, 64)
    want = np.zeros(4)
    for i in (1, 2, 3):
        flare = np.zeros((120, 160, 3), np.float32)
        add_flare(flare, xy[i].astype(np.float64), 1.0)
        unit = flare.mean(axis=2).astype(np.float64)
        crop = (_area_matrix(120, 64) @ unit @ _area_matrix(160, 85).T)[:, 10:74]
        want[i] = 0.5 * crop.mean() / unit.mean()
    np.testing.assert_allclose(got, want, rtol=1e-4)
    assert got[0] == 0 and got[1] > 0.5 > got[2]  # the blob in the crop counts more, one the crop cuts less


def _avoiding_scene(n: int = 60, side: int = 16, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Masks of a distractor that moves about the crop (a square at a random place per frame) and saliency that
    avoids it: the map is 1 everywhere but 0.05 on the frame's own mask."""
    rng = np.random.default_rng(seed)
    masks = np.zeros((n, side, side))
    for i in range(n):
        r, c = rng.integers(0, side - 5, size=2)
        masks[i, r:r + 5, c:c + 5] = 1
    return np.where(masks > 0, 0.05, 1.0), masks


def test_a_claim_stands_only_beyond_both_controls():
    maps, masks = _avoiding_scene()
    uniform = np.ones_like(maps)
    labels = ["m", tables.control_label("m", "random"), tables.control_label("m", "input")]
    # the controls spread evenly: the map's avoidance of its own distractors is its own
    table = tables.share_table("S", np.arange(len(maps)), dict(zip(labels, [maps, uniform, uniform])),
                               dict.fromkeys(labels, masks))
    row = tables.summarise(table, labels).set_index("run").loc["m"]
    assert row["verdict_nulls"] == dstats.LOOKS_AWAY and row["verdict"] == dstats.LOOKS_AWAY
    for control in tables.CONTROLS:
        for null in ("permutation", "mean_map"):
            key = f"diff_{control}_{null}"
            # the difference is the run's ratio minus the control's (the control's is 1: a uniform map)
            assert row[key] == pytest.approx(row[f"ratio_{null}"] - 1.0, abs=1e-9)
            assert row[f"{key}_hi"] < 0
    # the same avoidance in the randomised network's map: the claim is not the model's
    table = tables.share_table("S", np.arange(len(maps)), dict(zip(labels, [maps, maps, uniform])),
                               dict.fromkeys(labels, masks))
    summary = tables.summarise(table, labels).set_index("run")
    assert summary.loc["m", "verdict_nulls"] == dstats.LOOKS_AWAY and summary.loc["m", "verdict"] == tables.NOT_SPECIFIC
    assert "randomised control's" in summary.loc["m", "verdict_reason"]
    assert summary.loc[tables.control_label("m", "random"), "verdict"] == dstats.LOOKS_AWAY  # the control's own row
    # without controls in the table there is nothing to set the claim beside: the verdict is the nulls' one
    alone = tables.share_table("S", np.arange(len(maps)), {"m": maps}, {"m": masks})
    assert tables.summarise(alone, ["m"]).iloc[0]["verdict"] == dstats.LOOKS_AWAY


def test_summary_labels_list_each_run_then_its_controls():
    maps, masks = _avoiding_scene(n=12)
    labels = {"a": maps, tables.control_label("a", "input"): maps, "b": maps}
    table = tables.share_table("S", np.arange(12), labels, dict.fromkeys(labels, masks))
    assert tables.summary_labels(table, ["a", "b"]) == ["a", "a (input alone)", "b"]
