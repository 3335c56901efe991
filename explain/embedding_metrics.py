"""Whether one set of points keeps the neighbourhoods of another: trustworthiness and distance correlation.

The numbers ``explain.embeddings`` reports beside its maps, over row-aligned
sets of points (N frames):

- trustworthiness (``sklearn.manifold.trustworthiness``) of ``embedded``
  (N, d) as a picture of ``original`` (N, D): 1 when the k nearest of each
  point in ``embedded`` are among its k nearest in ``original`` (the features
  as a picture of the true positions; a 2-D map as a picture of the features);
- the same with each point's candidate neighbours, in both spaces, only the
  points of other groups (sequences, laps): ``trust(..., groups=...)``, our
  ``trustworthiness`` (sklearn has no way to leave neighbours out). Frames
  next to each other in time are near in place and look alike, so the plain
  score counts neighbours in time as neighbours in place; a "feature" that is
  only a frame's place along its own sequence (``sequence_fraction``, no image
  in it) scores high on it. Leaving out the frame's own sequence asks whether
  the features find the same place in another traversal;
- ``own_group_share``: the share of each point's k nearest (in ``embedded``)
  that are of its own group;
- Spearman correlation of pairwise feature distance with pairwise position
  distance, over every pair or a fixed sample of pairs for large N.

    trust(positions, features)                        # float in [0, 1]
    trust(positions, features, groups=sequence)       # neighbours from other sequences only
    rho, pairs = distance_correlation(features, positions)
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.distance import pdist
from scipy.stats import spearmanr
from sklearn.manifold import trustworthiness as sklearn_trustworthiness
from sklearn.metrics import pairwise_distances
from sklearn.neighbors import NearestNeighbors

from atloc.errors import AtLocError
from explain.knn import nearest_reference

#: Neighbourhood size of both trustworthiness scores (lowered for tiny splits: it must stay below N / 2).
TRUST_NEIGHBORS = 10
#: Pairs for the Spearman correlation: all of them up to this many, else a fixed sample of this many.
MAX_PAIRS = 500_000
#: Seed of that sample (fixed: the correlation must not move with the t-SNE/UMAP seed).
PAIR_SEED = 0


def trust_neighbors(n: int, wanted: int = TRUST_NEIGHBORS) -> int:
    """The neighbourhood size used for N points: ``wanted``, lowered to stay below N / 2 (sklearn's bound).

    Args:
        n: the number of points N.
        wanted: the neighbourhood size asked for.

    Returns:
        k (int, >= 1); raises AtLocError for fewer than 3 points.

    Examples:
        >>> trust_neighbors(100), trust_neighbors(5)
        (10, 2)
        >>> trust_neighbors(2)
        Traceback (most recent call last):
        ...
        atloc.errors.AtLocError: trustworthiness needs at least 3 frames, got 2
    """
    k = min(wanted, (n - 1) // 2)
    if k < 1:
        raise AtLocError(f"trustworthiness needs at least 3 frames, got {n}")
    return k


def candidate_counts(groups: np.ndarray | None, n: int) -> np.ndarray:
    """(N,) how many points each point may have as a neighbour: the N - 1 others, or those of other groups.

    Args:
        groups: each point's group, shape (N,), or None for no groups.
        n: the number of points N.

    Returns:
        the candidates of each point, shape (N,) int64.

    Examples:
        >>> candidate_counts(None, 4).tolist(), candidate_counts(np.array([0, 0, 1, 1, 1]), 5).tolist()
        ([3, 3, 3, 3], [3, 3, 2, 2, 2])
    """
    if groups is None:
        return np.full(n, n - 1, np.int64)
    groups = np.asarray(groups)
    _, inverse, counts = np.unique(groups, return_inverse=True, return_counts=True)
    return n - counts[inverse.reshape(-1)]


def group_trust_neighbors(groups: np.ndarray, wanted: int = TRUST_NEIGHBORS) -> int:
    """The neighbourhood size with neighbours from other groups only: ``wanted``, lowered to half the fewest
    candidates any point has (the bound that keeps the score in [0, 1], as ``trust_neighbors``); 0 when some point
    has fewer than 2 (one group only, say).

    Args:
        groups: each point's group, shape (N,).
        wanted: the neighbourhood size asked for.

    Returns:
        k (int, >= 0).

    Examples:
        >>> group_trust_neighbors(np.repeat([0, 1], 20)), group_trust_neighbors(np.array([0, 0, 1, 1, 1]))
        (10, 1)
        >>> group_trust_neighbors(np.zeros(5))  # one group: no candidates
        0
    """
    return max(0, min(wanted, int(candidate_counts(groups, len(groups)).min()) // 2))


def trustworthiness(original: np.ndarray, embedded: np.ndarray, n_neighbors: int,
                    groups: np.ndarray | None = None) -> float:
    """Trustworthiness (Venna and Kaski) of ``embedded`` (N, d) as a picture of ``original`` (N, D), the
    candidates of each point i, in both spaces, being the points of other groups when ``groups`` (N,) is given.

    T = 1 - sum_i sum_{j in N_i} max(0, r(i, j) - k) / sum_i W_i, with N_i the k nearest candidates of i in
    ``embedded``, r(i, j) the rank of j among i's candidates by distance in ``original`` (1 = nearest) and
    W_i = k (2 m_i - 3 k + 1) / 2 the largest that sum can be for i's m_i candidates (its k nearest in
    ``embedded`` its k farthest in ``original``). Without groups m_i = N - 1 and this is sklearn's
    ``trustworthiness`` to the last bit (the same distances, ranks and neighbour search; a test holds it).
    k must leave every point 2k candidates (``trust_neighbors``, ``group_trust_neighbors``).

    Args:
        original: points, shape (N, D).
        embedded: the same points elsewhere, shape (N, d).
        n_neighbors: k.
        groups: each point's group, shape (N,), or None.

    Returns:
        T (float), 1 when every point's k nearest in ``embedded`` are among its k nearest in ``original``.

    Examples:
        >>> rng = np.random.default_rng(0)
        >>> x, e = rng.uniform(size=(40, 3)), rng.normal(size=(40, 2))
        >>> t = trustworthiness(x, e, 5)
        >>> f"{t:.4f}", bool(t == sklearn_trustworthiness(x, e, n_neighbors=5))  # sklearn's, to the last bit
        ('0.5505', True)
        >>> trustworthiness(x, x, 5, groups=np.repeat([0, 1], 20))  # a picture of itself
        1.0
    """
    x = np.asarray(original, np.float64)
    e = np.asarray(embedded, np.float64)
    n, k = len(x), int(n_neighbors)
    if len(e) != n or (groups is not None and len(groups) != n):
        raise AtLocError(f"trustworthiness: {n} original points, {len(e)} embedded"
                         + ("" if groups is None else f", {len(groups)} groups"))
    candidates = candidate_counts(groups, n)
    if k < 1 or 2 * k > candidates.min():
        raise AtLocError(f"trustworthiness with k = {k}: some point has {int(candidates.min())} candidate "
                         f"neighbours, fewer than 2k")
    distance = pairwise_distances(x)
    np.fill_diagonal(distance, np.inf)  # a point is not its own neighbour
    if groups is None:
        found = NearestNeighbors(n_neighbors=k).fit(e).kneighbors(return_distance=False)
    else:
        groups = np.asarray(groups)
        distance[groups[:, None] == groups[None, :]] = np.inf  # its own group's points rank last, never counted
        found = nearest_reference(e, e, k, groups, groups)
    order = np.argsort(distance, axis=1)
    rank = np.zeros((n, n), dtype=int)  # rank[i, j]: j's place among i's candidates by distance in ``original``
    rank[np.arange(n)[:, None], order] = np.arange(1, n + 1)
    excess = rank[np.arange(n)[:, None], found] - k
    penalty = np.sum(excess[excess > 0])
    worst = int(np.sum(k * (2 * candidates - 3 * k + 1)))  # 2 sum_i W_i; n k (2n - 3k - 1) without groups
    return float(1.0 - penalty * (2.0 / worst))


def trust(original: np.ndarray, embedded: np.ndarray, n_neighbors: int = TRUST_NEIGHBORS,
          groups: np.ndarray | None = None) -> float:
    """Trustworthiness of ``embedded`` (N, d) as a picture of ``original`` (N, D): 1 when its k nearest are true.

    Without ``groups``: sklearn's, k from ``trust_neighbors``. With ``groups`` (N,): neighbours from other groups
    only (``trustworthiness``), k from ``group_trust_neighbors``; NaN when a point has fewer than 2 candidates.

    Args:
        original: points, shape (N, D).
        embedded: the same points elsewhere, shape (N, d).
        n_neighbors: the neighbourhood size asked for (lowered for small N).
        groups: each point's group (sequence, lap), shape (N,), or None.

    Returns:
        the score (float) in [0, 1], or NaN.

    Examples:
        Two laps of a loop, the second starting a quarter turn on; a "feature" that is only the time within the
        lap (and which lap) looks trustworthy until neighbours must come from the other lap:

        >>> n = 40
        >>> lap, frame = np.repeat([0, 1], n), np.tile(np.arange(n), 2)
        >>> angle, radius = 2 * np.pi * frame / n + np.pi / 2 * lap, 1 + 0.05 * lap
        >>> positions = np.stack([radius * np.cos(angle), radius * np.sin(angle), np.zeros(2 * n)], axis=1)
        >>> time_only = sequence_fraction(lap, frame) + 10 * lap[:, None]
        >>> f"{trust(positions, time_only):.3f}", f"{trust(positions, time_only, groups=lap):.3f}"
        ('0.934', '0.547')
        >>> f"{trust(positions, positions[:, :2], groups=lap):.3f}"  # the places themselves: the other lap agrees
        '0.999'
    """
    if groups is None:
        return float(sklearn_trustworthiness(np.asarray(original, np.float64), np.asarray(embedded, np.float64),
                                             n_neighbors=trust_neighbors(len(original), n_neighbors)))
    k = group_trust_neighbors(groups, n_neighbors)
    return trustworthiness(original, embedded, k, groups) if k >= 1 else float("nan")


def own_group_share(embedded: np.ndarray, groups: np.ndarray, n_neighbors: int = TRUST_NEIGHBORS) -> float:
    """The share of each point's k nearest others in ``embedded`` (N, d) (k from ``trust_neighbors``) that are
    of its own group (N,), averaged over the points.

    Args:
        embedded: points, shape (N, d).
        groups: each point's group, shape (N,).
        n_neighbors: the neighbourhood size asked for (lowered for small N).

    Returns:
        the share (float) in [0, 1].

    Examples:
        >>> lap = np.repeat([0, 1], 20)
        >>> own_group_share(np.stack([np.arange(40.0), 100.0 * lap], axis=1), lap)  # laps far apart
        1.0
        >>> own_group_share(np.tile(np.arange(20.0), 2)[:, None] + 0.01 * lap[:, None], lap) < 0.6  # interleaved
        True
    """
    e = np.asarray(embedded, np.float64)
    groups = np.asarray(groups)
    found = NearestNeighbors(n_neighbors=trust_neighbors(len(e), n_neighbors)).fit(e).kneighbors(
        return_distance=False)
    return float(np.mean(groups[found] == groups[:, None]))


#: Groups of a split with one sequence: this many blocks of consecutive frames stand for its laps.
SINGLE_SEQUENCE_BLOCKS = 4


def neighbour_groups(sequence: np.ndarray, frame: np.ndarray) -> tuple[np.ndarray, str]:
    """The groups whose points ``trust(..., groups=)`` leaves out of each other's neighbours, and what they are.

    sequence, frame: (N,) each frame's sequence id and its row in that sequence. Several sequences: the
    sequences. One: ``SINGLE_SEQUENCE_BLOCKS`` blocks of consecutive frames (by row), which stand for its laps.

    Args:
        sequence: each frame's sequence id, shape (N,).
        frame: each frame's row in its sequence, shape (N,).

    Returns:
        the groups, shape (N,), and a phrase saying what they are.

    Examples:
        >>> groups, what = neighbour_groups(np.array([3, 3, 5, 5]), np.array([0, 1, 0, 1]))
        >>> groups.tolist(), what
        ([3, 3, 5, 5], 'sequences')
        >>> groups, what = neighbour_groups(np.zeros(8, int), np.arange(8)[::-1])  # one sequence, rows reversed
        >>> groups.tolist(), what  # doctest: +ELLIPSIS
        ([3, 3, 2, 2, 1, 1, 0, 0], '4 blocks of consecutive frames (the split has one sequence; ...)')
    """
    sequence, frame = np.asarray(sequence), np.asarray(frame)
    if len(np.unique(sequence)) > 1:
        return sequence, "sequences"
    order = np.argsort(frame, kind="stable")
    blocks = np.empty(len(frame), np.int64)
    blocks[order] = np.arange(len(frame)) * SINGLE_SEQUENCE_BLOCKS // max(1, len(frame))
    return blocks, (f"{SINGLE_SEQUENCE_BLOCKS} blocks of consecutive frames (the split has one sequence; "
                    f"each block stands for a lap)")


def sequence_fraction(groups: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """(N, 1) each frame's place along its own group, 0 at its first frame and 1 at its last (by ``frame``): the
    control "feature" that holds no image, only time within the lap.

    Args:
        groups: each frame's group, shape (N,).
        frame: each frame's row (or time) in its group, shape (N,).

    Returns:
        the fractions, shape (N, 1) float64 (0 for a group of one frame).

    Examples:
        >>> sequence_fraction(np.array([0, 0, 0, 1, 1]), np.array([10, 11, 12, 0, 4])).ravel().tolist()
        [0.0, 0.5, 1.0, 0.0, 1.0]
    """
    groups, frame = np.asarray(groups), np.asarray(frame, np.float64)
    out = np.zeros(len(frame))
    for g in np.unique(groups):
        pick = groups == g
        first, last = frame[pick].min(), frame[pick].max()
        out[pick] = (frame[pick] - first) / (last - first) if last > first else 0.0
    return out[:, None]


def pair_sample(n: int, max_pairs: int = MAX_PAIRS, seed: int = PAIR_SEED) -> tuple[np.ndarray, np.ndarray] | None:
    """None when all n (n - 1) / 2 pairs fit in ``max_pairs``, else a fixed sample (i (P,), j (P,)), i != j.

    Args:
        n: the number of points.
        max_pairs: the most pairs, P.
        seed: the seed of the sample (the same sample every time).

    Returns:
        None, or the pairs' first and second indices, each shape (P,) int, ``i != j`` (drawn with replacement).

    Examples:
        >>> pair_sample(5) is None  # 10 pairs: all of them
        True
        >>> i, j = pair_sample(5, max_pairs=4)
        >>> i.shape, bool((i != j).all()), bool(np.array_equal(pair_sample(5, max_pairs=4)[0], i))
        ((4,), True, True)
    """
    if n * (n - 1) // 2 <= max_pairs:
        return None
    rng = np.random.default_rng(seed)
    i = rng.integers(0, n, size=max_pairs)
    j = rng.integers(0, n - 1, size=max_pairs)
    return i, j + (j >= i)


def pair_distances(x: np.ndarray, pairs: tuple[np.ndarray, np.ndarray] | None, chunk: int = 8192) -> np.ndarray:
    """L2 distance of the pairs of rows of x (N, D): all pairs in ``pdist`` order (pairs None), or (P,) given ones.

    Args:
        x: points, shape (N, D).
        pairs: None for all pairs, or indices (i (P,), j (P,)) from ``pair_sample``.
        chunk: pairs computed at a time (memory).

    Returns:
        the distances, shape (N (N - 1) / 2,) in ``pdist`` order or (P,).

    Examples:
        >>> x = np.array([[0.0, 0.0], [3.0, 4.0], [6.0, 8.0]])
        >>> pair_distances(x, None).tolist()  # (0, 1), (0, 2), (1, 2)
        [5.0, 10.0, 5.0]
        >>> pair_distances(x, (np.array([2, 1]), np.array([0, 0]))).tolist()
        [10.0, 5.0]
    """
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

    Args:
        features: per-frame features, shape (N, D).
        positions: the frames' positions, shape (N, 3).
        max_pairs: the most pairs (``pair_sample``).
        seed: the seed of the sample of pairs.

    Returns:
        rho (float) and the number of pairs (int).

    Examples:
        >>> rng = np.random.default_rng(0)
        >>> positions = rng.uniform(size=(40, 3))
        >>> rho, pairs = distance_correlation(2 * positions + 1, positions)  # distances scaled: the same order
        >>> f"{rho:.6f}", pairs  # 40 * 39 / 2 pairs
        ('1.000000', 780)
        >>> rho, pairs = distance_correlation(rng.normal(size=(40, 8)), positions)
        >>> f"{rho:.3f}", pairs
        ('-0.023', 780)
        >>> distance_correlation(2 * positions + 1, positions, max_pairs=100)[1]  # a fixed sample
        100
    """
    pairs = pair_sample(len(features), max_pairs, seed)
    d_feature = pair_distances(features, pairs)
    d_position = pair_distances(positions, pairs)
    if len(d_feature) < 2:
        raise AtLocError(f"Spearman correlation needs at least 3 frames, got {len(features)}")
    return float(spearmanr(d_feature, d_position).statistic), len(d_feature)
