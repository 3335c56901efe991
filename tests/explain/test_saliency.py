"""Saliency: exact on a model with a known gradient, shapes and ranges on the real one, colours, caching, CLI."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch
from torch import nn

import explain.saliency as sal
from atloc.runs import open_run
from explain.cache import open_sequence, sequence_dir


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


@pytest.mark.parametrize("target,k", [("x", 0), ("z", 2), ("wy", 4)])
def test_gradient_methods_are_exact_on_a_linear_model(toy, target, k):
    model, x = toy
    w = model.W[k].detach().reshape(1, 3, 8, 8)
    np.testing.assert_allclose(sal.saliency_maps(model, x, "gradxinput", target), expected(w, x, True), atol=1e-6)
    np.testing.assert_allclose(sal.saliency_maps(model, x, "saliency", target), expected(w, x, False), atol=1e-6)
    # IntegratedGradients from a zero baseline on a linear model is exactly gradient x input
    np.testing.assert_allclose(sal.saliency_maps(model, x, "integrated_gradients", target), expected(w, x, True),
                               atol=1e-5)


def test_norm_and_error_targets_have_their_analytic_gradients(toy):
    model, x = toy
    with torch.no_grad():
        out = model(x)
    t = out[:, :3]
    grad_t_norm = ((t / t.norm(dim=1, keepdim=True)) @ model.W[:3].detach()).reshape(-1, 3, 8, 8)
    np.testing.assert_allclose(sal.saliency_maps(model, x, "gradxinput", "t_norm"),
                               expected(grad_t_norm, x, True), atol=1e-5)
    truth = out + torch.randn_like(out)
    d_t, d_w = out[:, :3] - truth[:, :3], out[:, 3:] - truth[:, 3:]
    grad = (torch.cat([d_t / d_t.norm(dim=1, keepdim=True), d_w / d_w.norm(dim=1, keepdim=True)], 1)
            @ model.W.detach()).reshape(-1, 3, 8, 8)
    np.testing.assert_allclose(sal.saliency_maps(model, x, "gradxinput", "pose_error", truth),
                               expected(grad, x, True), atol=1e-5)


def test_weights_keep_requiring_gradients_and_stay_unchanged(toy):
    model, x = toy
    before = model.W.detach().clone()
    sal.saliency_maps(model, x, "gradxinput", "x")
    assert model.W.requires_grad and model.W.grad is None
    torch.testing.assert_close(model.W.detach(), before)


def test_every_method_on_the_real_model_gives_maps_in_unit_range(atloc_run):
    run = open_run(atloc_run)
    ref = open_sequence(run, "LOOP1")
    x = torch.stack([run.dataset(ref.index, progress=False)[i]["image"] for i in range(3)])
    from atloc.data.transforms import ImageNormalizer

    x = ImageNormalizer(run.stats.image)(x)
    truth = run.dataset(ref.index, progress=False).targets[:3]
    options = sal.MethodOptions(ig_steps=4, smoothgrad_samples=3)
    for method in sal.METHODS:
        maps = sal.saliency_maps(run.model, x, method, "pose_error", truth, options)
        assert maps.shape == (3, 32, 32), method
        assert float(maps.min()) >= 0 and torch.allclose(maps.flatten(1).amax(1), torch.ones(3)), method
    batched = sal.saliency_maps(run.model, x, "gradxinput", "x")
    single = torch.cat([sal.saliency_maps(run.model, x[i:i + 1], "gradxinput", "x") for i in range(3)])
    torch.testing.assert_close(batched, single, atol=2e-3, rtol=0)


def test_overlay_keeps_unsalient_pixels_and_colours_in_rgb():
    red = np.zeros((2, 4, 4, 3), np.uint8)
    red[..., 0] = 200
    none = np.zeros((2, 4, 4), np.float32)
    np.testing.assert_array_equal(sal.overlay(red, none), red)  # no saliency: the image itself, still red
    hot = sal.overlay(np.zeros_like(red), np.ones_like(none), alpha=1.0)
    assert (hot[..., 0] > 100).all() and (hot[..., 2] < 50).all()  # jet's top is red, not blue
    cold = sal.heatmap(np.zeros((1, 2, 2)))
    assert (cold[..., 2] > 100).all() and (cold[..., 0] < 50).all()
    with pytest.raises(ValueError, match="differ in size"):
        sal.overlay(red, none[:, :2])


def test_video_is_vp9_webm_in_rgb(tmp_path):
    frames = np.zeros((6, 32, 48, 3), np.uint8)
    frames[..., 0] = 220  # red
    path = sal.write_video(tmp_path / "v.webm", frames)
    cap = cv2.VideoCapture(str(path))
    read = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        read.append(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
    assert len(read) == 6 and read[0].shape == (32, 48, 3)
    assert read[2][..., 0].mean() > 180 and read[2][..., 2].mean() < 40
    assert path.read_bytes()[:4] == b"\x1a\x45\xdf\xa3"  # EBML: Matroska/WebM


def test_sequence_maps_are_cached_per_method_target_and_frames(atloc_run, monkeypatch):
    run = open_run(atloc_run)
    ref = open_sequence(run, "LOOP1")
    computed = []
    real = sal.compute_sequence_saliency
    monkeypatch.setattr(sal, "compute_sequence_saliency",
                        lambda ref, m, t, rows, *a: computed.append((m, t, list(rows))) or real(ref, m, t, rows, *a))
    some = sal.sequence_saliency(ref, "gradxinput", "x", frames=[1, 3])
    again = sal.sequence_saliency(ref, "gradxinput", "x", frames=[3])
    np.testing.assert_array_equal(again[0], some[1])
    everything = sal.sequence_saliency(ref, "gradxinput", "x")  # only the frames not held are computed
    assert computed == [("gradxinput", "x", [1, 3]), ("gradxinput", "x", [i for i in range(len(ref)) if i not in (1, 3)])]
    np.testing.assert_allclose(everything[[1, 3]], some)
    sal.sequence_saliency(ref, "gradxinput", "y", frames=[1])
    sal.sequence_saliency(ref, "saliency", "x", frames=[1])
    assert len(computed) == 4
    assert {p.name for p in sequence_dir(ref).glob("saliency_*")} == {
        "saliency_gradxinput_x.npz", "saliency_gradxinput_y.npz", "saliency_saliency_x.npz"}


def test_cli_writes_pngs_and_a_video_for_the_first_test_sequence(atloc_run, capsys):
    code = sal.cli(["--run", str(atloc_run), "--no-progress", "--pngs", "3"])
    out = capsys.readouterr().out
    assert code == 0
    folder = next((atloc_run / "explain" / "saliency").glob("LOOP1_*/gradxinput_t_norm"))
    assert len(list(folder.glob("frame_*.png"))) == 3 and (folder / "overlay.webm").stat().st_size > 0
    assert str(folder) in out
    png = cv2.imread(str(next(folder.glob("frame_*.png"))))
    assert png.shape == (32 * 4, 32 * 8, 3)


@pytest.mark.parametrize("args,message", [
    (["--method", "lime"], "method 'lime' does not exist; methods: gradxinput, saliency"),
    (["--target", "speed"], "target 'speed' does not exist; targets: x, y, z, t_norm"),
    (["--seq", "LOOP9"], "sequence 'LOOP9' is not in"),
    (["--frames", "0", "999"], "frame 999 is out of range"),
])
def test_bad_choices_are_one_line_errors(atloc_run, capsys, args, message):
    code = sal.cli(["--run", str(atloc_run), "--no-progress", *args])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and message in err, err


def test_display_stretch_lifts_faint_maps_and_keeps_their_order():
    maps = np.linspace(0, 1, 200, dtype=np.float32).reshape(2, 10, 10) ** 4
    shown = sal.stretch(maps, percentile=90)
    assert shown.max() == 1 and (shown >= maps).all()
    flat, orig = shown.reshape(2, -1), maps.reshape(2, -1)
    assert (np.diff(flat, axis=1) >= 0).all() and (np.diff(orig, axis=1) >= 0).all()  # order kept
    assert (flat[:, -10:] == 1).all() and (flat[:, :-10] < 1).all()  # the top 10% saturate, the rest do not
    assert (sal.stretch(np.zeros((1, 3, 3))) == 0).all()
