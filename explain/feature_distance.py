"""Feature-distance profile (paper Fig. 8): how far each frame's feature lies from a start frame's, along a sequence.

For every run compared (AtLoc against the no-attention ``atloc-basic`` by
default), the L2 distance of each frame's feature to the start frame's
feature, beside the camera's own motion from the start frame (ground truth)
and, on generated scenes, the share of the image covered by moving
distractors and the light. The paper's claim: attention makes the feature
ignore moving objects and light, so on PROBE_STATIC (the camera stands still
while traffic passes) the AtLoc curve stays flatter.

Two runs' feature spaces have different scales, so by default each run's
distances are divided by that run's *training scale*: the median L2 distance
between the features of two of its training frames. 1.0 means "as far apart
as two typical training images"; ``--normalise none`` keeps raw L2.

Features come only from the cached forward pass (``explain.cache``); the
CSV and PNG are rewritten on every call (cheap), ``--overwrite`` also
recomputes the forward passes.

    python -m explain.feature_distance --seq PROBE_STATIC
    python -m explain.feature_distance --run runs/demo/atloc --run runs/demo/atloc-basic --seq LOOP1 --start 40
"""

from __future__ import annotations

import argparse
import logging
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib
import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg  # the Agg canvas, attached per figure: no pyplot
from matplotlib.figure import Figure

from atloc.command import Command, add_out_argument, add_progress_argument, add_run_arguments, add_seq_argument
from atloc.errors import AtLocError
from atloc.geometry import rotation_error_deg
from atloc.runs import Run
from explain.annotations import FRAME_COLUMNS, no_annotations_message, sequence_annotations
from explain.cache import (FEATURE_KINDS, SequenceRef, check_frames, open_runs, open_sequence, run_labels,
                           sequence_features, split_sequences)

log = logging.getLogger(__name__)

#: ``train``: divide by the run's median training-pair distance; ``none``: raw L2.
NORMALISE_CHOICES = ("train", "none")
#: The training scale uses all pairs of at most this many training frames, evenly strided over the split.
SCALE_FRAMES = 600
#: Column suffixes of the distance columns: ``<run label><suffix>``.
RAW_SUFFIX = "_l2"
NORM_SUFFIX = "_l2_over_train_median"


# ----------------------------------------------------------------------------------------------- pure functions

def distances_to(features: np.ndarray, start: int) -> np.ndarray:
    """L2 distance of every row to row ``start``: (N, D) -> (N,) float64, 0 at ``start``."""
    f = np.asarray(features, dtype=np.float64)
    return np.linalg.norm(f - f[start], axis=1)


def strided_rows(n: int, at_most: int = SCALE_FRAMES) -> np.ndarray:
    """``min(n, at_most)`` distinct rows of ``range(n)``, evenly spaced, first and last included: (M,) int64."""
    if at_most < 2:
        raise AtLocError(f"at_most {at_most}: at least 2 frames are needed for a pair")
    if n <= at_most:
        return np.arange(n, dtype=np.int64)
    return np.unique(np.linspace(0, n - 1, at_most).round().astype(np.int64))


def pair_distances(features: np.ndarray) -> np.ndarray:
    """L2 distances of all pairs i < j of rows: (M, D) -> (M (M - 1) / 2,) float64 (Gram matrix in float64)."""
    f = np.asarray(features, dtype=np.float64)
    sq = np.einsum("ij,ij->i", f, f)
    d2 = sq[:, None] + sq[None, :] - 2.0 * (f @ f.T)
    iu = np.triu_indices(len(f), k=1)
    return np.sqrt(np.clip(d2[iu], 0.0, None))


def feature_scale(features: np.ndarray, at_most: int = SCALE_FRAMES) -> float:
    """Median L2 distance between two rows, over all pairs of ``strided_rows``: (N, D) -> float.

    The unit that makes two runs' distances comparable (1.0 = as far apart as two typical training frames).
    """
    if len(features) < 2:
        raise AtLocError(f"{len(features)} training frame(s): at least 2 are needed for a feature scale")
    scale = float(np.median(pair_distances(np.asarray(features)[strided_rows(len(features), at_most)])))
    if not scale > 0:
        raise AtLocError("all training features are identical: no feature scale (use --normalise none)")
    return scale


def camera_motion(t: np.ndarray, q: np.ndarray, start: int) -> tuple[np.ndarray, np.ndarray]:
    """Ground-truth motion from frame ``start``: (N, 3) m, (N, 4) wxyz -> displacement m (N,), rotation deg (N,)."""
    t = np.asarray(t, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    displacement = np.linalg.norm(t - t[start], axis=1)
    rotation = np.asarray(rotation_error_deg(q, np.broadcast_to(q[start], q.shape).copy()), dtype=np.float64)
    return displacement, rotation


def distance_column(label: str, normalise: str) -> str:
    """The CSV column of a run's distances: ``atloc_l2_over_train_median`` or (``none``) ``atloc_l2``."""
    return label + (NORM_SUFFIX if normalise == "train" else RAW_SUFFIX)


# ------------------------------------------------------------------------------------------------ the profile

@dataclass
class FeatureDistanceProfile:
    """The profile of one sequence: plain data (no runs or models), what the CSV, figure and summary show.

    ``table`` has one row per frame: ``frame`` (row in the sequence), ``frame_id``, per run
    ``<label>_l2`` (raw) and with ``normalise="train"`` also ``<label>_l2_over_train_median``,
    ``displacement_m``, ``rotation_deg`` from the start frame, and the annotation columns the
    scene has (``explain.annotations.FRAME_COLUMNS``; none for real data).
    """

    seq: str  # label, e.g. "PROBE_STATIC (2026-01-14-10-30-00)"
    stem: str  # for file names
    start: int
    feature: str
    normalise: str
    labels: list[str]
    scales: dict[str, float]  # per label: the training scale (1.0 with normalise="none")
    table: pd.DataFrame
    annotation_columns: list[str] = field(default_factory=list)

    @property
    def columns(self) -> dict[str, str]:
        """Run label -> the column of its (normalised, when asked for) distances."""
        return {label: distance_column(label, self.normalise) for label in self.labels}

    @property
    def unit(self) -> str:
        """What the distance columns measure, for axis labels and printed tables."""
        if self.normalise == "train":
            return "L2 / median training-pair L2"
        return "L2 (raw)"

    def summary(self) -> pd.DataFrame:
        """Per run (rows, by label): scale, mean, median, max of the distance over the frames other than the start."""
        others = self.table["frame"] != self.start
        rows = []
        for label, col in self.columns.items():
            d = self.table.loc[others, col].to_numpy()
            rows.append({"run": label, "scale": self.scales[label],
                         "mean": float(d.mean()) if len(d) else 0.0,
                         "median": float(np.median(d)) if len(d) else 0.0,
                         "max": float(d.max()) if len(d) else 0.0})
        return pd.DataFrame(rows).set_index("run")


def training_scale(run: Run, feature: str = "attended", overwrite: bool = False, progress: bool = False) -> float:
    """``feature_scale`` of the run's training-split features (every training sequence, cached forward passes)."""
    names = split_sequences(run, "train")
    if not names:
        raise AtLocError(f"{run.dir.path}: the dataset has no training sequences (use --normalise none)")
    feats = np.concatenate([sequence_features(run, name, overwrite, progress=progress).feature(feature)
                            for name in names])
    scale = feature_scale(feats)
    m = len(strided_rows(len(feats)))
    log.info("%s: training scale of the %s feature %.4g (median L2 over %d pairs of %d of %d training frames)",
             run.dir.path, feature, scale, m * (m - 1) // 2, m, len(feats))
    return scale


def check_same_frames(refs: list[SequenceRef], labels: list[str]) -> None:
    """All runs see the same frames of the sequence (same datasets), else a one-line error saying what each has."""
    ids = [r.index.sequences[0].frame_ids for r in refs]
    if all(len(i) == len(ids[0]) and np.array_equal(i, ids[0]) for i in ids[1:]):
        return
    what = "; ".join(f"{label}: {len(i)} frames" + (f" (ids {int(i[0])}..{int(i[-1])})" if len(i) else "")
                     + f" in {r.index.scene_dir}" for label, r, i in zip(labels, refs, ids))
    raise AtLocError(f"the runs see different frames of {refs[0].name}, so their distances do not compare "
                     f"(different datasets?): {what}")


def check_options(feature: str, normalise: str) -> None:
    """One-line errors for a feature or normalisation that does not exist."""
    if feature not in FEATURE_KINDS:
        raise AtLocError(f"feature {feature!r} does not exist; features: {', '.join(FEATURE_KINDS)}")
    if normalise not in NORMALISE_CHOICES:
        raise AtLocError(f"normalisation {normalise!r} does not exist; choices: {', '.join(NORMALISE_CHOICES)}")


def feature_distance_profile(runs: list[Run], seq: str, start: int = 0, feature: str = "attended",
                             normalise: str = "train", overwrite: bool = False, progress: bool = False
                             ) -> FeatureDistanceProfile:
    """The feature-distance profile of ``seq`` for ``runs`` (what the app shows; ``main`` writes it).

    Args:
        runs: opened runs (``explain.cache.open_runs``), at least one, on datasets holding the same frames of ``seq``.
        seq: a sequence folder or alias (LOOP1, PROBE_STATIC, ...).
        start: the frame (row in the sequence, 0-based) distances are measured from.
        feature: ``attended`` (what the pose heads see) or ``encoder``.
        normalise: ``train`` (divide by each run's training scale) or ``none``.
        overwrite: recompute the cached forward passes.

    Raises AtLocError (one line, listing what exists) for an unknown sequence, feature or
    normalisation, a start frame out of range, or runs that see different frames.
    """
    if not runs:
        raise AtLocError("no runs to compare")
    check_options(feature, normalise)
    labels = run_labels(runs)
    refs = [open_sequence(run, seq) for run in runs]
    check_frames(refs[0], [start])
    check_same_frames(refs, labels)

    table = pd.DataFrame({"frame": np.arange(len(refs[0]), dtype=np.int64)})
    scales: dict[str, float] = {}
    for label, run, ref in zip(labels, runs, refs):
        feats = sequence_features(run, ref, overwrite, progress=progress)
        if "frame_id" not in table:
            table["frame_id"] = feats.frame_ids
            t_true, q_true = feats.t_true, feats.q_true
        raw = distances_to(feats.feature(feature), start)
        table[distance_column(label, "none")] = raw
        if normalise == "train":
            scales[label] = training_scale(run, feature, overwrite, progress)
            table[distance_column(label, "train")] = raw / scales[label]
        else:
            scales[label] = 1.0
    table["displacement_m"], table["rotation_deg"] = camera_motion(t_true, q_true, start)

    ann = sequence_annotations(refs[0])
    ann_columns: list[str] = []
    if ann is None:
        log.info(no_annotations_message(refs[0]))
    else:
        for k in FRAME_COLUMNS:
            if k in ann.values:
                table[k] = ann.values[k]
                ann_columns.append(k)
    return FeatureDistanceProfile(refs[0].label, refs[0].stem, int(start), feature, normalise, labels, scales,
                                  table, ann_columns)


# ------------------------------------------------------------------------------------------------- the figure

def profile_figure(profile: FeatureDistanceProfile) -> Figure:
    """Fig. 8: distance per run vs frame (start marked); camera displacement and rotation; distractors and light.

    Pure: reads only ``profile`` (plain data), returns a new Figure (Agg canvas, no pyplot state).
    """
    t = profile.table
    frames = t["frame"].to_numpy()
    has_ann = any(k in t for k in ("distractor_fraction", "light_level", "glare_strength"))
    n_rows = 3 if has_ann else 2
    fig = Figure(figsize=(9, 2.6 + 1.9 * n_rows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(n_rows, 1, sharex=True, height_ratios=[2.2] + [1] * (n_rows - 1))

    ax = axes[0]
    colours = matplotlib.colormaps["tab10"]
    for i, (label, col) in enumerate(profile.columns.items()):
        scale = f", scale {profile.scales[label]:.3g}" if profile.normalise == "train" else ""
        ax.plot(frames, t[col], color=colours(i % 10), lw=1.6, marker="." if len(frames) < 80 else None,
                label=f"{label} (mean {t.loc[t['frame'] != profile.start, col].mean():.3g}{scale})")
    ax.axvline(profile.start, color="0.3", ls="--", lw=1)
    ax.plot([profile.start], [0.0], marker="v", color="0.2", ms=8, ls="none", label=f"start frame {profile.start}")
    values = np.concatenate([t[c].to_numpy() for c in profile.columns.values()])
    top = max(float(values.max()), 1e-9) * 1.15
    robust = float(np.percentile(values, 98)) * 1.5
    clipped = top > 3 * robust > 0  # a few outlier frames would squash every curve: cut them, say where
    if clipped:
        top = robust
    if profile.normalise == "train":
        if top > 1.0:
            ax.axhline(1.0, color="0.6", ls=":", lw=1)
        ax.set_ylabel(f"{profile.feature} feature distance\nto frame {profile.start}\n"
                      f"(1 = median distance of two\ntraining frames)")
    else:
        ax.set_ylabel(f"{profile.feature} feature\nL2 distance to frame {profile.start}")
    ax.set_ylim(0, top)
    if clipped:
        notes = []
        for i, (label, col) in enumerate(profile.columns.items()):
            over = t[col].to_numpy() > top
            if over.any():
                ax.plot(frames[over], np.full(over.sum(), top), marker="^", color=colours(i % 10), ls="none",
                        ms=7, clip_on=False)
                peak = int(np.argmax(t[col].to_numpy()))
                notes.append(f"{label}: {over.sum()} frame(s) above, up to {t[col].iloc[peak]:.3g} at frame "
                             f"{frames[peak]}")
        ax.text(0.99, 0.97, "axis cut (^): " + "; ".join(notes), transform=ax.transAxes, ha="right", va="top",
                fontsize=8, color="0.25", bbox={"facecolor": "white", "alpha": 0.8, "lw": 0})
    ax.legend(loc="upper left", fontsize=8, framealpha=0.85)
    ax.grid(alpha=0.3)
    ax.set_title(f"{profile.seq}: {profile.feature} feature distance to frame {profile.start}", fontsize=11)

    ax = axes[1]
    moved, turned = float(t["displacement_m"].max()), float(t["rotation_deg"].max())
    handles = ax.plot(frames, t["displacement_m"], color="tab:green", lw=1.4, label="displacement (m)")
    ax.set_ylabel("camera displacement\nfrom start (m)", color="tab:green")
    ax.set_ylim(0, max(1.0, moved) * 1.1)  # a still camera reads as a flat zero, not as magnified noise
    ax.grid(alpha=0.3)
    rot = ax.twinx()
    handles += rot.plot(frames, t["rotation_deg"], color="tab:purple", lw=1.2, ls="--", label="rotation (deg)")
    rot.set_ylabel("rotation from\nstart (deg)", color="tab:purple")
    rot.set_ylim(0, max(5.0, turned) * 1.1)
    ax.legend(handles=handles, loc="upper left", fontsize=8, framealpha=0.85,
              title=f"camera still (moved {100 * moved:.2g} cm, turned {turned:.2g} deg)"
              if moved < 0.05 and turned < 0.5 else None, title_fontsize=8)
    ax.axvline(profile.start, color="0.3", ls="--", lw=1)

    if has_ann:
        ax = axes[2]
        if "distractor_fraction" in t:
            ax.fill_between(frames, 100 * t["distractor_fraction"], color="tab:red", alpha=0.35, lw=0)
            ax.plot(frames, 100 * t["distractor_fraction"], color="tab:red", lw=1, label="distractors (% of image)")
            ax.set_ylabel("distractors\n(% of image)", color="tab:red")
            ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        light = ax.twinx()
        handles = []
        if "light_level" in t:
            handles += light.plot(frames, t["light_level"], color="tab:orange", lw=1.4, label="light level")
        if "glare_strength" in t and float(np.nanmax(t["glare_strength"])) > 0:
            handles += light.plot(frames, t["glare_strength"], color="goldenrod", lw=1.2, ls=":", label="glare")
        if handles:
            light.set_ylabel("light / glare", color="tab:orange")
            light.set_ylim(bottom=0)
            light.legend(handles=handles, loc="upper right", fontsize=8, framealpha=0.85)
        ax.axvline(profile.start, color="0.3", ls="--", lw=1)
    axes[-1].set_xlabel("frame (row in the sequence)")
    axes[-1].set_xlim(frames[0], frames[-1] if len(frames) > 1 else frames[0] + 1)
    return fig


# ---------------------------------------------------------------------------------------------------- writing

def output_paths(profile: FeatureDistanceProfile, out: Path) -> tuple[Path, Path]:
    """``OUT/<seq stem>_<feature>_start<N>[_raw].csv`` and ``.png``."""
    name = f"{profile.stem}_{profile.feature}_start{profile.start}" + ("_raw" if profile.normalise == "none" else "")
    return out / f"{name}.csv", out / f"{name}.png"


def format_summary(profile: FeatureDistanceProfile) -> str:
    """The per-run summary as printed: a header line, the table, and which run's features moved least."""
    s = profile.summary()
    head = (f"{profile.seq}: {profile.feature} feature distance to frame {profile.start} over the other "
            f"{len(profile.table) - 1} frames, in {profile.unit}")
    lines = [head, s.to_string(float_format=lambda v: f"{v:.4g}")]
    if len(s) > 1:
        order = s["mean"].sort_values()
        lines.append(f"least feature motion: {order.index[0]} (mean {order.iloc[0]:.4g}; "
                     + ", ".join(f"{k} {v:.4g}" for k, v in order.iloc[1:].items()) + ")")
    return "\n".join(lines)


def main(seq: str, runs: list[Path] | None = None, start: int = 0, feature: str = "attended",
         checkpoint: str = "auto", root: Path | None = None, normalise: str = "train", out: Path | None = None,
         overwrite: bool = False, progress: bool = True) -> list[Path]:
    """Write the profile of ``seq`` as CSV and PNG, print the per-run summary; returns [csv, png].

    ``runs``: run directories (default: the demo's ``runs/demo/atloc`` and ``runs/demo/atloc-basic``);
    ``out``: default the first run's ``explain/feature_distance/``. The outputs are rewritten each time;
    ``overwrite`` also recomputes the cached forward passes.
    """
    check_options(feature, normalise)
    opened = open_runs(runs, checkpoint, root)
    profile = feature_distance_profile(opened, seq, start, feature, normalise, overwrite, progress)
    out = Path(out) if out is not None else opened[0].dir.path / "explain" / "feature_distance"
    out.mkdir(parents=True, exist_ok=True)
    csv_path, png_path = output_paths(profile, out)
    profile.table.to_csv(csv_path, index=False, float_format="%.6g")
    profile_figure(profile).savefig(png_path, dpi=120)
    print(format_summary(profile))
    print(f"csv -> {csv_path}")
    print(f"png -> {png_path}")
    return [csv_path, png_path]


def add_flags(parser: argparse.ArgumentParser) -> None:
    """The command's flags, one to one with ``main``'s parameters."""
    add_seq_argument(parser, required=True, what="sequence folder")
    add_run_arguments(parser, many=True)
    parser.add_argument("--start", type=int, default=0, help="the frame (row in the sequence) to measure from")
    parser.add_argument("--feature", default="attended",
                        help=f"which feature: {', '.join(FEATURE_KINDS)} (attended: what the pose heads see)")
    parser.add_argument("--normalise", default="train", choices=NORMALISE_CHOICES,
                        help="train: divide by each run's median training-pair distance; none: raw L2")
    add_out_argument(parser, "RUN/explain/feature_distance")
    parser.add_argument("--overwrite", action="store_true", help="recompute the cached forward passes")
    add_progress_argument(parser)

COMMAND = Command(main, add_flags)


if __name__ == "__main__":
    COMMAND.run_as_main()
