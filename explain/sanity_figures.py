"""The sanity checks' figures: Adebayo et al.'s similarity-against-randomisation plot, and a grid of example maps.

Pure functions: plain data in (``explain.sanity_verdict.summarise``'s summary, the maps of ``explain.controls``),
a new matplotlib ``Figure`` or a uint8 RGB image out, so the command line saves what the app shows.
"""

from __future__ import annotations

import cv2
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from explain.controls import Maps
from explain.randomise import DEFAULT_MODES, MODES
from explain.render import Display, render_saliency
from explain.sanity_verdict import VERDICT_MEASURE


def sanity_figure(summary: dict, stages: list[str], title: str = "") -> Figure:
    """Adebayo et al.'s figure: similarity to the trained map against the stages randomised (left: cascading,
    right, when made: one stage alone), each measure with its interval, and the references as horizontal lines."""
    rows = pd.DataFrame(summary["similarities"])
    modes = [m for m in MODES if (rows["mode"] == m).any()] or list(DEFAULT_MODES)
    fig = Figure(figsize=(6 * len(modes), 4.4), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(modes), sharey=True))
    measures = list(dict.fromkeys(rows["measure"]))
    for ax, mode in zip(axes, modes):
        part = rows[rows["mode"] == mode]
        for k, measure in enumerate(measures):
            m = part[part["measure"] == measure].sort_values("depth")
            if not len(m):
                continue
            x = m["depth"].to_numpy()
            mid = m["mean"].to_numpy(np.float64)
            err = np.abs(np.vstack([mid - m["lo"].to_numpy(np.float64), m["hi"].to_numpy(np.float64) - mid]))
            ax.errorbar(x, mid, yerr=np.nan_to_num(err), marker="o", capsize=3, color=f"C{k}", label=measure)
        for ref, style in (("seed", "--"), ("input", ":"), ("permuted", "-.")):
            m = rows[(rows["comparison"] == ref) & (rows["measure"] == VERDICT_MEASURE)]
            if len(m):
                ax.axhline(float(m["mean"].iloc[0]), color="k", ls=style, lw=1,
                           label=f"{m['label'].iloc[0]} ({VERDICT_MEASURE})")
        ax.axhline(0, color="grey", lw=0.5)
        ticks = np.arange(1, len(stages) + 1)
        ax.set_xticks(ticks, [("+" if mode == "cascade" and i else "") + s for i, s in enumerate(stages)],
                      rotation=30)
        ax.set_xlabel("stages randomised, from the output down" if mode == "cascade" else "stage randomised alone")
        ax.set_title("cascading randomisation" if mode == "cascade" else "independent randomisation")
    axes[0].set_ylabel("similarity to the trained model's map")
    axes[-1].legend(fontsize=7, loc="upper right")
    fig.suptitle(f"{title}: {summary['verdict']}" if title else summary["verdict"])
    return fig


def example_maps(images: np.ndarray, maps: dict[str, Maps], columns: list[tuple[str, str]], picks: list[int],
                 display: Display = Display(size=128)) -> np.ndarray:
    """A grid of drawn maps: a row per picked frame (positions in ``images``), a column per (variant, title).

    images (N, S, S, 3) uint8; returns one uint8 RGB image with the titles written above the columns.
    """
    tile = display.size
    cells = []
    for i in picks:
        row = [cv2.resize(images[i], (tile, tile), interpolation=cv2.INTER_AREA)]
        row += [render_saliency(images[i:i + 1], maps[name].absolute[i:i + 1], display)[0] for name, _ in columns]
        cells.append(np.concatenate(row, axis=1))
    grid = np.concatenate(cells, axis=0)
    header = np.full((22, grid.shape[1], 3), 255, np.uint8)
    for k, text in enumerate(["crop"] + [t for _, t in columns]):
        cv2.putText(header, text[:18], (k * tile + 3, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (0, 0, 0), 1, cv2.LINE_AA)
    return np.concatenate([header, grid], axis=0)
