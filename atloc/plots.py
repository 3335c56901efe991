"""Plots saved next to the numbers they show (matplotlib, no display needed).

The figures are ``matplotlib.figure.Figure`` objects drawn by the Agg canvas
``savefig`` gives them, not pyplot's: no global figure registry to close, no
GUI backend chosen. matplotlib is imported where a figure is drawn, so this
module is light to import (``atloc eval`` hands ``plot_trajectory`` to its side
process by reference, ``atloc.side_executor``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from atloc.data.formats import dataset_format
from atloc.fileio import atomic_path


def top_view_axes(kind: str, positions: np.ndarray) -> tuple[int, int, str, str]:
    """Which two position axes to plot, as a right-handed top view, with their labels.

    The format's own where it has one (``DisplayFrame.top_view``: RobotCar positions are (northing, easting,
    altitude), plotted east right, north up). Others (7-Scenes, Cambridge Landmarks) have no fixed up axis:
    plot the two axes the ground-truth path spreads over most, in increasing index order.
    """
    fixed = dataset_format(kind).display.top_view
    if fixed is not None:
        return fixed
    spread = positions.std(axis=0)
    a, b = sorted(np.argsort(spread)[-2:])
    names = "xyz"
    return int(a), int(b), f"{names[a]} (m)", f"{names[b]} (m)"


def plot_trajectory(path: Path, t_true: np.ndarray, t_pred: np.ndarray, kind: str, title: str) -> Path:
    """Ground truth black, prediction red, start marked; axes in metres. (N, 3) x2 -> the PNG path."""
    from matplotlib.figure import Figure

    ax_x, ax_y, label_x, label_y = top_view_axes(kind, t_true)
    fig = Figure(figsize=(6, 6), dpi=110)
    ax = fig.subplots()
    ax.plot(t_true[:, ax_x], t_true[:, ax_y], "k-", lw=1.5, label="ground truth")
    ax.plot(t_pred[:, ax_x], t_pred[:, ax_y], "r.", ms=3, alpha=0.7, label="prediction")
    ax.plot(t_true[0, ax_x], t_true[0, ax_y], "g^", ms=10, label="start")
    ax.set_xlabel(label_x)
    ax.set_ylabel(label_y)
    ax.set_title(title)
    ax.set_aspect("equal", adjustable="datalim")
    ax.ticklabel_format(useOffset=False, style="plain")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp)
    return Path(path)
