"""The statistics of saliency on distractors: shares of a map's mass, and the nulls they are compared with.

For each frame i of a generated sequence, the observed share o_i of the
saliency mass on distractor pixels (their masks brought to the network's
input crop), against what that share would be if the map did not care where
this frame's distractors are. Saliency is not spread evenly (it sits on sky,
glare and facades) and distractors are not placed evenly (most in the crop's
middle band), so the distractors' area a_i is the right null only for a
uniform map (``share_ratio``, o_i / a_i, the number older outputs reported).
The two location-matched nulls (``location_nulls``), with u_i = s_i / sum(s_i)
the frame's map as a distribution, m_i its mask, C[i, j] = u_i . m_j (share of
map i under mask j, ``cross_shares``) and F_i = {j : |i - j| >= L} the frames
at least one block length L away (``far_frames``):

- permutation null (this frame's map under the other frames' masks, scaled
  to this frame's area): p_i = a_i * sum_{j in F_i} C[i, j] / sum_{j in F_i} a_j.
  It keeps where distractors usually are in the crop; the scaling keeps how
  much of the crop this frame's distractors cover (a uniform map gives
  p_i = a_i); near neighbours are left out because they show the same cars
  in nearly the same place, which would leak the frame's own mask into its null.
- mean-map null (this frame's mask under the run's usual saliency):
  q_i = sum_{j in F_i} C[j, i] / |F_i|, the share of the mean of the other
  frames' unit-mass maps under m_i; it keeps where the run usually looks.

L (``block_length``) is the longest lag at which the area or a run's
observed share is still autocorrelated. Each ratio of means over the counted
frames, sum(o) / sum(null), has a 95% interval from ``explain.intervals``: a
block jackknife over groups of consecutive frames, as many groups as the
independent frames allow (from the autocorrelation of each ratio's influence
per frame, ``null_influences``), with the location-matched nulls recomputed
from the frames kept, so their own estimation error counts
(``null_ratio_intervals``). What an interval lets one say: ``verdict``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from explain.intervals import LEVEL, TOO_SHORT, Interval, jackknife_interval, ratio_of_means

#: Frames whose distractors cover less of the crop than this are left out of the ratios.
MIN_AREA = 0.01
#: The nulls a share is compared with, in the order of the outputs' columns.
NULLS = ("uniform", "permutation", "mean_map")
#: What the summary says per run and sequence (docs/study.md reads these words); TOO_SHORT is explain.intervals'.
LOOKS_AWAY, LOOKS_AT, NO_EVIDENCE = "looks away", "looks at", "no evidence either way"


def distractor_share(maps: np.ndarray, masks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Share of saliency on distractors and their share of the area.

    maps: (N, H, W) >= 0; masks: (N, H, W) in [0, 1] (the share of each pixel covered).
    Returns (share (N,), area (N,)); share is NaN for an all-zero map.

    Examples:
        >>> maps = np.array([[[1.0, 3.0]], [[0.0, 0.0]]])  # two frames of 1 x 2 pixels, the second without saliency
        >>> share, area = distractor_share(maps, np.array([[[0.0, 1.0]], [[1.0, 1.0]]]))
        >>> share.tolist(), area.tolist()
        ([0.75, nan], [0.5, 1.0])
    """
    if maps.shape != masks.shape:
        raise ValueError(f"maps {maps.shape} and masks {masks.shape} differ in shape")
    maps = maps.astype(np.float64)
    mass = maps.sum(axis=(1, 2))
    on = (maps * masks).sum(axis=(1, 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        share = np.where(mass > 0, on / mass, np.nan)
    return share, masks.astype(np.float64).mean(axis=(1, 2))


def share_ratio(share: np.ndarray, area: np.ndarray, min_area: float = MIN_AREA) -> np.ndarray:
    """share / area per frame (the uniform null), NaN where distractors cover less than ``min_area``. (N,) -> (N,).

    Examples:
        >>> share_ratio(np.array([0.5, 0.2, 0.3]), np.array([0.25, 0.1, 0.005])).tolist()  # the last: too small
        [2.0, 2.0, nan]
    """
    return frame_ratio(share, area, area, min_area)


def frame_ratio(share: np.ndarray, null: np.ndarray, area: np.ndarray, min_area: float = MIN_AREA) -> np.ndarray:
    """observed / null per frame, NaN where distractors cover less than ``min_area`` or the null is 0. (N,) -> (N,).

    Examples:
        >>> frame_ratio(np.array([0.5, 0.2]), np.array([0.25, 0.0]), np.array([0.25, 0.1])).tolist()
        [2.0, nan]
    """
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where((area >= min_area) & (null > 0), share / null, np.nan)


def cross_shares(maps: np.ndarray, masks: np.ndarray) -> np.ndarray:
    """C[i, j]: the share of frame i's saliency under frame j's mask; the diagonal is the observed share.

    maps: (N, H, W) >= 0; masks: (N, H, W) in [0, 1]. Returns (N, N) float64;
    row i is NaN when map i is all zero.

    Examples:
        >>> maps = np.array([[[1.0, 3.0]], [[2.0, 2.0]]])
        >>> cross_shares(maps, np.array([[[0.0, 1.0]], [[1.0, 0.0]]])).tolist()  # diagonal: each its own mask
        [[0.75, 0.25], [0.5, 0.5]]
    """
    if maps.shape != masks.shape:
        raise ValueError(f"maps {maps.shape} and masks {masks.shape} differ in shape")
    n = len(maps)
    flat = maps.reshape(n, -1).astype(np.float64)
    mass = flat.sum(axis=1)
    unit = np.divide(flat, mass[:, None], out=np.zeros_like(flat), where=mass[:, None] > 0)
    cross = unit @ masks.reshape(n, -1).astype(np.float64).T
    cross[mass <= 0] = np.nan
    return cross


def far_frames(frames: np.ndarray, gap: int) -> np.ndarray:
    """F[i, j]: frame number j is at least ``gap`` (>= 1) from frame number i, so never j = i.

    frames: (N,) int, each row's frame number in the sequence (0 .. N - 1, or a subset of them). (N, N) bool.

    Examples:
        >>> far_frames(np.arange(4), 2).astype(int).tolist()
        [[0, 0, 1, 1], [0, 0, 0, 1], [1, 0, 0, 0], [1, 1, 0, 0]]
    """
    frames = np.asarray(frames)
    return np.abs(frames[:, None] - frames[None, :]) >= max(1, int(gap))


def location_nulls(cross: np.ndarray, area: np.ndarray, gap: int,
                   frames: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The permutation null and the mean-map null of every frame (the formulas of the module docstring).

    cross: (N, N) from ``cross_shares``; area: (N,) each frame's distractor
    area; gap: frames nearer than this to frame i are left out of its nulls;
    frames: (N,) the rows' frame numbers when they are a subset of a sequence
    (default 0 .. N - 1), so the gap stays one in time. Returns (permutation
    (N,), mean_map (N,)); NaN where frame i has no saliency (permutation) or
    no far frame has distractors (permutation) or saliency (mean map).

    Examples:
        >>> masks = np.zeros((4, 1, 4))  # four frames of 1 x 4 pixels, distractors on 1, 2, 3 and 1 of them
        >>> masks[0, 0, 0] = masks[1, 0, :2] = masks[2, 0, 1:] = masks[3, 0, 3] = 1
        >>> area = masks.mean(axis=(1, 2))
        >>> uniform = np.full((4, 1, 4), 0.25)  # a map spread evenly: both nulls are the area
        >>> [v.tolist() for v in location_nulls(cross_shares(uniform, masks), area, gap=1)]
        [[0.25, 0.5, 0.75, 0.25], [0.25, 0.5, 0.75, 0.25]]
    """
    area = np.asarray(area, np.float64)
    far = far_frames(np.arange(len(area)) if frames is None else frames, gap)
    has_map = np.isfinite(np.diag(cross))
    c = np.nan_to_num(cross, nan=0.0)
    other_area = far @ area
    with np.errstate(invalid="ignore", divide="ignore"):
        under_others = np.where(other_area > 0, (far * c).sum(axis=1) / other_area, np.nan)  # share per unit area
        permutation = np.where(has_map, area * under_others, np.nan)
        weights = far & has_map[None, :]  # the far frames that have a map
        mean_map = np.where(weights.any(axis=1), (weights * c.T).sum(axis=1) / weights.sum(axis=1), np.nan)
    return permutation, mean_map


def first_uncorrelated_lag(series: np.ndarray) -> int:
    """The first lag k >= 1 at which the sample autocorrelation of ``series`` (N,) falls below 2 / sqrt(N).

    2 / sqrt(N) is the usual 95% band of a series without correlation; NaN
    entries count as the series' mean. A constant series gives 1, one that
    stays correlated gives N.

    Examples:
        >>> first_uncorrelated_lag(np.random.default_rng(0).standard_normal(100))  # white noise
        1
        >>> first_uncorrelated_lag(np.sin(np.arange(100) / 10.0))  # a slow wave: alike for 14 frames
        14
    """
    x = np.asarray(series, np.float64)
    n = len(x)
    if n < 2 or not np.isfinite(x).any():
        return 1
    x = np.nan_to_num(x - np.nanmean(x), nan=0.0)
    power = float(x @ x)
    if power <= 0:
        return 1
    acf = np.correlate(x, x, mode="full")[n:] / power  # lags 1 .. N-1
    below = np.flatnonzero(acf < 2 / np.sqrt(n))
    return int(below[0]) + 1 if len(below) else n


def block_length(*series: np.ndarray) -> int:
    """The gap L of the nulls: frames closer than L are alike (they show the same cars), so not each other's null.

    The longest ``first_uncorrelated_lag`` of the given (N,) series (the
    distractor area and each run's observed share), at most N // 4 so most
    frames keep far frames; at least 1.

    Examples:
        >>> block_length(np.sin(np.arange(100) / 10.0), np.random.default_rng(0).standard_normal(100))
        14
        >>> block_length(np.random.default_rng(0).standard_normal(100))  # frames alike only to themselves
        1
    """
    n = len(series[0])
    lag = max(first_uncorrelated_lag(s) for s in series)
    return int(min(max(1, lag), max(1, n // 4)))


def verdict(lo: float, hi: float, reason: str = "") -> str:
    """What an interval of observed / null lets one say: below 1 looks away, above 1 looks at, else nothing;
    no bounds because the sequence is too short (``reason`` from ``explain.intervals.Interval``): TOO_SHORT.

    Examples:
        >>> verdict(0.7, 0.9), verdict(1.1, 1.3), verdict(0.9, 1.1)
        ('looks away', 'looks at', 'no evidence either way')
        >>> verdict(float("nan"), float("nan"), "too short for an honest interval: 3 frames (at least 10 needed)")
        'too short for an honest interval'
    """
    if hi < 1:
        return LOOKS_AWAY
    if lo > 1:
        return LOOKS_AT
    if not (math.isfinite(lo) and math.isfinite(hi)) and reason.startswith(TOO_SHORT):
        return TOO_SHORT
    return NO_EVIDENCE  # the interval holds 1, or is undefined (NaN)


@dataclass(frozen=True, eq=False)
class NullInputs:
    """What ``summarise`` needs to recompute the location-matched nulls on a subset of frames.

    cross: per run label (N, N) from ``cross_shares``; area: per run label (N,);
    gap: the nulls' ``block_length``. ``share_table`` keeps it in the table's
    ``attrs["null_inputs"]``. Read-only and shared, not copied: pandas copies
    ``attrs`` with every derived frame, and compares them with == when concatenating.
    """

    cross: dict[str, np.ndarray]
    area: dict[str, np.ndarray]
    gap: int

    def __post_init__(self) -> None:
        for array in (*self.cross.values(), *self.area.values()):
            array.flags.writeable = False

    def __deepcopy__(self, memo: dict) -> NullInputs:
        return self


def subset_nulls(cross: np.ndarray, area: np.ndarray, gap: int):
    """rows -> the three nulls (uniform, permutation, mean map) of frames ``rows`` from those frames alone;
    answers are kept, as the three ratios ask for the same subsets in turn."""
    known: dict[bytes, dict[str, np.ndarray]] = {}

    def nulls(rows: np.ndarray) -> dict[str, np.ndarray]:
        key = rows.tobytes()
        if key not in known:
            if len(rows) == len(area):
                permutation, mean_map = location_nulls(cross, area, gap)
            else:
                permutation, mean_map = location_nulls(cross[np.ix_(rows, rows)], area[rows], gap, frames=rows)
            known[key] = {"uniform": area[rows], "permutation": permutation, "mean_map": mean_map}
        return known[key]

    return nulls


def null_influences(cross: np.ndarray, area: np.ndarray, counted: np.ndarray, gap: int) -> dict[str, np.ndarray]:
    """Each frame's first-order influence on each ratio sum(o) / sum(null) over the counted frames. (N,) per null.

    A frame counts as a frame of the ratio (o_j - ratio * null_j) and, through
    the location-matched nulls, as one of the other frames they average: its
    mask in the permutation nulls of the frames far from it, its map in their
    mean-map nulls. Up to a common factor; only their autocorrelation is used
    (the jackknife's group count).
    """
    area = np.asarray(area, np.float64)
    far = far_frames(np.arange(len(area)), gap)
    c = np.nan_to_num(cross, nan=0.0)
    observed = np.diag(cross)
    has_map = np.isfinite(observed)
    permutation, mean_map = location_nulls(cross, area, gap)
    out = {}
    for name, null in (("uniform", area), ("permutation", permutation), ("mean_map", mean_map)):
        used = counted & np.isfinite(null)
        ratio = ratio_of_means(np.where(used, observed, np.nan), np.where(used, null, np.nan))
        ratio = ratio if math.isfinite(ratio) else 0.0
        direct = np.where(used, observed - ratio * np.where(used, null, 0.0), 0.0)
        if name == "uniform":
            out[name] = direct
            continue
        weight = (far & used[:, None]).astype(np.float64)  # rows i: the ratio's frames; columns j: their far frames
        if name == "permutation":  # d p_i / d w_j = (a_i C[i, j] - a_j p_i) / sum_{far} a
            weight /= np.where(far @ area > 0, far @ area, np.inf)[:, None]
            p = np.nan_to_num(permutation)
            via_null = (weight * (area[:, None] * c)).sum(axis=0) - area * (weight * p[:, None]).sum(axis=0)
        else:  # d q_i / d w_j = (C[j, i] - q_i) / |far frames with a map|, for j with a map
            weight *= has_map[None, :]
            weight /= np.maximum(weight.sum(axis=1), 1)[:, None]
            q = np.nan_to_num(mean_map)
            via_null = (weight * c.T).sum(axis=0) - (weight * q[:, None]).sum(axis=0)
        out[name] = direct - ratio * via_null
    return out


def null_ratio_intervals(cross: np.ndarray, area: np.ndarray, counted: np.ndarray, gap: int,
                         level: float = LEVEL) -> dict[str, Interval]:
    """sum(o) / sum(null) over the counted frames for each of ``NULLS``, with its ``explain.intervals`` interval.

    cross: (N, N) from ``cross_shares`` (o its diagonal); area: (N,); counted:
    (N,) bool, the frames of the ratios; gap: the nulls' ``block_length``. The
    jackknife recomputes the nulls from the frames it keeps; one group count
    for the three, from the largest integrated time of their influences.
    """
    area = np.asarray(area, np.float64)
    observed = np.diag(cross)
    counted = np.asarray(counted, bool) & np.isfinite(observed)
    nulls = subset_nulls(cross, area, gap)
    influences = list(null_influences(cross, area, counted, gap).values())

    def ratio_of(name: str):
        return lambda rows: ratio_of_means(np.where(counted[rows], observed[rows], np.nan), nulls(rows)[name])

    return {name: jackknife_interval(ratio_of(name), counted, influences, level) for name in NULLS}
