"""Coverage of the distractor verdicts' 95% intervals, simulated: today's block bootstrap against explain.intervals.

Series of N frames in time order of three kinds, each of unit variance:
``iid``; ``loop1``, white noise under a Gaussian filter (sigma 2 frames),
whose realised autocorrelation at N = 192 is the demo's LOOP1 shares' (0.93
at lag 1, 0.16 at lag 5); ``ar95``, an AR(1) with phi = 0.95. Two statistics:

- ``ratio``: sum(o) / sum(d) with d = 0.1 + 0.02 X, o = 0.8 d + 0.03 Y (X, Y
  independent series of the kind): positive, correlated, true ratio 0.8;
- ``nulls``: the distractor share against its location-matched nulls
  estimated from the other frames (``explain.distractor_stats.location_nulls``):
  a map place x_t and a mask place z_t (correlation 0.5 within a frame),
  areas a_t, C[i, j] = a_j (1 + 0.5 tanh(x_i + 0.5) tanh(z_j + 0.3)) and the
  observed share C[i, i] times (1 + 0.3 e_i); the true ratio, the population's
  E[o] / E[null] with the map of one frame and the mask of another
  independent, is computed by Gauss-Hermite quadrature.

Rows: today's method (``block_length`` of the two series, the moving-block
bootstrap of before, 2000 resamples, seed 0: its code is kept here, as
``old_ratio_interval``, to compare), ``explain.intervals`` (the block
jackknife; for ``nulls`` through ``explain.distractors.null_ratio_intervals``,
which recomputes the nulls without each group), and, with ``--candidates``,
the others measured before choosing: a moving-block bootstrap with the
Politis-White block length (the ``arch`` package, when installed), a fixed-b
HAC interval on the linearised ratio (Kiefer-Vogelsang, Bartlett kernel,
b = 1), batch means with 8 groups (Ibragimov-Müller), and for ``nulls`` the
jackknife with the nulls held fixed (their estimation error not counted).
Columns: coverage of the true ratio among the intervals given, its binomial
standard error, the median width, and the share of series called too short.

    python benchmarks/interval_coverage.py [--reps 1000] [--null-reps 500] [--n 96 192 384] [--seed 0]
        [--candidates] [--frames-per-group 7] [--workers 2]
"""

from __future__ import annotations

import argparse
import functools
import math
import os
import subprocess
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from scipy import signal

from explain import distractor_stats as dis
from explain import intervals as iv

KINDS = ("iid", "loop1", "ar95")
LOOP1_SIGMA = 2.0
PHI = 0.95
RATIO = 0.8
#: the ``nulls`` case: map and mask places' means, their correlation within a frame, the noise of the share
MU_MAP, MU_MASK, PLACE_CORRELATION, SHARE_NOISE = 0.5, 0.3, 0.5, 0.3
OLD_RESAMPLES, OLD_SEED = 2000, 0
LEVEL = 0.95


def cpu_name() -> str:
    """``lscpu``'s model name (/proc/cpuinfo's when lscpu is missing) and the cores this process may use."""
    name = ""
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=False).stdout
        name = next((line.split(":", 1)[1].strip() for line in out.splitlines() if line.startswith("Model name")), "")
    except OSError:
        pass
    if not name:
        with open("/proc/cpuinfo") as f:
            name = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), "unknown")
    return f"{name}, {len(os.sched_getaffinity(0))} cores"


def series(kind: str, reps: int, n: int, rng: np.random.Generator) -> np.ndarray:
    """(reps, n) stationary series of unit variance of one of ``KINDS``."""
    if kind == "iid":
        return rng.standard_normal((reps, n))
    if kind == "loop1":
        half = int(4 * LOOP1_SIGMA)
        kernel = np.exp(-0.5 * (np.arange(-half, half + 1) / LOOP1_SIGMA) ** 2)
        kernel /= np.sqrt((kernel ** 2).sum())  # unit variance
        return signal.fftconvolve(rng.standard_normal((reps, n + 2 * half)), kernel[None], mode="valid", axes=1)
    if kind == "ar95":
        before = rng.standard_normal(reps) / np.sqrt(1 - PHI ** 2)  # a stationary start
        x = signal.lfilter([1.0], [1.0, -PHI], rng.standard_normal((reps, n)), axis=1, zi=PHI * before[:, None])[0]
        return x * np.sqrt(1 - PHI ** 2)
    raise ValueError(kind)


def mean_acf(x: np.ndarray, lags: tuple[int, ...]) -> list[float]:
    """The sample autocorrelation at ``lags``, averaged over the rows of (reps, n)."""
    d = x - x.mean(axis=1, keepdims=True)
    power = (d * d).sum(axis=1)
    return [float(np.mean((d[:, :-k] * d[:, k:]).sum(axis=1) / power)) for k in lags]


# ------------------------------------------------------------------------------------------- today's method

def old_ratio_interval(numerator: np.ndarray, denominator: np.ndarray, block: int, resamples: int = OLD_RESAMPLES,
                       seed: int = OLD_SEED, level: float = LEVEL) -> tuple[float, float]:
    """The interval explain.distractors gave before explain.intervals (its code as it was): a percentile
    interval of sum(numerator) / sum(denominator) under a moving-block bootstrap (Künsch 1989)."""
    num, den = np.asarray(numerator, np.float64), np.asarray(denominator, np.float64)
    ok = np.isfinite(num) & np.isfinite(den)
    if ok.sum() < 2:
        return math.nan, math.nan
    num, den = np.where(ok, num, 0.0), np.where(ok, den, 0.0)
    n, rng = len(num), np.random.default_rng(seed)
    block = int(min(max(1, block), n))
    starts = rng.integers(0, n - block + 1, size=(resamples, -(-n // block)))
    index = (starts[:, :, None] + np.arange(block)).reshape(resamples, -1)[:, :n]
    top, bottom = num[index].sum(axis=1), den[index].sum(axis=1)
    defined = bottom > 0
    if (~defined).mean() > (1 - level) / 2:
        return math.nan, math.nan
    lo, hi = np.quantile(top[defined] / bottom[defined], [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def old_ratio_intervals(num: np.ndarray, den: np.ndarray, blocks: np.ndarray, resamples: int = OLD_RESAMPLES,
                        seed: int = OLD_SEED, level: float = LEVEL) -> np.ndarray:
    """``old_ratio_interval`` of each row of (reps, n) num and den (finite, den > 0), at once: (reps, 2) bounds.

    The same resamples (one seed for every call), summed through block sums of running totals."""
    reps, n = num.shape
    out = np.empty((reps, 2))
    for block in np.unique(blocks):
        rows = np.flatnonzero(blocks == block)
        block = int(min(max(1, block), n))
        count = -(-n // block)
        starts = np.random.default_rng(seed).integers(0, n - block + 1, size=(resamples, count))
        tail = n - (count - 1) * block  # the last block is cut to fit
        for chunk in np.array_split(rows, max(1, len(rows) * resamples * count // 20_000_000)):
            sums = []
            for x in (num[chunk], den[chunk]):
                run = np.concatenate([np.zeros((len(chunk), 1)), np.cumsum(x, axis=1)], axis=1)
                whole = run[:, block:] - run[:, :-block]  # (r, n - block + 1): the sum of each block
                cut = run[:, tail:tail + n - block + 1] - run[:, :n - block + 1]
                sums.append(whole[:, starts[:, :-1]].sum(axis=2) + cut[:, starts[:, -1]])
            out[chunk] = np.quantile(sums[0] / sums[1], [(1 - level) / 2, (1 + level) / 2], axis=1).T
    return out


# ------------------------------------------------------------------------------------------- the candidates

def bartlett_se(e: np.ndarray) -> np.ndarray:
    """The standard error of each row's mean from the Bartlett-kernel long-run variance with bandwidth N. (reps,)."""
    m = e.shape[1]
    d = e - e.mean(axis=1, keepdims=True)
    f = np.fft.rfft(d, 2 * m, axis=1)
    gamma = np.fft.irfft(f * f.conj(), axis=1)[:, :m] / m
    omega = gamma[:, 0] + 2 * ((1 - np.arange(1, m) / m) * gamma[:, 1:]).sum(axis=1)
    return np.sqrt(np.maximum(omega, 0) / m)


@functools.lru_cache
def kiefer_vogelsang_critical(level: float = LEVEL, draws: int = 20_000) -> float:
    """The fixed-b critical value of |t| (b = 1, Bartlett), simulated from i.i.d. series of 500: about 4.77 at 95%
    (Kiefer and Vogelsang 2002 tabulate 4.771)."""
    z = np.random.default_rng(0).standard_normal((draws, 500))
    return float(np.quantile(np.abs(z.mean(axis=1) / bartlett_se(z)), level))


def kiefer_vogelsang(num: np.ndarray, den: np.ndarray, level: float = LEVEL) -> np.ndarray:
    """Fixed-b HAC interval (Bartlett kernel, bandwidth N) of the ratio of means of each row, linearised. (reps, 2)."""
    ratio = num.sum(axis=1) / den.sum(axis=1)
    linear = (num - ratio[:, None] * den) / den.mean(axis=1, keepdims=True)
    half = kiefer_vogelsang_critical(level) * bartlett_se(linear)
    return np.stack([ratio - half, ratio + half], axis=1)


def politis_white_blocks(num: np.ndarray, den: np.ndarray) -> np.ndarray | None:
    """The Politis-White (2004, corrected 2009) block length of each row's linearised ratio, from ``arch``
    (``arch.bootstrap.optimal_block_length``, circular); None when arch is not installed."""
    try:
        from arch.bootstrap import optimal_block_length
    except ImportError:
        return None
    ratio = num.sum(axis=1) / den.sum(axis=1)
    linear = num - ratio[:, None] * den
    return np.array([max(1, math.ceil(float(optimal_block_length(e)["circular"].iloc[0]))) for e in linear])


# ------------------------------------------------------------------------------------------- the two cases

def gauss_hermite_truth() -> float:
    """The ``nulls`` case's true ratio E[o] / E[null]: (1 + 0.5 E[t(x) t(z)]) / (1 + 0.5 E[t(x)] E[t(z)])."""
    nodes, weights = np.polynomial.hermite_e.hermegauss(80)
    weights = weights / weights.sum()
    u, v = np.meshgrid(nodes, nodes, indexing="ij")
    w = np.outer(weights, weights)
    tx = np.tanh(u + MU_MAP)
    tz = np.tanh(PLACE_CORRELATION * u + math.sqrt(1 - PLACE_CORRELATION ** 2) * v + MU_MASK)
    return float((1 + 0.5 * (w * tx * tz).sum()) / (1 + 0.5 * (w * tx).sum() * (w * tz).sum()))


def nulls_case(kind: str, reps: int, n: int, rng: np.random.Generator):
    """(reps, n) areas, per rep (n, n) cross shares (a generator), as the ``nulls`` case describes."""
    place_map, other = series(kind, reps, n, rng), series(kind, reps, n, rng)
    place_mask = PLACE_CORRELATION * place_map + math.sqrt(1 - PLACE_CORRELATION ** 2) * other
    area = 0.1 * np.exp(0.3 * series(kind, reps, n, rng) - 0.045)
    noise = series(kind, reps, n, rng)
    tx, tz = np.tanh(place_map + MU_MAP), np.tanh(place_mask + MU_MASK)

    def cross(r: int) -> np.ndarray:
        c = area[r][None, :] * (1 + 0.5 * tx[r][:, None] * tz[r][None, :])
        c[np.diag_indices(n)] = np.diag(c) * (1 + SHARE_NOISE * noise[r])
        return c

    return area, cross


class Tally:
    """Coverage, widths and too-short calls of one method on one set of series."""

    def __init__(self) -> None:
        self.covered, self.widths, self.short = [], [], 0

    def add(self, lo: float, hi: float, truth: float, too_short: bool = False) -> None:
        if too_short or not (math.isfinite(lo) and math.isfinite(hi)):
            self.short += 1
            return
        self.covered.append(lo <= truth <= hi)
        self.widths.append(hi - lo)

    def add_interval(self, interval: iv.Interval, truth: float) -> None:
        self.add(interval.lo, interval.hi, truth, interval.too_short)

    def row(self) -> str:
        given = len(self.covered)
        total = given + self.short
        if not given:
            return f"{'-':>8} {'-':>6} {'-':>8} {self.short / total:>6.2f}"
        p = float(np.mean(self.covered))
        return f"{p:>8.3f} {math.sqrt(p * (1 - p) / given):>6.3f} {np.median(self.widths):>8.3f} " \
               f"{self.short / total:>6.2f}"


def ratio_rows(kind: str, reps: int, n: int, rng: np.random.Generator, candidates: bool) -> dict[str, Tally]:
    d = 0.1 + 0.02 * series(kind, reps, n, rng)
    o = RATIO * d + 0.03 * series(kind, reps, n, rng)
    tallies: dict[str, Tally] = {}
    blocks = np.array([dis.block_length(o[r], d[r]) for r in range(reps)])
    today = tallies.setdefault("today: block_length + moving-block bootstrap", Tally())
    for lo, hi in old_ratio_intervals(o, d, blocks):
        today.add(lo, hi, RATIO)
    mine = tallies.setdefault("explain.intervals: block jackknife, adaptive groups", Tally())
    for r in range(reps):
        mine.add_interval(iv.ratio_interval(o[r], d[r]), RATIO)
    if candidates:
        pw = politis_white_blocks(o, d)
        if pw is not None:
            tally = tallies.setdefault("moving-block bootstrap, Politis-White block (arch)", Tally())
            for lo, hi in old_ratio_intervals(o, d, pw):
                tally.add(lo, hi, RATIO)
        tally = tallies.setdefault("fixed-b HAC, Bartlett b = 1 (Kiefer-Vogelsang)", Tally())
        for lo, hi in kiefer_vogelsang(o, d):
            tally.add(lo, hi, RATIO)
        tally = tallies.setdefault("batch means, 8 groups, t_7 (Ibragimov-Müller)", Tally())
        for r in range(reps):
            tally.add_interval(iv.ratio_interval(o[r], d[r], groups=8), RATIO)
    return tallies


def nulls_rows(kind: str, reps: int, n: int, rng: np.random.Generator, candidates: bool) -> dict[str, Tally]:
    truth = gauss_hermite_truth()
    area, cross = nulls_case(kind, reps, n, rng)
    counted = np.ones(n, bool)
    tallies: dict[str, Tally] = {}
    today_nulls, fixed_nulls = np.empty((2, reps, n)), {}
    shares = np.empty((reps, n))
    blocks = np.empty(reps, int)
    for r in range(reps):
        c = cross(r)
        shares[r] = np.diag(c)
        blocks[r] = dis.block_length(area[r], shares[r])  # the gap of the nulls, as share_table takes it
        permutation, mean_map = dis.location_nulls(c, area[r], blocks[r])
        today_nulls[:, r] = permutation, mean_map
        found = dis.null_ratio_intervals(c, area[r], counted, int(blocks[r]))
        for name in ("permutation", "mean_map"):
            tallies.setdefault(f"explain.intervals, {name} null recomputed", Tally()).add_interval(found[name], truth)
            if candidates:
                held = permutation if name == "permutation" else mean_map
                fixed_nulls.setdefault(name, []).append(iv.ratio_interval(shares[r], held))
    for k, name in enumerate(("permutation", "mean_map")):
        tally = tallies.setdefault(f"today, {name} null: block bootstrap, nulls fixed", Tally())
        for lo, hi in old_ratio_intervals(shares, today_nulls[k], blocks):
            tally.add(lo, hi, truth)
        if candidates:
            tally = tallies.setdefault(f"explain.intervals, {name} null held fixed", Tally())
            for interval in fixed_nulls[name]:
                tally.add_interval(interval, truth)
    return tallies


def self_check(rng: np.random.Generator) -> None:
    """The batched bootstrap reproduces the old function on a few series (else the 'today' rows would lie)."""
    d = 0.1 + 0.02 * series("loop1", 3, 57, rng)
    o = RATIO * d + 0.03 * series("loop1", 3, 57, rng)
    blocks = np.array([1, 5, 9])
    got = old_ratio_intervals(o, d, blocks)
    for r in range(3):
        np.testing.assert_allclose(got[r], old_ratio_interval(o[r], d[r], int(blocks[r])), rtol=1e-12)


def table_rows(task: tuple) -> list[str]:
    """The printed rows of one (case, N, kind): one per method."""
    case, n, kind, count, seed, candidates, frames_per_group = task
    iv.FRAMES_PER_GROUP = frames_per_group  # in this worker process
    rows = (ratio_rows if case == "ratio" else nulls_rows)(kind, count, n, np.random.default_rng(seed), candidates)
    return [f"{case:6} {n:>4} {kind:6} {method:58} {tally.row()}" for method, tally in rows.items()]


def main(reps: int, sizes: list[int], seed: int, null_reps: int, candidates: bool, workers: int = 2,
         frames_per_group: float = iv.FRAMES_PER_GROUP) -> None:
    rng = np.random.default_rng(seed)
    began = time.perf_counter()
    self_check(rng)
    print(f"CPU: {cpu_name()}; seed {seed}; nominal level {LEVEL:.0%}; true ratio {RATIO} (ratio), "
          f"{gauss_hermite_truth():.4f} (nulls); explain.intervals with {frames_per_group:g} independent frames "
          f"per group")
    probe = {kind: series(kind, 2000, 192, rng) for kind in KINDS}
    for kind, x in probe.items():
        lag1, lag5 = mean_acf(x, (1, 5))
        print(f"  {kind}: realised autocorrelation at N = 192, lag 1 {lag1:.3f}, lag 5 {lag5:.3f}; integrated "
              f"time (Geyer) median {np.median([iv.integrated_time(r) for r in x[:500]]):.1f}")
    header = f"{'case':6} {'N':>4} {'series':6} {'method':58} {'coverage':>8} {'se':>6} {'width':>8} {'short':>6}"
    print(header)
    print("-" * len(header))
    tasks = [(case, n, kind, count, None, candidates) for case, count in (("ratio", reps), ("nulls", null_reps))
             if count > 0 for n in sizes for kind in KINDS]
    seeds = np.random.SeedSequence(seed).spawn(len(tasks))  # each task its own stream, whatever the workers
    tasks = [(*task[:4], child, task[5], frames_per_group) for task, child in zip(tasks, seeds)]
    with ProcessPoolExecutor(max_workers=max(1, workers)) as pool:
        for rows in pool.map(table_rows, tasks):
            print("\n".join(rows), flush=True)
    print(f"({reps} series per row for ratio, {null_reps} for nulls; coverage among the intervals given, "
          f"se its binomial standard error, width the median, short the share called too short; "
          f"{time.perf_counter() - began:.0f} s with {workers} worker processes)")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=1000, help="series per row of the ratio case")
    parser.add_argument("--null-reps", type=int, default=None,
                        help="series per row of the nulls case (default: --reps / 2; 0 skips it)")
    parser.add_argument("--n", type=int, nargs="+", default=[96, 192, 384], help="frames per series")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--frames-per-group", type=float, default=iv.FRAMES_PER_GROUP,
                        help=f"explain.intervals.FRAMES_PER_GROUP to try (default {iv.FRAMES_PER_GROUP:g})")
    parser.add_argument("--workers", type=int, default=min(2, len(os.sched_getaffinity(0))),
                        help="processes (default 2, or fewer cores)")
    parser.add_argument("--candidates", action="store_true",
                        help="add the methods measured before choosing (Politis-White with arch, Kiefer-Vogelsang, "
                             "8 batch means, nulls held fixed)")
    args = parser.parse_args()
    main(args.reps, args.n, args.seed, args.reps // 2 if args.null_reps is None else args.null_reps, args.candidates,
         args.workers, args.frames_per_group)
