"""What takes a removed pixel's place in a faithfulness curve (``IMPUTATIONS``).

- ``blur``: the same pixels of a Gaussian blur of x (``cv2.GaussianBlur``, sigma ``blur_sigma`` crop pixels,
  default RISE's 5 px at 224 px scaled to the crop: 5.7 px at 256, 0.71 at 32; OpenCV's default border,
  reflect-101);
- ``mean``: the training mean image, 0 in normalised units;
- ``road``: ROAD's noisy linear imputation (Rong et al., ICML 2022): every removed pixel the weighted mean of its 8
  neighbours (1/6 for the 4 direct ones, 1/12 for the diagonals, outside the crop left out), solved as one sparse
  linear system over the removed pixels per channel, plus Gaussian noise of std ``road_noise`` (normalised units,
  ROAD's and Quantus' 0.01; seeded per frame, curve, order and step): the system of Quantus'
  ``noisy_linear_imputation`` (tested equal), assembled with array operations. With nothing left to interpolate
  from (every pixel removed) the removed pixels are the training mean (0) plus the noise. Unlike blur and mean it
  depends on which pixels are removed, so each step imputes from x itself; at 256 px its solves (up to 65,536
  unknowns) cost about as much as the forward passes.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.sparse import csc_matrix
from scipy.sparse.linalg import spsolve

from atloc.errors import AtLocError

IMPUTATIONS = ("blur", "mean", "road")
#: What runs when none is named: the blur alone. At 256 px a frame's curves cost about 70 forward passes per
#: imputation, and ROAD's solves as much again (benchmarks/explain_cost.py): all three on 100 frames would take
#: over half an hour on a 2-core CPU; ``--imputation blur mean road`` asks for them.
DEFAULT_IMPUTATIONS = ("blur",)
#: ROAD's noisy linear imputation: the neighbours of a pixel and their weights (Rong et al.; Quantus' table).
ROAD_NEIGHBOURS = (((1, 1), 1 / 12), ((0, 1), 1 / 6), ((-1, 1), 1 / 12), ((1, -1), 1 / 12), ((0, -1), 1 / 6),
                   ((-1, -1), 1 / 12), ((1, 0), 1 / 6), ((-1, 0), 1 / 6))
ROAD_NOISE = 0.01
#: RISE's insertion blur, sigma 5 px on a 224 px input; scaled to the crop by default.
RISE_BLUR_SIGMA, RISE_SIDE = 5.0, 224


def default_blur_sigma(crop: int) -> float:
    """RISE's blur (sigma 5 px at 224 px) scaled to the crop side, in crop pixels.

    Examples:
        >>> default_blur_sigma(224), round(default_blur_sigma(256), 3), round(default_blur_sigma(32), 3)
        (5.0, 5.714, 0.714)
    """
    return RISE_BLUR_SIGMA * crop / RISE_SIDE


def check_imputations(imputations: list[str] | tuple[str, ...] | None) -> tuple[str, ...]:
    """The imputations asked for, each once in the order given (default ``DEFAULT_IMPUTATIONS``), or a one-line
    error naming ``IMPUTATIONS``.

    Examples:
        >>> check_imputations(None), check_imputations(["road", "blur", "road"])
        (('blur',), ('road', 'blur'))
    """
    chosen = tuple(dict.fromkeys(imputations or DEFAULT_IMPUTATIONS))
    for name in chosen:
        if name not in IMPUTATIONS:
            raise AtLocError(f"imputation {name!r} does not exist; imputations: {', '.join(IMPUTATIONS)}")
    return chosen


def blurred(x: np.ndarray, sigma: float) -> np.ndarray:
    """``cv2.GaussianBlur`` of each channel (kernel from sigma, OpenCV's default border): (B, C, S, S) -> same."""
    x = np.asarray(x, np.float32)
    out = np.empty_like(x)
    for b in range(x.shape[0]):
        for c in range(x.shape[1]):
            out[b, c] = cv2.GaussianBlur(x[b, c], (0, 0), sigmaX=sigma, sigmaY=sigma)
    return out


def road_fill(image: np.ndarray, removed: np.ndarray) -> np.ndarray:
    """ROAD's linear imputation without its noise: (C, H, W), (H, W) bool -> (C, H, W) float64.

    Every removed pixel v_i solves sum_j w_ij v_j = (sum_j w_ij) v_i over its neighbours j inside the image
    (``ROAD_NEIGHBOURS``), known neighbours on the right-hand side; kept pixels are unchanged. Every pixel removed:
    0 (the training mean), as the system then has no unique solution.

    Examples:
        >>> ramp = np.arange(9.0).reshape(1, 3, 3)
        >>> centre = np.zeros((3, 3), bool)
        >>> centre[1, 1] = True
        >>> round(float(road_fill(ramp, centre)[0, 1, 1]), 9)  # a linear image is its neighbours' weighted mean
        4.0
        >>> spot, corner = np.zeros((1, 3, 3)), np.zeros((3, 3), bool)
        >>> spot[0, 0, 1], corner[0, 0] = 1.0, True  # the corner's neighbours: 1/6, 1/6 and 1/12 of the weight
        >>> round(float(road_fill(spot, corner)[0, 0, 0]), 9)  # (1/6) / (1/6 + 1/6 + 1/12)
        0.4
        >>> float(road_fill(ramp, np.ones((3, 3), bool)).max())  # nothing left to interpolate from: the mean, 0
        0.0
    """
    c, h, w = image.shape
    flat = np.asarray(image, np.float64).reshape(c, h * w)
    unknown = np.flatnonzero(removed)
    out = flat.copy()
    n = len(unknown)
    if n == 0:
        return out.reshape(c, h, w)
    if n == h * w:
        out[:] = 0.0
        return out.reshape(c, h, w)
    variable = np.full(h * w, -1)
    variable[unknown] = np.arange(n)
    r, col = np.divmod(unknown, w)
    diagonal, rhs = np.zeros(n), np.zeros((n, c))
    ii, jj, vv = [np.arange(n)], [np.arange(n)], []
    for (dr, dc), weight in ROAD_NEIGHBOURS:
        rr, cc = r + dr, col + dc
        inside = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
        i, j = np.flatnonzero(inside), rr[inside] * w + cc[inside]
        diagonal[i] += weight
        known = variable[j] < 0
        rhs[i[known]] -= weight * flat[:, j[known]].T
        ii.append(i[~known])
        jj.append(variable[j[~known]])
        vv.append(np.full(int((~known).sum()), weight))
    system = csc_matrix((np.concatenate([-diagonal, *vv]), (np.concatenate(ii), np.concatenate(jj))), shape=(n, n))
    out[:, unknown] = spsolve(system, rhs).reshape(n, c).T
    return out.reshape(c, h, w)


def impute(x: np.ndarray, removed: np.ndarray, imputation: str, blur_sigma: float = 1.0, road_noise: float = 0.0,
           rngs: list[np.random.Generator] | None = None, blurred_x: np.ndarray | None = None) -> np.ndarray:
    """x with its removed pixels imputed: (B, C, S, S), removed (B, S, S) bool -> (B, C, S, S) float32.

    ``rngs``: one generator per frame for ROAD's noise (needed when ``road_noise`` > 0); ``blurred_x``: the blur
    of x when already computed.

    Examples:
        >>> removed = np.array([[[True, False], [False, False]]])
        >>> impute(np.ones((1, 1, 2, 2)), removed, "mean").tolist()  # the training mean, 0 in normalised units
        [[[[0.0, 1.0], [1.0, 1.0]]]]
    """
    x = np.asarray(x, np.float32)
    if imputation == "mean":
        return np.where(removed[:, None], np.float32(0), x)
    if imputation == "blur":
        fill = blurred(x, blur_sigma) if blurred_x is None else blurred_x
        return np.where(removed[:, None], fill, x)
    if imputation == "road":
        out = np.empty_like(x)
        for b in range(len(x)):
            filled = road_fill(x[b], removed[b])
            if road_noise > 0:
                filled[:, removed[b]] += road_noise * rngs[b].standard_normal((x.shape[1], int(removed[b].sum())))
            out[b] = filled
        return out
    raise AtLocError(f"imputation {imputation!r} does not exist; imputations: {', '.join(IMPUTATIONS)}")
