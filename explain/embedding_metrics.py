"""Whether one set of points keeps the neighbourhoods of another: trustworthiness and distance correlation.

The numbers ``explain.embeddings`` reports beside its maps, over row-aligned
sets of points (N frames):

- trustworthiness (``sklearn.manifold.trustworthiness``) of ``embedded``
  (N, d) as a picture of ``original`` (N, D): 1 when the k nearest of each
  point in ``embedded`` are among its k nearest in ``original`` (the features
  as a picture of the true positions; a 2-D map as a picture of the features);
- Spearman correlation of pairwise feature distance with pairwise position
  distance, over every pair or a fixed sample of pairs for large N.

    trust(positions, features)                 # float in [0, 1]
    rho, pairs = distance_correlation(features, positions)
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.distance import pdist
from scipy.stats import spearmanr
from sklearn.manifold import trustworthiness

from atloc.errors import AtLocError

#: Neighbourhood size of both trustworthiness scores (lowered for tiny splits: it must stay below N / 2).
TRUST_NEIGHBORS = 10
#: Pairs for the Spearman correlation: all of them up to this many, else a fixed sample of this many.
MAX_PAIRS = 500_000
#: Seed of that sample (fixed: the correlation must not move with the t-SNE/UMAP seed).
PAIR_SEED = 0


def trust_neighbors(n: int, wanted: int = TRUST_NEIGHBORS) -> int:
    """The neighbourhood size used for N points: ``wanted``, lowered to stay below N / 2 (sklearn's bound)."""
    k = min(wanted, (n - 1) // 2)
    if k < 1:
        raise AtLocError(f"trustworthiness needs at least 3 frames, got {n}")
    return k


def trust(original: np.ndarray, embedded: np.ndarray, n_neighbors: int = TRUST_NEIGHBORS) -> float:
    """Trustworthiness of ``embedded`` (N, d) as a picture of ``original`` (N, D): 1 when its k nearest are true."""
    return float(trustworthiness(np.asarray(original, np.float64), np.asarray(embedded, np.float64),
                                 n_neighbors=trust_neighbors(len(original), n_neighbors)))


def pair_sample(n: int, max_pairs: int = MAX_PAIRS, seed: int = PAIR_SEED) -> tuple[np.ndarray, np.ndarray] | None:
    """None when all n (n - 1) / 2 pairs fit in ``max_pairs``, else a fixed sample (i (P,), j (P,)), i != j."""
    if n * (n - 1) // 2 <= max_pairs:
        return None
    rng = np.random.default_rng(seed)
    i = rng.integers(0, n, size=max_pairs)
    j = rng.integers(0, n - 1, size=max_pairs)
    return i, j + (j >= i)


def pair_distances(x: np.ndarray, pairs: tuple[np.ndarray, np.ndarray] | None, chunk: int = 8192) -> np.ndarray:
    """L2 distance of the pairs of rows of x (N, D): all pairs in ``pdist`` order (pairs None), or (P,) given ones."""
    x = np.asarray(x, dtype=np.float64)
    if pairs is None:
        return pdist(x)
    i, j = pairs
    return np.concatenate([np.linalg.norm(x[i[lo:lo + chunk]] - x[j[lo:lo + chunk]], axis=1)
                           for lo in range(0, len(i), chunk)])


def distance_correlation(features: np.ndarray, positions: np.ndarray, max_pairs: int = MAX_PAIRS,
                         seed: int = PAIR_SEED) -> tuple[float, int]:
    """Spearman rho of feature distance with position distance over the same pairs of frames, and the pair count.

    (N, D), (N, 3) -> (rho, pairs): every pair up to ``max_pairs``, else a fixed sample of that many.
    """
    pairs = pair_sample(len(features), max_pairs, seed)
    d_feature = pair_distances(features, pairs)
    d_position = pair_distances(positions, pairs)
    if len(d_feature) < 2:
        raise AtLocError(f"Spearman correlation needs at least 3 frames, got {len(features)}")
    return float(spearmanr(d_feature, d_position).statistic), len(d_feature)
