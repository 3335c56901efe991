"""Map similarity: each measure against its library computed another way, and the properties that define it."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import pearsonr, rankdata, spearmanr
from skimage.feature import hog as skimage_hog
from skimage.metrics import structural_similarity

import explain.similarity as sim


def _maps(seed: int, n: int = 4, side: int = 16) -> np.ndarray:
    return np.random.default_rng(seed).random((n, side, side))


def test_spearman_is_scipys_per_frame_ties_included():
    a, b = _maps(0), _maps(1)
    a[:, :4] = 0.0  # ties
    got = sim.spearman(a, b)
    want = [spearmanr(x.ravel(), y.ravel()).statistic for x, y in zip(a, b)]
    np.testing.assert_allclose(got, want, atol=1e-12)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.1, 5.0))
def test_spearman_ignores_monotone_changes_and_flips_with_order(seed, power):
    a, b = _maps(seed, n=2, side=8), _maps(seed + 1, n=2, side=8)
    np.testing.assert_allclose(sim.spearman(a ** power, b), sim.spearman(a, b), atol=1e-12)
    np.testing.assert_allclose(sim.spearman(a, -b), -sim.spearman(a, b), atol=1e-12)
    np.testing.assert_allclose(sim.spearman(a, a), 1.0)


def test_ssim_and_hog_are_scikit_images():
    a, b = _maps(2), _maps(3)
    np.testing.assert_allclose(sim.ssim(a, b), [structural_similarity(x, y, data_range=1.0) for x, y in zip(a, b)])
    np.testing.assert_allclose(sim.ssim(a, a), 1.0)
    h = [(skimage_hog(x, pixels_per_cell=(2, 2), cells_per_block=(2, 2)),
          skimage_hog(y, pixels_per_cell=(2, 2), cells_per_block=(2, 2))) for x, y in zip(a, b)]
    np.testing.assert_allclose(sim.hog(a, b), [pearsonr(x, y).statistic for x, y in h], atol=1e-12)
    np.testing.assert_allclose(sim.hog(a, a), 1.0)


def test_a_constant_map_has_no_rank_or_hog_correlation():
    a, b = _maps(4, n=2), _maps(5, n=2)
    a[1] = 0.5
    assert np.isnan(sim.spearman(a, b)[1]) and np.isfinite(sim.spearman(a, b)[0])
    assert np.isnan(sim.hog(a, b)[1])


def test_signed_spearman_only_with_both_signed_maps():
    a, b = _maps(6), _maps(7)
    assert set(sim.similarities(a, b)) == {"spearman", "ssim", "hog"}
    both = sim.similarities(a, b, a - 0.5, b - 0.5)
    np.testing.assert_allclose(both["spearman_signed"], sim.spearman(a, b))  # a shift keeps the ranks
    with pytest.raises(ValueError, match="one shape"):
        sim.spearman(a, b[:, :8])


def test_features_made_once_give_every_measure_of_the_maps():
    a, b = _maps(8), _maps(9)
    a[:, :3] = 0.25  # ties, ranked alike either way
    fa, fb = sim.map_features(a, a - 0.5), sim.map_features(b, 0.5 - b)
    got = sim.compare_features(fa, fb)
    want = {"spearman": [spearmanr(x.ravel(), y.ravel()).statistic for x, y in zip(a, b)],
            "spearman_signed": [spearmanr(x.ravel(), -y.ravel()).statistic for x, y in zip(a, b)],
            "ssim": [structural_similarity(x, y, data_range=1.0) for x, y in zip(a, b)],
            "hog": sim.hog(a, b)}
    assert set(got) == set(want)
    for name, values in want.items():
        np.testing.assert_allclose(got[name], values, atol=1e-12, err_msg=name)
    assert "spearman_signed" not in sim.compare_features(fa, sim.map_features(b))
    with pytest.raises(ValueError, match="shape"):
        sim.map_features(a, a[:, :8])


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000), st.booleans())
def test_ranks_counted_for_float16_maps_are_scipys(seed, signed):
    rng = np.random.default_rng(seed)
    maps = rng.normal(size=(3, 12, 12)) if signed else rng.random((3, 12, 12))
    maps = maps.astype(np.float16).astype(np.float32)  # what the caches hold
    maps[0, :3] = maps[0, 5, 5]  # ties
    maps[1, 0, :4] = [0.0, -0.0, 0.0, -0.0]  # equal zeros of both signs
    maps[2, 1, :2] = [65504.0, -65504.0]  # float16's extremes
    want = np.stack([rankdata(m.ravel()) for m in maps.astype(np.float64)])
    np.testing.assert_array_equal(sim.map_ranks(maps), want)
    # not float16 numbers: scipy's own ranking
    other = maps + np.float32(1e-6) * rng.random(maps.shape, np.float32)
    np.testing.assert_array_equal(sim.map_ranks(other),
                                  np.stack([rankdata(m.ravel()) for m in other.astype(np.float64)]))
