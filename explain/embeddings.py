"""t-SNE and UMAP of a split's features, and whether feature distance follows place (docs/design.md §7).

For each run: the features of every frame of a split (the cached forward
pass, ``explain.cache``), mapped to 2-D by t-SNE (scikit-learn) and UMAP
(umap-learn), coloured by the place along the route and by sequence. With
the numbers a reviewer asked for, per run, side by side:

- retrieval error: for each frame, the training frame with the nearest
  feature (L2); the position (m) and rotation (deg) distance between the
  two frames' true poses, against the model's own regression error. For
  ``--split train`` a frame is matched to the other training sequences only
  (its own sequence would hand it its neighbour in time);
- trustworthiness (``sklearn.manifold.trustworthiness``) of the features as
  an embedding of the true positions (are feature-space neighbours spatial
  neighbours) and of each 2-D map as an embedding of the features (is the
  picture faithful). The first counts a frame's neighbours in time, which are
  near in place and look alike: so beside it the same with neighbours from
  other sequences only (``explain.embedding_metrics.trust`` with groups; a
  split of one sequence is cut into blocks of consecutive frames), the share
  of a frame's k feature neighbours that are of its own sequence, and both
  scores of a control "feature" holding only each frame's place along its
  own sequence (no image in it);
- Spearman correlation of pairwise feature distance with pairwise position
  distance (every pair, or a fixed sample of pairs for large splits).

Place along the route: the arc length (m) of the nearest point on the
reference path, the ground truth of the run's first training sequence
(closed into a loop when its ends are near each other), so one colour is one
place in every sequence whatever frame a sequence starts at; a closed loop is
drawn with a cyclic colour map.

Embeddings and metrics are cached under ``RUN/explain/<digest>/embeddings/``.

    python -m explain.embeddings                      # the demo's two runs, test split
    python -m explain.embeddings --run runs/demo/atloc --split train --method tsne
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from tqdm import tqdm

from atloc.command import Command, add_out_argument, add_progress_argument, add_run_arguments
from atloc.fileio import atomic_path, write_json_atomic
from atloc.plots import top_view_axes
from explain.cache import open_runs, run_labels
from explain.embedding_maps import METHOD_NAMES, METHODS, analyse_run, check_methods
from explain.split_features import check_feature, check_split

log = logging.getLogger(__name__)

#: Rows of the side-by-side table: metric key -> what it says.
METRIC_ROWS = {
    "frames": "frames",
    "regression_t_median_m": "regression position error, median (m)",
    "regression_t_mean_m": "regression position error, mean (m)",
    "retrieval_t_median_m": "retrieval position error, median (m)",
    "retrieval_t_mean_m": "retrieval position error, mean (m)",
    "regression_r_median_deg": "regression rotation error, median (deg)",
    "regression_r_mean_deg": "regression rotation error, mean (deg)",
    "retrieval_r_median_deg": "retrieval rotation error, median (deg)",
    "retrieval_r_mean_deg": "retrieval rotation error, mean (deg)",
    "trust_features_positions": "trustworthiness of features vs positions",
    "trust_features_positions_other_sequences": "trustworthiness of features vs positions, neighbours from other "
                                                "sequences only",
    "trust_control_positions": "control: trustworthiness of place along the sequence (no image) vs positions",
    "trust_control_positions_other_sequences": "control: the same, neighbours from other sequences only",
    "own_sequence_neighbour_share": "share of a frame's feature neighbours from its own sequence",
    "trust_map_tsne": "trustworthiness of t-SNE map vs features",
    "trust_map_umap": "trustworthiness of UMAP map vs features",
    "spearman_rho": "Spearman rho, feature vs position distance",
}


def metrics_table(metrics: dict[str, dict]) -> pd.DataFrame:
    """The numbers side by side: one row per metric, one column per run (label -> ``RunEmbeddings.metrics``)."""
    rows = {}
    for key, text in METRIC_ROWS.items():
        if not any(key in m for m in metrics.values()):
            continue
        first = next(iter(metrics.values()))
        if key.endswith("_other_sequences") and "trust_other_n_neighbors" in first:
            text += f" (k={first['trust_other_n_neighbors']})"
        elif key.startswith("trust_") or key == "own_sequence_neighbour_share":
            text += f" (k={first['trust_n_neighbors']})"
        if key == "spearman_rho":
            text += f" ({next(iter(metrics.values()))['spearman_pairs']:,} pairs)"
        rows[text] = {label: m.get(key, np.nan) for label, m in metrics.items()}
    frame = pd.DataFrame.from_dict(rows, orient="index")
    frame.index.name = "metric"
    return frame


def format_table(frame: pd.DataFrame) -> str:
    """The side-by-side table as text (integers plain, other numbers to 3 decimals)."""
    shown = frame.map(lambda v: f"{v:,.0f}" if float(v).is_integer() and abs(v) >= 10 else f"{v:.3f}")
    return shown.to_string()


# ---------------------------------------------------------------- the figure


def shifted(name: str, origin: float) -> str:
    """``easting (m)`` with an origin of 619900 -> ``easting - 619900 (m)``."""
    if origin == 0:
        return name
    base, _, unit = name.partition(" (")
    return f"{base} - {origin:.0f}" + (f" ({unit}" if unit else "")


def summary(info: dict) -> str:
    """A run's numbers in one title line (empty without them)."""
    if "retrieval_t_median_m" not in info:
        return ""
    # short lines: the title sits over the narrow route panel
    return (f"median error: retrieval {info['retrieval_t_median_m']:.2f} m, regression "
            f"{info['regression_t_median_m']:.2f} m\nSpearman {info['spearman_rho']:.2f}, trustworthiness vs place "
            f"{info['trust_features_positions']:.2f}"
            + (f",\nwith neighbours from other sequences only {info['trust_features_positions_other_sequences']:.2f}"
               if "trust_features_positions_other_sequences" in info else ""))


def embedding_figure(table: pd.DataFrame, metrics: dict[str, dict] | None = None,
                     methods: list[str] | tuple[str, ...] | None = None, kind: str = "robotcar") -> Figure:
    """Per run a row: the route (the colour key), then per method the map by route position and by sequence.

    ``table``: rows as ``RunEmbeddings.table`` (columns run, sequence, x, y, z,
    route_position_m, ``<method>_x``, ``<method>_y``), one or more runs;
    ``metrics``: label -> ``RunEmbeddings.metrics`` for titles and the route
    length (a closed route is coloured with a cyclic map). Pure: no pyplot.
    """
    metrics = metrics or {}
    runs = list(dict.fromkeys(table["run"]))
    methods = [m for m in (methods or METHODS) if f"{m}_x" in table.columns]
    sequences = list(dict.fromkeys(table["sequence"]))
    seq_colour = {s: f"C{i % 10}" for i, s in enumerate(sequences)}
    ncols = 1 + 2 * len(methods)
    fig = Figure(figsize=(3.3 * ncols, 3.5 * len(runs) + 0.6), dpi=110, layout="constrained")
    axes = np.atleast_2d(fig.subplots(len(runs), ncols, squeeze=False))
    for row, label in enumerate(runs):
        rows = table[table["run"] == label]
        info = metrics.get(label, {})
        closed = bool(info.get("route_closed", False))
        period = float(info.get("route_length_m") or rows["route_position_m"].max() or 1.0)
        norm, cmap = Normalize(0.0, period), ("hsv" if closed else "viridis")
        pos = rows[["x", "y", "z"]].to_numpy()
        ax_x, ax_y, name_x, name_y = top_view_axes(kind, pos)
        origin = np.floor(pos.min(axis=0) / 100.0) * 100.0  # UTM metres are unreadable as tick labels

        ax = axes[row, 0]
        dots = ax.scatter(pos[:, ax_x] - origin[ax_x], pos[:, ax_y] - origin[ax_y], c=rows["route_position_m"],
                          cmap=cmap, norm=norm, s=5, linewidths=0)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel(shifted(name_x, origin[ax_x]), fontsize=8)
        ax.set_ylabel(shifted(name_y, origin[ax_y]), fontsize=8)
        ax.tick_params(labelsize=6)
        ax.set_title(f"{label}\n{summary(info)}" if summary(info) else f"{label}\nroute", fontsize=9)
        bar = fig.colorbar(dots, ax=ax, shrink=0.8, pad=0.01)
        bar.set_label("route position (m)" + (", loop" if closed else ""), fontsize=7)
        bar.ax.tick_params(labelsize=6)

        for j, m in enumerate(methods):
            xy = rows[[f"{m}_x", f"{m}_y"]].to_numpy()
            score = info.get(f"trust_map_{m}")
            scored = f" (trustworthiness {score:.2f})" if score is not None else ""
            ax = axes[row, 1 + 2 * j]
            ax.scatter(xy[:, 0], xy[:, 1], c=rows["route_position_m"], cmap=cmap, norm=norm, s=5, linewidths=0)
            ax.set_title(f"{METHOD_NAMES[m]}{scored}\nby route position", fontsize=9)
            ax = axes[row, 2 + 2 * j]
            for s in dict.fromkeys(rows["sequence"]):
                pick = (rows["sequence"] == s).to_numpy()
                ax.scatter(xy[pick, 0], xy[pick, 1], color=seq_colour[s], s=5, linewidths=0, label=s)
            ax.set_title(f"{METHOD_NAMES[m]}\nby sequence", fontsize=9)
            if j == 0:
                ax.legend(fontsize=6, markerscale=2.5, loc="best", framealpha=0.7, handletextpad=0.2)
        for ax in axes[row, 1:]:
            ax.set_xticks([])
            ax.set_yticks([])
    if metrics:
        first = next(iter(metrics.values()))
        fig.suptitle(f"{first.get('feature', '')} features, {first.get('split', '')} split: where each frame "
                     f"lies on the route (left, the colour key) and where its feature lies in the map", fontsize=10)
    return fig


# ---------------------------------------------------------------- CLI


def output_paths(out: Path, split: str, feature: str) -> dict[str, Path]:
    stem = f"{split}-{feature}"
    return {"figure": out / f"embeddings-{stem}.png", "table": out / f"embeddings-{stem}.csv",
            "metrics": out / f"metrics-{stem}.json", "metrics_table": out / f"metrics-{stem}.csv"}


def main(runs: list[Path] | None = None, split: str = "test", method: list[str] | tuple[str, ...] = METHODS,
         feature: str = "attended", checkpoint: str = "auto", root: Path | None = None, out: Path | None = None,
         overwrite: bool = False, seed: int = 0, progress: bool = True) -> dict[str, Path]:
    """Maps and numbers of ``split`` for each run, side by side; returns the files written.

    Args:
        runs: run directories (default: the demo's ``runs/demo/atloc`` and ``runs/demo/atloc-basic``).
        split: ``test`` or ``train``.
        method: ``tsne`` and/or ``umap``.
        feature: ``attended`` (what the pose heads see) or ``encoder``.
        checkpoint: ``auto``, ``best``, ``last`` or a checkpoint file, for every run.
        root: the dataset's new place, if it has moved.
        out: folder of the PNG, CSV and JSON (default: the first run's ``explain/embeddings``).
        overwrite: recompute the cached maps and numbers (not the forward pass: ``explain.cache --overwrite``).
        seed: seed of t-SNE and UMAP.
        progress: progress bars.
    """
    methods = check_methods(method)
    check_split(split)
    check_feature(feature)
    opened = open_runs(list(runs) if runs else None, checkpoint, root)
    labels = run_labels(opened)
    results = [analyse_run(r, label, split, methods, feature, seed, overwrite, progress)
               for r, label in tqdm(list(zip(opened, labels)), desc="embeddings", unit="run", disable=not progress,
                                    leave=False)]
    table = pd.concat([r.table for r in results], ignore_index=True)
    metrics = {r.label: r.metrics for r in results}
    side = metrics_table(metrics)
    print(f"{split} split, {feature} features; retrieval = pose of the training frame with the nearest feature"
          + (" in another sequence" if split == "train" else ""))
    print(format_table(side))
    groups = next(iter(metrics.values()))["trust_groups"]
    print(f"trustworthiness: the k nearest of each frame; 'other sequences only': its candidate neighbours, in both "
          f"spaces, are the frames of the other groups (groups: {groups}); control: each frame's place along its "
          f"own sequence, no image in it")

    out = Path(out) if out is not None else opened[0].dir.path / "explain" / "embeddings"
    paths = output_paths(out, split, feature)
    fig = embedding_figure(table, metrics, methods, opened[0].kind)
    with atomic_path(paths["figure"]) as tmp:
        fig.savefig(tmp)
    with atomic_path(paths["table"]) as tmp:
        table.to_csv(tmp, index=False)
    with atomic_path(paths["metrics_table"]) as tmp:
        side.to_csv(tmp)
    write_json_atomic(paths["metrics"], {"split": split, "feature": feature, "methods": methods, "seed": seed,
                                         "runs": metrics})
    for what, path in paths.items():
        print(f"{what}: {path}")
    return paths


def add_flags(parser: argparse.ArgumentParser) -> None:
    """The command's flags, one to one with ``main``'s parameters."""
    add_run_arguments(parser, many=True)
    parser.add_argument("--split", default="test", help="test or train")
    parser.add_argument("--method", nargs="+", default=list(METHODS), help="tsne and/or umap (default both)")
    parser.add_argument("--feature", default="attended", help="attended or encoder")
    add_out_argument(parser, "RUN/explain/embeddings")
    parser.add_argument("--overwrite", action="store_true", help="recompute the cached maps and numbers")
    parser.add_argument("--seed", type=int, default=0, help="seed of t-SNE and UMAP")
    add_progress_argument(parser)

COMMAND = Command(main, add_flags)


if __name__ == "__main__":
    COMMAND.run_as_main()
