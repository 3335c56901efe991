"""Saliency ``release``: the original AtLoc release's map (tools/saliency_map.py), checked against a hand-written
per-frame version of its computation on the project's own models, batched against one frame at a time, its
range, its fixed target, the cache and the command line."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from torch import nn

import explain.saliency as sal
import explain.saliency_methods as methods
from atloc.errors import AtLocError
from atloc.models.atloc import AtLoc, AtLocPlus
from atloc.runs import open_run
from explain.cache import open_sequence, sequence_dir
from explain.map_normalisation import min_max_maps
from explain.saliency_targets import DEFAULT_TARGET, RELEASE_TARGET
from tests.helpers import record_saliency_computations

CROP = 32  # the smallest crop the encoder takes: the tests stay fast


def release_raw(model: torch.nn.Module, x: torch.Tensor, outputs=slice(None)) -> torch.Tensor:
    """The release's map before its normalisation, one frame at a time as it ran (batches of one):
    d mean(model(x)) / dx * x, |.|, max over the channels. ``outputs``: which of the six the mean is over."""
    model.eval()
    maps = []
    for i in range(len(x)):
        xi = x[i:i + 1].clone().requires_grad_(True)
        (grad,) = torch.autograd.grad(model(xi)[:, outputs].mean(), xi)
        maps.append((grad * xi).abs().amax(dim=1).detach())
    return torch.cat(maps)


def min_max(raw: torch.Tensor) -> torch.Tensor:
    """The release's ``act -= act.min(); act /= act.max()``, per frame."""
    low = raw.flatten(1).amin(1)[:, None, None]
    shifted = raw - low
    return shifted / shifted.flatten(1).amax(1)[:, None, None]


def images(n: int = 3, seed: int = 4) -> torch.Tensor:
    """Normalised-looking inputs (zero mean, unit spread), (n, 3, CROP, CROP)."""
    return torch.randn(n, 3, CROP, CROP, generator=torch.Generator().manual_seed(seed))


class SmoothPose(nn.Module):
    """A small smooth conv net to six outputs: conv, BatchNorm, tanh, strided conv, tanh, linear.

    Smooth, so fp32 rounding that differs with the batch's shape moves its gradients by rounding only; the
    AtLoc family is ReLU throughout, and a preactivation within rounding of 0 (seen while writing these tests:
    one of layer4's 1x1 units at 32 px, at 9e-6) falls on either side of the kink in a batch of one or of four, changing that
    frame's gradient by a few per cent. Batches are held to 1e-5 here; the AtLoc family frame by frame.
    """

    def __init__(self, seed: int = 0):
        super().__init__()
        torch.manual_seed(seed)
        self.body = nn.Sequential(nn.Conv2d(3, 8, 3, padding=1), nn.BatchNorm2d(8), nn.Tanh(),
                                  nn.Conv2d(8, 8, 3, stride=2, padding=1), nn.Tanh(), nn.Flatten(),
                                  nn.Linear(8 * (CROP // 2) ** 2, 6))

    def forward(self, x):
        return self.body(x)


def calibrated(net: nn.Module) -> nn.Module:
    """``net`` in eval mode with BatchNorm statistics of one pass over random images."""
    for m in net.modules():
        if isinstance(m, nn.BatchNorm2d):
            m.momentum = None  # the plain average of the passes seen
    net.train()
    with torch.no_grad():
        net(images(16, seed=11))
    return net.eval()


@pytest.fixture(scope="module", params=["attention", "lstm", "none"])
def model(request):
    """AtLoc, AtLoc-LSTM, AtLoc-basic from random weights, in eval mode (the release's test dropout is 0), with
    BatchNorm statistics of one pass over random images: with the initial ones (mean 0, variance 1) activations
    grow through the 34 layers to outputs of ~100, and the fp32 rounding with them."""
    torch.manual_seed(0)
    return calibrated(AtLoc(request.param, pretrained=False))


@pytest.fixture(scope="module")
def smooth():
    return calibrated(SmoothPose())  # BatchNorm statistics that are not the identity


def test_release_maps_equal_the_hand_written_computation_frame_by_frame(model):
    """Each frame alone, as the release ran it (batches of one): AtLoc, AtLoc-LSTM, AtLoc-basic."""
    x = images()
    one_by_one = torch.cat([methods.saliency_maps(model, x[i:i + 1], "release", None) for i in range(len(x))])
    np.testing.assert_allclose(one_by_one, min_max(release_raw(model, x)), atol=1e-5)


def test_release_maps_of_a_batch_equal_the_hand_written_per_frame_computation(smooth):
    x = images(4, seed=9)
    want = min_max(release_raw(smooth, x))
    np.testing.assert_allclose(methods.saliency_maps(smooth, x, "release", None), want, atol=1e-5)
    single = torch.cat([methods.saliency_maps(smooth, x[i:i + 1], "release", None) for i in range(len(x))])
    np.testing.assert_allclose(single, want, atol=1e-5)


def test_release_raw_map_is_the_gradient_of_the_mean_of_each_frames_six_outputs(smooth, model):
    """Before the min-max, the scale shows: the gradient of the sum (6x) or of the mean over the whole batch
    (1/B) would not match."""
    x = images(4, seed=9)
    want = release_raw(smooth, x)
    np.testing.assert_allclose(methods.raw_saliency_maps(smooth, x, "release", None), want, rtol=1e-5,
                               atol=1e-6 * float(want.max()))
    want = release_raw(model, x[:1])
    np.testing.assert_allclose(methods.raw_saliency_maps(model, x[:1], "release", None), want, rtol=1e-5,
                               atol=1e-6 * float(want.max()))


def test_a_frames_map_in_a_batch_comes_from_that_frame_alone(model):
    """Other frames in the batch do not change a frame's map (the same batch shape, so the same rounding); a batch
    and one frame at a time agree up to fp32 rounding and the ReLU kinks it can cross (``SmoothPose``)."""
    x = images(3, seed=9)
    others = images(3, seed=21)
    others[1] = x[1]
    batched = methods.saliency_maps(model, x, "release", None)
    np.testing.assert_allclose(methods.saliency_maps(model, others, "release", None)[1], batched[1], atol=1e-6)
    single = torch.cat([methods.saliency_maps(model, x[i:i + 1], "release", None) for i in range(len(x))])
    for b, s in zip(batched, single):
        assert float(torch.corrcoef(torch.stack([b.flatten(), s.flatten()]))[0, 1]) > 0.999


def test_release_runs_the_model_in_eval_mode(model):
    """A model handed over in training mode (dropout 0.5, BatchNorm of the batch) gives the eval-mode maps."""
    x = images()
    want = methods.saliency_maps(model, x, "release", None)
    model.train()
    try:
        got = methods.saliency_maps(model, x, "release", None)
    finally:
        model.eval()
    np.testing.assert_allclose(got, want, atol=1e-6)


def test_release_maps_lie_in_the_unit_range_with_min_0_and_max_1_per_frame(model):
    maps = methods.saliency_maps(model, images(), "release", None)
    assert maps.shape == (3, CROP, CROP)
    np.testing.assert_allclose(maps.flatten(1).amin(1), 0, atol=0)
    np.testing.assert_allclose(maps.flatten(1).amax(1), 1, atol=1e-6)
    assert float(maps.min()) >= 0 and float(maps.max()) <= 1


def test_release_is_the_mean_of_all_six_outputs_not_of_the_translation_alone(model):
    x = images()
    got = methods.saliency_maps(model, x, "release", None)
    translation_only = min_max(release_raw(model, x, slice(0, 3)))
    assert float((got - translation_only).abs().amax(dim=(1, 2)).min()) > 0.05  # every frame differs


def test_release_is_exact_on_a_linear_model():
    """outputs = W x: the gradient of the six outputs' mean is W's mean row, the same for every frame."""
    g = torch.Generator().manual_seed(3)
    W = torch.randn(6, 3 * 8 * 8, generator=g)
    model = torch.nn.Linear(3 * 8 * 8, 6, bias=False)
    model.weight.data.copy_(W)
    net = torch.nn.Sequential(torch.nn.Flatten(), model)
    x = torch.randn(5, 3, 8, 8, generator=g)
    raw = (W.mean(0).reshape(1, 3, 8, 8) * x).abs().amax(dim=1)
    np.testing.assert_allclose(methods.raw_saliency_maps(net, x, "release", None), raw, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(methods.saliency_maps(net, x, "release", None), min_max(raw), atol=1e-5)


def test_atloc_plus_maps_are_per_frame_as_the_releases_window_would_give():
    """AtLoc+ is one AtLoc applied to every frame, so the release's pose.mean() over a window of T frames is each
    frame's own mean divided by T: after the min-max, the per-frame map this method computes (the release's script
    itself stopped there: its 4-D gradient does not transpose to an image)."""
    torch.manual_seed(0)
    model = calibrated(AtLocPlus(pretrained=False))
    x = images(3, seed=5)
    window = x[None].clone().requires_grad_(True)  # (1, T, 3, H, W), the release's MF batch
    (grad,) = torch.autograd.grad(model(window).mean(), window)
    from_window = min_max((grad * window)[0].abs().amax(dim=1).detach())
    np.testing.assert_allclose(methods.saliency_maps(model, x, "release", None), from_window, atol=1e-5)
    np.testing.assert_allclose(methods.saliency_maps(model, x, "release", None),
                               methods.saliency_maps(model.atlocplus, x, "release", None), atol=1e-6)


def test_a_flat_map_is_zero_not_nan():
    flat = torch.stack([torch.full((4, 4), 2.0), torch.arange(16.0).reshape(4, 4)])
    out = min_max_maps(flat)
    assert torch.equal(out[0], torch.zeros(4, 4)) and float(out[1].min()) == 0 and float(out[1].max()) == 1


def test_release_has_its_own_target_and_refuses_another():
    model = torch.nn.Sequential(torch.nn.Flatten(), torch.nn.Linear(3 * CROP * CROP, 6))
    assert methods.check_choice("release", None) == methods.check_choice("release", RELEASE_TARGET) == "output_mean"
    assert methods.check_choice("gradxinput", None) == DEFAULT_TARGET == "t_norm"
    with pytest.raises(AtLocError, match="method release has a fixed target.*leave out target 't_norm'"):
        methods.saliency_maps(model, images(1), "release", "t_norm")
    with pytest.raises(AtLocError, match="target 'output_mean' does not exist"):
        methods.check_choice("gradxinput", RELEASE_TARGET)  # the release's scalar is not a target of the others
    assert methods.method_caption("release", None, model, CROP) == "release of output_mean, min-max per frame"


def test_release_maps_go_through_the_cache_under_a_key_of_their_own(atloc_run, monkeypatch):
    run = open_run(atloc_run)
    ref = open_sequence(run, "LOOP1")
    computed = record_saliency_computations(monkeypatch)
    first = sal.sequence_saliency(ref, "release", frames=[0, 2])
    again = sal.sequence_saliency(ref, "release", RELEASE_TARGET, frames=[2])  # read back, not computed
    assert [(c[0].name, *c[1:3]) for c in computed] == [("release", "output_mean", [0, 2])]
    np.testing.assert_array_equal(again[0], first[1])
    assert (sequence_dir(ref) / "saliency_release_output_mean.npz").is_file()
    key = sal.saliency_key(ref, "release", None)
    assert key == sal.saliency_key(ref, "release", RELEASE_TARGET)
    assert key != sal.saliency_key(ref, "gradxinput", None) and key["method"] == "release"
    sal.sequence_saliency(ref, "gradxinput", frames=[0])  # another method: computed, another file
    assert [c[0].name for c in computed] == ["release", "gradxinput"]
    # what was cached is this method's map of those frames (stored as float16)
    from atloc.data.transforms import ImageNormalizer

    ds = run.dataset(ref.index, progress=False)
    x = ImageNormalizer(run.stats.image)(torch.stack([ds[i]["image"] for i in (0, 2)]))
    np.testing.assert_allclose(first, methods.saliency_maps(run.model, x, "release", None), atol=2e-3)


def test_cli_release_writes_its_folder_and_refuses_a_target(atloc_run, capsys):
    assert sal.COMMAND.cli(["--run", str(atloc_run), "--no-progress", "--method", "release", "--frames", "0", "1",
                            "--pngs", "1", "--no-video"]) == 0
    out = capsys.readouterr().out
    folder = next((atloc_run / "explain" / "saliency").glob("LOOP1_*/release_output_mean"))
    meta = json.loads((folder / "saliency.json").read_text())
    assert meta["method"] == "release" and meta["target"] == "output_mean" and meta["options"] == {}
    assert "release of output_mean, min-max per frame on 2 frames" in out
    code = sal.COMMAND.cli(["--run", str(atloc_run), "--no-progress", "--method", "release", "--target", "x"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "method release has a fixed target" in err, err
