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
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from sklearn.manifold import TSNE
from tqdm import tqdm

from atloc.command import Command, add_out_argument, add_progress_argument, add_run_arguments
from atloc.errors import AtLocError
from atloc.fileio import atomic_path, write_json_atomic
from atloc.plots import top_view_axes
from atloc.runs import Run
from explain.cache import cached, open_runs, run_labels
from explain.cache_key import result_key
from explain.embedding_metrics import (MAX_PAIRS, PAIR_SEED, TRUST_NEIGHBORS, distance_correlation,
                                      group_trust_neighbors, neighbour_groups, own_group_share, sequence_fraction,
                                      trust, trust_neighbors)
from explain.split_features import SplitFeatures, check_feature, check_split, split_features
from explain.knn import retrieval_errors
from explain.route import is_loop, route_length, route_position

log = logging.getLogger(__name__)

METHODS = ("tsne", "umap")
METHOD_NAMES = {"tsne": "t-SNE", "umap": "UMAP"}
TSNE_PERPLEXITY = 30.0
UMAP_NEIGHBORS = 15
#: umap-learn's 0.5 pipeline, named so that 0.6's change of default neither warns nor moves the maps.
UMAP_PARAMS = {"min_dist": 0.1, "compatibility_layout": True}
#: Fewest frames a map is made of (t-SNE needs perplexity < N; trustworthiness k < N / 2).
MIN_FRAMES = 5


# ---------------------------------------------------------------- checks


def check_methods(methods: list[str] | tuple[str, ...] | str) -> list[str]:
    """The methods asked for, in order, without repeats; a one-line error names those there are."""
    methods = [methods] if isinstance(methods, str) else list(methods)
    if not methods:
        raise AtLocError(f"no method given; methods: {', '.join(METHODS)}")
    for m in methods:
        if m not in METHODS:
            raise AtLocError(f"method {m!r} does not exist; methods: {', '.join(METHODS)}")
    return list(dict.fromkeys(methods))


# ---------------------------------------------------------------- the maps


def tsne_perplexity(n: int, wanted: float = TSNE_PERPLEXITY) -> float:
    """t-SNE's perplexity for N points: ``wanted``, lowered to (N - 1) / 3 for small N (it must stay below N)."""
    return float(min(wanted, max(1.0, (n - 1) / 3)))


def embed(features: np.ndarray, method: str, seed: int = 0) -> tuple[np.ndarray, dict]:
    """A 2-D map of features (N, D) -> ((N, 2) float64, the parameters used). umap-learn is imported only here."""
    check_methods([method])
    n = len(features)
    if n < MIN_FRAMES:
        raise AtLocError(f"{METHOD_NAMES[method]} needs at least {MIN_FRAMES} frames, got {n}")
    x = np.asarray(features, dtype=np.float32)
    if method == "tsne":
        perplexity = tsne_perplexity(n)
        if perplexity < TSNE_PERPLEXITY:
            log.info("t-SNE: %d frames, perplexity lowered from %g to %.3g", n, TSNE_PERPLEXITY, perplexity)
        params = {"perplexity": perplexity, "init": "pca", "learning_rate": "auto", "max_iter": 1000}
        coords = TSNE(n_components=2, random_state=seed, **params).fit_transform(x)
    else:
        import umap  # slow first import (numba); only when asked for

        n_neighbors = min(UMAP_NEIGHBORS, n - 1)
        if n_neighbors < UMAP_NEIGHBORS:
            log.info("UMAP: %d frames, n_neighbors lowered from %d to %d", n, UMAP_NEIGHBORS, n_neighbors)
        params = {"n_neighbors": n_neighbors, **UMAP_PARAMS}
        coords = umap.UMAP(n_components=2, random_state=seed, n_jobs=1, **params).fit_transform(x)
    return np.asarray(coords, dtype=np.float64), params


def cache_dir(run: Run) -> Path:
    """``RUN/explain/<checkpoint digest>/embeddings``: where a run's embeddings and metrics are cached."""
    return run.dir.path / "explain" / run.digest / "embeddings"


def embedding_key(data: SplitFeatures, method: str, seed: int) -> dict:
    """What a cached map was computed from (a file whose key differs is recomputed; ``explain.cache_key``)."""
    return result_key("embedding", split=data.split, feature=data.feature, method=method, seed=int(seed),
                      perplexity=TSNE_PERPLEXITY, umap_neighbors=UMAP_NEIGHBORS, umap=UMAP_PARAMS,
                      trust_neighbors=TRUST_NEIGHBORS, sequences=data.key())


def embedding_path(data: SplitFeatures, method: str, seed: int) -> Path:
    return cache_dir(data.run) / f"{data.split}-{data.feature}-{method}-seed{seed}.npz"


def embedding(data: SplitFeatures, method: str, seed: int = 0, overwrite: bool = False) -> dict[str, np.ndarray]:
    """The cached map of a split: ``coords`` (N, 2) and ``trust`` () of the map as a picture of the features."""
    def compute() -> dict[str, np.ndarray]:
        log.info("%s: %s of %d %s features (%s split)", data.run.dir.path, METHOD_NAMES[method], len(data),
                 data.feature, data.split)
        coords, _ = embed(data.features, method, seed)
        return {"coords": coords, "trust": np.array(trust(data.features, coords))}

    return cached(embedding_path(data, method, seed), embedding_key(data, method, seed), compute, overwrite)


def metrics_key(data: SplitFeatures, reference: SplitFeatures) -> dict:
    return result_key("embedding-metrics", split=data.split, feature=data.feature, trust_neighbors=TRUST_NEIGHBORS,
                      max_pairs=MAX_PAIRS, pair_seed=PAIR_SEED, sequences=data.key(), reference=reference.key())


def metrics_path(data: SplitFeatures) -> Path:
    return cache_dir(data.run) / f"{data.split}-{data.feature}-metrics.npz"


def split_metrics(data: SplitFeatures, reference: SplitFeatures, overwrite: bool = False) -> dict[str, np.ndarray]:
    """The cached numbers of a split against the training split ``reference``.

    ``nn_index`` (N,) into the reference, ``nn_t_error_m`` / ``nn_r_error_deg`` (N,),
    ``trust_features`` () of the features as a picture of the positions, ``trust_features_other`` () the same
    with neighbours from other groups only (``neighbour_groups``), ``trust_control`` / ``trust_control_other`` ()
    both for the control of each frame's place along its group (``sequence_fraction``), ``trust_other_k`` () the
    k of the two "other" scores, ``own_group_share`` () of the features' k nearest,
    ``spearman_rho`` (), ``spearman_pairs`` ().
    """
    def compute() -> dict[str, np.ndarray]:
        log.info("%s: retrieval, trustworthiness and distance correlation of %d frames", data.run.dir.path,
                 len(data))
        same = data.split == reference.split
        index, t_err, r_err = retrieval_errors(
            data.features, reference.features, data.t_true, data.q_true, reference.t_true, reference.q_true,
            data.sequence if same else None, reference.sequence if same else None)
        rho, pairs = distance_correlation(data.features, data.t_true)
        groups, _ = neighbour_groups(data.sequence, data.frame)
        control = sequence_fraction(groups, data.frame)  # time within the lap, no image: what time alone scores
        return {"nn_index": index, "nn_t_error_m": t_err, "nn_r_error_deg": r_err,
                "trust_features": np.array(trust(data.t_true, data.features)),
                "trust_features_other": np.array(trust(data.t_true, data.features, groups=groups)),
                "trust_control": np.array(trust(data.t_true, control)),
                "trust_control_other": np.array(trust(data.t_true, control, groups=groups)),
                "trust_other_k": np.array(group_trust_neighbors(groups)),
                "own_group_share": np.array(own_group_share(data.features, groups)),
                "spearman_rho": np.array(rho), "spearman_pairs": np.array(pairs)}

    return cached(metrics_path(data), metrics_key(data, reference), compute, overwrite)


# ---------------------------------------------------------------- one run


@dataclass
class RunEmbeddings:
    """What one run contributes: the per-frame table (N rows) and its summary numbers."""

    label: str
    table: pd.DataFrame
    metrics: dict


def analyse_run(run: Run, label: str, split: str = "test", methods: list[str] | tuple[str, ...] = METHODS,
                feature: str = "attended", seed: int = 0, overwrite: bool = False, progress: bool = False
                ) -> RunEmbeddings:
    """Maps, route positions and numbers of one run's split, all from caches (computed on first use)."""
    methods = check_methods(methods)
    data = split_features(run, split, feature, progress)
    reference = data if split == "train" else split_features(run, "train", feature, progress)
    path = reference.t_true[reference.sequence == 0]
    closed = is_loop(path)
    arc, offset = route_position(data.t_true, path, closed)
    numbers = split_metrics(data, reference, overwrite)
    maps = {m: embedding(data, m, seed, overwrite) for m in methods}

    table = pd.DataFrame({
        "run": label, "sequence": [data.labels[i] for i in data.sequence], "frame": data.frame,
        "frame_id": data.frame_ids, "x": data.t_true[:, 0], "y": data.t_true[:, 1], "z": data.t_true[:, 2],
        "route_position_m": arc, "route_offset_m": offset, "t_error_m": data.t_error_m,
        "r_error_deg": data.r_error_deg, "nn_t_error_m": numbers["nn_t_error_m"],
        "nn_r_error_deg": numbers["nn_r_error_deg"]})
    for m, found in maps.items():
        table[f"{m}_x"], table[f"{m}_y"] = found["coords"][:, 0], found["coords"][:, 1]

    k = trust_neighbors(len(data))
    metrics = {
        "run": str(run.dir.path), "model": run.model_name, "checkpoint": run.checkpoint_path.name,
        "digest": run.digest, "split": split, "feature": feature, "frames": len(data),
        "reference_frames": len(reference),
        "regression_t_median_m": float(np.median(data.t_error_m)),
        "regression_t_mean_m": float(np.mean(data.t_error_m)),
        "regression_r_median_deg": float(np.median(data.r_error_deg)),
        "regression_r_mean_deg": float(np.mean(data.r_error_deg)),
        "retrieval_t_median_m": float(np.median(numbers["nn_t_error_m"])),
        "retrieval_t_mean_m": float(np.mean(numbers["nn_t_error_m"])),
        "retrieval_r_median_deg": float(np.median(numbers["nn_r_error_deg"])),
        "retrieval_r_mean_deg": float(np.mean(numbers["nn_r_error_deg"])),
        "trust_n_neighbors": k, "trust_features_positions": float(numbers["trust_features"]),
        "trust_features_positions_other_sequences": float(numbers["trust_features_other"]),
        "trust_control_positions": float(numbers["trust_control"]),
        "trust_control_positions_other_sequences": float(numbers["trust_control_other"]),
        "trust_other_n_neighbors": int(numbers["trust_other_k"]),
        "own_sequence_neighbour_share": float(numbers["own_group_share"]),
        "trust_groups": neighbour_groups(data.sequence, data.frame)[1],
        "trust_control": "each frame's place along its own sequence (its block, for a split of one sequence): 0 at "
                         "its first frame, 1 at its last, no image: what neighbours in time alone score",
        **{f"trust_map_{m}": float(found["trust"]) for m, found in maps.items()},
        "spearman_rho": float(numbers["spearman_rho"]), "spearman_pairs": int(numbers["spearman_pairs"]),
        "route_length_m": route_length(path, closed), "route_closed": closed,
        "route_reference": reference.refs[0].label,
        "retrieval_from": "other training sequences" if split == "train" else "training split",
        "seed": int(seed)}
    return RunEmbeddings(label, table, metrics)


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
