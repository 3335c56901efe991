"""The orders a faithfulness curve takes pixels in: square blocks ranked by a map, and the control orders.

The normalised crop x (C, S, S) is grouped in square blocks of ``block``
pixels (``default_block``: a few percent of the side) and ranked by an order:
a block's score is its mean over the order's map, highest first, ties to the
lower block index (row-major), so an order is deterministic. The orders
(``ORDERS``): ``map``, the method's saliency map; ``random``, uniform block
scores drawn per frame from ``numpy.random.default_rng([seed, frame])``;
``input``, the input alone, |x| maximised over the channels; ``sobel``, the
input's edges, OpenCV's 3x3 Sobel magnitude of each channel of x, maximised
over the channels (the last two need no model). At step k of ``steps``,
round(k / steps * blocks) blocks (halves up) are the removed or kept ones
(``steps_blocks``, ``removed_pixels``).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from atloc.errors import AtLocError

ORDERS = ("map", "random", "input", "sobel")
ORDER_HELP = {"map": "the method's saliency map",
              "random": "a random order (seeded per frame; insertion reads it from the other end)",
              "input": "the input alone, |x| max over channels (no model)",
              "sobel": "Sobel edge magnitude of x, max over channels (no model)"}


def default_block(crop: int) -> int:
    """The block side for a crop: the largest divisor of the crop not above max(4, crop // 32) (8 at 256, 7 at
    224, 4 at 32 and 64), so a block is a few percent of the side and the blocks tile the crop.

    Examples:
        >>> default_block(256), default_block(224), default_block(32)
        (8, 7, 4)
    """
    limit = max(4, crop // 32)
    return max(d for d in range(1, min(limit, crop) + 1) if crop % d == 0)


def check_settings(crop: int, block: int, steps: int) -> int:
    """The number of blocks (``(crop / block)^2``), or a one-line error naming the value that does not fit.

    Examples:
        >>> check_settings(32, 4, 8)
        64
        >>> check_settings(32, 5, 8)
        Traceback (most recent call last):
        ...
        atloc.errors.AtLocError: block 5: must divide the crop side 32 (e.g. 4)
    """
    if block < 1 or crop % block:
        raise AtLocError(f"block {block}: must divide the crop side {crop} (e.g. {default_block(crop)})")
    blocks = (crop // block) ** 2
    if steps < 1 or steps > blocks:
        raise AtLocError(f"steps {steps}: must be 1..{blocks}, the blocks of a {crop} px crop in {block} px blocks")
    return blocks


def block_scores(maps: np.ndarray, block: int) -> np.ndarray:
    """Each block's mean of the map: (B, S, S) -> (B, (S / block)^2), blocks row-major.

    Examples:
        >>> block_scores(np.arange(16.0).reshape(1, 4, 4), 2).tolist()  # the four 2 x 2 blocks' means
        [[2.5, 4.5, 10.5, 12.5]]
    """
    b, s, _ = maps.shape
    g = s // block
    return np.asarray(maps, np.float64).reshape(b, g, block, g, block).mean(axis=(2, 4)).reshape(b, g * g)


def block_order(scores: np.ndarray) -> np.ndarray:
    """Blocks highest score first, ties to the lower block index: (B, N) -> (B, N) int64 block indices.

    Examples:
        >>> block_order(np.array([[0.5, 1.0, 0.5, 1.0, 0.0]])).tolist()
        [[1, 3, 0, 2, 4]]
    """
    return np.argsort(-np.asarray(scores, np.float64), axis=1, kind="stable")


def steps_blocks(steps: int, blocks: int) -> np.ndarray:
    """Blocks taken at each step, round(k / steps * blocks) with halves up, exactly in integers: (steps + 1,).

    Examples:
        >>> steps_blocks(4, 10).tolist()  # 2.5 and 7.5 round up
        [0, 3, 5, 8, 10]
    """
    k = np.arange(steps + 1)
    return (2 * k * blocks + steps) // (2 * steps)


def input_map(x: np.ndarray) -> np.ndarray:
    """The input-alone order's map, |x| maximised over the channels: (B, C, S, S) -> (B, S, S).

    Examples:
        >>> input_map(np.array([[[[1.0, -3.0]], [[2.0, 0.0]]]])).tolist()
        [[[2.0, 3.0]]]
    """
    return np.abs(np.asarray(x, np.float64)).max(axis=1)


def sobel_map(x: np.ndarray) -> np.ndarray:
    """OpenCV's 3x3 Sobel gradient magnitude of each channel, maximised over them: (B, C, S, S) -> (B, S, S).

    Examples:
        >>> x = np.zeros((1, 3, 4, 4))
        >>> x[0, 1, :, 2:] = 1  # a vertical edge in the second channel
        >>> sobel_map(x)[0, 0].tolist()
        [0.0, 4.0, 4.0, 0.0]
    """
    x = np.asarray(x, np.float32)
    out = np.zeros((x.shape[0], *x.shape[2:]), np.float64)
    for b in range(x.shape[0]):
        for c in range(x.shape[1]):
            gx = cv2.Sobel(x[b, c], cv2.CV_32F, 1, 0, ksize=3)
            gy = cv2.Sobel(x[b, c], cv2.CV_32F, 0, 1, ksize=3)
            out[b] = np.maximum(out[b], np.hypot(gx, gy))
    return out


def random_scores(rows: np.ndarray, blocks: int, seed: int) -> np.ndarray:
    """Uniform block scores per frame, from ``default_rng([seed, frame])``: a frame's order depends on it and the
    seed alone. (B,) -> (B, blocks).

    Examples:
        >>> both = random_scores(np.array([3, 4]), 4, seed=1)
        >>> bool((random_scores(np.array([4]), 4, seed=1)[0] == both[1]).all())  # frame 4's, in any batch
        True
    """
    return np.stack([np.random.default_rng([seed, int(r)]).random(blocks) for r in rows])


def order_scores(x: np.ndarray, maps: np.ndarray, rows: np.ndarray, block: int, seed: int,
                 orders: tuple[str, ...] = ORDERS) -> dict[str, np.ndarray]:
    """The block scores of every order: x (B, C, S, S) normalised, maps (B, S, S) -> order -> (B, blocks)."""
    blocks = (x.shape[-1] // block) ** 2
    make = {"map": lambda: block_scores(maps, block), "random": lambda: random_scores(rows, blocks, seed),
            "input": lambda: block_scores(input_map(x), block), "sobel": lambda: block_scores(sobel_map(x), block)}
    return {name: make[name]() for name in orders}


def removed_pixels(order: np.ndarray, taken: int, block: int, curve: str) -> np.ndarray:
    """The pixels imputed after ``taken`` blocks of ``order`` (B, N): deletion removes those blocks, insertion
    everything else (it has put those back). -> (B, S, S) bool.

    Examples:
        >>> order = np.array([[3, 0, 1, 2]])  # four 1-pixel blocks of a 2 x 2 image, block 3 first
        >>> removed_pixels(order, 1, 1, "deletion").astype(int).tolist()
        [[[0, 0], [0, 1]]]
        >>> removed_pixels(order, 1, 1, "insertion").astype(int).tolist()
        [[[1, 1], [1, 0]]]
    """
    b, n = order.shape
    g = math.isqrt(n)
    rank = np.empty_like(order)
    rank[np.arange(b)[:, None], order] = np.arange(n)  # rank[b, j]: block j's place in the order
    first = rank < taken
    removed = first if curve == "deletion" else ~first
    return removed.reshape(b, g, 1, g, 1).repeat(block, 2).repeat(block, 4).reshape(b, g * block, g * block)
