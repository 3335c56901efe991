"""Saliency on distractors: the paper's claim (attention ignores cars, people) against location-matched nulls.

For each frame i of a generated sequence, the observed share o_i of the
saliency mass on distractor pixels (their masks from
``atloc_annotations.npz``, brought to the network's input crop), against
what that share would be if the map did not care where this frame's
distractors are. Saliency is not spread evenly (it sits on sky, glare and
facades) and distractors are not placed evenly (most in the crop's middle
band), so the distractors' area a_i is the right null only for a uniform
map (``ratio_uniform``, o_i / a_i, the number older outputs reported). The
two location-matched nulls, with u_i = s_i / sum(s_i) the frame's map as a
distribution, m_i its mask, C[i, j] = u_i . m_j (share of map i under mask j)
and F_i = {j : |i - j| >= L} the frames at least one block length L away:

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
observed share is still autocorrelated.

Per run and sequence: each ratio of means over the counted frames (those
whose distractors cover at least ``min_area`` of the run's own crop: runs of
another resize or crop count by their own masks), sum(o) / sum(null),
with a 95% interval from ``explain.intervals``: a block jackknife over groups
of consecutive frames, as many groups as the independent frames allow (from
the autocorrelation of each ratio's influence per frame, ``null_influences``),
with the location-matched nulls recomputed from the frames kept, so their own
estimation error counts (``null_ratio_intervals``). "Looks away" is said
only when both location-matched intervals lie below 1, "looks at" when both
lie above, "too short for an honest interval" when the sequence holds too few
independent frames for one; otherwise "no evidence either way". Real
datasets have no masks: their sequences are reported and skipped.

    python -m explain.distractors --seq LOOP1 LOOP2 PROBE_STATIC
"""

from __future__ import annotations

import argparse
import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from atloc.command import OneLineErrorParser, add_progress_argument, add_run_arguments, exit_process, run_cli
from atloc.errors import AtLocError
from atloc.fileio import atomic_path, write_json_atomic
from atloc.runs import Run
from explain.annotations import no_annotations_message, sequence_annotations
from explain.cache import open_runs, open_sequence, run_labels, split_sequences
from explain.intervals import LEVEL, METHOD, TOO_SHORT, Interval, jackknife_interval, ratio_of_means
from explain import controls
from explain.saliency import DEFAULT_TARGET, METHODS, TARGETS, check_choice, sequence_saliency

log = logging.getLogger(__name__)

#: Frames whose distractors cover less of the crop than this are left out of the ratios.
MIN_AREA = 0.01
#: The nulls a share is compared with, in the order of the outputs' columns.
NULLS = ("uniform", "permutation", "mean_map")
#: The controls every claim stands beside, and the words their labels add: the run's network with every stage
#: re-initialised (``explain.controls.fully_random``, seed ``CONTROL_SEED``), and the input alone (no model).
CONTROLS = {"random": "randomised", "input": "input alone"}
CONTROL_SEED = 0
#: The claim when a control makes it too.
NOT_SPECIFIC = "not specific to the model"
#: What the summary says per run and sequence (docs/study.md reads these words); TOO_SHORT is explain.intervals'.
LOOKS_AWAY, LOOKS_AT, NO_EVIDENCE = "looks away", "looks at", "no evidence either way"


def distractor_share(maps: np.ndarray, masks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Share of saliency on distractors and their share of the area.

    maps: (N, H, W) >= 0; masks: (N, H, W) in [0, 1] (the share of each pixel covered).
    Returns (share (N,), area (N,)); share is NaN for an all-zero map.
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
    """share / area per frame (the uniform null), NaN where distractors cover less than ``min_area``. (N,) -> (N,)."""
    return frame_ratio(share, area, area, min_area)


def frame_ratio(share: np.ndarray, null: np.ndarray, area: np.ndarray, min_area: float = MIN_AREA) -> np.ndarray:
    """observed / null per frame, NaN where distractors cover less than ``min_area`` or the null is 0. (N,) -> (N,)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where((area >= min_area) & (null > 0), share / null, np.nan)


def cross_shares(maps: np.ndarray, masks: np.ndarray) -> np.ndarray:
    """C[i, j]: the share of frame i's saliency under frame j's mask; the diagonal is the observed share.

    maps: (N, H, W) >= 0; masks: (N, H, W) in [0, 1]. Returns (N, N) float64;
    row i is NaN when map i is all zero.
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
    """
    n = len(series[0])
    lag = max(first_uncorrelated_lag(s) for s in series)
    return int(min(max(1, lag), max(1, n // 4)))


def verdict(lo: float, hi: float, reason: str = "") -> str:
    """What an interval of observed / null lets one say: below 1 looks away, above 1 looks at, else nothing;
    no bounds because the sequence is too short (``reason`` from ``explain.intervals.Interval``): TOO_SHORT."""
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


def _subset_nulls(cross: np.ndarray, area: np.ndarray, gap: int):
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
    nulls = _subset_nulls(cross, area, gap)
    influences = list(null_influences(cross, area, counted, gap).values())

    def ratio_of(name: str):
        return lambda rows: ratio_of_means(np.where(counted[rows], observed[rows], np.nan), nulls(rows)[name])

    return {name: jackknife_interval(ratio_of(name), counted, influences, level) for name in NULLS}


def sequence_table(runs: list[Run], seq: str, method: str = "gradxinput", target: str | None = None,
                   min_area: float = MIN_AREA, progress: bool = False, with_controls: bool = True
                   ) -> pd.DataFrame | None:
    """Per frame of ``seq``: the distractor area, the nulls' gap (``block_length``) and, per run, the observed
    share, both location-matched nulls and the three ratios (``ratio_uniform`` = share / area); None without
    masks. ``attrs["null_inputs"]`` keeps what ``summarise`` needs to recompute the nulls (``share_table``).
    ``with_controls``: the same columns for each run's controls (``control_label``): its fully randomised
    network's maps of the method and the input-alone maps, which ``summarise`` sets the run's claim beside."""
    labels = run_labels(runs)
    refs = [open_sequence(run, seq) for run in runs]
    for run, ref in zip(runs[1:], refs[1:]):
        if len(ref) != len(refs[0]):
            raise AtLocError(f"{seq}: {len(ref)} frames in {run.dir.path}, {len(refs[0])} in {runs[0].dir.path}; "
                             f"compare runs of one dataset")
    notes = sequence_annotations(refs[0])  # the dataset's masks, read once (each run crops them its own way)
    if notes is None:
        log.info(no_annotations_message(refs[0]))
        return None
    maps, masks = {}, {}
    rows = np.arange(len(refs[0]))
    for run, label, ref in zip(runs, labels, refs):
        mask = notes.crop_masks(run.config.data.resize, run.config.data.crop_size, preprocess=run.config.data.preprocess)
        masks[label] = mask
        maps[label] = sequence_saliency(ref, method, target, progress=progress)
        if with_controls:  # the same method on the network that learnt nothing, and the input alone: same masks
            random = controls.model_maps(ref, method, check_choice(method, target), rows,
                                         controls.fully_random(run.model, CONTROL_SEED))
            maps[control_label(label, "random")], masks[control_label(label, "random")] = random.absolute, mask
            maps[control_label(label, "input")] = controls.input_maps(ref, rows).absolute
            masks[control_label(label, "input")] = mask
    return share_table(refs[0].label, refs[0].index.sequences[0].frame_ids, maps, masks, min_area)


def control_label(label: str, control: str) -> str:
    """``atloc (randomised)``: the label of a run's control in tables and legends."""
    return f"{label} ({CONTROLS[control]})"


def share_table(sequence: str, frame_ids: np.ndarray, maps: dict[str, np.ndarray], masks: dict[str, np.ndarray],
                min_area: float = MIN_AREA) -> pd.DataFrame:
    """``sequence_table`` from arrays: maps and masks (N, H, W) per run label, frames in time order.

    One gap for the sequence, for every run (the same far frames):
    ``block_length`` of the first run's area and every run's observed share.
    ``distractor_area`` is the first run's; ``distractor_area_<label>`` each
    run's own (runs of another resize or crop see other masks), which
    ``summarise`` counts frames by (``run_area``). The cross shares, areas and gap
    stay in ``table.attrs["null_inputs"]`` (``NullInputs``), so that
    ``summarise`` can recompute the nulls on subsets of frames.
    """
    labels = list(maps)
    cross = {label: cross_shares(maps[label], masks[label]) for label in labels}
    areas = {label: masks[label].astype(np.float64).mean(axis=(1, 2)) for label in labels}
    block = block_length(areas[labels[0]], *(np.diag(c) for c in cross.values()))
    table = pd.DataFrame({"sequence": sequence, "frame": np.arange(len(frame_ids)), "frame_id": frame_ids,
                          "distractor_area": areas[labels[0]], "block_length": block})
    for label in labels:
        c, area = cross[label], areas[label]
        share = np.diag(c).copy()
        permutation, mean_map = location_nulls(c, area, block)
        table[f"distractor_area_{label}"] = area
        table[f"share_{label}"] = share
        table[f"null_permutation_{label}"] = permutation
        table[f"null_mean_map_{label}"] = mean_map
        table[f"ratio_uniform_{label}"] = share_ratio(share, area, min_area)
        table[f"ratio_permutation_{label}"] = frame_ratio(share, permutation, area, min_area)
        table[f"ratio_mean_map_{label}"] = frame_ratio(share, mean_map, area, min_area)
    table.attrs["null_inputs"] = NullInputs(cross, areas, block)
    return table


def run_area(table: pd.DataFrame, label: str) -> np.ndarray:
    """(N,) the distractor area of each frame in run ``label``'s crop: its ``distractor_area_<label>`` column,
    else (a table written before runs had their own) ``distractor_area``."""
    column = f"distractor_area_{label}"
    return table[column if column in table.columns else "distractor_area"].to_numpy(np.float64)


def _given_null_intervals(observed: np.ndarray, nulls: dict[str, np.ndarray], counted: np.ndarray,
                          level: float) -> dict[str, Interval]:
    """``null_ratio_intervals`` for a table without its ``NullInputs`` (read back from CSV, built by hand):
    the per-frame nulls as given, so their own estimation error is not counted."""
    ratios = {name: ratio_of_means(np.where(counted, observed, np.nan), np.where(counted, null, np.nan))
              for name, null in nulls.items()}
    linear = [np.where(counted, observed - (r if math.isfinite(r) else 0.0) * nulls[name], np.nan)
              for name, r in ratios.items()]
    out = {}
    for name, null in nulls.items():
        kept = np.where(counted, null, np.nan)
        out[name] = jackknife_interval(lambda rows, kept=kept: ratio_of_means(observed[rows], kept[rows]),
                                       counted & np.isfinite(observed), linear, level)
    return out


def summarise(table: pd.DataFrame, labels: list[str], min_area: float = MIN_AREA, level: float = LEVEL
              ) -> pd.DataFrame:
    """One row per run of one sequence's ``sequence_table``: frames counted, the means, the ratios of means
    observed / null for the three nulls with their intervals (``null_ratio_intervals``; from the per-frame
    nulls as given when the table has no ``attrs["null_inputs"]``), the verdicts, and the old mean ± std of
    the per-frame uniform ratios (``mean_ratio_uniform``, ``std_ratio_uniform``).

    Beside them: ``block_length``, the nulls' gap; ``interval_method``;
    ``interval_groups``, the jackknife's groups; ``independent_frames``, the
    counted frames over their integrated autocorrelation time; and
    ``interval_reason``, why an interval is missing ('' when none is).
    """
    rows = []
    block = int(table["block_length"].iloc[0])
    inputs = table.attrs.get("null_inputs")
    for label in labels:
        area = run_area(table, label)  # each run's own masks: another resize or crop covers other pixels
        share = table[f"share_{label}"].to_numpy(np.float64)
        counted = (area >= min_area) & np.isfinite(share)
        nulls = {"uniform": area, "permutation": table[f"null_permutation_{label}"].to_numpy(np.float64),
                 "mean_map": table[f"null_mean_map_{label}"].to_numpy(np.float64)}
        observed = np.where(counted, share, np.nan)
        row = {"sequence": table["sequence"].iloc[0], "run": label, "frames": int(counted.sum()),
               "block_length": block, "mean_area": float(np.mean(area[counted])) if counted.any() else math.nan,
               "mean_share": float(np.nanmean(observed)) if counted.any() else math.nan}
        for name, null in nulls.items():
            kept = np.where(counted & np.isfinite(null), null, np.nan)
            row[f"mean_null_{name}"] = float(np.nanmean(kept)) if np.isfinite(kept).any() else math.nan
        if isinstance(inputs, NullInputs) and label in inputs.cross:
            intervals = null_ratio_intervals(inputs.cross[label], inputs.area[label], counted, inputs.gap, level)
            method = f"{METHOD}; nulls recomputed without each group"
        else:
            intervals = _given_null_intervals(observed, nulls, counted, level)
            method = f"{METHOD}; nulls as given per frame (their error not counted)"
        for name, interval in intervals.items():
            row[f"ratio_{name}"], row[f"ratio_{name}_lo"], row[f"ratio_{name}_hi"] = \
                interval.estimate, interval.lo, interval.hi
        verdict_nulls = ("permutation", "mean_map")
        for name in verdict_nulls:
            row[f"verdict_{name}"] = verdict(intervals[name].lo, intervals[name].hi, intervals[name].reason)
        # a claim needs both location-matched nulls to say the same; too short for either: too short
        said = {row[f"verdict_{name}"] for name in verdict_nulls}
        row["verdict"] = TOO_SHORT if TOO_SHORT in said else said.pop() if len(said) == 1 else NO_EVIDENCE
        first = intervals["permutation"]
        row["interval_method"] = method
        row["interval_groups"] = first.groups  # one group count for the three (null_ratio_intervals)
        row["independent_frames"] = first.effective_frames
        row["interval_reason"] = "; ".join(dict.fromkeys(
            f"{name.replace('_', '-')} null: {intervals[name].reason}" for name in verdict_nulls
            if intervals[name].reason))
        ratio = table[f"ratio_uniform_{label}"]
        row["mean_ratio_uniform"], row["std_ratio_uniform"] = float(ratio.mean()), float(ratio.std())
        rows.append(row)
    return with_control_claims(pd.DataFrame(rows), table, labels, min_area, level)


def _ratio_function(table: pd.DataFrame, label: str, name: str, counted: np.ndarray):
    """(rows -> the label's ratio sum(o) / sum(null ``name``) over the counted frames among those, (N,) influences
    of the frames): the nulls recomputed from the frames kept (counted or not: every frame's mask and map is a
    null's) when the table holds its ``NullInputs``, else as given per frame. counted: (N,) bool."""
    inputs = table.attrs.get("null_inputs")
    observed = np.where(counted, table[f"share_{label}"].to_numpy(np.float64), np.nan)  # as the run's own ratios
    if isinstance(inputs, NullInputs) and label in inputs.cross:
        nulls = _subset_nulls(inputs.cross[label], inputs.area[label], inputs.gap)
        influence = null_influences(inputs.cross[label], inputs.area[label], counted, inputs.gap)[name]
        return (lambda rows: ratio_of_means(observed[rows], nulls(rows)[name])), influence
    given = run_area(table, label) if name == "uniform" else table[f"null_{name}_{label}"].to_numpy(np.float64)
    r = ratio_of_means(observed, given)
    return (lambda rows: ratio_of_means(observed[rows], given[rows])), observed - (r if math.isfinite(r) else 0) * given


def with_control_claims(summary: pd.DataFrame, table: pd.DataFrame, labels: list[str], min_area: float = MIN_AREA,
                        level: float = LEVEL) -> pd.DataFrame:
    """The summary with each run's claim set beside its controls (those the table has columns for).

    For a run whose location-matched verdict is "looks away" or "looks at":
    the difference of its ratio and each control's (``CONTROLS``) for both
    location-matched nulls, over the frames both count, with its interval
    (``explain.intervals``' jackknife, both runs' nulls recomputed from the
    frames kept). The claim stands only when every difference's interval lies
    on the claim's side of 0; otherwise it is "not specific to the model".
    Adds ``verdict_nulls`` (the verdict before the controls),
    ``diff_<control>_<null>`` with ``_lo`` and ``_hi`` (every run with
    controls, whatever its verdict) and ``verdict_reason``; ``verdict``
    becomes the claim. The controls' own rows keep their verdicts.
    """
    summary = summary.copy()
    summary["verdict_nulls"] = summary["verdict"]
    summary["verdict_reason"] = ""
    for label in labels:
        area = run_area(table, label)  # its controls share its masks
        present = [c for c in CONTROLS if f"share_{control_label(label, c)}" in table.columns]
        at = summary.index[summary["run"] == label]
        if not present or not len(at):
            continue
        said, reasons = summary.at[at[0], "verdict"], []
        for control in present:
            other = control_label(label, control)
            counted = (area >= min_area) & np.isfinite(table[f"share_{label}"].to_numpy(np.float64)) \
                & np.isfinite(table[f"share_{other}"].to_numpy(np.float64))
            for name in ("permutation", "mean_map"):
                mine, mine_influence = _ratio_function(table, label, name, counted)
                theirs, their_influence = _ratio_function(table, other, name, counted)
                iv = jackknife_interval(lambda rows, a=mine, b=theirs: a(rows) - b(rows), counted,
                                        [mine_influence, their_influence], level)
                key = f"diff_{control}_{name}"
                for column, value in ((key, iv.estimate), (f"{key}_lo", iv.lo), (f"{key}_hi", iv.hi)):
                    summary.loc[at[0], column] = value
                beyond = iv.hi < 0 if said == LOOKS_AWAY else iv.lo > 0
                if said in (LOOKS_AWAY, LOOKS_AT) and not beyond:
                    reasons.append(f"its ratio to the {name.replace('_', '-')} null differs from the "
                                   f"{CONTROLS[control]} control's by {iv.estimate:+.3f} [{iv.lo:+.3f}, {iv.hi:+.3f}]")
        if said in (LOOKS_AWAY, LOOKS_AT):
            summary.at[at[0], "verdict"] = NOT_SPECIFIC if reasons else said
            summary.at[at[0], "verdict_reason"] = "; ".join(reasons) if reasons else \
                f"beyond both controls ({', '.join(CONTROLS[c] for c in present)}) for both nulls"
    return summary


def summary_labels(table: pd.DataFrame, labels: list[str]) -> list[str]:
    """The run labels, each followed by the controls the table holds for it: the rows ``summarise`` can give."""
    out = []
    for label in labels:
        out += [label] + [control_label(label, c) for c in CONTROLS if f"share_{control_label(label, c)}" in table.columns]
    return out


def _with_interval(r, name: str) -> str:
    """'1.05 [0.99, 1.11]' for ratio ``name`` of a summary row; the bare ratio when it has no interval."""
    mid, lo, hi = r[f"ratio_{name}"], r[f"ratio_{name}_lo"], r[f"ratio_{name}_hi"]
    return f"{mid:.2f} [{lo:.2f}, {hi:.2f}]" if np.isfinite(lo) and np.isfinite(hi) else f"{mid:.2f} (no interval)"


def _frames_words(r) -> str:
    """'192 frames, about 29 independent, 4 groups' for a summary row."""
    words = f"{r['frames']} frames, about {r['independent_frames']:.0f} independent"
    return words + (f", {r['interval_groups']} groups" if r["interval_groups"] else "")


def verdict_lines(summary: pd.DataFrame) -> list[str]:
    """One line per run and sequence: both location-matched ratios with their intervals, and the verdict
    (with the reason when there is no interval)."""
    out = []
    for _, r in summary.iterrows():
        said = r["verdict"] + (f" ({r['interval_reason']})" if r["interval_reason"] else "")
        if isinstance(r.get("verdict_reason"), str) and r["verdict_reason"]:
            said += f" ({r['verdict_reason']})"
        out.append(f"{r['sequence']}, {r['run']}: observed / permutation null {_with_interval(r, 'permutation')}, "
                   f"observed / mean-map null {_with_interval(r, 'mean_map')} ({_frames_words(r)}): {said}")
    return out


def frame_caption(table: pd.DataFrame, summary: pd.DataFrame, label: str, frame: int) -> str:
    """The app's words for one frame and run: observed share, the three nulls, and the sequence's ratios."""
    row = table.iloc[int(frame)]
    seq = summary[summary["run"] == label].iloc[0]
    pct = lambda v: "n/a" if not np.isfinite(v) else f"{v:.1%}"  # noqa: E731
    return (f"saliency on distractors {pct(row[f'share_{label}'])} of the mass; nulls: uniform (their area) "
            f"{pct(run_area(table, label)[int(frame)])}, permutation {pct(row[f'null_permutation_{label}'])}, mean map "
            f"{pct(row[f'null_mean_map_{label}'])}. Sequence, observed / null: permutation "
            f"{_with_interval(seq, 'permutation')}, mean map {_with_interval(seq, 'mean_map')} "
            f"(95%, {_frames_words(seq)}): {seq['verdict']}"
            + (f" ({seq['verdict_reason']})" if isinstance(seq.get("verdict_reason"), str) and seq["verdict_reason"]
               else ""))


def share_figure(tables: list[pd.DataFrame], summary: pd.DataFrame, labels: list[str], title: str = "") -> Figure:
    """Left: observed / null per sequence, run and null with its 95% block-jackknife interval (1 = as the null).
    Right: the observed share against the permutation null, per frame."""
    fig = Figure(figsize=(11, 4.2), layout="constrained")
    ax_bar, ax_pts = fig.subplots(1, 2)
    seqs = list(dict.fromkeys(summary["sequence"]))
    groups = [(label, null) for label in labels for null in NULLS]
    width = 0.8 / max(1, len(groups))
    markers = {"uniform": "s", "permutation": "o", "mean_map": "^"}
    for k, (label, null) in enumerate(groups):
        rows = summary[summary["run"] == label].set_index("sequence").reindex(seqs)
        mid = rows[f"ratio_{null}"].to_numpy(np.float64)
        err = np.abs(np.vstack([mid - rows[f"ratio_{null}_lo"], rows[f"ratio_{null}_hi"] - mid]))
        ax_bar.errorbar(np.arange(len(seqs)) + k * width, mid, yerr=np.nan_to_num(err), fmt=markers[null],
                        color=f"C{labels.index(label)}", capsize=3, label=f"{label}, {null.replace('_', '-')} null",
                        alpha=0.5 if null == "uniform" else 1.0)
    ax_bar.axhline(1.0, color="k", lw=0.8, ls="--")
    ax_bar.set_xticks(np.arange(len(seqs)) + width * (len(groups) - 1) / 2, [s.split(" ")[0] for s in seqs])
    ax_bar.set_ylabel("observed share / null share")
    ax_bar.set_title("ratio of means per sequence, 95% block jackknife")
    ax_bar.legend(fontsize=7)
    table = pd.concat(tables)
    for label in labels:
        keep = table[f"ratio_permutation_{label}"].notna()
        ax_pts.scatter(table.loc[keep, f"null_permutation_{label}"], table.loc[keep, f"share_{label}"], s=6,
                       alpha=0.5, label=label)
    top = float(np.nanmax([np.nanmax(table[f"null_permutation_{label}"]) for label in labels])) \
        if len(table) and np.isfinite(table[[f"null_permutation_{label}" for label in labels]].to_numpy()).any() \
        else 1.0
    ax_pts.plot([0, top], [0, top], "k--", lw=0.8, label="share = null")
    ax_pts.set_xlabel("permutation null (share under other frames' masks)")
    ax_pts.set_ylabel("saliency share on distractors")
    ax_pts.set_title("per frame")
    ax_pts.legend()
    if title:
        fig.suptitle(title)
    return fig


def main(runs: list[Path] | None = None, seq: list[str] | None = None, method: str = "gradxinput",
         target: str | None = None, checkpoint: str = "auto", root: Path | None = None, out: Path | None = None,
         min_area: float = MIN_AREA, progress: bool = True) -> Path | None:
    """Write the per-frame CSV, the summary CSV and JSON and the plot; returns the summary CSV (None: no masks).

    ``target`` None: the method's default (``explain.saliency.check_choice``)."""
    target = check_choice(method, target)
    opened = open_runs(runs, checkpoint, root)
    labels = run_labels(opened)
    names = seq or split_sequences(opened[0], "test")
    tables = [t for t in (sequence_table(opened, s, method, target, min_area, progress) for s in names)
              if t is not None]
    if not tables:
        print(f"no sequence of {', '.join(names)} has distractor masks (real datasets have none): nothing written")
        return None
    shown_labels = summary_labels(tables[0], labels)  # each run, then its controls
    summary = pd.concat([summarise(t, shown_labels, min_area) for t in tables], ignore_index=True)
    out = Path(out) if out is not None else opened[0].dir.path / "explain" / "distractors"
    out.mkdir(parents=True, exist_ok=True)
    stem = f"{method}_{target}"
    with atomic_path(out / f"frames_{stem}.csv") as tmp:
        pd.concat(tables).to_csv(tmp, index=False)
    with atomic_path(out / f"summary_{stem}.csv") as tmp:
        summary.to_csv(tmp, index=False)
    write_json_atomic(out / f"summary_{stem}.json", {
        "method": method, "target": target, "runs": labels, "min_area": min_area, "level": LEVEL, "nulls": {
            "uniform": "the distractors' area a_i (right only for a map spread evenly over the crop)",
            "permutation": "a_i * sum_j C[i, j] / sum_j a_j over frames j with |i - j| >= block_length: "
                           "this frame's map under the other frames' masks, scaled to this frame's area",
            "mean_map": "mean over frames j with |i - j| >= block_length of C[j, i]: the share of the mean of "
                        "the other frames' unit-mass maps under this frame's mask"},
        "ratio": "sum(observed) / sum(null) over the counted frames (area >= min_area), with a 95% interval from "
                 "a block jackknife (explain.intervals): interval_groups groups of consecutive frames, as many as "
                 "the independent_frames allow, the nulls recomputed without each group, Student's t quantiles",
        "block_length": "the nulls' gap: frames nearer than this to a frame are left out of its nulls",
        "verdict": f"'{LOOKS_AWAY}' / '{LOOKS_AT}' only when both location-matched intervals lie below / above 1 "
                   f"and the run's ratios differ from both controls' (its fully randomised network's map, the input "
                   f"alone) beyond their intervals, for both nulls; '{NOT_SPECIFIC}' when a control makes the same "
                   f"claim (verdict_reason); '{TOO_SHORT}' when the sequence holds too few independent frames "
                   f"(interval_reason); verdict_nulls: the verdict before the controls",
        "controls": {"random": f"the run's network with every stage re-initialised (seed {CONTROL_SEED}), the same "
                               "method and target", "input": "|normalised input| maximised over channels, no model"},
        "summary": summary.to_dict(orient="records")})
    with atomic_path(out / f"share_{stem}.png") as tmp:
        share_figure(tables, summary, shown_labels, f"{method} saliency of {target} on distractors").savefig(tmp, dpi=110)
    shown = summary[["sequence", "run", "frames", "independent_frames", "interval_groups", "mean_area", "mean_share",
                     "mean_null_permutation", "mean_null_mean_map", "ratio_uniform", "ratio_permutation",
                     "ratio_mean_map"]]
    print(shown.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    print("\n".join(verdict_lines(summary)))
    print(f"wrote {out / f'frames_{stem}.csv'}, {out / f'summary_{stem}.csv'} (and .json), "
          f"{out / f'share_{stem}.png'}")
    return out / f"summary_{stem}.csv"


def build_parser(prog: str = "python -m explain.distractors") -> argparse.ArgumentParser:
    parser = OneLineErrorParser(prog=prog, description=__doc__.splitlines()[0])
    add_run_arguments(parser, many=True)
    parser.add_argument("--seq", nargs="+", default=None, help="sequences or aliases (default: the test split's)")
    parser.add_argument("--method", default="gradxinput", help=f"one of {', '.join(METHODS)}")
    parser.add_argument("--target", default=None,
                        help=f"one of {', '.join(TARGETS)} (default {DEFAULT_TARGET}); not with --method release")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default RUN/explain/distractors)")
    parser.add_argument("--min-area", type=float, default=MIN_AREA,
                        help="frames with less distractor area are left out of the ratios")
    add_progress_argument(parser)
    return parser


def cli(argv: list[str] | None = None, prog: str = "python -m explain.distractors") -> int:
    """The command line: exit status 0, or 2 with a one-line error on stderr."""
    return run_cli(main, build_parser(prog), argv)


if __name__ == "__main__":
    exit_process(cli())
