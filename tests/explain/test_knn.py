"""explain.knn: retrieval errors on poses of known answer, and the shared search against brute force."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from explain.knn import nearest_reference, retrieval_errors
from tests.helpers import loop_poses


def test_retrieval_of_features_equal_to_poses_is_exact():
    t, q = loop_poses(40)
    rng = np.random.default_rng(0)
    pick = rng.permutation(40)[:15]
    feats = np.concatenate([t, q], axis=1)
    index, t_err, r_err = retrieval_errors(feats[pick], feats, t[pick], q[pick], t, q)
    np.testing.assert_array_equal(index, pick)
    np.testing.assert_allclose(t_err, 0.0, atol=1e-12)
    np.testing.assert_allclose(r_err, 0.0, atol=1e-6)


def test_retrieval_errors_are_the_pose_distance_to_the_feature_neighbour():
    t, q = loop_poses(40)
    feats = t.copy()
    # the reference frames' features say "I am the frame 90 degrees further on": a wrong match of known error
    t_ref, q_ref = loop_poses(40, phase=np.pi / 2)
    index, t_err, r_err = retrieval_errors(feats, feats, t, q, t_ref, q_ref)
    np.testing.assert_array_equal(index, np.arange(40))
    np.testing.assert_allclose(t_err, 10.0 * np.sqrt(2.0), rtol=1e-9)
    np.testing.assert_allclose(r_err, 90.0, atol=1e-6)


def test_retrieval_within_a_split_skips_the_frame_and_its_sequence():
    t, q = loop_poses(30)
    t2 = t + np.array([0.0, 0.0, 1.0])  # a second traversal one metre above
    both_t, both_q = np.concatenate([t, t2]), np.concatenate([q, q])
    groups = np.repeat([0, 1], 30)
    index, t_err, r_err = retrieval_errors(both_t, both_t, both_t, both_q, both_t, both_q, groups, groups)
    np.testing.assert_array_equal(index, np.concatenate([np.arange(30) + 30, np.arange(30)]))
    np.testing.assert_allclose(t_err, 1.0, rtol=1e-9)
    np.testing.assert_allclose(r_err, 0.0, atol=1e-6)


def test_nearest_reference_sorted_and_outside_own_group():
    rng = np.random.default_rng(0)
    feats = rng.normal(size=(30, 4))
    query = feats[:5] + 1e-6
    idx = nearest_reference(query, feats, 3)
    assert (idx[:, 0] == np.arange(5)).all()
    d = np.linalg.norm(feats[idx] - query[:, None], axis=-1)
    assert (np.diff(d, axis=1) >= 0).all()
    # brute force agrees
    brute = np.argsort(np.linalg.norm(feats[None] - query[:, None], axis=-1), axis=1)[:, :3]
    assert (idx == brute).all()
    groups = np.repeat([0, 1, 2], 10)
    found = nearest_reference(feats, feats, 2, groups, groups)
    assert (groups[found] != groups[:, None]).all()


# ---------------------------------------------------------------- property: the search is brute force


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2 ** 32 - 1), n=st.integers(1, 25), m=st.integers(1, 60),
       d=st.sampled_from([1, 2, 3, 8, 40]), k=st.integers(1, 8), n_groups=st.integers(1, 4),
       scale=st.sampled_from([1e-3, 1.0, 1e3]))
def test_nearest_reference_is_the_argsort_of_the_pairwise_distances(seed, n, m, d, k, n_groups, scale):
    # continuous random features: no two distances tie, so the order is the order
    rng = np.random.default_rng(seed)
    query, reference = scale * rng.normal(size=(n, d)), scale * rng.normal(size=(m, d))
    pairwise = np.linalg.norm(query[:, None, :] - reference[None, :, :], axis=-1)  # (n, m)
    k = min(k, m)
    distance, index = nearest_reference(query, reference, k, return_distance=True)
    np.testing.assert_array_equal(index, np.argsort(pairwise, axis=1)[:, :k])
    np.testing.assert_allclose(distance, np.take_along_axis(pairwise, index, axis=1), rtol=1e-9, atol=1e-12 * scale)
    np.testing.assert_array_equal(nearest_reference(query, reference, k), index)  # the same without distances

    # with groups: the same, over the reference frames of the other groups only
    query_groups, reference_groups = rng.integers(0, n_groups, n), rng.integers(0, n_groups, m)
    others = np.where(query_groups[:, None] != reference_groups[None, :], pairwise, np.inf)
    k = min(k, int((np.isfinite(others)).sum(axis=1).min()))
    if k < 1:
        return
    distance, index = nearest_reference(query, reference, k, query_groups, reference_groups, return_distance=True)
    np.testing.assert_array_equal(index, np.argsort(others, axis=1)[:, :k])
    np.testing.assert_allclose(distance, np.take_along_axis(pairwise, index, axis=1), rtol=1e-9, atol=1e-12 * scale)
    assert (reference_groups[index] != query_groups[:, None]).all()
