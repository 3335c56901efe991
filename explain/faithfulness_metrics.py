"""What the faithfulness curves say: areas per order, the map's minus each control's with its interval.

Deletion: a larger area of target change means the order finds what moves the target sooner; insertion: a
smaller one means it puts back what sets the target sooner. The map beats a control only when the interval over
frames (``explain.intervals``) of its area minus the control's lies on that side of 0.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from explain.faithfulness_curves import CURVES, QUANTITIES, Curves
from explain.intervals import mean_interval


def nan_mean(values: np.ndarray, axis: int | None = None) -> np.ndarray | float:
    """``np.nanmean``, NaN where a slice holds only NaN (a quantity the frames lack: the pose errors of frames
    without a ground truth) without NumPy's warning on the user's stderr."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "Mean of empty slice", RuntimeWarning)
        return np.nanmean(values, axis=axis)


def nan_median(values: np.ndarray) -> float:
    """``np.nanmedian``, NaN for values that are all NaN, without NumPy's warning (``nan_mean``)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "All-NaN slice encountered", RuntimeWarning)
        return float(np.nanmedian(values))


def difference_row(per_frame: np.ndarray, curve: str) -> dict:
    """The mean over frames (in time order) of the map's area minus a control's, its interval
    (``explain.intervals.mean_interval``, frames alike for a while count as fewer) and whether the map beats the
    control beyond it: a larger area for deletion (what it removes first moves the pose sooner), a smaller one
    for insertion; None when the sequence is too short for an honest interval.

    Args:
        per_frame: the map's area minus the control's, one per frame in time order, shape (N,).
        curve: ``deletion`` or ``insertion``.

    Returns:
        ``mean``, ``lo``, ``hi`` (NaN bounds when too short), ``beats``, ``interval`` and ``reason``.

    Examples:
        >>> row = difference_row(np.full(40, 0.25), "deletion")
        >>> row["mean"], row["lo"], row["hi"], row["beats"]
        (0.25, 0.25, 0.25, True)
        >>> difference_row(np.full(40, 0.25), "insertion")["beats"]  # insertion wants a smaller area
        False
        >>> print(difference_row(np.array([1.0, 2.0]), "deletion")["beats"])
        None
    """
    iv = mean_interval(np.asarray(per_frame, np.float64))
    if not (math.isfinite(iv.lo) and math.isfinite(iv.hi)):
        beats = None
    else:
        beats = bool(iv.lo > 0) if curve == "deletion" else bool(iv.hi < 0)
    return {"mean": iv.estimate, "lo": iv.lo, "hi": iv.hi, "beats": beats, "interval": iv.method,
            "reason": iv.reason}


def summary(curves: Curves, infidelity: np.ndarray, sensitivity: np.ndarray) -> dict:
    """Mean areas per imputation, curve and order, the map's minus each control's, mean curves, captum's means.

    Args:
        curves: the curves of N frames (``explain.faithfulness_curves.faithfulness_curves``).
        infidelity: captum's infidelity per frame, shape (N,).
        sensitivity: captum's sensitivity_max per frame, shape (N,).

    Returns:
        ``auc`` [imputation][curve][order][quantity]: the mean area; ``map_minus`` [imputation][curve][control]
        [quantity]: ``difference_row``; ``mean_curves`` likewise, the mean curve as a list; ``captum``: the
        metrics' means and medians.

    Examples:
        >>> values = {q: np.zeros((1, 2, 2, 12, 2)) for q in QUANTITIES}  # 1 imputation, 2 curves, 2 orders
        >>> values["target_change"][0, 0, 0, :, 1] = 1.0  # deleting by the map moves the target at once
        >>> said = summary(Curves(np.array([0.0, 1.0]), ("mean",), ("map", "random"), values), np.zeros(12),
        ...                np.zeros(12))
        >>> said["auc"]["mean"]["deletion"]["map"]["target_change"], said["auc"]["mean"]["deletion"]["random"]
        (0.5, {'target_change': 0.0, 't_error_m': 0.0, 'r_error_deg': 0.0})
        >>> said["map_minus"]["mean"]["deletion"]["random"]["target_change"]["beats"]
        True
    """
    aucs = curves.aucs()
    out: dict = {"auc": {}, "map_minus": {}, "mean_curves": {}}
    for i, imputation in enumerate(curves.imputations):
        for d in ("auc", "map_minus", "mean_curves"):
            out[d][imputation] = {}
        for c, curve in enumerate(CURVES):
            out["auc"][imputation][curve] = {name: {q: float(nan_mean(aucs[q][i, c, o])) for q in QUANTITIES}
                                             for o, name in enumerate(curves.orders)}
            out["mean_curves"][imputation][curve] = {
                name: {q: nan_mean(curves.values[q][i, c, o], axis=0).tolist() for q in QUANTITIES}
                for o, name in enumerate(curves.orders)}
            if "map" in curves.orders:
                m = curves.orders.index("map")
                out["map_minus"][imputation][curve] = {
                    name: {q: difference_row(aucs[q][i, c, m] - aucs[q][i, c, o], curve) for q in QUANTITIES}
                    for o, name in enumerate(curves.orders) if name != "map"}
    out["captum"] = {"infidelity": {"mean": float(nan_mean(infidelity)), "median": nan_median(infidelity)},
                     "sensitivity_max": {"mean": float(nan_mean(sensitivity)), "median": nan_median(sensitivity)}}
    return out


def mean_curves(curves: Curves) -> np.ndarray:
    """(imputations, curves, orders, quantities, steps + 1): the curves averaged over frames, for ``curves_figure``."""
    return np.stack([nan_mean(curves.values[q], axis=3) for q in QUANTITIES], axis=3)
