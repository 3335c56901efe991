"""The maps and numbers of ``explain.embeddings``, computed and cached: t-SNE or UMAP of a split's features,
and how well the features keep places apart (``explain.embedding_metrics``), per run.

``analyse_run`` gives a run's ``RunEmbeddings``: per frame its route position
and map coordinates, per run the numbers. Embeddings and metrics are cached
under ``RUN/explain/<digest>/embeddings/``, keyed by everything they depend on
(``explain.cache_key``).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from sklearn.manifold import TSNE

from atloc.errors import AtLocError
from atloc.runs import Run
from explain.cache import cached
from explain.cache_key import result_key
from explain.embedding_metrics import (MAX_PAIRS, PAIR_SEED, TRUST_NEIGHBORS, distance_correlation,
                                      group_trust_neighbors, neighbour_groups, own_group_share, sequence_fraction,
                                      trust, trust_neighbors)
from explain.split_features import SplitFeatures, split_features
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
