"""How alike two saliency maps are, frame by frame: the measures of Adebayo et al.'s sanity checks (NeurIPS 2018).

- ``spearman``: Spearman rank correlation of the flattened maps (scipy's
  ``rankdata`` with average ranks for ties, then Pearson of the ranks: what
  ``scipy.stats.spearmanr`` computes), of absolute maps or, for methods with a
  sign, of signed maps;
- ``ssim``: scikit-image's structural similarity, ``data_range`` 1 (maps in [0, 1]);
- ``hog``: Pearson correlation of the maps' histograms of oriented gradients
  (scikit-image's ``hog``), which compares edges and layout rather than values.

All take (N, H, W) arrays and return (N,) float64; a frame where either map
is constant has no rank or HOG correlation (NaN). ``map_features`` makes what
the measures read of one model's maps once (ranks, HOG), and
``compare_features`` compares two: a sanity check compares the trained maps
with a dozen others, and ranking and HOG were two thirds of a comparison's cost.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import rankdata
from skimage.feature import hog as skimage_hog
from skimage.metrics import structural_similarity

MEASURES = ("spearman", "ssim", "hog")


def _check(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if a.shape != b.shape or a.ndim != 3:
        raise ValueError(f"maps must be two (N, H, W) arrays of one shape, got {a.shape} and {b.shape}")
    return a, b


def rows_pearson(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pearson correlation of each row of a and b: (N, D), (N, D) -> (N,) in float64; NaN for a constant row.

    Args:
        a: rows, shape (N, D).
        b: rows, shape (N, D).

    Returns:
        the correlation of ``a[i]`` with ``b[i]``, shape (N,).

    Examples:
        >>> a = np.array([[1.0, 2.0, 3.0], [1.0, 1.0, 1.0]])
        >>> rows_pearson(a, np.array([[2.0, 4.0, 6.0], [1.0, 2.0, 3.0]])).tolist()  # the second row is constant
        [1.0, nan]
        >>> rows_pearson(a[:1], -a[:1]).tolist()
        [-1.0]
    """
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    a = a - a.mean(axis=1, keepdims=True)
    b = b - b.mean(axis=1, keepdims=True)
    den = np.sqrt((a * a).sum(axis=1) * (b * b).sum(axis=1))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, (a * b).sum(axis=1) / np.where(den > 0, den, 1.0), np.nan)


def spearman(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Spearman rank correlation per frame: (N, H, W), (N, H, W) -> (N,).

    Args:
        a: maps, shape (N, H, W).
        b: maps, shape (N, H, W).

    Returns:
        the rank correlation of each pair of flattened maps, shape (N,); NaN where either map is constant.

    Examples:
        >>> a = np.random.default_rng(0).uniform(size=(2, 16, 16))
        >>> spearman(a, a ** 3).tolist(), spearman(a, 1 - a).tolist()  # only the order counts
        ([1.0, 1.0], [-1.0, -1.0])
        >>> spearman(a, np.zeros_like(a)).tolist()
        [nan, nan]
    """
    a, b = _check(a, b)
    return rows_pearson(map_ranks(a), map_ranks(b))


def ssim(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Structural similarity per frame of maps in [0, 1]: (N, H, W), (N, H, W) -> (N,).

    The window is 7 px (scikit-image's default), smaller for maps under 7 px a side.

    Args:
        a: maps in [0, 1], shape (N, H, W).
        b: maps in [0, 1], shape (N, H, W).

    Returns:
        the mean structural similarity of each pair, shape (N,); 1 for equal maps.

    Examples:
        >>> a = np.random.default_rng(0).uniform(size=(2, 16, 16))
        >>> np.round(ssim(a, a), 6).tolist(), np.round(ssim(a, np.clip(a + 0.1, 0, 1)), 3).tolist()
        ([1.0, 1.0], [0.985, 0.984])
        >>> bool((np.abs(ssim(a, a[:, ::-1])) < 0.1).all())  # flipped upside down: nothing alike
        True
    """
    a, b = _check(a, b)
    win = min(7, *a.shape[1:])
    win -= 1 - win % 2  # odd
    return np.array([structural_similarity(x, y, data_range=1.0, win_size=win) for x, y in zip(a, b)])


def hog_features(maps: np.ndarray) -> np.ndarray:
    """scikit-image HOG of each map: (N, H, W) -> (N, D); cells of an eighth of the side (at least 2 px), 9 bins.

    Args:
        maps: maps, shape (N, H, W).

    Returns:
        the HOG feature vector of each map, shape (N, D), D from H and W (blocks of 2 x 2 cells, 9 bins each).

    Examples:
        >>> hog_features(np.zeros((2, 16, 16))).shape  # 2 px cells: 7 x 7 blocks of 2 x 2 cells of 9 bins
        (2, 1764)
    """
    maps = np.asarray(maps, np.float64)
    cell = max(2, min(maps.shape[1:]) // 8)
    return np.stack([skimage_hog(m, orientations=9, pixels_per_cell=(cell, cell), cells_per_block=(2, 2),
                                 feature_vector=True) for m in maps])


def hog(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pearson correlation of the maps' HOG features per frame: (N, H, W), (N, H, W) -> (N,).

    Args:
        a: maps, shape (N, H, W).
        b: maps, shape (N, H, W).

    Returns:
        the correlation of the HOG features of each pair, shape (N,); NaN where either map is constant.

    Examples:
        >>> a = np.random.default_rng(0).uniform(size=(2, 16, 16))
        >>> np.round(hog(a, a), 6).tolist()
        [1.0, 1.0]
        >>> bool((hog(a, a ** 3) < 0.6).all())  # the same order (Spearman 1) but other gradients
        True
    """
    a, b = _check(a, b)
    return rows_pearson(hog_features(a), hog_features(b))


@dataclass(frozen=True)
class MapFeatures:
    """What the measures read of one model's maps, made once so that comparing it with many others costs only the
    correlations: the absolute maps (N, H, W) float64 (for SSIM), their flattened ranks (N, H*W), their HOG features
    (N, D) and the signed maps' ranks (N, H*W) or None. Ranks are whole or half numbers below 2^23: float32 holds
    them exactly."""

    absolute: np.ndarray
    ranks: np.ndarray
    hog: np.ndarray
    signed_ranks: np.ndarray | None = None


def map_ranks(maps: np.ndarray) -> np.ndarray:
    """Average ranks of each flattened map (scipy's ``rankdata``, ties averaged): (N, H, W) -> (N, H*W) float32.

    Maps whose values are all float16 numbers (the caches store maps in float16) are ranked by counting: each value
    has one of 65,536 bit patterns, mapped to an integer key in the values' order, and a value's average rank is
    the count of smaller keys plus half its ties, plus a half: 6 times faster than sorting for 100 maps of 256 x 256,
    and equal to ``rankdata`` (a test holds them equal). Other maps go to ``rankdata``.

    Args:
        maps: maps, shape (N, H, W).

    Returns:
        the ranks of each map's values, 1 for the smallest, shape (N, H*W) float32.

    Examples:
        >>> map_ranks(np.array([[[0.5, 0.25], [0.25, 1.0]]])).tolist()  # ties share the average rank
        [[3.0, 1.5, 1.5, 4.0]]
        >>> m16 = np.random.default_rng(0).uniform(-1, 1, (3, 8, 8)).astype(np.float16)  # ranked by counting
        >>> bool(np.array_equal(map_ranks(m16), rankdata(m16.reshape(3, -1).astype(np.float64), axis=1)))
        True
    """
    maps = np.asarray(maps)
    flat = maps.reshape(len(maps), -1)
    half = flat.astype(np.float16)
    if not (np.isfinite(half).all() and np.array_equal(half.astype(flat.dtype), flat)):
        return rankdata(np.asarray(flat, np.float64), axis=1).astype(np.float32)
    bits = (half + np.float16(0)).view(np.uint16)  # + 0 makes -0 the +0 it equals
    keys = np.where(bits & 0x8000, 0xFFFF - bits, bits | 0x8000)  # negatives reversed below the positives
    out = np.empty(flat.shape, np.float32)
    for i, row in enumerate(keys):
        counts = np.bincount(row, minlength=1 << 16)
        below = np.cumsum(counts) - counts  # values smaller than each key
        out[i] = (below + (counts + 1) / 2)[row]
    return out


def map_features(absolute: np.ndarray, signed: np.ndarray | None = None) -> MapFeatures:
    """The features of absolute maps (N, H, W) in [0, 1] and, when given, their signed maps (N, H, W).

    Args:
        absolute: maps in [0, 1], shape (N, H, W).
        signed: the signed maps, shape (N, H, W), or None.

    Returns:
        a ``MapFeatures``: ranks (N, H*W), HOG features (N, D), signed ranks (N, H*W) or None.

    Examples:
        >>> a = np.random.default_rng(0).uniform(size=(2, 16, 16))
        >>> f = map_features(a, signed=a - 0.5)
        >>> f.absolute.shape, f.ranks.shape, f.hog.shape, f.signed_ranks.shape
        ((2, 16, 16), (2, 256), (2, 1764), (2, 256))
    """
    absolute = np.asarray(absolute, np.float64)
    if absolute.ndim != 3:
        raise ValueError(f"maps must be an (N, H, W) array, got {absolute.shape}")
    if signed is not None and np.shape(signed) != absolute.shape:
        raise ValueError(f"signed maps must have the absolute maps' shape {absolute.shape}, got {np.shape(signed)}")
    return MapFeatures(absolute, map_ranks(absolute), hog_features(absolute),
                       None if signed is None else map_ranks(signed))


def compare_features(a: MapFeatures, b: MapFeatures) -> dict[str, np.ndarray]:
    """Every measure of two models' maps from their features; ``spearman_signed`` when both have signed maps.

    Args:
        a: one model's ``MapFeatures`` of N maps.
        b: another's, of the same N maps.

    Returns:
        measure name -> per-frame values, shape (N,): what ``similarities`` gives for the maps themselves.

    Examples:
        >>> rng = np.random.default_rng(0)
        >>> a, b = rng.uniform(size=(2, 16, 16)), rng.uniform(size=(2, 16, 16))
        >>> out = compare_features(map_features(a), map_features(b))  # each model's features made once
        >>> sorted(out), all(np.allclose(out[k], similarities(a, b)[k]) for k in out)
        (['hog', 'spearman', 'ssim'], True)
    """
    _check(a.absolute, b.absolute)
    out = {"spearman": rows_pearson(a.ranks, b.ranks), "ssim": ssim(a.absolute, b.absolute),
           "hog": rows_pearson(a.hog, b.hog)}
    if a.signed_ranks is not None and b.signed_ranks is not None:
        out["spearman_signed"] = rows_pearson(a.signed_ranks, b.signed_ranks)
    return out


def similarities(a: np.ndarray, b: np.ndarray, signed_a: np.ndarray | None = None,
                 signed_b: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Every measure of two absolute maps (N, H, W) in [0, 1], and ``spearman_signed`` when both signed maps are given.

    Args:
        a: maps in [0, 1], shape (N, H, W).
        b: maps in [0, 1], shape (N, H, W).
        signed_a: the signed maps of ``a``, shape (N, H, W), or None.
        signed_b: the signed maps of ``b``, shape (N, H, W), or None.

    Returns:
        measure name -> per-frame values, shape (N,).

    Examples:
        >>> a = np.random.default_rng(0).uniform(size=(2, 16, 16))
        >>> out = similarities(a, a, a - 0.5, 0.5 - a)  # the same magnitudes, opposite signs
        >>> {k: np.round(v, 6).tolist() for k, v in out.items()}
        {'spearman': [1.0, 1.0], 'ssim': [1.0, 1.0], 'hog': [1.0, 1.0], 'spearman_signed': [-1.0, -1.0]}
    """
    _check(a, b)
    return compare_features(map_features(a, signed_a), map_features(b, signed_b))
