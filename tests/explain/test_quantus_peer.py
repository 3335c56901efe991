"""The project's numbers against Quantus' (0.6) on the same inputs, the pose target wrapped as a model's column.

Quantus is written for classifiers: its metrics read ``model(x)[:, y]``. ``TargetColumn`` makes the pose target a
classifier's column 0 (and a constant column 1 where ROAD's argmax needs a second class). Quantus' conventions,
read from its source, and how each comparison is set up so both sides compute the same thing:

- PixelFlipping flips single input values (one channel of one pixel) cumulatively, most relevant first
  (``np.argsort(-a)``, not stable), ``features_in_step`` at a time, and asserts that the step divides H x W: the
  comparison runs on one-channel inputs, with a map constant on each block and distinct between blocks (so its
  unstable sort still groups whole blocks), ``features_in_step`` = the pixels of one of our steps,
  ``perturb_baseline=0.0`` (our ``mean``: 0 in normalised units; Quantus' ``"mean"`` would be the image's mean),
  ``normalise=False``, ``softmax=False``. It returns the column after each step; ours is |that - before|.
- RegionPerturbation removes one ``patch_size`` patch per step, patches ranked by their summed attribution over
  all channels: our deletion with ``steps`` = the number of blocks; it returns before - after.
- ROAD imputes from the original image at each percentage (int(H W p / 100) pixels, most relevant first) and
  scores argmax(model) == y; its indices are pixel indices of one channel, so again one-channel inputs. With
  ``noise=0.0`` on both sides the imputation is deterministic; column 1 is a threshold per frame, so ROAD's
  "accuracy" is [target after the step > threshold], compared with our ROAD deletion curve's target.
- RelevanceMassAccuracy is the share of the attribution inside a boolean mask: ``explain.distractors``'
  ``distractor_share`` on binary masks.
- MPRT compares maps of the original and randomised models by ``scipy.stats.spearmanr`` over the flattened,
  absolute (and max-normalised, which ranks ignore) maps: ``explain.similarity.spearman`` of the same two maps.

Tolerances: 1e-5 on curves (the same float32 images through the same model, in batches of other sizes), 1e-10 on
ROAD's imputation (two direct sparse solves in float64), 1e-12 on the mass share and the rank correlations.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

import explain.deletion_orders as orders
import explain.faithfulness_curves as fc
import explain.imputation as imputation
from explain.distractor_stats import distractor_share
from explain.saliency_methods import saliency_maps
from explain.saliency_targets import target_values

quantus = pytest.importorskip("quantus", reason="quantus is not installed (pip install --no-deps quantus==0.6.0)")

SIDE, BLOCK = 32, 4
GRID = SIDE // BLOCK
BLOCKS = GRID * GRID


class TinyPose(nn.Module):
    """A small nonlinear pose regressor: a 3x3 convolution, tanh, 4x4 average pools, a linear head to 6."""

    def __init__(self, channels: int = 3, seed: int = 0):
        super().__init__()
        torch.manual_seed(seed)
        self.conv = nn.Conv2d(channels, 4, 3, padding=1)
        self.head = nn.Linear(4 * 8 * 8, 6)

    def forward(self, x):
        return self.head(nn.functional.avg_pool2d(torch.tanh(self.conv(x)), 4).flatten(1))


class TargetColumn(nn.Module):
    """(B, 2): column 0 the pose target of ``pose``'s output, column 1 a constant (ROAD's second class)."""

    def __init__(self, pose: nn.Module, target: str, constant: float = 0.0):
        super().__init__()
        self.pose, self.target, self.constant = pose, target, constant

    def forward(self, x):
        y = target_values(self.pose(x), self.target)
        return torch.stack([y, torch.full_like(y, self.constant)], dim=1)


def setup(channels: int, n: int = 4, seed: int = 1, block: int = BLOCK):
    """A model, images (n, channels, 32, 32), distinct block scores (n, blocks) and the map (n, 1, 32, 32) constant
    on those blocks."""
    pose = TinyPose(channels).eval()
    x = torch.randn(n, channels, SIDE, SIDE, generator=torch.Generator().manual_seed(seed))
    grid = SIDE // block
    scores = np.random.default_rng(seed).permutation(grid * grid * n).reshape(n, grid * grid) / (grid * grid * n)
    block_map = scores.reshape(n, grid, 1, grid, 1).repeat(block, 2).repeat(block, 4).reshape(n, SIDE, SIDE)
    return pose, x, scores, block_map.astype(np.float32)[:, None]


def quantus_kwargs(model: nn.Module, x: torch.Tensor, a: np.ndarray) -> dict:
    return dict(model=model.eval(), x_batch=x.numpy(), y_batch=np.zeros(len(x), int), a_batch=a, channel_first=True,
                softmax=False, device="cpu")


def test_pixel_flipping_equals_our_deletion_curve_with_the_mean_imputation():
    pose, x, scores, a = setup(channels=1)
    steps = 8  # 8 blocks of 16 pixels a step
    ours = fc.faithfulness_curves(pose, x, {"map": scores}, "x",
                                  fc.Settings(steps=steps, block=BLOCK, imputations=("mean",)))
    metric = quantus.PixelFlipping(features_in_step=BLOCKS // steps * BLOCK * BLOCK, perturb_baseline=0.0,
                                   normalise=False, disable_warnings=True)
    flipped = np.array(metric(**quantus_kwargs(TargetColumn(pose, "x"), x, a)))  # (B, steps): the column after each
    assert flipped.shape == (4, steps)
    np.testing.assert_allclose(np.abs(flipped - ours.base["target"][:, None]),
                               ours.values["target_change"][0, 0, 0][:, 1:], atol=1e-5)
    np.testing.assert_allclose(flipped, ours.values["target"][0, 0, 0][:, 1:], atol=1e-5)


def test_region_perturbation_equals_our_deletion_curve_one_block_a_step():
    block = 8  # 16 blocks, 16 steps
    pose, x, scores, a = setup(channels=3, block=block)
    ours = fc.faithfulness_curves(pose, x, {"map": scores}, "wy",
                                  fc.Settings(steps=16, block=block, imputations=("mean",)))
    metric = quantus.RegionPerturbation(patch_size=block, regions_evaluation=16, perturb_baseline=0.0,
                                        normalise=False, disable_warnings=True)
    drop = np.array(metric(**quantus_kwargs(TargetColumn(pose, "wy"), x, a)))  # (B, blocks): before - after
    np.testing.assert_allclose(drop, ours.base["target"][:, None] - ours.values["target"][0, 0, 0][:, 1:], atol=1e-5)


def test_our_road_imputation_is_quantus_noisy_linear_imputation():
    from quantus.functions.perturb_func import noisy_linear_imputation

    rng = np.random.default_rng(3)
    image = rng.standard_normal((3, SIDE, SIDE))
    order = orders.block_order(rng.random((1, BLOCKS)))
    for taken in (1, 13, 40, 63):  # from one block to all but one, border blocks among them
        for curve in fc.CURVES:
            removed = orders.removed_pixels(order, taken, BLOCK, curve)[0]
            theirs = noisy_linear_imputation(image, np.flatnonzero(removed), noise=0.0)
            np.testing.assert_allclose(imputation.road_fill(image, removed), theirs, atol=1e-10)


def test_road_equals_our_road_deletion_curve_thresholded():
    pose, x, scores, a = setup(channels=1)
    steps = 8
    ours = fc.faithfulness_curves(pose, x, {"map": scores}, "x",
                                  fc.Settings(steps=steps, block=BLOCK, imputations=("road",), road_noise=0.0))
    inner = ours.values["target"][0, 0, 0][:, 1:steps]  # ROAD cannot impute 100% (its system is singular there)
    percentages = [100 * k / steps for k in range(1, steps)]  # 12.5, 25, ...: whole blocks, exact in binary
    for b in range(len(x)):
        values = np.sort(inner[b])
        gap = np.argmax(np.diff(values))
        threshold = (values[gap] + values[gap + 1]) / 2  # halfway across the widest gap: rounding cannot flip it
        metric = quantus.ROAD(percentages=percentages, noise=0.0, normalise=False, disable_warnings=True)
        scored = metric(**quantus_kwargs(TargetColumn(pose, "x", threshold), x[b:b + 1], a[b:b + 1]))
        np.testing.assert_array_equal([scored[p] for p in percentages], (inner[b] > threshold).astype(float))


def test_relevance_mass_accuracy_is_our_distractor_share():
    rng = np.random.default_rng(4)
    maps = rng.random((5, 16, 16)) ** 3
    masks = np.zeros((5, 16, 16))
    masks[:, 3:9, 4:12] = 1
    masks[2] = 0
    masks[2, :2] = 1
    masks[4, 10:, :] = 1
    metric = quantus.RelevanceMassAccuracy(disable_warnings=True)
    theirs = np.array(metric(model=None, x_batch=rng.standard_normal((5, 3, 16, 16)).astype(np.float32),
                             y_batch=np.zeros(5, int), a_batch=maps[:, None], s_batch=masks[:, None].astype(bool),
                             channel_first=True))
    share, _ = distractor_share(maps, masks)
    np.testing.assert_allclose(share, theirs, atol=1e-12)


def test_mprt_similarity_is_our_spearman_of_the_same_maps():
    """Quantus' MPRT with our saliency as its explanation: per randomised layer, its score is
    ``explain.similarity.spearman`` of the absolute maps (the randomisation itself is not compared here)."""
    from explain.similarity import spearman

    pose, x, _, _ = setup(channels=3, n=3)
    seen = []

    def explain(model, inputs, targets, **kwargs):
        maps = saliency_maps(model, torch.as_tensor(inputs), "gradxinput", "x").numpy()[:, None]
        seen.append(maps)
        return maps

    original = saliency_maps(pose, x, "gradxinput", "x").numpy()[:, None]
    metric = quantus.MPRT(layer_order="independent", seed=3, return_average_correlation=False,
                          disable_warnings=True)
    scores = metric(**{**quantus_kwargs(pose, x, original), "explain_func": explain})
    assert list(scores) == ["original", "conv", "head"] and len(seen) == 3
    for (layer, score), maps in zip(scores.items(), seen):
        np.testing.assert_allclose(score, spearman(np.abs(original[:, 0]), np.abs(maps[:, 0])), atol=1e-12)
    assert max(scores["head"]) < 0.9  # a randomised layer did change the maps
