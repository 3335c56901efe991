"""The distractor share's location-matched nulls and the block bootstrap: answers known by hand or computed another way.

No runs: hand-made maps and masks (``share_table``, ``location_nulls``), the
bootstrap's resample indices and its coverage on synthetic series, and the
masks brought to the crop at the demo's real sizes.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pandas as pd
import pytest

import explain.distractors as dis
from atloc.data.image_store import resized_shape
from atloc.data.synth.light import add_flare
from explain.annotations import SequenceAnnotations


def _table(maps: np.ndarray, masks: np.ndarray, min_area: float = dis.MIN_AREA) -> pd.DataFrame:
    return dis.share_table("S", np.arange(len(maps)), {"m": maps}, {"m": masks}, min_area)


def _nulls_by_loops(maps: np.ndarray, masks: np.ndarray, gap: int) -> tuple[np.ndarray, np.ndarray]:
    """The two nulls straight from their definitions, one frame pair at a time."""
    n = len(maps)
    area = masks.reshape(n, -1).mean(axis=1)
    unit = [m / m.sum() for m in maps]
    perm, mean_map = np.empty(n), np.empty(n)
    for i in range(n):
        far = [j for j in range(n) if abs(i - j) >= gap]
        perm[i] = area[i] * sum(float((unit[i] * masks[j]).sum()) for j in far) / sum(area[j] for j in far)
        average = sum(unit[j] for j in far) / len(far)  # the mean of the far frames' unit-mass maps
        mean_map[i] = float((average * masks[i]).sum() / average.sum())
    return perm, mean_map


def test_nulls_agree_with_their_definitions_computed_frame_by_frame():
    rng = np.random.default_rng(1)
    maps = rng.random((9, 6, 7)) ** 3
    masks = (rng.random((9, 6, 7)) < 0.3) * rng.random((9, 6, 7))
    cross = dis.cross_shares(maps, masks)
    share, area = dis.distractor_share(maps, masks)
    np.testing.assert_allclose(np.diag(cross), share)
    for gap in (1, 3):
        perm, mean_map = dis.location_nulls(cross, area, gap)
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
    row = dis.summarise(table, ["m"], resamples=200).iloc[0]
    assert math.isnan(row["ratio_permutation"]) and math.isnan(row["ratio_mean_map"])
    assert math.isnan(row["ratio_permutation_lo"]) and row["verdict"] == dis.NO_EVIDENCE
    assert row["ratio_uniform"] == 0 and row["ratio_uniform_hi"] == 0


def test_uniform_saliency_matches_every_null_and_the_area():
    rng = np.random.default_rng(3)
    masks = (rng.random((15, 10, 12)) < rng.random((15, 1, 1)) * 0.5).astype(np.float64)
    table = _table(np.ones_like(masks), masks)
    for col in ("share_m", "null_permutation_m", "null_mean_map_m"):
        np.testing.assert_allclose(table[col], table["distractor_area"])
    row = dis.summarise(table, ["m"], resamples=200).iloc[0]
    for name in dis.NULLS:
        assert row[f"ratio_{name}"] == pytest.approx(1.0)
        assert row[f"ratio_{name}_lo"] == pytest.approx(1.0) and row[f"ratio_{name}_hi"] == pytest.approx(1.0)
    assert row["verdict"] == dis.NO_EVIDENCE


def test_saliency_on_its_own_distractors_in_places_that_move():
    # 8 frames, the distractor in one quadrant each (cycling), each map on its own mask; gap 1:
    # 1 of the 7 other frames shares the quadrant, so both nulls are 1/7 and both ratios 7
    n, q = 8, np.zeros((4, 8, 8))
    q[0, :4, :4], q[1, :4, 4:], q[2, 4:, :4], q[3, 4:, 4:] = 1, 1, 1, 1
    masks = q[np.arange(n) % 4]
    cross = dis.cross_shares(masks.copy(), masks)
    perm, mean_map = dis.location_nulls(cross, masks.mean(axis=(1, 2)), gap=1)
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
    cross = dis.cross_shares(maps, masks)
    perm, mean_map = dis.location_nulls(cross, masks.mean(axis=(1, 2)), gap)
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
    n = len(observed)
    table = pd.DataFrame({"sequence": "S", "frame": np.arange(n), "distractor_area": 0.1, "block_length": block,
                          "share_m": observed, "null_permutation_m": perm, "null_mean_map_m": mean_map,
                          "ratio_uniform_m": observed / 0.1})
    return dis.summarise(table, ["m"], resamples=500).iloc[0]


def test_verdict_needs_both_location_matched_intervals_on_one_side_of_one():
    rng = np.random.default_rng(4)
    null = 0.1 + 0.02 * rng.random(300)
    noise = 1 + 0.1 * rng.standard_normal(300)
    assert _summary_of(0.5 * null * noise, null, null)["verdict"] == dis.LOOKS_AWAY
    assert _summary_of(2.0 * null * noise, null, null)["verdict"] == dis.LOOKS_AT
    assert _summary_of(null * noise, null, null)["verdict"] == dis.NO_EVIDENCE
    split = _summary_of(0.5 * null * noise, null, 0.5 * null)  # away from one null, as the other
    assert split["verdict_permutation"] == dis.LOOKS_AWAY and split["verdict_mean_map"] == dis.NO_EVIDENCE
    assert split["verdict"] == dis.NO_EVIDENCE
    assert dis.verdict(math.nan, math.nan) == dis.NO_EVIDENCE


def test_frames_with_few_distractors_are_not_counted():
    rng = np.random.default_rng(5)
    masks = (rng.random((10, 8, 8)) < 0.3).astype(float)
    masks[3:5] = 0
    masks[4, 0, 0] = 0.25  # 0.4% of the crop
    maps = rng.random((10, 8, 8))
    table = _table(maps, masks)
    assert table.loc[[3, 4], ["ratio_uniform_m", "ratio_permutation_m", "ratio_mean_map_m"]].isna().all().all()
    row = dis.summarise(table, ["m"], resamples=100).iloc[0]
    keep = table["distractor_area"] >= dis.MIN_AREA
    assert row["frames"] == 8
    assert row["ratio_permutation"] == pytest.approx(table.loc[keep, "share_m"].sum()
                                                     / table.loc[keep, "null_permutation_m"].sum())


# ------------------------------------------------------------------------------------------ block bootstrap

def test_resamples_are_contiguous_blocks_with_valid_starts():
    rng = np.random.default_rng(6)
    n, block = 23, 5
    index = dis.block_bootstrap_indices(n, block, 300, rng)
    assert index.shape == (300, n) and index.min() >= 0 and index.max() < n
    for row in index:
        for start in range(0, n, block):
            chunk = row[start:start + block]
            assert chunk[0] <= n - block  # a whole block fits before the end
            np.testing.assert_array_equal(np.diff(chunk), 1)  # consecutive frames
    # every start is used: not just a few fixed blocks
    assert len(np.unique(index[:, ::block])) == n - block + 1
    # block 1 is the ordinary bootstrap, a block longer than the series the series itself
    assert dis.block_bootstrap_indices(4, 9, 3, rng).tolist() == [[0, 1, 2, 3]] * 3


def _ar1(n: int, phi: float, rng: np.random.Generator) -> np.ndarray:
    e = rng.standard_normal(n)
    x = np.empty(n)
    x[0] = e[0] / np.sqrt(1 - phi ** 2)
    for t in range(1, n):
        x[t] = phi * x[t - 1] + e[t]
    return x


def _ratio_series(n: int, ratio: float, rng: np.random.Generator, phi: float = 0.8) -> tuple[np.ndarray, np.ndarray]:
    """Correlated (AR(1)) null shares around 0.1 and observed = ratio * null + correlated noise of mean 0."""
    null = 0.1 + 0.02 * _ar1(n, phi, rng) * np.sqrt(1 - phi ** 2)
    observed = ratio * null + 0.03 * _ar1(n, phi, rng) * np.sqrt(1 - phi ** 2)
    return observed, null


def test_interval_covers_the_true_ratio_and_narrows_with_more_frames():
    rng = np.random.default_rng(7)
    covered, widths = 0, {}
    for rep in range(60):
        observed, null = _ratio_series(300, 0.8, rng)
        lo, hi = dis.ratio_interval(observed, null, block=10, resamples=400, seed=rep)
        covered += lo <= 0.8 <= hi
    assert covered >= 51  # >= 85% of 60 at a nominal 95%
    for n in (100, 1600):
        widths[n] = np.mean([np.subtract(*dis.ratio_interval(*_ratio_series(n, 0.8, rng), block=10,
                                                             resamples=400, seed=s)[::-1]) for s in range(10)])
    assert widths[1600] < 0.5 * widths[100]  # about 1 / sqrt(16)


def test_blocks_widen_the_interval_of_correlated_frames():
    # single frames treat neighbours as independent and make the interval too narrow; blocks do not
    rng = np.random.default_rng(8)
    block_w, single_w = [], []
    for s in range(10):
        observed, null = _ratio_series(400, 1.0, rng, phi=0.95)
        lo, hi = dis.ratio_interval(observed, null, block=dis.block_length(observed, null), resamples=400, seed=s)
        block_w.append(hi - lo)
        lo, hi = dis.ratio_interval(observed, null, block=1, resamples=400, seed=s)
        single_w.append(hi - lo)
    assert np.mean(block_w) > 1.8 * np.mean(single_w)


def test_interval_is_seeded_and_skips_uncounted_frames():
    observed, null = _ratio_series(200, 0.9, np.random.default_rng(9))
    a = dis.ratio_interval(observed, null, 8, resamples=300, seed=3)
    assert a == dis.ratio_interval(observed, null, 8, resamples=300, seed=3)
    assert a != dis.ratio_interval(observed, null, 8, resamples=300, seed=4)
    observed[::7] = np.nan  # not counted, but still in the blocks' places
    lo, hi = dis.ratio_interval(observed, null, 8, resamples=300)
    assert lo < dis.ratio_of_means(observed, null) < hi
    assert math.isnan(dis.ratio_interval(np.array([1.0, np.nan]), np.array([1.0, 1.0]), 1)[0])


def test_block_length_follows_the_correlation():
    rng = np.random.default_rng(10)
    assert dis.first_uncorrelated_lag(rng.standard_normal(2000)) <= 2
    lag = dis.first_uncorrelated_lag(_ar1(2000, 0.9, rng))
    assert 15 <= lag <= 50  # 0.9^k falls below 2 / sqrt(2000) near k = 29
    assert dis.first_uncorrelated_lag(np.ones(50)) == 1
    assert dis.block_length(np.linspace(0, 1, 40)) == 10  # a trend stays correlated: at most N // 4
    assert dis.block_length(rng.standard_normal(100), _ar1(100, 0.9, rng)) > 3  # the longer of the two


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
