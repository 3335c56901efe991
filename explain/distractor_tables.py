"""Saliency on distractors as tables: a sequence's shares and nulls per frame, and per run the ratios with their
intervals and the claim, set beside its controls.

``share_table`` puts every run's (and control's) per-frame share, nulls and
ratios in one table (``explain.distractor_stats``); ``summarise`` gives one
row per run: the ratios of means over the counted frames (those whose
distractors cover at least ``min_area`` of the run's own crop: runs of
another resize or crop count by their own masks) with their intervals, and
the verdict: "looks away" only when both location-matched intervals lie below
1, "looks at" when both lie above, "too short for an honest interval" when the
sequence holds too few independent frames for one, else "no evidence either
way". Every claim stands beside its controls (``CONTROLS``: the same method on
the run's network with every stage re-initialised, and the input alone):
``with_control_claims`` keeps it only when the run's ratio differs from each
control's beyond their intervals, for both nulls, else "not specific to the
model".
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from explain.distractor_stats import (
    LOOKS_AT,
    LOOKS_AWAY,
    MIN_AREA,
    NO_EVIDENCE,
    NullInputs,
    block_length,
    cross_shares,
    frame_ratio,
    location_nulls,
    null_influences,
    null_ratio_intervals,
    share_ratio,
    subset_nulls,
    verdict,
)
from explain.intervals import LEVEL, METHOD, TOO_SHORT, Interval, jackknife_interval, ratio_of_means

#: The controls every claim stands beside, and the words their labels add: the run's network with every stage
#: re-initialised (``explain.controls.fully_random``, seed ``CONTROL_SEED``), and the input alone (no model).
CONTROLS = {"random": "randomised", "input": "input alone"}
CONTROL_SEED = 0
#: The claim when a control makes it too.
NOT_SPECIFIC = "not specific to the model"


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
        nulls = subset_nulls(inputs.cross[label], inputs.area[label], inputs.gap)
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
        out += [label] + [control_label(label, c) for c in CONTROLS
                          if f"share_{control_label(label, c)}" in table.columns]
    return out
