"""One run scored against several ground truths, side by side: ``atloc eval RUN --ground-truth dslam sfm``.

Brachmann et al. (ICCV 2021) advise reporting 7-Scenes results against both of its pseudo ground truths, the
dataset's D-SLAM poses and their SfM ones, since rankings change between them. ``open_ground_truths`` reads
the split under each named ground truth, cuts them all to the frames every one lists (so each is scored on
the same frames; how many were left out is reported) and, where a ground truth is not the one the run
trained on and either is a pseudo ground truth, compares their frames first (``atloc.data.pseudo_gt.fit_frames``
on the training split's camera centres):

- the same frame (``SAME_FRAME``; the published dslam and sfm are, scale within 1.7 %, rotation within 2.4°):
  scored as predicted;
- another frame: predictions in the run's frame cannot be scored against it, and ``AtLocError`` says so, unless
  ``align="similarity"``: then predictions (and the mean-position baseline) are mapped through the similarity
  fitted on the training frames before scoring, and metrics.json says so. A model trained on that ground
  truth (``atloc train --ground-truth sfm``) needs neither, as in the paper.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from atloc.data.index import DatasetIndex
from atloc.data.pseudo_gt import PSEUDO_GROUND_TRUTHS, FrameFit, common_frames, fit_frames
from atloc.errors import AtLocError
from atloc.geometry import matrix_to_quat, quat_hemisphere, quat_to_matrix
from atloc.pose_metrics import FramePoses, sequence_metrics

#: ``--align``: ``none`` (a ground truth in another frame than the run's is refused) or ``similarity``.
ALIGNMENTS = ("none", "similarity")


@dataclass
class ScoredGroundTruth:
    """One ground truth a run is scored against.

    Attributes:
        name: ``dataset``, ``sfm``, ``sdk``, ...
        pseudo_gt: the folder it was read from (pseudo ground truths), else None.
        index: the split under it, cut to the frames every ground truth scored lists.
        fit: how the run's own ground truth maps onto it (None where they were not compared).
        aligned: predictions are mapped through ``fit`` before scoring.
    """

    name: str
    pseudo_gt: Path | None
    index: DatasetIndex
    fit: FrameFit | None = None
    aligned: bool = False

    def predictions(self, t_pred: np.ndarray, q_pred: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Predicted positions (N, 3) and quaternions (N, 4) in this ground truth's frame."""
        if not self.aligned:
            return t_pred, q_pred
        return self.fit.positions(t_pred), quat_hemisphere(matrix_to_quat(self.fit.rotations(quat_to_matrix(q_pred))))

    def baseline(self, train_mean_m: np.ndarray) -> np.ndarray:
        """The training mean position in this ground truth's frame."""
        return self.fit.positions(train_mean_m[None])[0] if self.aligned else train_mean_m

    def describe(self) -> dict:
        """What metrics.json records of it beside its metrics."""
        return {"pseudo_gt": str(self.pseudo_gt) if self.pseudo_gt else None,
                "frame_fit": self.fit.as_dict() if self.fit else None, "aligned": self.aligned}


def needs_frame_check(trained_on: str, scored_on: str) -> bool:
    """Whether a run trained on one ground truth may be in another frame than ``scored_on``: they differ and
    either is a pseudo ground truth (the others of a format share its frame by construction)."""
    return trained_on != scored_on and (trained_on in PSEUDO_GROUND_TRUTHS or scored_on in PSEUDO_GROUND_TRUTHS)


def pseudo_gt_folders(names: list[str], folders: list[Path] | None) -> list[Path | None]:
    """The ``--pseudo-gt`` folder of each ground truth in ``names``: the folders given, one per pseudo ground
    truth named, in order; None for the others (and for a pseudo ground truth when none is given: the run's)."""
    pseudo = [n for n in names if n in PSEUDO_GROUND_TRUTHS]
    folders = list(folders or [])
    if folders and len(folders) != len(pseudo):
        raise AtLocError(f"--pseudo-gt: give one folder per pseudo ground truth named ({' '.join(pseudo) or 'none'}: "
                         f"{len(pseudo)}), got {len(folders)}")
    given = iter(folders)
    return [next(given) if n in PSEUDO_GROUND_TRUTHS and folders else None for n in names]


def open_ground_truths(run, split: str, sequences: list[str] | None, names: list[str],
                       folders: list[Path] | None = None, align: str = "none") -> tuple[list[ScoredGroundTruth], int]:
    """The split of an opened run (``atloc.runs.Run``) under each ground truth of ``names`` (the run's own for
    None), cut to the frames all list, each checked against the run's (module docstring); and how many frames of
    the first were left out for not being in every one."""
    if align not in ALIGNMENTS:
        raise AtLocError(f"--align {align}: must be one of {', '.join(ALIGNMENTS)}")
    names = [n or run.ground_truth for n in names]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise AtLocError(f"--ground-truth {twice[0]}: named twice")
    scored = []
    for name, folder in zip(names, pseudo_gt_folders(names, folders)):
        data = run.ground_truth_config(name, folder)
        index = run.index(split, sequences, ground_truth=name, pseudo_gt=data.pseudo_gt)
        scored.append(ScoredGroundTruth(name, data.pseudo_gt, index))
    own = None
    for gt in scored:
        if not needs_frame_check(run.ground_truth, gt.name):
            continue
        own = own or run.index("train", None, require_images=False)
        theirs = run.index("train", None, require_images=False, ground_truth=gt.name, pseudo_gt=gt.pseudo_gt)
        gt.fit = fit_frames(own, theirs, run.ground_truth, gt.name)
        if not gt.fit.same_frame and align == "none":
            raise AtLocError(f"--ground-truth {gt.name}: its poses are in another frame than the {run.ground_truth} "
                             f"poses the run trained on ({gt.fit.describe()}); train on them (atloc train "
                             f"--ground-truth {gt.name}) or score after aligning (--align similarity)")
        gt.aligned = align == "similarity"
    cut, left_out = common_frames([gt.index for gt in scored])
    for gt, index in zip(scored, cut):
        gt.index = index
    return scored, left_out


def format_side_by_side(metrics: dict) -> str:
    """The per-sequence medians under each ground truth of ``metrics["ground_truths"]``, side by side, and how
    each was compared with the run's own."""
    gts = metrics["ground_truths"]
    names = list(gts)
    labels = {name: s.get("label") or name for name, s in metrics["sequences"].items()}
    width = max([8, *(len(v) for v in labels.values())])
    col = 18
    left = metrics.get("frames_left_out", 0)
    lines = [f"median position / rotation error under each ground truth, on the {metrics['overall']['frames']} "
             f"frames all list" + (f" ({left} left out: not in every ground truth)" if left else ""),
             f"{'sequence':{width}s}" + "".join(f"  {n:>{col}s}" for n in names)]
    lines.append("-" * len(lines[-1]))

    def cell(m: dict) -> str:
        return f"{m['median_t_m']:7.3f} m {m['median_r_deg']:6.2f}°" if m.get("frames") else f"{'-':>{col}s}"

    for seq, label in labels.items():
        lines.append(f"{label:{width}s}" + "".join(f"  {cell(gts[n]['sequences'][seq]):>{col}s}" for n in names))
    lines.append(f"{'overall':{width}s}" + "".join(f"  {cell(gts[n]['overall']):>{col}s}" for n in names))
    for name in names:
        fit = gts[name].get("frame_fit")
        if fit:
            how = ("predictions mapped into its frame by the similarity (--align similarity)" if gts[name]["aligned"]
                   else "scored as predicted")
            lines.append(f"{name} vs the run's {fit['source']}: {'the same frame' if fit['same_frame'] else 'another frame'}"
                         f" (scale {fit['scale']:.4f}, rotation {fit['rotation_deg']:.2f}°, centroids "
                         f"{fit['centroid_offset_m']:.3f} m apart over {fit['frames']} training frames); {how}")
    return "\n".join(lines)


def score(gt: ScoredGroundTruth, predicted, train_mean_m: np.ndarray, thresholds=()) -> tuple:
    """(the frames' poses under ``gt`` with the predictions in its frame, ``atloc.pose_metrics.FramePoses``; their
    ``sequence_metrics``) of predictions made on ``gt.index``'s frames in its order."""
    T = gt.index.poses
    t_pred, q_pred = gt.predictions(predicted.t_pred, predicted.q_pred)
    poses = FramePoses(T[:, :3, 3], matrix_to_quat(T[:, :3, :3]), t_pred, q_pred)
    return poses, sequence_metrics(poses, gt.index, gt.baseline(np.asarray(train_mean_m, dtype=np.float64)),
                                   thresholds)
