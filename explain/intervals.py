"""Intervals for a statistic of frames in time order: a block jackknife whose group count follows the autocorrelation.

Frames of a sequence are alike for a while (the demo's LOOP1 shares: lag-1
autocorrelation 0.93, lag-5 0.16), so a sequence of N frames holds far fewer
independent ones. The method (``jackknife_interval``):

1. the integrated autocorrelation time tau = 1 + 2 sum_k rho_k of the series
   that drive the statistic (``integrated_time``: Geyer's initial monotone
   sequence, Statistical Science 1992; the largest over the series given),
   and the independent frames K = n / tau of the n counted frames;
2. q = floor(K / FRAMES_PER_GROUP) groups of consecutive frames (at least 2,
   at most MAX_GROUPS), each holding about the same number of counted frames;
3. the statistic recomputed without each group (a delete-a-group jackknife,
   so whatever the statistic estimates from other frames, such as the
   distractor share's location-matched nulls, is re-estimated too and its
   error counted), the jackknife variance (q - 1) / q * sum_g (theta_-g - mean)^2
   and the interval theta +- t_{q-1} * sqrt(variance) (Student's t with q - 1
   degrees of freedom, as for q independent group estimates: Ibragimov and
   Müller, JBES 2010). For a mean this is batch means with q batches.

With fewer than MIN_INDEPENDENT independent frames (or MIN_FRAMES frames)
the bounds are NaN and ``reason`` says so. Frames with NaN keep their place
in time (the lags, the groups) but do not count.

Why this method: coverage of nominal 95% intervals of a ratio of means
sum(o) / sum(d) at N = 192, 4000 series each (median width in brackets;
``benchmarks/interval_coverage.py --reps 4000 --null-reps 1500 --candidates``,
Intel(R) Xeon(R) Processor, 2 cores):

===========================================  ==============  ==============  ==============
method                                       i.i.d.          LOOP1-like      AR(1) phi .95
===========================================  ==============  ==============  ==============
moving-block bootstrap, block_length (old)   0.945 (0.084)   0.867 (0.175)   0.662 (0.259)
the same, Politis-White block (arch 9.0)     0.942 (0.084)   0.874 (0.189)   0.657 (0.257)
fixed-b HAC, Bartlett b = 1 (K-V 2002)       0.951 (0.100)   0.942 (0.256)   0.861 (0.456)
batch means, 8 groups, t_7 (I-M 2010)        0.950 (0.097)   0.950 (0.248)   0.806 (0.354)
this block jackknife                         0.949 (0.088)   0.941 (0.331)   0.937 (1.907)
===========================================  ==============  ==============  ==============

(LOOP1-like: white noise under a Gaussian filter of 2 frames, realised
autocorrelation 0.93 at lag 1 and 0.16 at lag 5.) For the distractor share
against its location-matched nulls estimated from the other frames, with the
nulls recomputed without each group: 0.949-0.950, 0.937-0.940, 0.927-0.933
(the old bootstrap: 0.942-0.946, 0.859-0.864, 0.671-0.682). An AR(1) with
phi = 0.95 has about 5 independent frames in 192, and the realisations that
look least correlated are the ones whose mean is off, so any interval with a
data-chosen bandwidth or block undercovers there unless the groups stay few
until a series looks clearly uncorrelated: hence the large
FRAMES_PER_GROUP (``--frames-per-group 5 --reps 3000``: the AR(1) covers
0.930 at N = 192 but 0.917 at N = 384). The price is width: about 4 groups
(t_3) on LOOP1-like series, a third wider than 8 batch means, and 2 groups
(t_1) on the AR(1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from scipy import stats

LEVEL = 0.95
#: Independent frames per jackknife group (chosen by simulation, module docstring).
FRAMES_PER_GROUP = 7.0
#: Fewest and most jackknife groups.
MIN_GROUPS, MAX_GROUPS = 2, 32
#: Fewer independent frames than this, or fewer counted frames than MIN_FRAMES: no interval.
MIN_INDEPENDENT = 3.0
MIN_FRAMES = 10
#: The words ``reason`` starts with when a series is too short (the verdicts print them).
TOO_SHORT = "too short for an honest interval"
METHOD = "block jackknife, t quantiles, groups from the autocorrelation time"


@dataclass(frozen=True)
class Interval:
    """A statistic of frames in time order with its interval.

    estimate: the statistic on all frames; lo, hi: the bounds at ``level``
    (NaN when ``reason`` is not empty); method: how they were computed;
    groups: the jackknife's group count (0 when none was formed);
    effective_frames: the independent frames K = frames / tau; frames: the
    counted frames; reason: why there are no bounds, in a user's words ('' when there are).
    """

    estimate: float
    lo: float
    hi: float
    level: float
    method: str
    groups: int
    effective_frames: float
    frames: int
    reason: str = ""

    @property
    def too_short(self) -> bool:
        """Whether the bounds are NaN because the series holds too few independent frames."""
        return self.reason.startswith(TOO_SHORT)


def integrated_time(series: np.ndarray) -> float:
    """tau = 1 + 2 sum_{k>=1} rho_k of (N,) in time order, by Geyer's initial monotone sequence; at least 1.

    rho_k from the usual (1 / N) autocovariance; NaN entries are missing
    (they keep their place; each lag's products are scaled up by the share
    of its pairs that are present, a lag without pairs is interpolated from
    its neighbours). The sums rho_2m + rho_2m+1 are added while
    positive and made non-increasing, which cuts the noisy tail. A constant
    series, or one with fewer than 2 values, gives 1.

    Args:
        series: values in time order, shape (N,); NaN where missing.

    Returns:
        tau (float, >= 1): about how many consecutive frames hold one independent frame's information.

    Examples:
        >>> integrated_time(np.ones(10)), integrated_time(np.array([3.0, np.nan]))  # constant; one value
        (1.0, 1.0)
        >>> e = np.random.default_rng(0).normal(size=400)
        >>> integrated_time(e)  # white noise: every frame independent
        1.0
        >>> ma = np.convolve(e, np.ones(5), "valid")  # moving sums of 5: tau = 5 in theory
        >>> f"{integrated_time(ma):.2f}"
        '5.12'
        >>> ma[::7] = np.nan  # every 7th frame missing: about the same
        >>> f"{integrated_time(ma):.2f}"
        '5.06'
    """
    x = np.asarray(series, np.float64)
    present = np.isfinite(x)
    n = len(x)
    if present.sum() < 2:
        return 1.0
    centred = np.where(present, x - x[present].mean(), 0.0)
    size = 1 << (2 * n - 1).bit_length()  # zero-padded: no wrap-around
    f, g = np.fft.rfft(centred, size), np.fft.rfft(present.astype(np.float64), size)
    products = np.fft.irfft(f * f.conj(), size)[:n]
    pairs = np.rint(np.fft.irfft(g * g.conj(), size)[:n])
    lags = np.arange(n)
    paired = pairs > 0
    cov = products[paired] * (n - lags[paired]) / (n * pairs[paired])
    if cov[0] <= (1e-12 * float(np.abs(x[present]).max())) ** 2:  # constant up to rounding
        return 1.0
    rho = np.interp(lags, lags[paired], cov / cov[0])  # lags without a pair (a regular gap): from their neighbours
    m = (n - 1) // 2
    sums = rho[0:2 * m:2] + rho[1:2 * m + 1:2]  # Gamma_m = rho_2m + rho_2m+1, m = 0 .. M - 1
    negative = np.flatnonzero(sums <= 0)
    sums = np.minimum.accumulate(sums[:negative[0] if len(negative) else len(sums)])
    return max(1.0, float(-1.0 + 2.0 * sums.sum()))


def group_labels(counted: np.ndarray, groups: int) -> np.ndarray:
    """Each frame's group, 0 .. groups - 1: consecutive spans of time holding equal shares of the counted frames.

    counted: (N,) bool. A span runs from one group's first counted frame to
    the next group's, so uncounted frames fall in the group of the counted
    frame before them (the first span starts at frame 0). Returns (N,) int.

    Args:
        counted: whether each frame counts, shape (N,) bool.
        groups: the number of groups.

    Returns:
        each frame's group, shape (N,) int, non-decreasing in time.

    Examples:
        >>> group_labels(np.ones(6, bool), 3).tolist()
        [0, 0, 1, 1, 2, 2]
        >>> group_labels(np.array([False, True, False, True, True, False, True]), 2).tolist()  # 2 counted each
        [0, 0, 0, 0, 1, 1, 1]
    """
    counted = np.asarray(counted, bool)
    firsts = [chunk[0] for chunk in np.array_split(np.flatnonzero(counted), groups) if len(chunk)]
    return np.maximum(np.searchsorted(firsts, np.arange(len(counted)), side="right") - 1, 0)


def _empty(estimate: float, level: float, groups: int, effective: float, frames: int, reason: str) -> Interval:
    return Interval(estimate, math.nan, math.nan, level, METHOD, groups, effective, frames, reason)


def jackknife_interval(estimate: Callable[[np.ndarray], float], counted: np.ndarray, series: Sequence[np.ndarray],
                       level: float = LEVEL, groups: int | None = None) -> Interval:
    """The module's interval of ``estimate`` over N frames in time order.

    estimate(rows) -> float: the statistic from the frames ``rows`` alone
    (sorted int indices into 0 .. N - 1, uncounted frames among them: the
    statistic skips those itself); everything it estimates from other frames
    must be recomputed from ``rows``. counted: (N,) bool, the frames that
    count. series: (N,) series in time order whose autocorrelation sets the
    group count (the largest integrated time wins; uncounted frames are
    treated as missing); e.g. the linearised statistic. groups: None for the
    adaptive rule; a number fixes the group count (comparisons, tests) and
    skips the too-short check.

    Args:
        estimate: the statistic of a subset of frames, ``rows`` (M,) int -> float.
        counted: the frames that count, shape (N,) bool.
        series: series whose autocorrelation sets the group count, each of shape (N,).
        level: the coverage of the interval.
        groups: a fixed group count, or None for the adaptive rule.

    Returns:
        an ``Interval`` (NaN bounds and a ``reason`` when there are too few independent frames).

    Examples:
        For a mean, the jackknife over q equal groups is the t interval of the q batch means:

        >>> x = np.random.default_rng(1).normal(size=100)
        >>> iv = jackknife_interval(lambda rows: float(x[rows].mean()), np.ones(100, bool), [x], groups=10)
        >>> f"{iv.estimate:.4f} [{iv.lo:.4f}, {iv.hi:.4f}]"
        '-0.0736 [-0.1983, 0.0510]'
        >>> batches = x.reshape(10, 10).mean(axis=1)
        >>> half = stats.t.ppf(0.975, 9) * batches.std(ddof=1) / np.sqrt(10)
        >>> bool(np.isclose(iv.hi - iv.estimate, half)), bool(np.isclose(iv.estimate - iv.lo, half))
        (True, True)
    """
    counted = np.asarray(counted, bool)
    rows = np.arange(len(counted))
    frames = int(counted.sum())
    theta = float(estimate(rows))
    tau = max([integrated_time(np.where(counted, np.asarray(s, np.float64), np.nan)) for s in series] or [1.0])
    effective = frames / tau
    if not math.isfinite(theta):
        return _empty(theta, level, 0, effective, frames, "no estimate: the statistic is undefined on these frames")
    if groups is None:
        if frames < MIN_FRAMES:
            return _empty(theta, level, 0, effective, frames,
                          f"{TOO_SHORT}: {frames} frames (at least {MIN_FRAMES} needed)")
        if effective < MIN_INDEPENDENT:
            return _empty(theta, level, 0, effective, frames, f"{TOO_SHORT}: about {max(1, round(effective))} "
                          f"independent frames in {frames} (at least {MIN_INDEPENDENT:g} needed)")
        groups = int(np.clip(effective // FRAMES_PER_GROUP, MIN_GROUPS, MAX_GROUPS))
    groups = min(int(groups), frames)
    if groups < 2:
        return _empty(theta, level, groups, effective, frames, f"{TOO_SHORT}: {frames} frames")
    labels = group_labels(counted, groups)
    left_out = np.array([estimate(rows[labels != g]) for g in range(groups)], np.float64)
    if not np.isfinite(left_out).all():
        return _empty(theta, level, groups, effective, frames,
                      "no interval: the statistic is undefined without some of the frames")
    variance = (groups - 1) / groups * float(((left_out - left_out.mean()) ** 2).sum())
    half = float(stats.t.ppf((1 + level) / 2, groups - 1)) * math.sqrt(variance)
    return Interval(theta, theta - half, theta + half, level, METHOD, groups, effective, frames)


def mean_interval(values: np.ndarray, level: float = LEVEL, groups: int | None = None) -> Interval:
    """The interval of the mean of (N,) per-frame values in time order; NaN frames keep their place, do not count.

    Args:
        values: per-frame values in time order, shape (N,); NaN where a frame does not count.
        level: the coverage of the interval.
        groups: a fixed group count, or None for the adaptive rule (``jackknife_interval``).

    Returns:
        an ``Interval`` of the mean of the finite values.

    Examples:
        >>> x = np.random.default_rng(0).normal(1.0, 1.0, 200)
        >>> iv = mean_interval(x)
        >>> f"{iv.estimate:.3f} [{iv.lo:.3f}, {iv.hi:.3f}], {iv.groups} groups", bool(iv.lo < 1.0 < iv.hi)
        ('1.015 [0.856, 1.174], 20 groups', True)

        Each frame shown four times holds no more information: the interval is not half as wide.

        >>> iv4 = mean_interval(np.repeat(x, 4))
        >>> f"{iv.hi - iv.lo:.3f} vs {iv4.hi - iv4.lo:.3f}"
        '0.318 vs 0.341'
        >>> x[:20] = np.nan  # not counted
        >>> mean_interval(x).frames
        180
        >>> short = mean_interval(np.arange(5.0))
        >>> short.estimate, short.too_short, short.reason
        (2.0, True, 'too short for an honest interval: 5 frames (at least 10 needed)')
    """
    x = np.asarray(values, np.float64)
    counted = np.isfinite(x)

    def mean(rows: np.ndarray) -> float:
        kept = x[rows][counted[rows]]
        return float(kept.mean()) if len(kept) else math.nan

    return jackknife_interval(mean, counted, [x], level, groups)


def paired_difference_interval(a: np.ndarray, b: np.ndarray, level: float = LEVEL,
                               groups: int | None = None) -> Interval:
    """The interval of mean(a - b) over frames where both of the (N,) paired series are finite.

    Args:
        a: per-frame values, shape (N,).
        b: the same frames' other values, shape (N,).
        level: the coverage of the interval.
        groups: a fixed group count, or None for the adaptive rule (``jackknife_interval``).

    Returns:
        an ``Interval`` of ``mean(a - b)``.

    Examples:
        What the two share cancels, so the paired interval is much narrower than either series':

        >>> rng = np.random.default_rng(2)
        >>> a = rng.normal(size=60)
        >>> b = a - 0.2 + 0.01 * rng.normal(size=60)
        >>> iv = paired_difference_interval(a, b)
        >>> f"{iv.estimate:.4f} [{iv.lo:.4f}, {iv.hi:.4f}]", bool(iv.lo < 0.2 < iv.hi)
        ('0.2003 [0.1979, 0.2027]', True)
        >>> f"{iv.hi - iv.lo:.4f} vs {mean_interval(a).hi - mean_interval(a).lo:.4f}"
        '0.0048 vs 0.3933'
    """
    return mean_interval(np.asarray(a, np.float64) - np.asarray(b, np.float64), level, groups)


def ratio_of_means(numerator: np.ndarray, denominator: np.ndarray) -> float:
    """sum(numerator) / sum(denominator) over the frames where both are finite; NaN unless that sum is > 0.

    Args:
        numerator: per-frame values, shape (N,).
        denominator: per-frame values, shape (N,).

    Returns:
        the ratio (float), NaN when no frame has both or the denominators' sum is not positive.

    Examples:
        >>> ratio_of_means([1.0, 2.0, np.nan], [2.0, 2.0, 5.0])  # the third frame does not count
        0.75
        >>> ratio_of_means([1.0, 1.0], [-1.0, 1.0]), ratio_of_means([], [])
        (nan, nan)
    """
    num, den = np.asarray(numerator, np.float64), np.asarray(denominator, np.float64)
    ok = np.isfinite(num) & np.isfinite(den)
    bottom = den[ok].sum()
    return float(num[ok].sum() / bottom) if ok.any() and bottom > 0 else math.nan


def ratio_interval(numerator: np.ndarray, denominator: np.ndarray, level: float = LEVEL,
                   groups: int | None = None) -> Interval:
    """The interval of sum(numerator) / sum(denominator) over frames where both (N,) series are finite.

    The group count follows the linearised ratio numerator - ratio * denominator.

    Args:
        numerator: per-frame values, shape (N,).
        denominator: per-frame values, shape (N,).
        level: the coverage of the interval.
        groups: a fixed group count, or None for the adaptive rule (``jackknife_interval``).

    Returns:
        an ``Interval`` of ``ratio_of_means(numerator, denominator)``.

    Examples:
        >>> rng = np.random.default_rng(3)
        >>> den = rng.uniform(1.0, 2.0, 100)
        >>> num = 0.3 * den + 0.05 * rng.normal(size=100)
        >>> iv = ratio_interval(num, den)
        >>> f"{iv.estimate:.4f} [{iv.lo:.4f}, {iv.hi:.4f}]", bool(iv.lo < 0.3 < iv.hi)
        ('0.3054 [0.2975, 0.3132]', True)
    """
    num, den = np.asarray(numerator, np.float64), np.asarray(denominator, np.float64)
    counted = np.isfinite(num) & np.isfinite(den)
    ratio = ratio_of_means(num, den)
    linear = num - (ratio if math.isfinite(ratio) else 0.0) * den
    return jackknife_interval(lambda rows: ratio_of_means(num[rows], den[rows]), counted, [linear], level, groups)
