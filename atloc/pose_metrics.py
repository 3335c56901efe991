"""The pose errors of frames and their metrics (docs/design.md §6), from arrays: no model runs here.

Per frame: position error ``|t_hat - t|_2`` in metres after un-normalising,
rotation error ``2 arccos |<q_hat, q>|`` in degrees (``FramePoses``). Reported per sequence
and overall (``sequence_metrics``): median and mean of both, the error of always predicting the
training mean position (``baseline_median_t_m``), which says whether a model
localises at all, and the recall at the dataset's thresholds; ``format_table`` prints them, the overall
numbers also in the AtLoc paper's layout (``atloc.standard_tables``). ``atloc.evaluate`` and
``atloc.ground_truths`` score with them, and the training loop's validation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence as Seq

import numpy as np

from atloc.data.index import DatasetIndex
from atloc.data.stats import PoseStats
from atloc.geometry import matrix_to_quat, position_error, qexp, quat_hemisphere, rotation_error_deg
from atloc.standard_tables import RECALL_RULE, Threshold, format_paper_table, recall_at, recall_key


@dataclass
class FramePoses:
    """Ground-truth and predicted poses of N frames, metres and unit quaternions (u >= 0)."""

    t_true: np.ndarray  # (N, 3)
    q_true: np.ndarray  # (N, 4)
    t_pred: np.ndarray  # (N, 3)
    q_pred: np.ndarray  # (N, 4)

    @classmethod
    def from_outputs(cls, outputs: np.ndarray, index: DatasetIndex, stats: PoseStats) -> "FramePoses":
        """From network outputs (N, 6) and the index they were predicted for."""
        poses = index.poses
        return cls(poses[:, :3, 3], matrix_to_quat(poses[:, :3, :3]),
                   stats.denormalize(outputs[:, :3].astype(np.float64)),
                   quat_hemisphere(qexp(outputs[:, 3:].astype(np.float64))))

    @property
    def t_error_m(self) -> np.ndarray:
        return position_error(self.t_pred, self.t_true)

    @property
    def r_error_deg(self) -> np.ndarray:
        return rotation_error_deg(self.q_pred, self.q_true)


def summarize_errors(t_err: np.ndarray, r_err: np.ndarray) -> dict:
    """``frames, median_t_m, mean_t_m, median_r_deg, mean_r_deg`` of per-frame errors."""
    if len(t_err) == 0:
        return {"frames": 0, "median_t_m": None, "mean_t_m": None, "median_r_deg": None, "mean_r_deg": None}
    return {"frames": int(len(t_err)), "median_t_m": float(np.median(t_err)), "mean_t_m": float(np.mean(t_err)),
            "median_r_deg": float(np.median(r_err)), "mean_r_deg": float(np.mean(r_err))}


def sequence_metrics(poses: FramePoses, index: DatasetIndex, train_mean_m: np.ndarray,
                     recall: Seq[Threshold] = ()) -> dict:
    """Metrics per sequence and ``overall`` (the run's scene, named in its ``scene``), each with the
    mean-position baseline and, for each pair of ``recall``, the share of frames under both thresholds
    (``atloc.standard_tables.recall_at``)."""
    t_err, r_err = poses.t_error_m, poses.r_error_deg
    baseline = position_error(np.broadcast_to(train_mean_m, poses.t_true.shape), poses.t_true)
    seq_of = index.sequence_index
    result = {"sequences": {}, "overall": {}}
    for i, seq in enumerate(index.sequences):
        m = seq_of == i
        result["sequences"][seq.name] = {**summarize_errors(t_err[m], r_err[m]),
                                         "baseline_median_t_m": float(np.median(baseline[m])) if m.any() else None,
                                         "recall": recall_at(t_err[m], r_err[m], recall)}
    result["overall"] = {**summarize_errors(t_err, r_err),
                         "baseline_median_t_m": float(np.median(baseline)) if len(baseline) else None,
                         "recall": recall_at(t_err, r_err, recall), "scene": index.scene}
    return result


def format_table(metrics: dict, title: str = "") -> str:
    """Per sequence and overall: mean and median position / rotation error, the baseline, the recall at each
    of ``recall_thresholds`` (percent); then the overall numbers as the paper lays them out (``paper_table``)."""
    lines = []
    if title:
        lines.append(title)
    names = [m.get("label") or name for name, m in metrics["sequences"].items()]
    width = max([24, *(len(n) for n in names)])
    thresholds = [tuple(p) for p in metrics.get("recall_thresholds", [])]
    heads = [f"<{t:g} m {r:g}°" for t, r in thresholds]
    header = (f"{'sequence':{width}s} {'frames':>6s}  {'mean':>16s}  {'median':>16s}  {'mean-position baseline':>22s}"
              + "".join(f"  {h:>11s}" for h in heads))
    lines += [header, "-" * len(header)]

    def row(name, m):
        if not m["frames"]:
            return f"{name:{width}s} {0:6d}"
        recall = m.get("recall", {})
        return (f"{name:{width}s} {m['frames']:6d}  {m['mean_t_m']:7.2f} m {m['mean_r_deg']:6.2f}°  "
                f"{m['median_t_m']:7.2f} m {m['median_r_deg']:6.2f}°  {m['baseline_median_t_m']:20.2f} m"
                + "".join(f"  {100 * recall[recall_key(p)]:10.1f}%" for p in thresholds))

    for name, m in zip(names, metrics["sequences"].values()):
        lines.append(row(name, m))
    lines.append(row("overall", metrics["overall"]))
    if thresholds:
        lines.append(f"recall: {metrics.get('recall_rule', RECALL_RULE)}")
    if metrics.get("paper_table"):
        lines += ["", format_paper_table(metrics["paper_table"], metrics.get("model") or "this run")]
    return "\n".join(lines)
