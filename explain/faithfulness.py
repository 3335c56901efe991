"""Faithfulness in pose units: do the pixels a saliency map ranks first move the pose when they are taken away?

Deletion and insertion curves (Petsiuk et al., RISE, 2018; ROAD, Rong et al., ICML 2022) over the normalised
crop x (C, S, S) the network sees. Its pixels are grouped in square blocks of ``block`` pixels and ranked by an
order: a block's score is its mean over the order's map, highest first, ties to the lower block index (row-major),
so an order is deterministic. The orders compared (``ORDERS``):

- ``map``: the method's saliency map of the target (``explain.saliency.sequence_saliency``, cached);
- ``random``: uniform block scores drawn per frame from ``numpy.random.default_rng([seed, frame])``; insertion
  reads this order from its other end (the reverse of a uniformly random order is one too), so its images are
  deletion's, step k of one being step steps - k of the other, and each is made and passed once;
- ``input``: the input alone, |x| maximised over the channels (no model);
- ``sobel``: the input's edges, OpenCV's 3x3 Sobel magnitude of each channel of x, maximised over the channels
  (no model).

At step k of ``steps`` (fraction f = k / steps, k = 0..steps) the n_k = round(f * blocks) first blocks (halves up)
are the kept or removed ones, and removed pixels are replaced by an imputation (``IMPUTATIONS``):

- ``blur``: the same pixels of a Gaussian blur of x (``cv2.GaussianBlur``, sigma ``blur_sigma`` crop pixels,
  default RISE's 5 px at 224 px scaled to the crop: 5.7 px at 256, 0.71 at 32; OpenCV's default border,
  reflect-101);
- ``mean``: the training mean image, 0 in normalised units;
- ``road``: ROAD's noisy linear imputation: every removed pixel the weighted mean of its 8 neighbours (1/6 for the
  4 direct ones, 1/12 for the diagonals, outside the crop left out), solved as one sparse linear system over the
  removed pixels per channel, plus Gaussian noise of std ``road_noise`` (normalised units, ROAD's and Quantus'
  0.01; seeded per frame, curve, order and step): the system of Quantus' ``noisy_linear_imputation`` (tested
  equal), assembled with array operations. With nothing left to interpolate from (every pixel removed) the removed
  pixels are the training mean (0) plus the noise. Unlike blur and mean it depends on which pixels are removed,
  so each step imputes from x itself; at 256 px its solves (up to 65,536 unknowns) cost about as much as the
  forward passes.

Deletion starts from x and removes the order's first blocks first; insertion starts from the fully imputed image
and puts x's pixels back, the order's first blocks first (ROAD's MoRF, and its LeRF read from the other end).
After each step: the change of the saliency target, |target(x_k) - target(x)| (``explain.saliency.target_values``,
normalised units), and the position error (m) and rotation error (degrees) of the prediction against the ground
truth (denormalised as ``atloc.evaluate.FramePoses`` does). Areas under the curves are trapezoids over the
fraction (0..1). How to read them: for deletion a larger area of target change means the order finds what moves
the target sooner; for insertion a smaller one means it puts back what sets the target sooner. The summary gives
each order's mean areas and the map's area minus each control's.

Beside the curves, per frame, captum's ``infidelity`` (the map as the method gives it, |.| maximised over the
channels and normalised, broadcast over the channels; perturbation I ~ N(0, ``INFIDELITY_SIGMA``^2) per input
value, ``normalize=True``: the map scaled by its best factor) and ``sensitivity_max`` (the largest relative change
of the normalised map over inputs perturbed uniformly within ``SENSITIVITY_RADIUS`` per value, captum's default
perturbation), each over ``perturb_samples`` perturbations seeded per frame.

Outputs in ``RUN/explain/faithfulness/<seq>/<method>_<target>/``: ``curves.csv`` (one row per frame, imputation,
curve, order and step), ``aucs.csv`` (one row per frame, imputation, curve and order), ``frames.csv`` (one row per
frame: its errors, infidelity and sensitivity), ``summary.json`` and ``curves.png`` (the mean curves per order).

    python -m explain.faithfulness --run runs/demo/atloc --seq LOOP1 --method gradxinput --target t_norm
"""

from __future__ import annotations

import argparse
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pandas as pd
import torch
from matplotlib.figure import Figure
from scipy.sparse import csc_matrix
from scipy.sparse.linalg import spsolve
from torch import nn
from tqdm import tqdm

from atloc.command import (
    OneLineErrorParser,
    add_progress_argument,
    add_run_arguments,
    exit_process,
    non_negative_int,
    positive_int,
    run_cli,
)
from atloc.data.stats import PoseStats
from atloc.errors import AtLocError
from atloc.evaluate import FramePoses
from atloc.fileio import atomic_path, write_json_atomic
from atloc.runs import open_run
from explain.cache import check_frames, frame_batches, open_sequence, split_sequences
from explain.intervals import mean_interval
from explain.saliency import (DEFAULT_TARGET, METHODS, TARGETS, MethodOptions, check_choice, method_caption,
                              method_label, saliency_maps, seeded, sequence_saliency, target_values,
                              torch_seed)

log = logging.getLogger(__name__)

IMPUTATIONS = ("blur", "mean", "road")
#: What runs when none is named: the blur alone. At 256 px a frame's curves cost about 70 forward passes per
#: imputation, and ROAD's solves as much again (benchmarks/explain_cost.py): all three on 100 frames would take
#: over half an hour on a 2-core CPU; ``--imputation blur mean road`` asks for them.
DEFAULT_IMPUTATIONS = ("blur",)
#: Steps of each curve when none is given: an eighth of the blocks a step, 50 forward passes a frame at 256 px
#: (ten steps take 64): the sanity check and these curves of 100 frames then fit in 10 minutes on a 2-core AVX2
#: CPU (benchmarks/explain_cost.py, docs/benchmarks.md).
DEFAULT_STEPS = 8
#: Images per forward pass of the curves: the best of 4..32 at 256 px for the folded model in AVX2-only mode here,
#: a few percent ahead of 32 (docs/benchmarks.md), and a smaller peak of activations.
CURVE_BATCH = 8
ORDERS = ("map", "random", "input", "sobel")
ORDER_HELP = {"map": "the method's saliency map",
              "random": "a random order (seeded per frame; insertion reads it from the other end)",
              "input": "the input alone, |x| max over channels (no model)",
              "sobel": "Sobel edge magnitude of x, max over channels (no model)"}
CURVES = ("deletion", "insertion")
#: What each curve records after every step: the target's change, then the pose errors against the ground truth.
QUANTITIES = ("target_change", "t_error_m", "r_error_deg")
QUANTITY_LABELS = {"target_change": "|target change| (normalised)", "t_error_m": "position error (m)",
                   "r_error_deg": "rotation error (deg)"}
#: ROAD's noisy linear imputation: the neighbours of a pixel and their weights (Rong et al.; Quantus' table).
ROAD_NEIGHBOURS = (((1, 1), 1 / 12), ((0, 1), 1 / 6), ((-1, 1), 1 / 12), ((1, -1), 1 / 12), ((0, -1), 1 / 6),
                   ((-1, -1), 1 / 12), ((1, 0), 1 / 6), ((-1, 0), 1 / 6))
ROAD_NOISE = 0.01
#: RISE's insertion blur, sigma 5 px on a 224 px input; scaled to the crop by default.
RISE_BLUR_SIGMA, RISE_SIDE = 5.0, 224
INFIDELITY_SIGMA = 0.1  # normalised input units: about 2.5% of a channel's range for a std of a quarter of it
SENSITIVITY_RADIUS = 0.02  # captum's default L-infinity radius, normalised input units
PERTURB_SAMPLES = 4


def default_block(crop: int) -> int:
    """The block side for a crop: the largest divisor of the crop not above max(4, crop // 32) (8 at 256, 7 at
    224, 4 at 32 and 64), so a block is a few percent of the side and the blocks tile the crop."""
    limit = max(4, crop // 32)
    return max(d for d in range(1, min(limit, crop) + 1) if crop % d == 0)


def default_blur_sigma(crop: int) -> float:
    """RISE's blur (sigma 5 px at 224 px) scaled to the crop side, in crop pixels."""
    return RISE_BLUR_SIGMA * crop / RISE_SIDE


def check_settings(crop: int, block: int, steps: int) -> int:
    """The number of blocks (``(crop / block)^2``), or a one-line error naming the value that does not fit."""
    if block < 1 or crop % block:
        raise AtLocError(f"block {block}: must divide the crop side {crop} (e.g. {default_block(crop)})")
    blocks = (crop // block) ** 2
    if steps < 1 or steps > blocks:
        raise AtLocError(f"steps {steps}: must be 1..{blocks}, the blocks of a {crop} px crop in {block} px blocks")
    return blocks


def block_scores(maps: np.ndarray, block: int) -> np.ndarray:
    """Each block's mean of the map: (B, S, S) -> (B, (S / block)^2), blocks row-major."""
    b, s, _ = maps.shape
    g = s // block
    return np.asarray(maps, np.float64).reshape(b, g, block, g, block).mean(axis=(2, 4)).reshape(b, g * g)


def block_order(scores: np.ndarray) -> np.ndarray:
    """Blocks highest score first, ties to the lower block index: (B, N) -> (B, N) int64 block indices."""
    return np.argsort(-np.asarray(scores, np.float64), axis=1, kind="stable")


def steps_blocks(steps: int, blocks: int) -> np.ndarray:
    """Blocks taken at each step, round(k / steps * blocks) with halves up, exactly in integers: (steps + 1,)."""
    k = np.arange(steps + 1)
    return (2 * k * blocks + steps) // (2 * steps)


def input_map(x: np.ndarray) -> np.ndarray:
    """The input-alone order's map, |x| maximised over the channels: (B, C, S, S) -> (B, S, S)."""
    return np.abs(np.asarray(x, np.float64)).max(axis=1)


def sobel_map(x: np.ndarray) -> np.ndarray:
    """OpenCV's 3x3 Sobel gradient magnitude of each channel, maximised over them: (B, C, S, S) -> (B, S, S)."""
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
    seed alone. (B,) -> (B, blocks)."""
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
    everything else (it has put those back). -> (B, S, S) bool."""
    b, n = order.shape
    g = math.isqrt(n)
    rank = np.empty_like(order)
    rank[np.arange(b)[:, None], order] = np.arange(n)  # rank[b, j]: block j's place in the order
    first = rank < taken
    removed = first if curve == "deletion" else ~first
    return removed.reshape(b, g, 1, g, 1).repeat(block, 2).repeat(block, 4).reshape(b, g * block, g * block)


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


def frame_rng(seed: int, row: int, *stream: int) -> np.random.Generator:
    """A generator for one frame and one use of it: the same seed, frame and stream give the same numbers
    whatever else is computed."""
    return np.random.default_rng([seed, int(row), *stream])


@torch.inference_mode()
def model_outputs(model: nn.Module, images: np.ndarray | torch.Tensor, batch_size: int = 64) -> np.ndarray:
    """The network's outputs for normalised images, in eval mode: (N, C, S, S) -> (N, 6) float64. The batches go
    in channels-last, the layout an inference copy's weights are in (``PoseRegressor.inference_copy``)."""
    model.eval()
    images = torch.as_tensor(images, dtype=torch.float32)
    parts = [model(images[i:i + batch_size].contiguous(memory_format=torch.channels_last)).double()
             for i in range(0, len(images), batch_size)]
    return torch.cat(parts).numpy() if parts else np.zeros((0, 6))


@dataclass(frozen=True)
class Settings:
    """How the curves are made (each value is written to the summary)."""

    steps: int = DEFAULT_STEPS
    block: int = 4
    imputations: tuple[str, ...] = IMPUTATIONS
    blur_sigma: float = 1.0
    road_noise: float = ROAD_NOISE
    seed: int = 0


@dataclass
class Curves:
    """Deletion and insertion curves of B frames. ``values[q]``: (imputations, curves, orders, B, steps + 1) for
    each of ``QUANTITIES`` and for ``target``, the target itself after each step (signed, normalised units);
    ``base``: the unperturbed frames' target, t_error_m and r_error_deg, each (B,)."""

    fractions: np.ndarray
    imputations: tuple[str, ...]
    orders: tuple[str, ...]
    values: dict[str, np.ndarray]
    base: dict[str, np.ndarray] = field(default_factory=dict)

    def aucs(self) -> dict[str, np.ndarray]:
        """Areas under every curve (trapezoids over the fraction): quantity -> (imputations, curves, orders, B)."""
        return {q: trapezoid(self.values[q], self.fractions) for q in QUANTITIES}


def trapezoid(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The trapezoid rule over the last axis: (..., K), (K,) -> (...)."""
    return ((y[..., 1:] + y[..., :-1]) / 2 * np.diff(x)).sum(axis=-1)


def curve_quantities(outputs: np.ndarray, target: str, base_target: np.ndarray, truth: np.ndarray | None,
                     poses: np.ndarray | None, pose_stats: PoseStats) -> dict[str, np.ndarray]:
    """From outputs (B, K, 6) of perturbed frames: the target, |target - base_target| and both pose errors,
    each (B, K).

    truth: (B, 6) normalised ground truth (``pose_error`` needs it); poses: (B, 4, 4) true poses (None: NaN
    errors)."""
    b, k, _ = outputs.shape
    flat = torch.from_numpy(outputs.reshape(b * k, 6))
    truth_rows = None if truth is None else torch.as_tensor(truth, dtype=torch.float64).repeat_interleave(k, 0)
    values = target_values(flat, target, truth_rows).numpy().reshape(b, k)
    out = {"target": values, "target_change": np.abs(values - base_target[:, None])}
    if poses is None:
        out["t_error_m"] = out["r_error_deg"] = np.full((b, k), np.nan)
    else:  # FramePoses reads only the poses of the index it is given: these frames', once per output row
        framed = FramePoses.from_outputs(outputs.reshape(b * k, 6), SimpleNamespace(poses=np.repeat(poses, k, 0)),
                                         pose_stats)
        out["t_error_m"], out["r_error_deg"] = framed.t_error_m.reshape(b, k), framed.r_error_deg.reshape(b, k)
    return out


def faithfulness_curves(model: nn.Module, x: np.ndarray | torch.Tensor, scores: dict[str, np.ndarray], target: str,
                        settings: Settings, rows: np.ndarray | None = None, truth: np.ndarray | None = None,
                        poses: np.ndarray | None = None, pose_stats: PoseStats | None = None, batch_size: int = 64,
                        bar: tqdm | None = None) -> Curves:
    """Deletion and insertion curves of B frames for every order and imputation.

    x: (B, C, S, S) normalised crops; scores: order -> (B, blocks) block scores (``order_scores``; the order is
    ``block_order`` of them); rows (B,): the frames' rows in the sequence (they seed ROAD's noise; default
    0..B-1); truth (B, 6), poses (B, 4, 4), pose_stats: as ``curve_quantities``. The unperturbed image goes
    through the model once, and per imputation the fully imputed one (deletion's last step, insertion's first) and
    every inner step of every curve and order in one pass of full batches, an image made once however many
    steps remove its pixels (so B frames hold 2 x orders x (steps - 1) + 1 perturbed images each at a time, less
    the random order's insertion, which reads deletion's: 50 at 8 steps, 39 MB a frame at 256 px).
    ``bar`` is advanced once per frame, curve and order.
    """
    x = np.asarray(x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else x, np.float32)
    b, _, side, _ = x.shape
    rows = np.arange(b) if rows is None else np.asarray(rows)
    pose_stats = pose_stats or PoseStats.identity()
    blocks = check_settings(side, settings.block, settings.steps)
    taken = steps_blocks(settings.steps, blocks)
    fractions = np.arange(settings.steps + 1) / settings.steps
    orders = tuple(scores)
    shape = (len(settings.imputations), len(CURVES), len(orders), b, settings.steps + 1)
    values = {q: np.empty(shape) for q in ("target", *QUANTITIES)}
    base_outputs = model_outputs(model, x, batch_size)
    base_target = target_values(torch.from_numpy(base_outputs), target,
                                None if truth is None else torch.as_tensor(truth, dtype=torch.float64)).numpy()
    base = curve_quantities(base_outputs[:, None], target, base_target, truth, poses, pose_stats)
    ordered = {name: block_order(s) for name, s in scores.items()}

    def curve_order(c: int, o: int) -> np.ndarray:
        # insertion reads the random order from its other end: still a uniformly random order, and its images
        # are deletion's (step k of one is step steps - k of the other), made and passed once
        order = ordered[orders[o]]
        return order[:, ::-1] if orders[o] == "random" and CURVES[c] == "insertion" else order

    for i, imputation in enumerate(settings.imputations):
        blur = blurred(x, settings.blur_sigma) if imputation == "blur" else None
        # which step of which curve and order needs an image of its own: none removed is x, all removed is the
        # fully imputed image, the same for every curve and order; an inner step whose removed pixels another
        # step already removes (for every frame) reads that step's image
        removed_counts = {(c, o, k): n if curve == "deletion" else blocks - n for c, curve in enumerate(CURVES)
                          for o in range(len(orders)) for k, n in enumerate(taken)}
        made: dict[bytes, int] = {}  # the removed pixels (packed) -> the image's place in the stack
        inner: dict[tuple[int, int, int], int] = {}
        masks = []
        for key, n in removed_counts.items():
            if 0 < n < blocks:
                c, o, k = key
                removed = removed_pixels(curve_order(c, o), int(taken[k]), settings.block, CURVES[c])
                packed = np.packbits(removed).tobytes()
                if packed not in made:
                    made[packed] = 1 + len(masks)
                    masks.append((key, removed))
                inner[key] = made[packed]
        # every perturbed image of this imputation goes through the model in one pass (full batches): the fully
        # imputed one first, then the inner steps
        stack = np.empty((1 + len(masks), *x.shape), np.float32)
        stack[0] = impute(x, np.ones((b, side, side), bool), imputation, settings.blur_sigma, settings.road_noise,
                          [frame_rng(settings.seed, r, 0) for r in rows], blur)
        for j, ((c, o, k), removed) in enumerate(masks, start=1):
            stack[j] = impute(x, removed, imputation, settings.blur_sigma, settings.road_noise,
                              [frame_rng(settings.seed, r, 1 + c, o, k) for r in rows], blur)
        del masks
        passed = model_outputs(model, stack.reshape(-1, *x.shape[1:]), batch_size).reshape(len(stack), b, 6)
        outputs = np.empty((len(CURVES), len(orders), b, settings.steps + 1, 6))
        for (c, o, k), n in removed_counts.items():
            outputs[c, o, :, k] = base_outputs if n == 0 else passed[0]
        for (c, o, k), j in inner.items():
            outputs[c, o, :, k] = passed[j]
        for c in range(len(CURVES)):
            for o in range(len(orders)):
                for q, v in curve_quantities(outputs[c, o], target, base_target, truth, poses, pose_stats).items():
                    values[q][i, c, o] = v
        if bar is not None:
            bar.update(b * len(CURVES) * len(orders))
    unperturbed = {"target": base_target, **{q: base[q][:, 0] for q in ("t_error_m", "r_error_deg")}}
    return Curves(fractions, tuple(settings.imputations), orders, values, unperturbed)


def infidelity_scores(model: nn.Module, x: torch.Tensor, maps: torch.Tensor, target: str, truth: torch.Tensor | None,
                      rows: np.ndarray, seed: int, samples: int = PERTURB_SAMPLES,
                      sigma: float = INFIDELITY_SIGMA) -> np.ndarray:
    """captum's infidelity of each frame's map (B, S, S), broadcast over the channels, against perturbations
    I ~ N(0, sigma^2) of x (B, C, S, S), ``normalize=True``; seeded per frame. -> (B,) float64."""
    from captum.metrics import infidelity

    def forward(inp: torch.Tensor, truth_rows: torch.Tensor | None) -> torch.Tensor:
        return target_values(model(inp.contiguous(memory_format=torch.channels_last)), target, truth_rows)

    def perturb(inp: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        noise = torch.randn_like(inp) * sigma
        return noise, inp - noise

    model.eval()
    out = []
    with torch.no_grad():
        for i, row in enumerate(rows):
            attr = maps[i:i + 1, None].expand_as(x[i:i + 1]).float()
            with seeded(torch_seed(seed, row, 0), x.device):
                out.append(float(infidelity(forward, perturb, x[i:i + 1], attr, n_perturb_samples=samples,
                                            additional_forward_args=(None if truth is None else truth[i:i + 1],),
                                            normalize=True)))
    return np.array(out)


def sensitivity_scores(model: nn.Module, x: torch.Tensor, method: str, target: str, truth: torch.Tensor | None,
                       rows: np.ndarray, seed: int, options: MethodOptions = MethodOptions(),
                       samples: int = PERTURB_SAMPLES, radius: float = SENSITIVITY_RADIUS) -> np.ndarray:
    """captum's sensitivity_max of the method's normalised map (``saliency_maps``) for each frame of x (B, C, S, S):
    the largest |map(x + d) - map(x)| / |map(x)| (Frobenius) over d uniform in [-radius, radius]; seeded per frame.
    -> (B,) float64."""
    from captum.metrics import sensitivity_max

    row = 0

    def explain(inp: torch.Tensor | tuple, additional_forward_args: tuple) -> tuple[torch.Tensor]:
        # captum passes the inputs as a tuple and iterates over what this returns: a tuple of explanations. Every
        # perturbed copy is the frame's: its map draws the frame's own SmoothGrad noise, so only the perturbation
        # differs between the map of x and of x + d
        inp = inp[0] if isinstance(inp, tuple) else inp
        return (saliency_maps(model, inp, method, target, additional_forward_args[0], options,
                              rows=np.full(len(inp), row)),)

    out = []
    for i, row in enumerate(rows):
        with seeded(torch_seed(seed, row, 1), x.device):
            out.append(float(sensitivity_max(explain, x[i:i + 1], perturb_radius=radius, n_perturb_samples=samples,
                                             additional_forward_args=(None if truth is None else truth[i:i + 1],))))
    return np.array(out)


# ---------------------------------------------------------------------------------------------------- tables


def curve_table(curves: Curves, rows: np.ndarray, frame_ids: np.ndarray) -> pd.DataFrame:
    """One row per frame, imputation, curve, order and step: the fraction and every quantity."""
    i, c, o, b, k = np.indices(curves.values["target_change"].shape).reshape(5, -1)
    table = pd.DataFrame({"frame": rows[b], "frame_id": frame_ids[b], "imputation": np.array(curves.imputations)[i],
                          "curve": np.array(CURVES)[c], "order": np.array(curves.orders)[o], "step": k,
                          "fraction": curves.fractions[k]})
    for q in ("target", *QUANTITIES):
        table[q] = curves.values[q].reshape(-1)
    return table


def auc_table(curves: Curves, rows: np.ndarray, frame_ids: np.ndarray) -> pd.DataFrame:
    """One row per frame, imputation, curve and order: the area under each quantity's curve (``auc_<quantity>``)."""
    aucs = curves.aucs()
    i, c, o, b = np.indices(aucs["target_change"].shape).reshape(4, -1)
    table = pd.DataFrame({"frame": rows[b], "frame_id": frame_ids[b], "imputation": np.array(curves.imputations)[i],
                          "curve": np.array(CURVES)[c], "order": np.array(curves.orders)[o]})
    for q in QUANTITIES:
        table[f"auc_{q}"] = aucs[q].reshape(-1)
    return table


def difference_row(per_frame: np.ndarray, curve: str) -> dict:
    """The mean over frames (in time order) of the map's area minus a control's, its interval
    (``explain.intervals.mean_interval``, frames alike for a while count as fewer) and whether the map beats the
    control beyond it: a larger area for deletion (what it removes first moves the pose sooner), a smaller one
    for insertion; None when the sequence is too short for an honest interval."""
    iv = mean_interval(np.asarray(per_frame, np.float64))
    if not (math.isfinite(iv.lo) and math.isfinite(iv.hi)):
        beats = None
    else:
        beats = bool(iv.lo > 0) if curve == "deletion" else bool(iv.hi < 0)
    return {"mean": iv.estimate, "lo": iv.lo, "hi": iv.hi, "beats": beats, "interval": iv.method,
            "reason": iv.reason}


def summary(curves: Curves, infidelity: np.ndarray, sensitivity: np.ndarray) -> dict:
    """Mean areas per imputation, curve and order, the map's minus each control's, mean curves, captum's means."""
    aucs = curves.aucs()
    out: dict = {"auc": {}, "map_minus": {}, "mean_curves": {}}
    for i, imputation in enumerate(curves.imputations):
        for d in ("auc", "map_minus", "mean_curves"):
            out[d][imputation] = {}
        for c, curve in enumerate(CURVES):
            out["auc"][imputation][curve] = {name: {q: float(np.nanmean(aucs[q][i, c, o])) for q in QUANTITIES}
                                             for o, name in enumerate(curves.orders)}
            out["mean_curves"][imputation][curve] = {
                name: {q: np.nanmean(curves.values[q][i, c, o], axis=0).tolist() for q in QUANTITIES}
                for o, name in enumerate(curves.orders)}
            if "map" in curves.orders:
                m = curves.orders.index("map")
                out["map_minus"][imputation][curve] = {
                    name: {q: difference_row(aucs[q][i, c, m] - aucs[q][i, c, o], curve) for q in QUANTITIES}
                    for o, name in enumerate(curves.orders) if name != "map"}
    out["captum"] = {"infidelity": {"mean": float(np.nanmean(infidelity)), "median": float(np.nanmedian(infidelity))},
                     "sensitivity_max": {"mean": float(np.nanmean(sensitivity)),
                                         "median": float(np.nanmedian(sensitivity))}}
    return out


def curves_figure(fractions: np.ndarray, means: np.ndarray, imputations: tuple[str, ...], orders: tuple[str, ...],
                  title: str = "") -> Figure:
    """The mean curves per order. means: (imputations, curves, orders, quantities, steps + 1), ``QUANTITIES`` in
    order; one row of panels per quantity, one column per imputation and curve, the area in each legend."""
    n_cols = len(imputations) * len(CURVES)
    fig = Figure(figsize=(3.2 * n_cols, 2.6 * len(QUANTITIES) + 0.5), layout="constrained")
    axes = np.asarray(fig.subplots(len(QUANTITIES), n_cols, squeeze=False))
    for i, imputation in enumerate(imputations):
        for c, curve in enumerate(CURVES):
            col = i * len(CURVES) + c
            for q, quantity in enumerate(QUANTITIES):
                ax = axes[q, col]
                for o, name in enumerate(orders):
                    y = means[i, c, o, q]
                    ax.plot(fractions, y, marker=".", label=f"{name} ({trapezoid(y, fractions):.3g})")
                ax.set_title(f"{curve}, {imputation}", fontsize=9)
                ax.set_xlabel("fraction of blocks " + ("removed" if curve == "deletion" else "put back"), fontsize=8)
                ax.set_ylabel(QUANTITY_LABELS[quantity], fontsize=8)
                ax.grid(alpha=0.3)
                ax.legend(fontsize=7, title="order (area)", title_fontsize=7)
    if title:
        fig.suptitle(title)
    return fig


def mean_curves(curves: Curves) -> np.ndarray:
    """(imputations, curves, orders, quantities, steps + 1): the curves averaged over frames, for ``curves_figure``."""
    return np.stack([np.nanmean(curves.values[q], axis=3) for q in QUANTITIES], axis=3)


# ------------------------------------------------------------------------------------------------------ main


def check_imputations(imputations: list[str] | tuple[str, ...] | None) -> tuple[str, ...]:
    chosen = tuple(dict.fromkeys(imputations or DEFAULT_IMPUTATIONS))
    for name in chosen:
        if name not in IMPUTATIONS:
            raise AtLocError(f"imputation {name!r} does not exist; imputations: {', '.join(IMPUTATIONS)}")
    return chosen


def main(run: Path, seq: str | None = None, method: str = "gradxinput", target: str | None = None,
         frames: list[int] | None = None, imputation: list[str] | None = None, steps: int = DEFAULT_STEPS,
         block: int | None = None, seed: int = 0, blur_sigma: float | None = None, road_noise: float = ROAD_NOISE,
         perturb_samples: int = PERTURB_SAMPLES, checkpoint: str = "auto", root: Path | None = None,
         out: Path | None = None, batch_size: int = 32, overwrite: bool = False, progress: bool = True) -> Path:
    """Deletion and insertion curves of one sequence's frames (default all) for the map of ``method`` and
    ``target`` beside the control orders, with captum's infidelity and sensitivity; returns the output folder
    (``RUN/explain/faithfulness/<seq>/<method>_<target>``). ``seed``: the random order, ROAD's noise, captum's
    perturbations and SmoothGrad's noise."""
    target = check_choice(method, target)
    imputations = check_imputations(imputation)
    if blur_sigma is not None and not blur_sigma > 0:
        raise AtLocError(f"blur sigma {blur_sigma}: must be above 0 (crop pixels)")
    if not road_noise >= 0:
        raise AtLocError(f"ROAD noise {road_noise}: must be 0 or more (normalised units)")
    opened = open_run(run, checkpoint, root)
    crop = opened.config.data.crop_size
    block = default_block(crop) if block is None else block
    blocks = check_settings(crop, block, steps)
    sigma = default_blur_sigma(crop) if blur_sigma is None else float(blur_sigma)
    settings = Settings(steps, block, imputations, sigma, float(road_noise), seed)
    ref = open_sequence(opened, seq or split_sequences(opened, "test")[0])
    rows = check_frames(ref, frames)
    options = MethodOptions(seed=seed)
    maps = sequence_saliency(ref, method, target, rows, batch_size, options=options, overwrite=overwrite,
                             progress=progress)
    where = {int(r): i for i, r in enumerate(rows)}
    model = opened.model
    model.eval()
    fast = model.inference_copy()  # the curves' and infidelity's forward passes, no gradients
    truth_all = ref.dataset.targets
    poses_all = ref.index.poses
    frame_ids = ref.index.sequences[0].frame_ids.astype(np.int64)
    parts: list[Curves] = []
    infidelity, sensitivity = [], []
    per_chunk = max(1, batch_size // steps)  # a chunk's perturbed images of one curve make about one batch
    bar = tqdm(total=len(rows) * len(imputations) * len(CURVES) * len(ORDERS), disable=not progress,
               desc=f"faithfulness {method} {target} {ref.label}", unit="curve", leave=False)
    with bar:
        for chunk_rows, _, x in frame_batches(ref, per_chunk, rows):
            k = [where[int(r)] for r in chunk_rows]
            chunk_maps = maps[k]
            truth = truth_all[chunk_rows]
            scores = order_scores(x.numpy(), chunk_maps, chunk_rows, block, seed)
            parts.append(faithfulness_curves(fast, x, scores, target, settings, chunk_rows, truth.numpy(),
                                             poses_all[chunk_rows], opened.stats.pose, CURVE_BATCH, bar))
            infidelity.append(infidelity_scores(fast, x, torch.from_numpy(chunk_maps), target, truth, chunk_rows,
                                                seed, perturb_samples))
            sensitivity.append(sensitivity_scores(model, x, method, target, truth, chunk_rows, seed, options,
                                                  perturb_samples))
    curves = Curves(parts[0].fractions, parts[0].imputations, parts[0].orders,
                    {q: np.concatenate([p.values[q] for p in parts], axis=3) for q in parts[0].values},
                    {q: np.concatenate([p.base[q] for p in parts]) for q in parts[0].base})
    infid, sens = np.concatenate(infidelity), np.concatenate(sensitivity)
    name, what = method_label(method, opened, crop), method_caption(method, target, opened, crop, options)
    out = Path(out) if out is not None else opened.dir.path / "explain" / "faithfulness" / ref.stem / f"{name}_{target}"
    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(out / "curves.csv") as tmp:
        curve_table(curves, rows, frame_ids[rows]).to_csv(tmp, index=False)
    with atomic_path(out / "aucs.csv") as tmp:
        auc_table(curves, rows, frame_ids[rows]).to_csv(tmp, index=False)
    frame_table = pd.DataFrame({"frame": rows, "frame_id": frame_ids[rows], "target": curves.base["target"],
                                "t_error_m": curves.base["t_error_m"], "r_error_deg": curves.base["r_error_deg"],
                                "infidelity": infid, "sensitivity_max": sens})
    with atomic_path(out / "frames.csv") as tmp:
        frame_table.to_csv(tmp, index=False)
    result = {
        "sequence": ref.label, "method": method, "target": target, "caption": what, "frames": len(rows),
        "crop": crop, "block": block, "blocks": blocks, "steps": steps, "fractions": curves.fractions.tolist(),
        "seed": seed, "orders": {o: ORDER_HELP[o] for o in ORDERS},
        "imputations": {i: {"blur": {"sigma_px": sigma, "border": "reflect-101 (OpenCV's default)"},
                            "mean": {"value": 0.0, "units": "normalised (the training mean image)"},
                            "road": {"noise_std": float(road_noise), "units": "normalised"}}[i] for i in imputations},
        "reading": {"deletion": "larger area of target change: the order finds what moves the target sooner",
                    "insertion": "smaller area of target change: the order puts back what sets the target sooner"},
        "captum_settings": {"infidelity": {"perturbation": f"I ~ N(0, {INFIDELITY_SIGMA}^2) per input value",
                                           "normalize": True, "n_perturb_samples": perturb_samples},
                            "sensitivity_max": {"perturbation": f"uniform in [-{SENSITIVITY_RADIUS}, "
                                                                f"{SENSITIVITY_RADIUS}] per input value",
                                                "n_perturb_samples": perturb_samples}},
        **summary(curves, infid, sens),
    }
    write_json_atomic(out / "summary.json", result)
    with atomic_path(out / "curves.png") as tmp:
        curves_figure(curves.fractions, mean_curves(curves), curves.imputations, curves.orders,
                      f"{ref.label}: {what}, {len(rows)} frames, {block} px blocks").savefig(tmp, dpi=100)
    for imputation_name in imputations:
        diff = result["map_minus"][imputation_name]
        said = []
        for curve in CURVES:
            d = diff[curve]["random"]["target_change"]
            beats = {True: "beats random", False: "does not beat random", None: d["reason"]}[d["beats"]]
            said.append(f"{curve} {d['mean']:+.4g} [{d['lo']:+.4g}, {d['hi']:+.4g}]: {beats}")
        print(f"{ref.label} {what}, {imputation_name}: area of target change, map minus random: {'; '.join(said)}")
    print(f"wrote curves, areas, frames (CSV), summary.json and curves.png to {out}")
    return out


def build_parser(prog: str = "python -m explain.faithfulness") -> argparse.ArgumentParser:
    parser = OneLineErrorParser(prog=prog, description=__doc__.splitlines()[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="orders:\n" + "\n".join(f"  {k:7s} {v}" for k, v in ORDER_HELP.items()))
    add_run_arguments(parser)
    parser.add_argument("--seq", default=None, help="sequence or alias (default: the test split's first)")
    parser.add_argument("--method", default="gradxinput", help=f"one of {', '.join(METHODS)}")
    parser.add_argument("--target", default=None, help=f"one of {', '.join(TARGETS)} (default {DEFAULT_TARGET})")
    parser.add_argument("--frames", type=int, nargs="+", default=None, help="frame rows (default: all)")
    parser.add_argument("--imputation", nargs="+", default=None,
                        help=f"one or more of {', '.join(IMPUTATIONS)} (default: {', '.join(DEFAULT_IMPUTATIONS)}; "
                             "ROAD's costs about twice the others at 256 px)")
    parser.add_argument("--steps", type=positive_int, default=DEFAULT_STEPS,
                        help=f"steps of each curve (default {DEFAULT_STEPS}: an eighth of the blocks a step)")
    parser.add_argument("--block", type=positive_int, default=None,
                        help="block side in crop pixels (default: 8 at 256 px, 4 at 32 px)")
    parser.add_argument("--seed", type=non_negative_int, default=0,
                        help="seed of the random order, ROAD's noise and captum's perturbations (default 0)")
    parser.add_argument("--blur-sigma", type=float, default=None,
                        help="blur imputation's sigma in crop pixels (default: 5 px at 224, scaled)")
    parser.add_argument("--road-noise", type=float, default=ROAD_NOISE,
                        help=f"std of ROAD's noise, normalised units (default {ROAD_NOISE})")
    parser.add_argument("--perturb-samples", type=positive_int, default=PERTURB_SAMPLES,
                        help=f"perturbations of captum's infidelity and sensitivity_max (default {PERTURB_SAMPLES})")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default RUN/explain/faithfulness/...)")
    parser.add_argument("--batch-size", type=positive_int, default=32)
    parser.add_argument("--overwrite", action="store_true", help="recompute the cached maps")
    add_progress_argument(parser)
    return parser


def cli(argv: list[str] | None = None, prog: str = "python -m explain.faithfulness") -> int:
    """The command line: exit status 0, or 2 with a one-line error on stderr."""
    return run_cli(main, build_parser(prog), argv)


if __name__ == "__main__":
    exit_process(cli())
