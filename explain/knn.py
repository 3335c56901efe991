"""Nearest neighbours in feature space, and localisation by them: the one search every analysis shares.

A query frame's features (D) are matched to a reference set's (the training
split, usually) by L2 distance (scikit-learn's ``NearestNeighbors``), nearest
first. Optional groups (sequence ids) keep a frame from matching its own
sequence when a split is matched against itself. ``explain.neighbours``
lists the nearest training frames of one frame, ``explain.retrieval``
compares k-NN poses with the regressed ones, ``explain.embeddings`` takes
the pose of the 1-NN as a retrieval error.

    index = nearest_reference(query, reference, k=3)                        # (N, 3)
    distance, index = nearest_reference(query, reference, 3, return_distance=True)
    index, t_error_m, r_error_deg = retrieval_errors(query, reference, t_q, q_q, t_ref, q_ref)
"""

from __future__ import annotations

import numpy as np
from sklearn.neighbors import NearestNeighbors

from atloc.errors import AtLocError
from atloc.geometry import rotation_error_deg


def nearest_reference(query: np.ndarray, reference: np.ndarray, k: int = 1, query_groups: np.ndarray | None = None,
                      reference_groups: np.ndarray | None = None, *, return_distance: bool = False
                      ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """For each query feature, the ``k`` reference features nearest to it (L2), nearest first.

    query (N, D), reference (M, D). With groups (N,), (M,) (e.g. sequence
    ids), a query frame is matched only to reference frames of other groups
    (pass the same set twice with its sequences as groups: a frame never
    finds itself or its own sequence). Returns indices into the reference (N, k);
    with ``return_distance``, (L2 distances (N, k) float64, indices (N, k)).
    """
    query, reference = np.asarray(query), np.asarray(reference)
    index = np.empty((len(query), k), dtype=np.int64)
    distance = np.empty((len(query), k), dtype=np.float64)
    if query_groups is None or reference_groups is None:
        blocks = [(np.arange(len(query)), np.arange(len(reference)))]
    else:
        blocks = [(np.flatnonzero(query_groups == g), np.flatnonzero(reference_groups != g))
                  for g in np.unique(query_groups)]
    for rows, candidates in blocks:
        if len(candidates) < k:
            raise AtLocError(f"retrieval: {len(candidates)} reference frames outside the query's own sequence, "
                             f"fewer than k = {k}")
        nn = NearestNeighbors(n_neighbors=k).fit(reference[candidates])
        found_distance, found = nn.kneighbors(query[rows])
        index[rows] = candidates[found]
        distance[rows] = found_distance
    return (distance, index) if return_distance else index


def retrieval_errors(query: np.ndarray, reference: np.ndarray, t_query: np.ndarray, q_query: np.ndarray,
                     t_reference: np.ndarray, q_reference: np.ndarray, query_groups: np.ndarray | None = None,
                     reference_groups: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Localisation by feature retrieval: each query frame takes the pose of the reference frame nearest in feature.

    Features and groups as ``nearest_reference``; poses t (., 3) metres and q (., 4).
    Returns (index into the reference (N,), position error m (N,), rotation error deg (N,)).
    """
    index = nearest_reference(query, reference, 1, query_groups, reference_groups)[:, 0]
    t_error = np.linalg.norm(np.asarray(t_query) - np.asarray(t_reference)[index], axis=1)
    r_error = rotation_error_deg(np.asarray(q_query, dtype=np.float64), np.asarray(q_reference, np.float64)[index])
    return index, t_error, np.asarray(r_error)
