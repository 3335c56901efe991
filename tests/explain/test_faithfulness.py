"""Faithfulness curves on models whose answers are known (one region, linear, blind), the imputations and orders,
and main() on the session's tiny run. Quantus' own numbers are in test_quantus_peer.py."""

from __future__ import annotations

import json
import math
import warnings

import cv2
import numpy as np
import pandas as pd
import pytest
import torch
from torch import nn

import explain.captum_metrics as cm
import explain.deletion_orders as orders
import explain.faithfulness as fa
import explain.faithfulness_curves as fc
import explain.faithfulness_metrics as fm
import explain.imputation as imputation
from atloc.errors import AtLocError
from atloc.runs import open_run
from explain.cache import open_sequence, sequence_features
from explain.method_options import MethodOptions
from explain.saliency_methods import SmoothGrad, saliency_method

SIDE, BLOCK = 32, 4  # 8 x 8 = 64 blocks
GRID = SIDE // BLOCK


def block_image(values: np.ndarray) -> np.ndarray:
    """(B, GRID * GRID) block values -> (B, SIDE, SIDE) maps constant on each block."""
    b = len(values)
    return values.reshape(b, GRID, 1, GRID, 1).repeat(BLOCK, 2).repeat(BLOCK, 4).reshape(b, SIDE, SIDE)


def images(n: int = 3, seed: int = 1) -> torch.Tensor:
    return torch.randn(n, 3, SIDE, SIDE, generator=torch.Generator().manual_seed(seed))


class RegionPose(nn.Module):
    """x (the first output) is the sum of the input over blocks 2 and 3 of the top row (rows 0..3, columns 8..15);
    the other outputs are 0. Nothing else of the image matters."""

    REGION = (slice(0, 4), slice(8, 16))
    BLOCKS = (2, 3)

    def forward(self, x):
        s = x[:, :, self.REGION[0], self.REGION[1]].sum(dim=(1, 2, 3))
        return torch.stack([s, *[torch.zeros_like(s)] * 5], dim=1)


class LinearPose(nn.Module):
    """outputs = W x.flatten(), W small so the rotation stays well under 90 degrees."""

    def __init__(self, seed: int = 0):
        super().__init__()
        self.W = nn.Parameter(0.005 * torch.randn(6, 3 * SIDE * SIDE, generator=torch.Generator().manual_seed(seed)))

    def forward(self, x):
        return x.flatten(1) @ self.W.T


class BlindPose(nn.Module):
    """Ignores its input: the same pose for every image (x enters times 0, so its gradient exists and is 0)."""

    def __init__(self):
        super().__init__()
        self.pose = nn.Parameter(torch.tensor([0.3, -0.2, 0.1, 0.05, 0.02, -0.04]))

    def forward(self, x):
        return self.pose + 0.0 * x.flatten(1).sum(dim=1, keepdim=True)


def region_map(n: int) -> np.ndarray:
    values = np.zeros((n, GRID * GRID))
    values[:, list(RegionPose.BLOCKS)] = [1.0, 0.5]
    return block_image(values)


def test_deleting_the_region_first_moves_the_target_at_the_first_step_and_beats_random():
    x = images(4).abs()  # the region's blocks add up, so removing part of it moves the target less than all
    model = RegionPose()
    region_sum = x[:, :, 0:4, 8:16].sum(dim=(1, 2, 3)).double().numpy()
    scores = orders.order_scores(x.numpy(), region_map(4), np.arange(4), BLOCK, seed=0, orders=("map", "random"))
    curves = fc.faithfulness_curves(model, x, scores, "x", fc.Settings(steps=8, block=BLOCK, imputations=("mean",)))
    deletion = curves.values["target_change"][0, 0]  # (orders, B, 9)
    want = np.abs(region_sum)[:, None] * (np.arange(9) >= 1)  # gone with the first step's 8 blocks, then constant
    np.testing.assert_allclose(deletion[0], want, rtol=1e-6, atol=1e-6)
    auc = curves.aucs()["target_change"][0, 0]
    np.testing.assert_allclose(auc[0], np.abs(region_sum) * (1 - 1 / 16), rtol=1e-6)  # trapezoid: 0 -> s over 1/8
    assert (auc[0] >= auc[1] - 1e-9).all() and auc[0].mean() > auc[1].mean() + 0.2 * np.abs(region_sum).mean()
    # insertion puts the region back at the first step: from there on the target is x's own
    insertion = curves.values["target_change"][0, 1, 0]
    np.testing.assert_allclose(insertion, np.abs(region_sum)[:, None] * (np.arange(9) == 0), atol=1e-6)


def test_the_summary_says_the_map_beats_random_only_beyond_its_interval():
    n = 24  # enough frames for an interval (independent ones: no correlation in time here)
    x = images(n, seed=3).abs()
    scores = orders.order_scores(x.numpy(), region_map(n), np.arange(n), BLOCK, seed=0, orders=("map", "random"))
    curves = fc.faithfulness_curves(RegionPose(), x, scores, "x", fc.Settings(steps=8, block=BLOCK,
                                                                               imputations=("mean",)))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a warning would be a line on the user's stderr
        whole = fm.summary(curves, np.full(n, np.nan), np.zeros(n))
    # this target has no pose errors: they come out NaN, as does the mean of an infidelity never measured
    assert math.isnan(whole["auc"]["mean"]["deletion"]["map"]["t_error_m"])
    assert math.isnan(whole["captum"]["infidelity"]["mean"]) and math.isnan(whole["captum"]["infidelity"]["median"])
    said = whole["map_minus"]["mean"]
    deletion, insertion = said["deletion"]["random"]["target_change"], said["insertion"]["random"]["target_change"]
    assert deletion["beats"] is True and deletion["lo"] > 0 and insertion["beats"] is True and insertion["hi"] < 0
    per_frame = curves.aucs()["target_change"][0, 0]
    assert deletion["mean"] == pytest.approx(float(np.mean(per_frame[0] - per_frame[1])))
    # the map as the random order's equal: no claim either way
    same = fc.faithfulness_curves(RegionPose(), x, {"map": scores["random"], "random": scores["random"]}, "x",
                                  fc.Settings(steps=8, block=BLOCK, imputations=("mean",)))
    tie = fm.summary(same, np.zeros(n), np.zeros(n))["map_minus"]["mean"]["deletion"]["random"]["target_change"]
    assert tie["beats"] is None or tie["beats"] is False
    # three frames are too few for an honest interval: no claim, and the reason
    few = fc.faithfulness_curves(RegionPose(), x[:3], {k: v[:3] for k, v in scores.items()}, "x",
                                 fc.Settings(steps=8, block=BLOCK, imputations=("mean",)))
    short = fm.summary(few, np.zeros(3), np.zeros(3))["map_minus"]["mean"]["deletion"]["random"]["target_change"]
    assert short["beats"] is None and "too short" in short["reason"]


def test_deleting_everything_but_the_region_moves_nothing_until_the_region_goes():
    x = images(3)
    away = 1.0 - region_map(3)  # the region's blocks score 0 and come last (ties to the lower index among them)
    scores = orders.order_scores(x.numpy(), away, np.arange(3), BLOCK, seed=0, orders=("map",))
    curves = fc.faithfulness_curves(RegionPose(), x, scores, "x",
                                    fc.Settings(steps=16, block=BLOCK, imputations=("mean", "blur", "road")))
    change = curves.values["target_change"][:, 0, 0]  # (imputations, B, 17)
    assert np.abs(change[:, :, :16]).max() < 1e-5  # 60 of 64 blocks gone and the target has not moved
    assert (change[:, :, 16] > 1e-3).all()  # the last step takes the region too


def test_linear_model_curves_equal_the_sums_worked_out_block_by_block():
    x = images(2, seed=3)
    model = LinearPose()
    W = model.W.detach().double().numpy().reshape(6, 3, SIDE, SIDE)
    maps = np.random.default_rng(4).random((2, SIDE, SIDE))
    scores = orders.order_scores(x.numpy(), maps, np.arange(2), BLOCK, seed=0, orders=("map",))
    settings = fc.Settings(steps=5, block=BLOCK, imputations=("mean", "blur"), blur_sigma=1.5)
    poses = np.tile(np.eye(4), (2, 1, 1))
    poses[:, :3, 3] = [[1.0, 2.0, -1.0], [0.5, 0.0, 0.0]]
    curves = fc.faithfulness_curves(model, x, scores, "y", settings, poses=poses)
    xd = x.double().numpy()
    blur = np.stack([[cv2.GaussianBlur(xd[b, c].astype(np.float32), (0, 0), 1.5) for c in range(3)] for b in range(2)])
    for b in range(2):
        # the order by hand: block means, highest first, ties to the lower index (Python's sort is stable)
        means = [maps[b, r * BLOCK:(r + 1) * BLOCK, c * BLOCK:(c + 1) * BLOCK].mean()
                 for r in range(GRID) for c in range(GRID)]
        order = sorted(range(GRID * GRID), key=lambda j: -means[j])
        for k in range(6):
            taken = math.floor(k / 5 * 64 + 0.5)
            for ci, curve in enumerate(fc.CURVES):
                removed = order[:taken] if curve == "deletion" else order[taken:]
                for ii, fill in enumerate((np.zeros_like(xd[b]), blur[b])):
                    xk = xd[b].copy()
                    for j in removed:
                        r, c = divmod(j, GRID)
                        rows, cols = slice(r * BLOCK, (r + 1) * BLOCK), slice(c * BLOCK, (c + 1) * BLOCK)
                        xk[:, rows, cols] = fill[:, rows, cols]
                    out = (W * xk).sum(axis=(1, 2, 3))
                    base = (W * xd[b]).sum(axis=(1, 2, 3))
                    got = {q: curves.values[q][ii, ci, 0, b, k] for q in fc.QUANTITIES}
                    assert got["target_change"] == pytest.approx(abs(out[1] - base[1]), rel=1e-4, abs=1e-5)
                    assert got["t_error_m"] == pytest.approx(np.linalg.norm(out[:3] - poses[b, :3, 3]), rel=1e-4)
                    # identity rotation: the error of exp(w) is 2|w| (|w| well under 90 degrees)
                    assert got["r_error_deg"] == pytest.approx(math.degrees(2 * np.linalg.norm(out[3:])), rel=1e-4)


class Counted(nn.Module):
    """A model that counts the images it is given."""

    def __init__(self, model: nn.Module):
        super().__init__()
        self.model, self.images = model, 0

    def forward(self, x):
        self.images += len(x)
        return self.model(x)


@pytest.mark.parametrize("steps", [5, 8])
def test_random_insertion_reads_the_random_order_backwards_and_reuses_deletions_images(steps):
    x = images(2, seed=5)
    model = Counted(LinearPose(seed=2))
    W = model.model.W.detach().double().numpy().reshape(6, 3, SIDE, SIDE)
    scores = orders.order_scores(x.numpy(), np.random.default_rng(6).random((2, SIDE, SIDE)), np.array([4, 9]),
                                 BLOCK, seed=3)
    curves = fc.faithfulness_curves(model, x, scores, "y", fc.Settings(steps=steps, block=BLOCK,
                                                                       imputations=("mean",)), rows=np.array([4, 9]))
    # x, the fully imputed image, every order's inner steps of both curves, less random insertion's
    assert model.images == 2 * (2 + (2 * len(orders.ORDERS) - 1) * (steps - 1))
    o = orders.ORDERS.index("random")
    change = curves.values["target_change"][0, :, o]  # (curves, B, steps + 1)
    xd = x.double().numpy()
    for b in range(2):
        order = np.argsort(-scores["random"][b], kind="stable")
        for k in range(steps + 1):
            kept = order[::-1][:int(orders.steps_blocks(steps, GRID * GRID)[k])]  # insertion puts these back first
            xk = np.zeros_like(xd[b])
            for j in kept:
                r, c = divmod(int(j), GRID)
                xk[:, r * BLOCK:(r + 1) * BLOCK, c * BLOCK:(c + 1) * BLOCK] = xd[b, :, r * BLOCK:(r + 1) * BLOCK,
                                                                                  c * BLOCK:(c + 1) * BLOCK]
            want = abs((W[1] * xk).sum() - (W[1] * xd[b]).sum())
            assert change[1, b, k] == pytest.approx(want, rel=1e-4, abs=1e-5)
            assert change[1, b, k] == change[0, b, steps - k]  # the very image deletion made
    # the map's insertion still reads the map first: its images are its own
    m = orders.ORDERS.index("map")
    assert not np.array_equal(curves.values["target_change"][0, 1, m], curves.values["target_change"][0, 0, m, :, ::-1])


def test_a_model_that_ignores_its_input_has_flat_curves_and_zero_areas():
    x = images(2)
    scores = orders.order_scores(x.numpy(), np.random.default_rng(0).random((2, SIDE, SIDE)), np.arange(2), BLOCK, 0)
    curves = fc.faithfulness_curves(BlindPose(), x, scores, "t_norm", fc.Settings(steps=4, block=BLOCK),
                                    poses=np.tile(np.eye(4), (2, 1, 1)))
    assert curves.orders == orders.ORDERS and curves.imputations == imputation.IMPUTATIONS
    assert np.abs(curves.values["target_change"]).max() == 0
    assert np.abs(curves.aucs()["target_change"]).max() == 0
    for q in ("t_error_m", "r_error_deg"):
        np.testing.assert_allclose(curves.values[q], np.broadcast_to(curves.base[q][:, None], curves.values[q].shape),
                                   rtol=1e-12)


def test_mean_and_blur_replace_exactly_the_removed_blocks():
    x = images(2).numpy()
    order = orders.block_order(np.random.default_rng(5).random((2, GRID * GRID)))
    removed = orders.removed_pixels(order, 10, BLOCK, "deletion")
    assert removed.shape == (2, SIDE, SIDE) and removed.sum() == 2 * 10 * BLOCK * BLOCK
    np.testing.assert_array_equal(orders.removed_pixels(order, 10, BLOCK, "insertion"), ~removed)
    mean = imputation.impute(x, removed, "mean")
    assert (mean[np.broadcast_to(removed[:, None], x.shape)] == 0).all()
    np.testing.assert_array_equal(mean[~np.broadcast_to(removed[:, None], x.shape)],
                                  x[~np.broadcast_to(removed[:, None], x.shape)])
    blur = imputation.impute(x, removed, "blur", blur_sigma=2.0)
    for b in range(2):
        for c in range(3):
            want = np.where(removed[b], cv2.GaussianBlur(x[b, c], (0, 0), 2.0), x[b, c])
            np.testing.assert_array_equal(blur[b, c], want)


def test_road_fills_each_removed_pixel_with_the_weighted_mean_of_its_neighbours():
    rng = np.random.default_rng(6)
    image = rng.standard_normal((3, 12, 12))
    removed = np.zeros((12, 12), bool)
    removed[0:4, 0:4] = removed[5:9, 6:10] = removed[11, :] = True  # a corner, an inner block and a border row
    filled = imputation.road_fill(image, removed)
    np.testing.assert_array_equal(filled[:, ~removed], image[:, ~removed])
    for r, c in zip(*np.nonzero(removed)):
        total = weight = 0.0
        for (dr, dc), w in imputation.ROAD_NEIGHBOURS:
            if 0 <= r + dr < 12 and 0 <= c + dc < 12:
                total, weight = total + w * filled[:, r + dr, c + dc], weight + w
        np.testing.assert_allclose(filled[:, r, c], total / weight, atol=1e-10)
    # a linear ramp is reproduced inside the image (the stencil is symmetric); nothing left: the training mean
    ramp = np.broadcast_to(np.add.outer(np.arange(12.0), 2 * np.arange(12.0)), (1, 12, 12))
    inner = np.zeros((12, 12), bool)
    inner[3:9, 2:7] = True
    np.testing.assert_allclose(imputation.road_fill(ramp, inner), ramp, atol=1e-10)
    assert (imputation.road_fill(image, np.ones((12, 12), bool)) == 0).all()


def test_road_noise_is_seeded_per_frame_and_only_on_removed_pixels():
    x = images(2).numpy()
    removed = orders.removed_pixels(orders.block_order(np.random.default_rng(1).random((2, 64))), 20, BLOCK, "deletion")
    quiet = imputation.impute(x, removed, "road")
    noisy = [imputation.impute(x, removed, "road", road_noise=0.5, rngs=[fc.frame_rng(0, r, 1) for r in (7, 8)])
             for _ in range(2)]
    np.testing.assert_array_equal(noisy[0], noisy[1])
    diff = noisy[0] - quiet
    assert (diff[np.broadcast_to(~removed[:, None], x.shape)] == 0).all()
    assert abs(diff[np.broadcast_to(removed[:, None], x.shape)].std() - 0.5) < 0.05
    alone = imputation.impute(x[1:], removed[1:], "road", road_noise=0.5, rngs=[fc.frame_rng(0, 8, 1)])
    np.testing.assert_allclose(alone[0], noisy[0][1], atol=1e-6)  # frame 8's noise whatever comes with it


def test_orders_ties_steps_and_the_controls():
    np.testing.assert_array_equal(orders.block_order(np.array([[0.5, 1.0, 0.5, 1.0, 0.0]])), [[1, 3, 0, 2, 4]])
    np.testing.assert_array_equal(orders.steps_blocks(10, 16), [0, 2, 3, 5, 6, 8, 10, 11, 13, 14, 16])  # halves up
    np.testing.assert_array_equal(orders.steps_blocks(4, 64), [0, 16, 32, 48, 64])
    x = images(2).numpy()
    np.testing.assert_array_equal(orders.input_map(x), np.abs(x).max(axis=1))
    a = orders.random_scores(np.array([3, 4]), 64, seed=1)
    np.testing.assert_array_equal(orders.random_scores(np.array([4]), 64, seed=1)[0], a[1])  # per frame, not per batch
    assert not np.array_equal(a[0], a[1]) and not np.array_equal(orders.random_scores(np.array([3]), 64, 2)[0], a[0])
    edge = np.zeros((1, 3, SIDE, SIDE), np.float32)
    edge[..., 18:] = 1.0  # a vertical edge between columns 17 and 18: blocks of columns 16..19 come first
    first = orders.block_order(orders.block_scores(orders.sobel_map(edge), BLOCK))[0, :GRID]
    assert sorted(first % GRID) == [4] * GRID
    assert orders.default_block(256) == 8 and orders.default_block(32) == 4 and orders.default_block(224) == 7
    assert imputation.default_blur_sigma(224) == 5.0


@pytest.mark.parametrize("crop,block,steps,message", [(32, 5, 4, "block 5: must divide the crop side 32"),
                                                      (32, 8, 17, "steps 17: must be 1..16")])
def test_bad_settings_are_one_line_errors(crop, block, steps, message):
    with pytest.raises(AtLocError, match=message):
        orders.check_settings(crop, block, steps)


def test_captum_metrics_on_a_linear_model():
    x = images(2)
    model = LinearPose()
    maps = torch.from_numpy(np.random.default_rng(0).random((2, SIDE, SIDE))).float()
    rows = np.array([0, 1])
    infid = cm.infidelity_scores(model, x, maps, "x", None, rows, seed=0, samples=3)
    assert infid.shape == (2,) and np.isfinite(infid).all() and (infid >= 0).all()
    np.testing.assert_array_equal(infid, cm.infidelity_scores(model, x, maps, "x", None, rows, seed=0, samples=3))
    # gradient x input of a linear model is |w x|: a perturbation d moves it by |w d| at most, so the relative
    # change is bounded by radius / min |x| where w x is largest; small and positive
    gradxinput = saliency_method("gradxinput")
    sens = cm.sensitivity_scores(model, x, gradxinput, "x", None, rows, seed=0, samples=3)
    assert ((sens > 0) & (sens < 0.2)).all()
    # the saliency map of a model that ignores its input is 0 whatever the input: no sensitivity
    assert (cm.sensitivity_scores(BlindPose(), x, gradxinput, "x", None, rows, seed=0, samples=2) == 0).all()


def test_main_writes_curves_areas_frames_summary_and_figure(atloc_run, capsys):
    code = fa.COMMAND.cli(["--run", str(atloc_run), "--no-progress", "--frames", "0", "5", "--steps", "2",
                           "--block", "16", "--imputation", "blur", "road", "--perturb-samples", "1"])
    assert code == 0, capsys.readouterr().err
    folder = next((atloc_run / "explain" / "faithfulness").glob("LOOP1_*/gradxinput_t_norm"))
    assert str(folder) in capsys.readouterr().out
    curves = pd.read_csv(folder / "curves.csv")
    assert list(curves.columns) == ["frame", "frame_id", "imputation", "curve", "order", "step", "fraction", "target",
                                    "target_change", "t_error_m", "r_error_deg"]
    assert len(curves) == 2 * 2 * 2 * 4 * 3 and set(curves["order"]) == set(orders.ORDERS)
    assert (curves[(curves.curve == "deletion") & (curves.step == 0)]["target_change"] == 0).all()
    assert (curves[(curves.curve == "insertion") & (curves.step == 2)]["target_change"] == 0).all()
    aucs = pd.read_csv(folder / "aucs.csv")
    assert list(aucs.columns) == ["frame", "frame_id", "imputation", "curve", "order", "auc_target_change",
                                  "auc_t_error_m", "auc_r_error_deg"] and len(aucs) == 2 * 2 * 2 * 4
    frames = pd.read_csv(folder / "frames.csv")
    assert list(frames.columns) == ["frame", "frame_id", "target", "t_error_m", "r_error_deg", "infidelity",
                                    "sensitivity_max"] and list(frames["frame"]) == [0, 5]
    # the unperturbed errors are atloc.evaluate's, as the cached forward pass has them (to the float rounding that
    # a batch of another size changes, ReLUs near zero flipping: test_saliency.py)
    run = open_run(atloc_run)
    feats = sequence_features(run, open_sequence(run, "LOOP1"))
    np.testing.assert_allclose(frames["t_error_m"], feats.t_error_m[[0, 5]], rtol=1e-3)
    np.testing.assert_allclose(frames["r_error_deg"], feats.r_error_deg[[0, 5]], rtol=1e-3)
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["block"] == 16 and summary["blocks"] == 4 and summary["fractions"] == [0, 0.5, 1]
    assert set(summary["auc"]) == {"blur", "road"} and set(summary["auc"]["road"]["deletion"]) == set(orders.ORDERS)
    assert set(summary["map_minus"]["blur"]["insertion"]) == {"random", "input", "sobel"}
    assert summary["imputations"]["blur"]["sigma_px"] == pytest.approx(5 * 32 / 224)
    assert math.isfinite(summary["captum"]["infidelity"]["mean"])
    assert (folder / "curves.png").stat().st_size > 0


@pytest.mark.parametrize("args,message", [(["--imputation", "noise"], "imputation 'noise' does not exist"),
                                          (["--block", "5"], "block 5: must divide the crop side 32"),
                                          (["--steps", "99"], "steps 99: must be 1..64")])
def test_bad_flags_are_one_line_errors(atloc_run, capsys, args, message):
    code = fa.COMMAND.cli(["--run", str(atloc_run), "--no-progress", *args])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and message in err, err


def test_smoothgrads_sensitivity_draws_each_frames_own_noise(monkeypatch):
    """The maps of x and of its perturbed copies are the frame's (its row's SmoothGrad noise), so only the
    perturbation differs between them: the rows given to the maps are the frame's, for every copy."""
    x = images(2)
    seen = []
    real = SmoothGrad.attribute

    def recorded(self, model, inp, target=None, truth=None, options=MethodOptions(), rows=None):
        seen.append(None if rows is None else [int(r) for r in rows])
        return real(self, model, inp, target, truth, options, rows=rows)

    monkeypatch.setattr(SmoothGrad, "attribute", recorded)
    options = MethodOptions(smoothgrad_samples=2)
    cm.sensitivity_scores(LinearPose(), x, saliency_method("smoothgrad"), "x", None, np.array([3, 7]), seed=0,
                          options=options, samples=2)
    half = len(seen) // 2  # the first frame's maps (x, then its copies), then the second's
    assert seen and all(set(r or ()) == {3} for r in seen[:half]) and all(set(r or ()) == {7} for r in seen[half:])
