"""Saliency: every method and target exact on models with known gradients, Grad-CAM's layer rule, seeding,
shapes and ranges on the real model, the rendering, caching, CLI."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
import torch
from torch import nn

import explain.render as render
import explain.saliency as sal
import explain.saliency_methods as methods
from atloc.models.protocol import PoseRegressor
from atloc.models.resnet import RESNET_STAGES, resnet_map_size
from atloc.runs import open_run
from explain.cache import frame_batches, open_sequence, sequence_dir
from explain.gradcam_layer import GRADCAM_MIN_SIDE, CamLayer, gradcam_layer
from explain.method_options import SMOOTHGRAD_STREAM, MethodOptions, pass_images, seeded, torch_seed
from explain.saliency_targets import TARGETS, target_values
from tests.helpers import record_saliency_computations


class LinearPose(nn.Module):
    """outputs = W x.flatten(): the gradient of output k with respect to x is W[k] (as an image)."""

    def __init__(self, size: int = 8, seed: int = 0):
        super().__init__()
        g = torch.Generator().manual_seed(seed)
        self.W = nn.Parameter(torch.randn(6, 3 * size * size, generator=g))

    def forward(self, x):
        return x.flatten(1) @ self.W.T


@pytest.fixture
def toy():
    torch.manual_seed(1)
    return LinearPose(), torch.randn(5, 3, 8, 8)


def expected(weights_image: torch.Tensor, x: torch.Tensor, times_input: bool) -> torch.Tensor:
    raw = (weights_image * x if times_input else weights_image.expand_as(x)).abs().amax(dim=1)
    return raw / raw.flatten(1).amax(dim=1)[:, None, None]


#: The targets that are one output component: linear in the input for ``LinearPose``.
COMPONENT = {"x": 0, "y": 1, "z": 2, "wx": 3, "wy": 4, "wz": 5}


def analytic_gradient(model: LinearPose, x: torch.Tensor, target: str, truth: torch.Tensor) -> torch.Tensor:
    """d target / d x of ``LinearPose`` worked out by hand (chain rule through the norms): (B, 3, 8, 8)."""
    W = model.W.detach()
    with torch.no_grad():
        out = model(x)
    t, w = out[:, :3], out[:, 3:]
    unit = lambda v: v / v.norm(dim=1, keepdim=True)  # noqa: E731
    if target in COMPONENT:
        g = W[COMPONENT[target]].expand(len(x), -1)
    elif target == "t_norm":
        g = unit(t) @ W[:3]
    elif target == "rotation":
        g = unit(w) @ W[3:]
    else:  # pose_error = |t - t_true| + |w - w_true|
        g = torch.cat([unit(t - truth[:, :3]), unit(w - truth[:, 3:])], 1) @ W
    return g.reshape(-1, 3, 8, 8)


@pytest.mark.parametrize("target", TARGETS)
def test_gradient_maps_are_exact_on_a_linear_model_for_every_target(toy, target):
    model, x = toy
    with torch.no_grad():
        truth = model(x) + torch.randn(len(x), 6, generator=torch.Generator().manual_seed(5))
    g = analytic_gradient(model, x, target, truth)
    np.testing.assert_allclose(methods.saliency_maps(model, x, "gradxinput", target, truth), expected(g, x, True),
                               atol=1e-5)
    np.testing.assert_allclose(methods.saliency_maps(model, x, "saliency", target, truth), expected(g, x, False),
                               atol=1e-5)


@pytest.mark.parametrize("target", list(COMPONENT))
def test_integrated_gradients_and_smoothgrad_are_exact_on_a_linear_model(toy, target):
    model, x = toy
    w = model.W[COMPONENT[target]].detach().reshape(1, 3, 8, 8)
    # IntegratedGradients from a zero baseline on a linear model: exactly w * x (gradient x input)
    np.testing.assert_allclose(methods.saliency_maps(model, x, "integrated_gradients", target), expected(w, x, True),
                               atol=1e-5)
    # SmoothGrad on a linear model: |w| whatever the noise (every noisy sample has the same gradient)
    for seed in (0, 7):
        options = MethodOptions(smoothgrad_samples=3, smoothgrad_stdev=3.0, seed=seed)
        np.testing.assert_allclose(methods.saliency_maps(model, x, "smoothgrad", target, options=options),
                                   expected(w, x, False), atol=1e-5)


class PooledPose(PoseRegressor):
    """Looks like the AtLoc family to Grad-CAM: ``feature_extractor.layer1..4`` are average pools to the sizes of
    ResNet34's stages (the input / 4, 8, 16, 32) and the pose is linear in layer4's mean.

    So every stage's output A_L is known (``avg_pool2d(x, stride_L)``) and so is the gradient: d y_k / d A_L[c]
    is W[k, c] / (cells of A_L) at every cell. Grad-CAM's channel weights are then W[k] / cells and its map is
    relu(sum_c W[k, c] A_L[c]), upsampled bilinearly to the input.
    """

    def __init__(self, seed: int = 0):
        super().__init__()
        self.stages = nn.ModuleDict({name: nn.AvgPool2d(k) for name, k in zip(RESNET_STAGES, (4, 2, 2, 2))})
        self.W = nn.Parameter(torch.randn(6, 3, generator=torch.Generator().manual_seed(seed)))

    def spatial_layers(self):
        return dict(self.stages)

    def forward(self, x):
        for stage in self.stages.values():
            x = stage(x)
        return x.mean(dim=(2, 3)) @ self.W.T


@pytest.mark.parametrize("size,layer,stride", [(32, "layer1", 4), (64, "layer2", 8)])
@pytest.mark.parametrize("target", ["x", "wz"])
def test_gradcam_is_exact_on_the_layer_the_rule_picks(size, layer, stride, target):
    model = PooledPose()
    assert gradcam_layer(model, size, size).name == layer
    x = torch.randn(3, 3, size, size, generator=torch.Generator().manual_seed(2))
    A = torch.nn.functional.avg_pool2d(x, stride)  # the chosen stage's output, (3, 3, size/stride, size/stride)
    cam = torch.einsum("c,bchw->bhw", model.W[COMPONENT[target]].detach(), A).clamp_min(0)
    up = torch.nn.functional.interpolate(cam[:, None], size=(size, size), mode="bilinear", align_corners=False)[:, 0]
    want = up.clamp_min(0) / up.flatten(1).amax(1)[:, None, None]
    got = methods.saliency_maps(model, x, "gradcam", target)
    np.testing.assert_allclose(got, want, atol=1e-5)
    assert float(got.flatten(1).std(1).min()) > 0.05  # a map that varies (layer4 at these sizes: 1x1 or 2x2)


def test_gradcam_layer_rule_against_the_real_encoder_at_several_crops(caplog):
    """The deepest stage whose map is at least 7x7, its sizes read from the real encoder by forward hooks."""
    from atloc.models.atloc import AtLoc

    model = AtLoc("attention", pretrained=False).eval()
    seen = {}
    for name in RESNET_STAGES:
        model.spatial_layers()[name].register_forward_hook(
            lambda mod, inp, out, name=name: seen.__setitem__(name, tuple(out.shape[-2:])))
    picks = {32: ("layer1", 8), 64: ("layer2", 8), 224: ("layer4", 7), 256: ("layer4", 8)}
    for size, (name, side) in picks.items():
        with torch.no_grad():
            model(torch.zeros(1, 3, size, size))
        assert seen == {n: resnet_map_size(size, size, n) for n in RESNET_STAGES} == model.layer_sizes(size, size)
        layer = gradcam_layer(model, size, size)
        assert (layer.name, layer.size, layer.fallback) == (name, (side, side), False), size
        deeper = RESNET_STAGES[RESNET_STAGES.index(name) + 1:]
        assert all(min(seen[d]) < GRADCAM_MIN_SIDE for d in deeper), (size, seen)
    assert seen["layer3"] == (16, 16) and resnet_map_size(64, 64, "layer3") == (4, 4)  # not layer3 at 64
    assert gradcam_layer(model, 64, 128).name == "layer2"  # both sides count: layer3 would be 4x8
    with caplog.at_level("WARNING"):
        small = gradcam_layer(model, 20, 20)
    assert (small.name, small.size, small.fallback) == ("layer1", (5, 5), True)
    assert "below 7x7" in small.describe() and "using layer1" in caplog.text
    assert methods.method_caption("gradcam", "x", model, 64) == "gradcam of x on layer2 (8x8)"


class HalfSquare(nn.Module):
    """outputs[:, 0] = |x|^2 / 2, the other five 0: the gradient of target ``x`` is the image itself, so SmoothGrad's
    map of an all-zero image is the mean |noise| of its samples (max over channels), its leftover noise alone."""

    def forward(self, x):
        return torch.nn.functional.pad(0.5 * x.square().flatten(1).sum(dim=1, keepdim=True), (0, 5))


def test_smoothgrad_is_seeded_frame_by_frame(toy):
    model, x = toy  # t_norm is not linear in x: the noise changes the gradient
    options = MethodOptions(smoothgrad_samples=4, smoothgrad_stdev=1.0)
    rows = np.array([4, 9, 2, 7, 3])
    state = torch.random.get_rng_state()
    first = methods.saliency_maps(model, x, "smoothgrad", "t_norm", options=options, rows=rows)
    assert torch.equal(torch.random.get_rng_state(), state)  # torch's own random state left alone
    other = methods.saliency_maps(model, x, "smoothgrad", "t_norm", options=MethodOptions(
        smoothgrad_samples=4, smoothgrad_stdev=1.0, seed=1), rows=rows)
    assert (other - first).abs().amax(dim=(1, 2)).min() > 1e-3  # another seed, other maps (every frame)
    alone = methods.saliency_maps(model, x[2:3], "smoothgrad", "t_norm", options=options, rows=rows[2:3])
    torch.testing.assert_close(alone, first[2:3], rtol=0, atol=1e-6)  # a frame's map does not depend on its batch


def test_smoothgrad_noise_is_each_frames_own_from_seed_and_row():
    # two identical all-zero images at rows 3 and 7: the maps are each frame's mean |noise|, so they differ only
    # if each frame draws noise of its own; row 3's map alone equals its map beside row 7
    options = MethodOptions(smoothgrad_samples=8, smoothgrad_stdev=0.5, seed=5)
    zeros = torch.zeros(2, 3, 8, 8)
    pair = methods.raw_saliency_maps(HalfSquare(), zeros, "smoothgrad", "x", options=options, rows=[3, 7])
    alone = methods.raw_saliency_maps(HalfSquare(), zeros[:1], "smoothgrad", "x", options=options, rows=[3])
    torch.testing.assert_close(alone[0], pair[0], rtol=0, atol=1e-6)
    assert (pair[0] - pair[1]).abs().mean() > 0.05  # one noise for both would give 0; their own, about 0.1
    # the value: row r's noise is torch's normal draws (captum's NoiseTunnel: one draw of samples x image) after
    # torch_seed(seed, r, SMOOTHGRAD_STREAM), written out here
    for k, row in enumerate((3, 7)):
        with seeded(torch_seed(5, row, SMOOTHGRAD_STREAM), torch.device("cpu")):
            noise = torch.normal(0.0, torch.full((8, 3, 8, 8), 0.5))
        torch.testing.assert_close(pair[k], noise.abs().mean(dim=0).amax(dim=0), rtol=1e-5, atol=1e-6)
    # the same frames in another order: the same maps
    swapped = methods.raw_saliency_maps(HalfSquare(), zeros, "smoothgrad", "x", options=options, rows=[7, 3])
    torch.testing.assert_close(swapped.flip(0), pair, rtol=0, atol=1e-6)
    assert torch_seed(5, 3, SMOOTHGRAD_STREAM) != torch_seed(5, 7, SMOOTHGRAD_STREAM)


def test_sequence_smoothgrad_maps_are_seeded_by_their_rows(atloc_run, monkeypatch):
    # the maps of a sequence's frames are computed with their rows, whatever batch they come in
    run = open_run(atloc_run)
    ref = open_sequence(run, "LOOP1")
    seen = []
    real = methods.SmoothGrad.attribute

    def spy(self, *args, **kwargs):
        seen.append(np.asarray(kwargs.get("rows")).tolist())
        return real(self, *args, **kwargs)

    monkeypatch.setattr(methods.SmoothGrad, "attribute", spy)
    options = MethodOptions(smoothgrad_samples=2)
    sal.compute_sequence_saliency(ref, methods.saliency_method("smoothgrad"), "x", np.array([5, 1, 8]), 2, options,
                                  False)
    assert seen == [[5, 1], [8]]


def test_weights_keep_requiring_gradients_and_stay_unchanged(toy):
    model, x = toy
    before = model.W.detach().clone()
    methods.saliency_maps(model, x, "gradxinput", "x")
    assert model.W.requires_grad and model.W.grad is None
    torch.testing.assert_close(model.W.detach(), before)


def test_every_method_on_the_real_model_gives_maps_in_unit_range(atloc_run):
    run = open_run(atloc_run)
    ref = open_sequence(run, "LOOP1")
    x = torch.stack([run.dataset(ref.index, progress=False)[i]["image"] for i in range(3)])
    from atloc.data.transforms import ImageNormalizer

    x = ImageNormalizer(run.stats.image)(x)
    truth = run.dataset(ref.index, progress=False).targets[:3]
    options = MethodOptions(ig_steps=4, smoothgrad_samples=3)
    for method in methods.METHODS:
        target = None if method == "release" else "pose_error"  # the release's map has a target of its own
        maps = methods.saliency_maps(run.model, x, method, target, truth, options)
        assert maps.shape == (3, 32, 32), method
        assert float(maps.min()) >= 0 and torch.allclose(maps.flatten(1).amax(1), torch.ones(3)), method
    # the methods worked out here with autograd alone, on the real network
    def grad_of(fn, inp):
        inp = inp.clone().requires_grad_(True)
        (g,) = torch.autograd.grad(fn(inp).sum(), inp)
        return g

    def pose_error(inp):
        out = run.model(inp)
        return (out[:, :3] - truth[:, :3]).norm(dim=1) + (out[:, 3:] - truth[:, 3:]).norm(dim=1)

    def unit(raw):
        raw = raw.abs().amax(dim=1)
        return raw / raw.flatten(1).amax(dim=1)[:, None, None]

    g = grad_of(pose_error, x)
    want = {"gradxinput": unit(g * x), "saliency": unit(g)}
    # integrated gradients from 0: Gauss-Legendre nodes and weights on [0, 1] (captum's default rule), 4 steps
    nodes, weights = np.polynomial.legendre.leggauss(4)
    path = sum(float(w) / 2 * grad_of(pose_error, float(a + 1) / 2 * x) for a, w in zip(nodes, weights))
    want["integrated_gradients"] = unit(path * x)
    g_mean = grad_of(lambda inp: run.model(inp).mean(dim=1), x)  # the release: d mean(outputs) / dx * x, min-max
    raw = (g_mean * x).abs().amax(dim=1)
    low, high = raw.flatten(1).amin(1)[:, None, None], raw.flatten(1).amax(1)[:, None, None]
    want["release"] = (raw - low) / (high - low)
    for method, expected_map in want.items():
        target = None if method == "release" else "pose_error"
        got = methods.saliency_maps(run.model, x, method, target, truth, options)
        torch.testing.assert_close(got, expected_map.float(), atol=2e-4, rtol=1e-3, msg=method)
    batched = methods.saliency_maps(run.model, x, "gradxinput", "x")
    single = torch.cat([methods.saliency_maps(run.model, x[i:i + 1], "gradxinput", "x") for i in range(3)])
    # the same maps, but for ReLU units within rounding of zero that flip with the batch size (a batched
    # convolution rounds differently): a handful of pixels, never the map
    diff = (batched - single).abs()
    assert float(diff.max()) < 2e-2 and float((diff > 2e-3).float().mean()) < 0.01
    assert float(torch.corrcoef(torch.stack([batched.flatten(), single.flatten()]))[0, 1]) > 0.999


def test_sequence_maps_are_cached_per_method_target_and_frames(atloc_run, monkeypatch):
    run = open_run(atloc_run)
    ref = open_sequence(run, "LOOP1")
    computed = record_saliency_computations(monkeypatch)
    some = sal.sequence_saliency(ref, "gradxinput", "x", frames=[1, 3])
    again = sal.sequence_saliency(ref, "gradxinput", "x", frames=[3])
    np.testing.assert_array_equal(again[0], some[1])
    everything = sal.sequence_saliency(ref, "gradxinput", "x")  # only the frames not held are computed
    assert [(c[0].name, *c[1:3]) for c in computed] == [("gradxinput", "x", [1, 3]),
                                         ("gradxinput", "x", [i for i in range(len(ref)) if i not in (1, 3)])]
    np.testing.assert_allclose(everything[[1, 3]], some)
    sal.sequence_saliency(ref, "gradxinput", "y", frames=[1])
    sal.sequence_saliency(ref, "saliency", "x", frames=[1])
    assert len(computed) == 4
    assert {p.name for p in sequence_dir(ref).glob("saliency_*")} == {
        "saliency_gradxinput_x.npz", "saliency_gradxinput_y.npz", "saliency_saliency_x.npz"}


def test_cli_writes_pngs_and_a_video_for_the_first_test_sequence(atloc_run, capsys):
    code = sal.COMMAND.cli(["--run", str(atloc_run), "--no-progress", "--pngs", "3"])
    out = capsys.readouterr().out
    assert code == 0
    folder = next((atloc_run / "explain" / "saliency").glob("LOOP1_*/gradxinput_t_norm"))
    assert len(list(folder.glob("frame_*.png"))) == 3 and (folder / "saliency.webm").stat().st_size > 0
    assert str(folder) in out
    png = cv2.imread(str(next(folder.glob("frame_*.png"))))
    bar = render.colorbar_image(render.Display(), 256)
    assert png.shape[1] == 256 + 4 + 256 and png.shape[0] > 256 + bar.shape[0]  # [crop | map] at 256 px, bar, title
    meta = json.loads((folder / "saliency.json").read_text())
    assert meta["display"]["colormap"] == "inferno" and meta["frames"] == 12 and len(meta["pngs"]) == 3


def test_cli_names_gradcams_layer_in_the_folder_the_metadata_and_the_printed_line(atloc_run, capsys):
    assert sal.COMMAND.cli(["--run", str(atloc_run), "--no-progress", "--pngs", "1", "--no-video",
                            "--method", "gradcam", "--frames", "0", "1", "--blur", "1"]) == 0
    out = capsys.readouterr().out
    folder = next((atloc_run / "explain" / "saliency").glob("LOOP1_*/gradcam@layer1_t_norm"))
    assert "gradcam of t_norm on layer1 (8x8)" in out
    meta = json.loads((folder / "saliency.json").read_text())
    assert meta["gradcam_layer"] == {"name": "layer1", "size": [8, 8], "fallback": False}
    assert meta["options"] == {"layer": "layer1"} and "blur sigma 1 crop px" in meta["caption"]


def test_gradcams_layer_is_in_the_cache_key(atloc_run, monkeypatch):
    """A map of another layer (the old rule: layer4, 1x1 at 32x32) is not read back as this rule's."""
    ref = open_sequence(open_run(atloc_run), "LOOP1")
    computed = record_saliency_computations(monkeypatch)
    rule = methods.gradcam_layer
    monkeypatch.setattr(methods, "gradcam_layer",
                        lambda src, h, w: CamLayer("layer4", resnet_map_size(h, w, "layer4")))
    old = sal.sequence_saliency(ref, "gradcam", "x", frames=[0, 1])
    monkeypatch.setattr(methods, "gradcam_layer", rule)
    new = sal.sequence_saliency(ref, "gradcam", "x", frames=[0, 1])
    assert [c[0].name for c in computed] == ["gradcam", "gradcam"]
    assert np.ptp(old, axis=(1, 2)).max() < 1e-3  # 1x1 is flat
    # what is served is the rule's own map, computed directly (it can be all zero: Grad-CAM's ReLU of a
    # negative channel combination, depending on how the tiny run trained on this CPU)
    (_, _, x), = frame_batches(ref, 2, np.array([0, 1]))
    np.testing.assert_allclose(new, methods.saliency_maps(ref.run.model, x, "gradcam", "x").numpy(), atol=2e-3)
    sal.sequence_saliency(ref, "gradcam", "x", frames=[0, 1])
    assert len(computed) == 2


def test_smoothgrad_seed_is_in_the_cache_key_and_the_maps_repeat(atloc_run, monkeypatch):
    ref = open_sequence(open_run(atloc_run), "LOOP1")
    computed = record_saliency_computations(monkeypatch)
    options = MethodOptions(smoothgrad_samples=2)
    first = sal.sequence_saliency(ref, "smoothgrad", "x", frames=[0, 1], options=options)
    again = sal.sequence_saliency(ref, "smoothgrad", "x", frames=[0, 1], options=options, overwrite=True)
    np.testing.assert_array_equal(first, again)
    other = sal.sequence_saliency(ref, "smoothgrad", "x", frames=[0, 1], options=MethodOptions(
        smoothgrad_samples=2, seed=1))
    assert [c[3].seed for c in computed] == [0, 0, 1] and not np.array_equal(first, other)


@pytest.mark.parametrize("args,message", [
    (["--method", "lime"], "method 'lime' does not exist; methods: gradxinput, saliency"),
    (["--target", "speed"], "target 'speed' does not exist; targets: x, y, z, t_norm"),
    (["--seq", "LOOP9"], "sequence 'LOOP9' is not in"),
    (["--frames", "0", "999"], "frame 999 is out of range"),
    (["--blur", "-1"], "blur sigma -1"),
])
def test_bad_choices_are_one_line_errors(atloc_run, capsys, args, message):
    code = sal.COMMAND.cli(["--run", str(atloc_run), "--no-progress", *args])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and message in err, err


class CurvedPose(nn.Module):
    """A small convolutional net with saturating units: integrated gradients depend on the steps, so a step
    summed twice or left out, or a frame given another frame's steps or truth rows, changes the map. Records
    the batch size of every forward pass."""

    def __init__(self, seed: int = 0):
        super().__init__()
        torch.manual_seed(seed)
        self.conv = nn.Conv2d(3, 4, 3, padding=1)
        self.head = nn.Linear(4, 6)
        self.passes: list[int] = []

    def forward(self, x):
        self.passes.append(len(x))
        return self.head(torch.tanh(2 * self.conv(x)).mean(dim=(2, 3)))


def plain_integrated_gradients(model: nn.Module, x: torch.Tensor, target: str, truth: torch.Tensor | None,
                               steps: int) -> torch.Tensor:
    """captum's IntegratedGradients in one call, every step of every frame in one pass (no internal batching)."""
    from captum.attr import IntegratedGradients

    forward = lambda inp, rows: target_values(model(inp), target, rows)  # noqa: E731
    with torch.enable_grad():
        return IntegratedGradients(forward).attribute(x, baselines=torch.zeros_like(x), n_steps=steps,
                                                      additional_forward_args=(truth,)).detach()


@pytest.mark.parametrize("steps,per_pass", [(5, 1), (5, 3), (5, 5), (5, 12), (4, 20), (7, None)])
@pytest.mark.parametrize("target", ["x", "pose_error"])
def test_batched_integrated_gradients_equal_captums_plain_call_per_frame(steps, per_pass, target):
    model = CurvedPose()
    x = torch.randn(5, 3, 6, 6, generator=torch.Generator().manual_seed(3))
    truth = torch.randn(5, 6, generator=torch.Generator().manual_seed(4))
    options = MethodOptions(ig_steps=steps, internal_batch_size=per_pass)
    batched = methods.attributions(model, x, "integrated_gradients", target, truth, options)
    passes, model.passes = model.passes, []
    whole = plain_integrated_gradients(model, x, target, truth, steps)
    per_frame = torch.cat([plain_integrated_gradients(model, x[i:i + 1], target, truth[i:i + 1], steps)
                           for i in range(len(x))])
    torch.testing.assert_close(batched, whole, rtol=1e-5, atol=1e-7)
    torch.testing.assert_close(batched, per_frame, rtol=1e-5, atol=1e-7)
    # every step of every frame once, no pass above the pass size
    limit = pass_images(options, 6, 6)
    assert sum(passes) == len(x) * steps and max(passes) <= limit
    alone = methods.attributions(model, x[3:4], "integrated_gradients", target, truth[3:4], options)
    torch.testing.assert_close(alone, batched[3:4], rtol=1e-5, atol=1e-7)  # whatever the batch the frame came in


def test_integrated_gradients_fill_passes_of_the_default_pixels():
    model = CurvedPose()
    for side, frames, expected in ((256, 3, [16] * 6), (64, 10, [256, 64])):
        model.passes = []
        methods.attributions(model, torch.randn(frames, 3, side, side), "integrated_gradients", "x")
        assert model.passes == expected, side  # 32 steps: 16 images of 256x256 a pass, 8 frames of 64x64
    base = MethodOptions()
    ig = methods.saliency_method("integrated_gradients")
    assert ig.key_options(base, model, 64) == ig.key_options(
        MethodOptions(internal_batch_size=3), model, 64)  # the pass size is not in the key
    assert ig.key_options(base, model, 64) != ig.key_options(MethodOptions(ig_steps=8), model, 64)


class SquarePose(nn.Module):
    """x (the first output) = sum of the input squared: its gradient 2 x changes sign with x, so SmoothGrad's |.| of
    each noisy sample (what the method takes) and the |.| of their mean differ, and by a known amount at x = 0."""

    def forward(self, x):
        s = (x * x).flatten(1).sum(dim=1)
        return torch.stack([s, *[torch.zeros_like(s)] * 5], dim=1)


def test_smoothgrad_takes_the_absolute_gradient_of_each_noisy_sample():
    # at x = 0 the gradient of a sample x + n is 2 n: the mean of |2 n| is 2 sigma sqrt(2 / pi) per value, while the
    # mean of 2 n (|.| after averaging) would shrink toward 0 as 1 / sqrt(samples)
    sigma, samples = 0.5, 64
    x = torch.zeros(1, 3, 16, 16)
    options = MethodOptions(smoothgrad_samples=samples, smoothgrad_stdev=sigma)
    attr = methods.attributions(SquarePose(), x, "smoothgrad", "x", options=options)
    expected = 2 * sigma * math.sqrt(2 / math.pi)
    assert float(attr.mean()) == pytest.approx(expected, rel=0.03)  # 768 values x 64 samples
    assert float(attr.min()) >= 0  # |.| per sample: nothing cancels
    # the plain gradient of the same model at x = 0 is exactly 0: the noise alone makes SmoothGrad's map
    assert float(methods.attributions(SquarePose(), x, "saliency", "x").abs().max()) == 0


class TanhPose(nn.Module):
    """outputs = tanh(W x.flatten()): along the path s x the target is tanh(s a), no polynomial, so integrated
    gradients' Gauss-Legendre sum over a few steps misses the integral by a known, captum-computed delta."""

    def __init__(self, size: int = 8, seed: int = 2):
        super().__init__()
        self.W = nn.Parameter(0.1 * torch.randn(6, 3 * size * size, generator=torch.Generator().manual_seed(seed)))

    def forward(self, x):
        return torch.tanh(x.flatten(1) @ self.W.T)


def test_integrated_gradients_completeness_is_captums_convergence_delta(toy):
    from captum.attr import IntegratedGradients

    linear, x = toy
    attr = methods.attributions(linear, x, "integrated_gradients", "y")
    gap, delta = methods.completeness(linear, x, attr, "y")
    np.testing.assert_allclose(gap, (linear(x) - linear(torch.zeros_like(x)))[:, 1].detach(), rtol=1e-5)
    assert np.abs(delta.numpy()).max() < 1e-4 * np.abs(gap.numpy()).max()  # exact on a linear model
    model = TanhPose()
    worst = {}
    for steps in (2, 8):
        options = MethodOptions(ig_steps=steps)
        attr = methods.attributions(model, x, "integrated_gradients", "t_norm", options=options)
        gap, delta = methods.completeness(model, x, attr, "t_norm")
        forward = lambda inp: target_values(model(inp), "t_norm")  # noqa: E731
        _, want = IntegratedGradients(forward).attribute(x, baselines=torch.zeros_like(x), n_steps=steps,
                                                         return_convergence_delta=True)
        np.testing.assert_allclose(delta, want.detach().double(), rtol=1e-3, atol=1e-6 * float(gap.abs().max()))
        worst[steps] = np.abs(delta.numpy()).max() / np.abs(gap.numpy()).max()
    assert worst[2] > 1e-4 and worst[8] < worst[2] / 10  # not exact (tanh is no polynomial); more steps converge


def test_the_saliency_command_writes_integrated_gradients_completeness(atloc_run, capsys):
    out = sal.main(atloc_run, "LOOP1", method="integrated_gradients", target="x", frames=[0, 3, 5], video=False,
                   pngs=0, progress=False)
    table = __import__("pandas").read_csv(out / "completeness.csv")
    assert table["frame"].tolist() == [0, 3, 5]
    meta = json.loads((out / "saliency.json").read_text())["completeness"]
    assert meta["median_abs_delta"] == pytest.approx(float(np.median(np.abs(table["delta"]))))
    # the same numbers worked out here from the maps' own attributions
    run = open_run(atloc_run)
    ref = open_sequence(run, "LOOP1")
    (_, _, x), = frame_batches(ref, 3, np.array([0, 3, 5]))
    attr = methods.attributions(run.model, x, "integrated_gradients", "x")
    np.testing.assert_allclose(table["delta"], attr.double().flatten(1).sum(1) - (
        run.model(x)[:, 0] - run.model(torch.zeros_like(x))[:, 0]).detach().double(), rtol=1e-3, atol=1e-4)
    assert "completeness, 32 steps" in capsys.readouterr().out


def test_maps_on_one_scale_for_the_sequence_are_the_methods_own_units(atloc_run):
    run = open_run(atloc_run)
    ref = open_sequence(run, "LOOP1")
    rows = np.array([1, 4, 6])
    (_, _, x), = frame_batches(ref, 3, rows)
    for method in ("gradxinput", "release"):
        target = None if method == "release" else "x"
        raw = sal.sequence_raw_maps(ref, method, methods.check_choice(method, target), rows)
        want = methods.raw_saliency_maps(run.model, x, method, target).numpy()  # the unnormalised maps, directly
        np.testing.assert_allclose(raw, want, rtol=2e-3, atol=2e-3 * want.max())  # maps stored in float16


def test_the_saliency_command_draws_every_frame_on_one_scale_when_asked(atloc_run):
    from explain.render import sequence_scale

    out = sal.main(atloc_run, "LOOP1", method="gradxinput", target="x", frames=[0, 2, 4], video=False, pngs=1,
                   scale="sequence", progress=False)
    meta = json.loads((out / "saliency.json").read_text())
    ref = open_sequence(open_run(atloc_run), "LOOP1")
    _, top = sequence_scale(sal.sequence_raw_maps(ref, "gradxinput", "x", [0, 2, 4]), 99.0)
    assert meta["sequence_scale_top"] == pytest.approx(top)
    assert meta["display"]["scale"] == "sequence" and "one scale for every frame" in meta["caption"]
    frame = sal.main(atloc_run, "LOOP1", method="gradxinput", target="x", frames=[0, 2, 4], video=False, pngs=0,
                     progress=False)
    said = json.loads((frame / "saliency.json").read_text())
    assert said["sequence_scale_top"] is None and "each frame its own scale" in said["caption"]


def test_integrated_gradients_takes_its_steps(toy):
    """Each frame's path is ``ig_steps`` images through the model (in passes of ``pass_images``)."""
    model, x = toy
    seen = []
    hook = model.register_forward_pre_hook(lambda module, inputs: seen.append(len(inputs[0])))
    for steps in (3, 7):
        seen.clear()
        methods.attributions(model, x, "integrated_gradients", "x", options=MethodOptions(ig_steps=steps))
        assert sum(seen) == steps * len(x)
    hook.remove()
