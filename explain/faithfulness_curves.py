"""Deletion and insertion curves in pose units (RISE, Petsiuk et al., 2018; ROAD, Rong et al., ICML 2022).

Deletion starts from x and removes the order's first blocks first
(``explain.deletion_orders``); insertion starts from the fully imputed image
(``explain.imputation``) and puts x's pixels back, the order's first blocks
first (ROAD's MoRF, and its LeRF read from the other end). The random order's
insertion reads that order from its other end (the reverse of a uniformly
random order is one too), so its images are deletion's, step k of one being
step steps - k of the other, and each is made and passed once. After each
step: the change of the saliency target, |target(x_k) - target(x)|
(``explain.saliency_targets.target_values``, normalised units), and the
position error (m) and rotation error (degrees) of the prediction against the
ground truth (denormalised as ``atloc.pose_metrics.FramePoses`` does). Areas under
the curves are trapezoids over the fraction (0..1).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from atloc.data.stats import PoseStats
from atloc.pose_metrics import FramePoses
from explain.deletion_orders import block_order, check_settings, removed_pixels, steps_blocks
from explain.imputation import IMPUTATIONS, ROAD_NOISE, blurred, impute
from explain.saliency_targets import target_values

#: Steps of each curve when none is given: an eighth of the blocks a step, 50 forward passes a frame at 256 px
#: (ten steps take 64): the sanity check and these curves of 100 frames then fit in 10 minutes on a 2-core AVX2
#: CPU (benchmarks/explain_cost.py, docs/benchmarks.md).
DEFAULT_STEPS = 8
#: Images per forward pass of the curves: the best of 4..32 at 256 px for the folded model in AVX2-only mode here,
#: a few percent ahead of 32 (docs/benchmarks.md), and a smaller peak of activations.
CURVE_BATCH = 8
CURVES = ("deletion", "insertion")
#: What each curve records after every step: the target's change, then the pose errors against the ground truth.
QUANTITIES = ("target_change", "t_error_m", "r_error_deg")
QUANTITY_LABELS = {"target_change": "|target change| (normalised)", "t_error_m": "position error (m)",
                   "r_error_deg": "rotation error (deg)"}


def frame_rng(seed: int, row: int, *stream: int) -> np.random.Generator:
    """A generator for one frame and one use of it: the same seed, frame and stream give the same numbers
    whatever else is computed.

    Examples:
        >>> draw = lambda *key: float(frame_rng(*key).random())
        >>> draw(0, 7, 1) == draw(0, 7, 1) != draw(0, 8, 1)  # the same frame and stream: the same numbers
        True
    """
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
    """The trapezoid rule over the last axis: the area under each curve.

    Args:
        y: values at the fractions, shape (..., K).
        x: the fractions, shape (K,).

    Returns:
        the area under each curve, shape (...).

    Examples:
        >>> fractions = np.array([0.0, 0.5, 1.0])
        >>> trapezoid(np.array([[0.0, 1.0, 1.0], [1.0, 1.0, 1.0]]), fractions).tolist()
        [0.75, 1.0]
    """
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
