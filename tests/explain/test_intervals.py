"""explain.intervals: the block jackknife against textbook intervals, its adaptive group count, its coverage on
the demo's autocorrelation and an AR(1) with phi = 0.95, and what it says of series too short for an interval."""

from __future__ import annotations

import math
from dataclasses import FrozenInstanceError, asdict

import numpy as np
import pytest
from scipy import signal, stats

import explain.intervals as iv


def _ar1(reps: int, n: int, phi: float, rng: np.random.Generator) -> np.ndarray:
    """(reps, n) stationary AR(1) of unit variance."""
    before = rng.standard_normal(reps) / np.sqrt(1 - phi ** 2)
    x = signal.lfilter([1.0], [1.0, -phi], rng.standard_normal((reps, n)), axis=1, zi=phi * before[:, None])[0]
    return x * np.sqrt(1 - phi ** 2)


def _smooth(reps: int, n: int, rng: np.random.Generator, sigma: float = 2.0) -> np.ndarray:
    """(reps, n) white noise under a Gaussian filter: the demo's LOOP1 shares' autocorrelation (0.93 at lag 1,
    0.16 at lag 5 at N = 192); integrated time 2 sigma sqrt(pi)."""
    half = int(4 * sigma)
    kernel = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma) ** 2)
    kernel /= np.sqrt((kernel ** 2).sum())
    return signal.fftconvolve(rng.standard_normal((reps, n + 2 * half)), kernel[None], mode="valid", axes=1)


# ------------------------------------------------------------------------------------ answers known another way

def test_one_frame_per_group_is_the_textbook_t_interval_of_the_mean():
    x = np.random.default_rng(0).normal(3.0, 2.0, 30)
    got = iv.mean_interval(x, groups=30)
    lo, hi = stats.t.interval(0.95, 29, loc=x.mean(), scale=stats.sem(x))
    assert got.estimate == pytest.approx(x.mean())
    assert (got.lo, got.hi) == (pytest.approx(lo), pytest.approx(hi))
    assert got.groups == 30 and got.frames == 30 and got.reason == ""


def test_groups_of_a_mean_are_batch_means_with_t_quantiles():
    # the jackknife of a mean over q equal groups is the t interval of the q group means (batch means)
    x = np.random.default_rng(1).standard_normal(60)
    means = x.reshape(6, 10).mean(axis=1)
    lo, hi = stats.t.interval(0.9, 5, loc=means.mean(), scale=stats.sem(means))
    got = iv.mean_interval(x, level=0.9, groups=6)
    assert (got.lo, got.hi) == (pytest.approx(lo), pytest.approx(hi))


def test_ratio_of_independent_frames_agrees_with_the_delta_method():
    rng = np.random.default_rng(2)
    den = rng.uniform(0.5, 1.5, 2000)
    num = 0.7 * den + 0.2 * rng.standard_normal(2000)
    ratio = num.sum() / den.sum()
    se = np.sqrt(((num - ratio * den) ** 2).sum() / (2000 * 1999)) / den.mean()  # linearised ratio
    got = iv.ratio_interval(num, den, groups=2000)
    assert got.estimate == pytest.approx(ratio)
    assert (got.hi - got.lo) / 2 == pytest.approx(stats.t.ppf(0.975, 1999) * se, rel=0.01)


def test_paired_difference_is_the_interval_of_the_differences():
    rng = np.random.default_rng(3)
    a, b = rng.standard_normal(80), rng.standard_normal(80)
    got, want = iv.paired_difference_interval(a, b), iv.mean_interval(a - b)
    assert asdict(got) == asdict(want) and got.estimate == pytest.approx(a.mean() - b.mean())


def test_integrated_time_of_known_processes():
    rng = np.random.default_rng(4)
    assert iv.integrated_time(rng.standard_normal(20000)) == pytest.approx(1.0, abs=0.1)
    assert iv.integrated_time(_ar1(1, 20000, 0.5, rng)[0]) == pytest.approx(3.0, rel=0.1)  # (1 + phi) / (1 - phi)
    assert iv.integrated_time(_smooth(1, 20000, rng)[0]) == pytest.approx(4 * math.sqrt(math.pi), rel=0.15)
    assert iv.integrated_time(np.full(50, 0.3)) == 1.0 and iv.integrated_time(np.array([1.0])) == 1.0


# ------------------------------------------------------------------------------------------ the adaptive rule

def test_more_correlated_series_get_fewer_groups_and_wider_intervals():
    rng = np.random.default_rng(5)
    found = {name: iv.mean_interval(x) for name, x in
             (("iid", rng.standard_normal(192)), ("loop1", _smooth(1, 192, rng)[0]),
              ("ar95", _ar1(1, 192, 0.95, rng)[0]))}
    assert found["iid"].groups >= 15  # at most 192 / FRAMES_PER_GROUP
    assert 2 < found["loop1"].groups < 8 and found["ar95"].groups == 2
    assert found["iid"].effective_frames > found["loop1"].effective_frames > found["ar95"].effective_frames
    for interval in found.values():  # the rule that ran: K / FRAMES_PER_GROUP groups, within the bounds
        want = min(iv.MAX_GROUPS, max(iv.MIN_GROUPS, int(interval.effective_frames // iv.FRAMES_PER_GROUP)))
        assert interval.groups == want
    widths = {name: i.hi - i.lo for name, i in found.items()}
    assert widths["iid"] < widths["loop1"] < widths["ar95"]
    # not a fixed block: more frames of the same process, more groups
    assert iv.mean_interval(_smooth(1, 1536, rng)[0]).groups > 2 * found["loop1"].groups


def test_coverage_on_the_demo_autocorrelation_and_a_strong_ar1():
    # a cheap version of benchmarks/interval_coverage.py: 400 ratios of means sum(o) / sum(d), true ratio 0.8;
    # at a true 94%, 400 draws fall below 0.905 or above 0.975 with probability about 0.002
    rng = np.random.default_rng(6)
    for make in (lambda r: _smooth(r, 192, rng), lambda r: _ar1(r, 192, 0.95, rng)):
        d = 0.1 + 0.02 * make(400)
        o = 0.8 * d + 0.03 * make(400)
        found = [iv.ratio_interval(o[r], d[r]) for r in range(400)]
        assert not any(i.too_short for i in found)
        covered = np.mean([i.lo <= 0.8 <= i.hi for i in found])
        assert 0.905 <= covered <= 0.975, covered


# ------------------------------------------------------------------------------------- too short, NaN, undefined

def test_tiny_and_trend_like_series_are_too_short_for_an_interval():
    tiny = iv.mean_interval(np.array([0.2, 0.4, 0.3, 0.5, 0.1]))
    assert tiny.too_short and math.isnan(tiny.lo) and math.isnan(tiny.hi) and tiny.estimate == pytest.approx(0.3)
    assert tiny.reason == f"{iv.TOO_SHORT}: 5 frames (at least {iv.MIN_FRAMES} needed)"
    # near constant, drifting slowly: about 3 independent frames however long
    drift = np.linspace(0.50, 0.52, 200) + 1e-4 * np.random.default_rng(7).standard_normal(200)
    slow = iv.mean_interval(drift)
    assert slow.too_short and slow.groups == 0 and slow.effective_frames < iv.MIN_INDEPENDENT
    assert slow.reason.startswith(f"{iv.TOO_SHORT}: about ") and slow.reason.endswith(
        f"independent frames in 200 (at least {iv.MIN_INDEPENDENT:g} needed)")
    # exactly constant: nothing varies, the mean is known
    flat = iv.mean_interval(np.full(40, 0.25))
    assert (flat.lo, flat.hi) == (pytest.approx(0.25), pytest.approx(0.25)) and not flat.too_short


def test_nan_frames_keep_their_place_but_do_not_count():
    rng = np.random.default_rng(8)
    x = rng.standard_normal(64)
    holes = rng.choice(64, 16, replace=False)
    x[holes] = np.nan
    got = iv.mean_interval(x, groups=4)
    means = np.array([c.mean() for c in np.array_split(x[np.isfinite(x)], 4)])  # 4 runs of 12 counted frames
    lo, hi = stats.t.interval(0.95, 3, loc=means.mean(), scale=stats.sem(means))
    assert got.frames == 48 and got.estimate == pytest.approx(np.nanmean(x))
    assert (got.lo, got.hi) == (pytest.approx(lo), pytest.approx(hi))
    labels = iv.group_labels(np.isfinite(x), 4)
    assert (np.diff(labels) >= 0).all() and labels[0] == 0  # groups are spans of time, uncounted frames inside
    # the autocorrelation keeps lags in time: half the frames missing leaves tau about that of the whole series
    ar = _ar1(1, 8000, 0.9, rng)[0]
    gappy = ar.copy()
    gappy[rng.random(8000) < 0.5] = np.nan
    assert iv.integrated_time(gappy) == pytest.approx(iv.integrated_time(ar), rel=0.2)  # about 19
    assert iv.integrated_time(gappy) > 1.5 * iv.integrated_time(gappy[np.isfinite(gappy)])  # squeezed: about 9.5
    alternate = ar.copy()
    alternate[1::2] = np.nan  # odd lags have no pairs at all: read between the even ones
    assert iv.integrated_time(alternate) == pytest.approx(iv.integrated_time(ar), rel=0.2)


def test_an_undefined_statistic_has_no_interval_and_says_why():
    nothing = iv.ratio_interval(np.ones(30), np.zeros(30))
    assert math.isnan(nothing.estimate) and math.isnan(nothing.lo) and not nothing.too_short
    assert nothing.reason.startswith("no estimate")
    # defined on all frames, undefined without the second half's denominators
    den = np.r_[np.zeros(15), np.ones(15)]
    part = iv.ratio_interval(np.ones(30), den, groups=2)
    assert math.isfinite(part.estimate) and math.isnan(part.lo) and part.reason.startswith("no interval")


def test_interval_is_a_frozen_record():
    got = iv.mean_interval(np.random.default_rng(9).standard_normal(50))
    with pytest.raises(FrozenInstanceError):
        got.lo = 0.0  # type: ignore[misc]
    assert set(asdict(got)) == {"estimate", "lo", "hi", "level", "method", "groups", "effective_frames", "frames",
                                "reason"}
    assert got.level == 0.95 and got.method == iv.METHOD
