"""Robustness by condition: the per-frame errors of runs, binned by what the scene knows about each frame.

Do the cars and people in view, the dark, a bright exposure or the sun's
glare make a run worse, and less so with attention? Per condition, each
frame of the chosen sequences falls in one bin; a bin reports its frame
count and each run's median and mean position and rotation errors (the same
frames for every run, from the cached forward passes of ``explain.cache``).

Generated scenes (``explain.annotations``), each condition with its
``source``: of the ``crop`` the network sees (the test-time resize and centre
crop of the images) or of the whole ``render``:

- ``distractor_fraction`` (crop): share of the crop covered by cars and
  pedestrians, the mean of ``SequenceAnnotations.crop_masks`` (the render's
  share, the annotations' per-frame value, stays in the frame CSV as
  ``distractor_fraction_render``, not binned);
- ``light_level`` (render): sun or lamp strength, one number for the scene;
- ``exposure`` (render): the camera's gain, the same factor on every pixel,
  so the crop's gain is the render's; ``crop_brightness`` (crop): the mean
  grey level (0-1) of the test-time crop, which exposure, light and what is
  in view make together;
- ``glare_strength`` (render): the lens flare's strength (0: none), from the
  source's angle to the optical axis; ``glare_crop`` (crop): that strength
  times how much brighter the flare is on the crop than on the whole render
  (``SequenceAnnotations.crop_glare``), so a flare whose blob the crop leaves
  out counts for less.

Real data has no such annotations and is binned by what exists (source
``pose``): ``route_position_m`` (the place along the route, arc length on
the first training sequence's path, as ``explain.embeddings``) and ``speed``
(m/s from the ground truth and the RobotCar timestamps; m per frame for
7-Scenes, which has none).

Errors in one bin come from its places along the route as well as from its
condition: compare runs within a bin, and bins with care.

    python -m explain.robustness --run runs/demo/atloc --run runs/demo/atloc-basic --seq LOOP1 LOOP2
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

from atloc.command import Command, add_out_argument, add_progress_argument, add_run_arguments, add_seq_argument
from atloc.data.formats import dataset_format
from atloc.errors import AtLocError
from atloc.fileio import atomic_path, write_json_atomic
from atloc.runs import Run
from explain.annotations import SequenceAnnotations, sequence_annotations
from explain.cache import (SequenceRef, frame_batches, open_runs, open_sequence, run_labels, sequence_features,
                           split_sequences)
from explain.route import is_loop, route_position

log = logging.getLogger(__name__)

INF = math.inf


@dataclass(frozen=True)
class Condition:
    """How one per-frame value is binned: fixed edges (bins [lo, hi)), or ``quantiles`` equal-count bins."""

    title: str
    edges: tuple[float, ...] | None = None
    quantiles: int | None = None
    labels: tuple[str, ...] | None = None  # one per bin, for fixed edges
    source: str = "render"  # what the value describes: "crop" (what the network sees), "render" or "pose"


GLARE_LABELS = ("none", "weak (< 0.2)", "strong (>= 0.2)")
#: Conditions of generated scenes (their annotations), with the bins the study reads.
ANNOTATED = {
    "distractor_fraction": Condition("share of the crop covered by distractors", (0.0, 0.05, 0.10, 0.20, INF),
                                     source="crop"),
    "light_level": Condition("light level (sun / lamp strength)", (0.0, 0.6, 0.8, 0.95, INF)),
    "exposure": Condition("exposure (camera gain)", (0.0, 0.8, 0.95, 1.05, 1.2, INF)),
    "crop_brightness": Condition("mean brightness of the crop", quantiles=4, source="crop"),
    "glare_strength": Condition("glare strength (render)", (0.0, 1e-6, 0.2, INF), labels=GLARE_LABELS),
    "glare_crop": Condition("glare strength on the crop", (0.0, 1e-6, 0.2, INF), labels=GLARE_LABELS,
                            source="crop"),
}
#: Conditions any dataset has (computed from the ground truth).
GEOMETRIC = {
    "route_position_m": Condition("place along the route (m)", quantiles=6, source="pose"),
    "speed": Condition("speed", quantiles=4, source="pose"),
}
CONDITIONS = {**ANNOTATED, **GEOMETRIC}
#: The error columns each bin summarises.
ERROR_COLUMNS = ("t_error_m", "r_error_deg")


def bin_edges(values: np.ndarray, condition: Condition) -> np.ndarray:
    """The edges of ``condition``'s bins for these values: its fixed edges, or quantiles (duplicates merged)."""
    if condition.edges is not None:
        return np.asarray(condition.edges, dtype=np.float64)
    finite = np.asarray(values, np.float64)
    finite = finite[np.isfinite(finite)]
    if len(finite) == 0:
        return np.array([-INF, INF])
    edges = np.unique(np.quantile(finite, np.linspace(0, 1, condition.quantiles + 1)))
    if len(edges) == 1:  # every value the same: one bin holding them
        edges = np.append(edges, edges[0])
    edges[-1] = np.nextafter(edges[-1], INF)  # the largest value falls in the last bin
    return edges


def bin_label(lo: float, hi: float) -> str:
    fmt = lambda v: "inf" if math.isinf(v) else f"{v:.3g}"  # noqa: E731
    return f"[{fmt(lo)}, {fmt(hi)})"


def bin_errors(values: np.ndarray, errors: dict[str, dict[str, np.ndarray]], condition: Condition) -> pd.DataFrame:
    """Bin frames by ``values`` and summarise each run's errors per bin.

    values: (N,) the condition per frame (NaN: the frame is left out).
    errors: run label -> {error column -> (N,)} (``ERROR_COLUMNS``).
    Returns one row per (bin, run): bin (label), lo, hi, frames, run, and
    ``median_<col>`` / ``mean_<col>`` per error column (NaN for an empty bin).
    """
    values = np.asarray(values, np.float64)
    edges = bin_edges(values, condition)
    which = np.digitize(values, edges) - 1  # bin k holds edges[k] <= v < edges[k + 1]; NaN lands past the last
    rows = []
    for k in range(len(edges) - 1):
        in_bin = which == k
        label = condition.labels[k] if condition.labels and len(condition.labels) == len(edges) - 1 \
            else bin_label(edges[k], edges[k + 1])
        for run, cols in errors.items():
            row = {"bin": label, "lo": float(edges[k]), "hi": float(edges[k + 1]), "frames": int(in_bin.sum()),
                   "run": run}
            for col, v in cols.items():
                picked = np.asarray(v, np.float64)[in_bin]
                row[f"median_{col}"] = float(np.median(picked)) if len(picked) else math.nan
                row[f"mean_{col}"] = float(np.mean(picked)) if len(picked) else math.nan
            rows.append(row)
    return pd.DataFrame(rows)


def frame_speed(ref: SequenceRef, t_true: np.ndarray) -> tuple[np.ndarray, str]:
    """Speed per frame from the ground truth: (N,) and its unit. Frame ids are timestamps in µs where the format
    says so (``DatasetFormat.frame_ids_are_timestamps``: RobotCar), else frame numbers."""
    t = np.asarray(t_true, np.float64)
    step = np.linalg.norm(np.diff(t, axis=0), axis=1)
    if dataset_format(ref.index.kind).frame_ids_are_timestamps:
        dt = np.diff(ref.index.sequences[0].frame_ids.astype(np.float64)) / 1e6
        step = np.divide(step, dt, out=np.full_like(step, np.nan), where=dt > 0)
        unit = "m/s"
    else:
        unit = "m/frame"
    if len(step) == 0:
        return np.full(len(t), np.nan), unit
    # a frame's speed: the mean of the steps on either side of it
    padded = np.concatenate([step[:1], step, step[-1:]])
    return (padded[:-1] + padded[1:]) / 2, unit


def crop_brightness(ref: SequenceRef) -> np.ndarray:
    """The mean grey level (0-1) of each test-time crop of ``ref``: (N,) float64."""
    out = np.empty(len(ref))
    for rows, images, _ in frame_batches(ref):
        out[rows] = images.double().mean(dim=(1, 2, 3)).numpy() / 255.0
    return out


def annotated_conditions(notes: SequenceAnnotations, ref: SequenceRef) -> dict[str, np.ndarray]:
    """The ``ANNOTATED`` conditions of one sequence, those of the crop on ``ref``'s run's crop, plus
    ``distractor_fraction_render`` (the annotations' own value, for comparison): name -> (N,) float64."""
    data = ref.run.config.data
    masks = notes.crop_masks(data.resize, data.crop_size, preprocess=data.preprocess)
    out = {"distractor_fraction": masks.astype(np.float64).mean(axis=(1, 2))}
    if "distractor_fraction" in notes.values:
        out["distractor_fraction_render"] = notes.values["distractor_fraction"].astype(np.float64)
    for k in ("light_level", "exposure", "glare_strength"):
        if k in notes.values:
            out[k] = notes.values[k].astype(np.float64)
    out["crop_brightness"] = crop_brightness(ref)
    glare = notes.crop_glare(data.resize, data.crop_size, data.preprocess)
    if glare is not None:
        out["glare_crop"] = glare
    return out


def frame_table(runs: list[Run], seqs: list[str], progress: bool = False
                ) -> tuple[pd.DataFrame, list[str], dict[str, str]]:
    """Per frame of ``seqs``: sequence, frame, every condition that exists, each run's errors.

    Returns (table, run labels, condition -> unit or title). Runs must hold the same frames.
    """
    labels = run_labels(runs)
    parts, units = [], {}
    reference = None
    geometry = lambda run: (run.config.data.resize, run.config.data.crop_size)  # noqa: E731
    if any(geometry(run) != geometry(runs[0]) for run in runs[1:]):
        log.warning("the runs resize or crop differently: the crop's conditions are %s's (resize %d, crop %d)",
                    runs[0].dir.path, *geometry(runs[0]))
    for seq in seqs:
        refs = [open_sequence(run, seq) for run in runs]
        feats = [sequence_features(run, ref, progress=progress) for run, ref in zip(runs, refs)]
        for run, f in zip(runs[1:], feats[1:]):
            if len(f) != len(feats[0]) or not np.array_equal(f.frame_ids, feats[0].frame_ids):
                raise AtLocError(f"{seq}: {run.dir.path} holds other frames than {runs[0].dir.path}; compare runs "
                                 f"of one dataset")
        ref, first = refs[0], feats[0]
        part = pd.DataFrame({"sequence": ref.label, "frame": np.arange(len(first)), "frame_id": first.frame_ids})
        notes = sequence_annotations(ref)
        if notes is not None:  # the crop's conditions on the first run's geometry (its frames are every run's)
            for k, v in annotated_conditions(notes, ref).items():
                part[k] = v
        if reference is None:  # the first training lap's ground truth, from its pose files (no forward pass)
            train = split_sequences(runs[0], "train")
            reference = runs[0].index("test", train[:1], require_images=False).poses[:, :3, 3] if train \
                else first.t_true
        part["route_position_m"], _ = route_position(first.t_true, reference, is_loop(reference))
        part["speed"], units["speed"] = frame_speed(ref, first.t_true)
        for label, f in zip(labels, feats):
            part[f"t_error_m_{label}"], part[f"r_error_deg_{label}"] = f.t_error_m, f.r_error_deg
        parts.append(part)
    table = pd.concat(parts, ignore_index=True)
    return table, labels, units


def robustness_tables(table: pd.DataFrame, labels: list[str]) -> pd.DataFrame:
    """Every condition the frame table has, binned: the rows of ``bin_errors`` with a ``condition`` column."""
    out = []
    for name, condition in CONDITIONS.items():
        if name not in table or table[name].isna().all():
            continue
        errors = {label: {col: table[f"{col}_{label}"].to_numpy() for col in ERROR_COLUMNS} for label in labels}
        binned = bin_errors(table[name].to_numpy(), errors, condition)
        binned.insert(0, "condition", name)
        binned.insert(1, "source", condition.source)
        out.append(binned)
    if not out:
        raise AtLocError("no condition to bin by")
    return pd.concat(out, ignore_index=True)


def robustness_figure(binned: pd.DataFrame, labels: list[str], units: dict[str, str], title: str = "") -> Figure:
    """Median position error per bin and run, one panel per condition, with each bin's frame count."""
    conditions = list(dict.fromkeys(binned["condition"]))
    cols = min(3, len(conditions))
    nrows = (len(conditions) + cols - 1) // cols
    fig = Figure(figsize=(4.6 * cols, 3.4 * nrows + 0.4), layout="constrained")
    axes = np.atleast_1d(fig.subplots(nrows, cols)).ravel()
    width = 0.8 / max(1, len(labels))
    for ax, name in zip(axes, conditions):
        part = binned[binned["condition"] == name]
        bins = list(dict.fromkeys(part["bin"]))
        x = np.arange(len(bins))
        for j, label in enumerate(labels):
            rows = part[part["run"] == label].set_index("bin").loc[bins]
            ax.bar(x + (j - (len(labels) - 1) / 2) * width, rows["median_t_error_m"], width, label=label)
        counts = part.drop_duplicates("bin").set_index("bin").loc[bins, "frames"]
        ax.set_xticks(x, [f"{b}\nn={n}" for b, n in zip(bins, counts)], fontsize=7)
        unit = f" ({units[name]})" if name in units else ""
        ax.set_title(f"{CONDITIONS[name].title}{unit} [{CONDITIONS[name].source}]", fontsize=9)
        ax.set_ylabel("median position error (m)", fontsize=8)
        ax.grid(axis="y", alpha=0.3)
    for ax in axes[len(conditions):]:
        ax.axis("off")
    axes[0].legend(fontsize=8)
    if title:
        fig.suptitle(title)
    return fig


def main(runs: list[Path] | None = None, seq: list[str] | None = None, checkpoint: str = "auto",
         root: Path | None = None, out: Path | None = None, progress: bool = True) -> Path:
    """Frame CSV, binned CSV, JSON and plot of the runs' errors by condition on ``seq``; returns the folder."""
    opened = open_runs(runs, checkpoint, root)
    names = seq or split_sequences(opened[0], "test")
    if not names:
        raise AtLocError(f"{opened[0].dir.path}: no test sequences; name them with --seq")
    table, labels, units = frame_table(opened, names, progress)
    binned = robustness_tables(table, labels)
    out = Path(out) if out is not None else opened[0].dir.path / "explain" / "robustness"
    out.mkdir(parents=True, exist_ok=True)
    stem = "_".join(open_sequence(opened[0], s).stem for s in names)
    with atomic_path(out / f"frames_{stem}.csv") as tmp:
        table.to_csv(tmp, index=False)
    with atomic_path(out / f"bins_{stem}.csv") as tmp:
        binned.to_csv(tmp, index=False)
    seq_labels = list(dict.fromkeys(table["sequence"]))
    sources = {k: CONDITIONS[k].source for k in dict.fromkeys(binned["condition"])}
    write_json_atomic(out / f"bins_{stem}.json", {"sequences": seq_labels, "runs": labels, "units": units,
                                                  "sources": sources, "bins": binned.to_dict(orient="records")})
    with atomic_path(out / f"bins_{stem}.png") as tmp:
        robustness_figure(binned, labels, units, f"errors by condition on {', '.join(seq_labels)}").savefig(
            tmp, dpi=100)
    shown = binned[["condition", "source", "bin", "frames", "run", "median_t_error_m", "mean_t_error_m",
                    "median_r_error_deg"]]
    print(shown.to_string(index=False, float_format=lambda v: f"{v:.2f}"))
    if not any(k in table for k in ANNOTATED):
        print("no annotations (real data): binned by place along the route and speed only")
    print(f"wrote frames, bins (CSV, JSON) and the plot to {out}")
    return out


def add_flags(parser: argparse.ArgumentParser) -> None:
    """The command's flags, one to one with ``main``'s parameters."""
    add_run_arguments(parser, many=True)
    add_seq_argument(parser, many=True, default="the test split's")
    add_out_argument(parser, "FIRST_RUN/explain/robustness")
    add_progress_argument(parser)

COMMAND = Command(main, add_flags)


if __name__ == "__main__":
    COMMAND.run_as_main()
