"""explain.embedding_metrics: trustworthiness and distance correlation on cases with a known answer."""

from __future__ import annotations

import numpy as np
import pytest

from atloc.errors import AtLocError
from explain import embedding_metrics as em
from tests.helpers import direct_own_group_share, direct_trustworthiness, loop_poses


@pytest.mark.parametrize("max_pairs", [em.MAX_PAIRS, 500])
def test_spearman_is_one_when_feature_distance_grows_with_position_distance(max_pairs):
    rng = np.random.default_rng(1)
    pos = rng.normal(size=(80, 3)) * [30.0, 20.0, 1.0]
    rotation, _ = np.linalg.qr(rng.normal(size=(16, 16)))
    feats = 7.0 * np.pad(pos, ((0, 0), (0, 13))) @ rotation  # a scaled isometry into 16-D
    rho, pairs = em.distance_correlation(feats, pos, max_pairs=max_pairs)
    assert rho == pytest.approx(1.0, abs=1e-9)
    assert pairs == min(max_pairs, 80 * 79 // 2)


def test_distance_correlation_is_spearmans_not_pearsons():
    from scipy.spatial.distance import pdist
    from scipy.stats import pearsonr, spearmanr

    rng = np.random.default_rng(3)
    pos = rng.normal(size=(60, 3))
    feats = np.sign(pos) * np.abs(pos) ** 3  # monotone per axis, far from an isometry
    rho, pairs = em.distance_correlation(feats, pos)
    d_f, d_p = pdist(feats), pdist(pos)
    assert pairs == len(d_f) and rho == pytest.approx(spearmanr(d_f, d_p).statistic, abs=1e-12)
    assert abs(rho - pearsonr(d_f, d_p).statistic) > 0.05  # a Pearson correlation would not pass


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


# ---------------------------------------------------------------- trustworthiness with neighbours left out


@pytest.mark.parametrize("seed, n, k", [(0, 30, 5), (1, 41, 10), (2, 60, 3)])
def test_our_trustworthiness_is_sklearns_to_the_bit_when_nothing_is_left_out(seed, n, k):
    from sklearn.manifold import trustworthiness as sklearn_trustworthiness

    rng = np.random.default_rng(seed)
    original = rng.normal(size=(n, 3))
    for embedded in (original[:, :2] + 0.3 * rng.normal(size=(n, 2)), rng.normal(size=(n, 6)),
                     np.round(rng.normal(size=(n, 2)), 1)):  # the last with ties in distance
        assert em.trustworthiness(original, embedded, k) == sklearn_trustworthiness(original, embedded, n_neighbors=k)
    grid = np.round(rng.normal(size=(n, 2)))  # many ties in the input space too
    assert em.trustworthiness(grid, original, k) == sklearn_trustworthiness(grid, original, n_neighbors=k)


def test_trustworthiness_leaving_out_a_group_equals_its_definition_point_by_point():
    rng = np.random.default_rng(5)
    original = rng.normal(size=(36, 3))
    embedded = original[:, :2] + 0.5 * rng.normal(size=(36, 2))
    groups = np.repeat([0, 1, 2], [10, 12, 14])
    for k in (1, 4, 11):  # 11: the largest the 22 candidates of group 2's points allow
        want = direct_trustworthiness(original, embedded, k, groups)
        assert em.trustworthiness(original, embedded, k, groups) == pytest.approx(want, abs=1e-12)
    assert em.group_trust_neighbors(groups, 20) == 11
    assert em.trust(original, embedded, groups=groups) == pytest.approx(
        direct_trustworthiness(original, embedded, 10, groups), abs=1e-12)
    assert em.trustworthiness(original, embedded, 4) == pytest.approx(
        direct_trustworthiness(original, embedded, 4), abs=1e-12)
    with pytest.raises(AtLocError, match="fewer than 2k"):
        em.trustworthiness(original, embedded, 12, groups)
    assert np.isnan(em.trust(original, embedded, groups=np.zeros(36)))  # one group: no candidate at all


def laps(n: int = 40, starts=(0.0, np.pi)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Laps of one circular route, each starting at another place: positions (L n, 3), lap ids, rows in the lap."""
    t = np.concatenate([loop_poses(n, radius=20.0, phase=phase)[0] for phase in starts])
    return t, np.repeat(np.arange(len(starts)), n), np.tile(np.arange(n), len(starts))


def test_features_that_know_only_the_lap_and_the_time_in_it_lose_their_score_with_other_laps_only():
    positions, lap, row = laps()
    # time within the lap and which lap it is, no place: each frame's feature neighbours are its neighbours in
    # time, near in place as long as they are of its own lap; the laps start at opposite places, so the same time
    # in the other lap is the other side of the loop
    timed = np.column_stack([100.0 * lap, row])
    plain, other = em.trust(positions, timed), em.trust(positions, timed, groups=lap)
    assert plain > 0.9 and other < 0.1
    assert em.own_group_share(timed, lap) == 1.0
    # a feature of place (the position seen through noise) keeps its score: its neighbours in other laps are
    # at the same place
    rng = np.random.default_rng(0)
    placed = np.column_stack([positions[:, :2] + 0.3 * rng.normal(size=(len(positions), 2)), 0.1 * lap])
    assert em.trust(positions, placed) > 0.97 and em.trust(positions, placed, groups=lap) > 0.97
    assert em.own_group_share(placed, lap) == pytest.approx(direct_own_group_share(placed, lap, 10))
    assert em.own_group_share(placed, lap) < 0.5


def test_the_control_is_each_frames_place_along_its_lap_and_one_sequence_is_cut_into_blocks():
    _, lap, row = laps(n=5, starts=(0.0, 1.0))
    control = em.sequence_fraction(lap, row)
    np.testing.assert_allclose(control[:, 0], np.tile([0, 0.25, 0.5, 0.75, 1.0], 2))
    groups, words = em.neighbour_groups(lap, row)
    np.testing.assert_array_equal(groups, lap)
    assert words == "sequences"
    groups, words = em.neighbour_groups(np.zeros(12, np.int64), np.arange(12)[::-1])
    np.testing.assert_array_equal(groups, np.repeat([3, 2, 1, 0], 3))  # by row, whatever order the frames come in
    assert "4 blocks of consecutive frames" in words and "one sequence" in words
    np.testing.assert_allclose(em.sequence_fraction(groups, np.arange(12)[::-1])[:, 0],
                               np.tile([1.0, 0.5, 0.0], 4))
