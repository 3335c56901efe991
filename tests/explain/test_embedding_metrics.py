"""explain.embedding_metrics: trustworthiness and distance correlation on cases with a known answer."""

from __future__ import annotations

import numpy as np
import pytest

from atloc.errors import AtLocError
from explain import embedding_metrics as em


@pytest.mark.parametrize("max_pairs", [em.MAX_PAIRS, 500])
def test_spearman_is_one_when_feature_distance_grows_with_position_distance(max_pairs):
    rng = np.random.default_rng(1)
    pos = rng.normal(size=(80, 3)) * [30.0, 20.0, 1.0]
    rotation, _ = np.linalg.qr(rng.normal(size=(16, 16)))
    feats = 7.0 * np.pad(pos, ((0, 0), (0, 13))) @ rotation  # a scaled isometry into 16-D
    rho, pairs = em.distance_correlation(feats, pos, max_pairs=max_pairs)
    assert rho == pytest.approx(1.0, abs=1e-9)
    assert pairs == min(max_pairs, 80 * 79 // 2)


@pytest.mark.parametrize("max_pairs", [em.MAX_PAIRS, 2000])
def test_spearman_is_near_zero_for_shuffled_features(max_pairs):
    rng = np.random.default_rng(2)
    pos = rng.normal(size=(300, 3))
    feats = pos[rng.permutation(300)]
    rho, _ = em.distance_correlation(feats, pos, max_pairs=max_pairs)
    assert abs(rho) < 0.1


def test_pair_sample_is_fixed_and_never_pairs_a_frame_with_itself():
    assert em.pair_sample(10, max_pairs=45) is None
    i, j = em.pair_sample(1000, max_pairs=5000)
    assert len(i) == 5000 and not np.any(i == j) and j.max() < 1000
    i2, j2 = em.pair_sample(1000, max_pairs=5000)
    np.testing.assert_array_equal(i, i2)
    np.testing.assert_array_equal(j, j2)


def test_trustworthiness_is_one_for_features_equal_to_positions_and_low_for_noise():
    rng = np.random.default_rng(3)
    pos = rng.uniform(0, 100, size=(60, 3))
    assert em.trust(pos, pos) == pytest.approx(1.0)
    assert em.trust(pos, rng.normal(size=(60, 8))) < 0.75
    assert em.trust_neighbors(1000) == em.TRUST_NEIGHBORS
    assert em.trust_neighbors(12) == 5  # sklearn wants k < N / 2
    with pytest.raises(AtLocError):
        em.trust_neighbors(2)


def test_trustworthiness_punishes_false_neighbours_in_the_embedding_not_lost_ones():
    line = np.arange(41.0)[:, None]
    folded = np.abs(line - 20.0)  # the fold makes frames 19 and 21 one point: false neighbours
    assert em.trust(line, folded, 3) < 0.95
    assert em.trust(folded, line, 3) > em.trust(line, folded, 3)
