"""Regression or retrieval? Each run's regressed pose against the poses of its nearest training frames.

Sattler et al. (CVPR 2019, "Understanding the limitations of CNN-based
absolute camera pose regression") found that pose regressors behave like
image retrieval: they interpolate the training poses. Per run and test
sequence this compares, on the same frames:

- **regression**: the network's pose;
- **1-NN retrieval**: the true pose of the training frame whose feature is
  nearest (L2, the run's own feature space; the shared search of
  ``explain.knn``);
- **k-NN retrieval**: the mean position of the k nearest training frames and
  the mean of their rotations (``scipy.spatial.transform.Rotation.mean``);

and how far each prediction lies from the training trajectory (the nearest
point on any training sequence's path) against how far the ground truth
does. A regressor that interpolates training poses puts its predictions on
the training trajectory however far off it the camera is; one that
extrapolates follows the ground truth. (Averaging poses from far apart on a
route, as a confused regressor does, lands off the trajectory as well:
the distance says where predictions go, the retrieval errors whether
recognising the place would have done better.)

    python -m explain.retrieval --run runs/demo/atloc --run runs/demo/atloc-basic --seq LOOP1 LOOP2
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from scipy.spatial.transform import Rotation

from atloc.command import (
    Command,
    add_out_argument,
    add_progress_argument,
    add_run_arguments,
    add_seq_argument,
    positive_int,
)
from atloc.errors import AtLocError
from atloc.geometry import rotation_error_deg
from atloc.fileio import atomic_path, write_json_atomic
from atloc.runs import Run
from explain.cache import open_runs, run_labels, sequence_features, split_sequences
from explain.split_features import SplitFeatures, check_feature, split_features
from explain.knn import nearest_reference
from explain.route import route_position

#: How many training frames the k-NN pose averages by default.
DEFAULT_K = 5
#: The errors compared, in table order: column stem -> what it is.
ESTIMATES = {"regression": "regressed pose", "nn1": "1-NN retrieval", "knn": "k-NN retrieval"}


def knn_poses(index: np.ndarray, t_reference: np.ndarray, q_reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The mean pose of each query's k retrieved reference frames.

    index (N, k) into the reference; t_reference (M, 3), q_reference (M, 4) (w, x, y, z).
    Returns positions (N, 3) (their mean) and unit quaternions (N, 4) (w, x, y, z; the rotation mean).
    """
    index = np.asarray(index)
    t = np.asarray(t_reference, np.float64)[index].mean(axis=1)
    q_ref = np.asarray(q_reference, np.float64)
    q = np.empty((len(index), 4))
    for i, rows in enumerate(index):
        q[i] = Rotation.from_quat(q_ref[rows], scalar_first=True).mean().as_quat(scalar_first=True)
    return t, q


def trajectory_distance(points: np.ndarray, paths: list[np.ndarray]) -> np.ndarray:
    """Distance (m) of each point to the nearest point on any of the paths (segments, not only vertices).

    points (N, 3); paths: (M_i, 3) each, open polylines. -> (N,).
    """
    if not paths:
        raise AtLocError("no training trajectory to measure against")
    return np.min([route_position(points, p, closed=False)[1] for p in paths], axis=0)


def frame_table(run: Run, seq: str, train: SplitFeatures, k: int = DEFAULT_K, feature: str = "attended",
                progress: bool = False) -> pd.DataFrame:
    """Per frame of ``seq``: the three estimates' position and rotation errors and the distances to the
    training trajectory of the ground truth and of the regressed position."""
    f = sequence_features(run, seq, progress=progress)
    k_eff = min(k, len(train))
    index = nearest_reference(f.feature(feature), train.features, k_eff)
    t_knn, q_knn = knn_poses(index, train.t_true, train.q_true)
    nn1 = index[:, 0]
    paths = [train.t_true[train.sequence == s] for s in np.unique(train.sequence)]
    return pd.DataFrame({
        "sequence": f.ref.label, "frame": np.arange(len(f)), "frame_id": f.frame_ids,
        "regression_t_m": f.t_error_m, "regression_r_deg": f.r_error_deg,
        "nn1_t_m": np.linalg.norm(f.t_true - train.t_true[nn1], axis=1),
        "nn1_r_deg": np.asarray(rotation_error_deg(f.q_true, train.q_true[nn1])),
        "knn_t_m": np.linalg.norm(f.t_true - t_knn, axis=1),
        "knn_r_deg": np.asarray(rotation_error_deg(f.q_true, q_knn)),
        "truth_to_training_m": trajectory_distance(f.t_true, paths),
        "prediction_to_training_m": trajectory_distance(f.t_pred, paths),
    })


def summarise(frames: pd.DataFrame) -> dict[str, float]:
    """Medians and means of a frame table's errors, how often regression beats 1-NN, and the distances."""
    out: dict[str, float] = {"frames": int(len(frames))}
    for stem in ESTIMATES:
        for unit in ("t_m", "r_deg"):
            col = frames[f"{stem}_{unit}"]
            out[f"{stem}_median_{unit}"] = float(col.median())
            out[f"{stem}_mean_{unit}"] = float(col.mean())
    out["regression_beats_nn1"] = float((frames["regression_t_m"] < frames["nn1_t_m"]).mean())
    truth, pred = frames["truth_to_training_m"], frames["prediction_to_training_m"]
    out["truth_to_training_median_m"] = float(truth.median())
    out["prediction_to_training_median_m"] = float(pred.median())
    # a share, not a ratio of medians: test traversals of one road can lie within centimetres of the training ones
    out["prediction_farther_than_truth"] = float((pred > truth).mean())
    return out


def run_retrieval(run: Run, seqs: list[str], k: int = DEFAULT_K, feature: str = "attended", progress: bool = False
                  ) -> tuple[pd.DataFrame, dict[str, dict[str, float]]]:
    """Frame tables of ``seqs`` (concatenated) and their summaries per sequence label and ``overall``."""
    if k < 1:
        raise AtLocError(f"k {k}: must be at least 1")
    check_feature(feature)
    train = split_features(run, "train", feature, progress)
    tables = [frame_table(run, s, train, k, feature, progress) for s in seqs]
    frames = pd.concat(tables, ignore_index=True)
    summary = {t["sequence"].iloc[0]: summarise(t) for t in tables}
    summary["overall"] = summarise(frames)
    summary["overall"]["k"] = int(min(k, len(train)))
    return frames, summary


def summary_table(summaries: dict[str, dict[str, dict[str, float]]]) -> pd.DataFrame:
    """Run label -> its summaries, as one row per (run, sequence) with the columns people compare."""
    rows = []
    for label, per_seq in summaries.items():
        for seq, s in per_seq.items():
            rows.append({"run": label, "sequence": seq, "frames": s["frames"],
                         "regression median t (m)": s["regression_median_t_m"],
                         "1-NN median t (m)": s["nn1_median_t_m"], "k-NN median t (m)": s["knn_median_t_m"],
                         "regression median R (deg)": s["regression_median_r_deg"],
                         "1-NN median R (deg)": s["nn1_median_r_deg"], "k-NN median R (deg)": s["knn_median_r_deg"],
                         "regression beats 1-NN": s["regression_beats_nn1"],
                         "truth to training (m)": s["truth_to_training_median_m"],
                         "prediction to training (m)": s["prediction_to_training_median_m"]})
    return pd.DataFrame(rows)


def retrieval_figure(frames: dict[str, pd.DataFrame], summaries: dict[str, dict], k: int, title: str = "") -> Figure:
    """Left: median position error of regression, 1-NN and k-NN per run. Right: how far the regressed
    positions and the ground truth lie from the training trajectory (cumulative share of frames)."""
    fig = Figure(figsize=(11, 4.2), layout="constrained")
    left, right = fig.subplots(1, 2)
    labels = list(frames)
    width = 0.8 / len(ESTIMATES)
    x = np.arange(len(labels))
    for j, (stem, name) in enumerate(ESTIMATES.items()):
        values = [summaries[label]["overall"][f"{stem}_median_t_m"] for label in labels]
        left.bar(x + (j - 1) * width, values, width, label=name if stem != "knn" else f"{k}-NN retrieval")
    left.set_xticks(x, labels)
    left.set_ylabel("median position error (m)")
    left.legend(fontsize=8)
    left.grid(axis="y", alpha=0.3)
    def cdf(ax, values, **kw):
        v = np.sort(np.asarray(values, np.float64))
        ax.plot(v, np.arange(1, len(v) + 1) / len(v), **kw)

    cdf(right, next(iter(frames.values()))["truth_to_training_m"], color="k", ls="--", label="ground truth")
    for label, t in frames.items():
        cdf(right, t["prediction_to_training_m"], label=f"{label} prediction")
    right.set_xscale("symlog", linthresh=0.1)
    right.set_xlabel("distance to the training trajectory (m)")
    right.set_ylabel("share of frames within")
    right.legend(fontsize=8)
    right.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    return fig


def main(runs: list[Path] | None = None, seq: list[str] | None = None, k: int = DEFAULT_K, feature: str = "attended",
         checkpoint: str = "auto", root: Path | None = None, out: Path | None = None, progress: bool = True) -> Path:
    """Per-frame CSV, summary JSON and plot of regression against retrieval for each run; returns the folder."""
    opened = open_runs(runs, checkpoint, root)
    labels = run_labels(opened)
    frames, summaries = {}, {}
    for run, label in zip(opened, labels):
        names = seq or split_sequences(run, "test")
        frames[label], summaries[label] = run_retrieval(run, names, k, feature, progress)
    out = Path(out) if out is not None else opened[0].dir.path / "explain" / "retrieval"
    out.mkdir(parents=True, exist_ok=True)
    for label, table in frames.items():
        with atomic_path(out / f"frames_{label}.csv") as tmp:
            table.to_csv(tmp, index=False)
    write_json_atomic(out / "summary.json", {"k": k, "feature": feature, "runs": summaries})
    k_used = next(iter(summaries.values()))["overall"]["k"]
    with atomic_path(out / "retrieval.png") as tmp:
        retrieval_figure(frames, summaries, k_used, "regression or retrieval?").savefig(tmp, dpi=100)
    table = summary_table(summaries)
    print(table.to_string(index=False, float_format=lambda v: f"{v:.2f}"))
    print(f"wrote per-frame CSVs, summary.json and retrieval.png to {out}")
    return out


def add_flags(parser: argparse.ArgumentParser) -> None:
    """The command's flags, one to one with ``main``'s parameters."""
    add_run_arguments(parser, many=True)
    add_seq_argument(parser, many=True, default="the test split's")
    parser.add_argument("--k", type=positive_int, default=DEFAULT_K, help="training frames the k-NN pose averages")
    parser.add_argument("--feature", default="attended", help="attended or encoder")
    add_out_argument(parser, "FIRST_RUN/explain/retrieval")
    add_progress_argument(parser)

COMMAND = Command(main, add_flags)


if __name__ == "__main__":
    COMMAND.run_as_main()
