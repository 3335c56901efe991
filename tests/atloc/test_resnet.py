"""atloc.models.resnet against torchvision's resnet34: the same modules, initial weights and outputs."""

import subprocess
import sys

import pytest
import torch
from torchvision.models import ResNet34_Weights
from torchvision.models import resnet34 as torchvision_resnet34

from atloc.models.backbone import IMAGENET_WEIGHTS_URL
from atloc.models.resnet import resnet34


def _pair(seed: int = 0):
    torch.manual_seed(seed)
    ours = resnet34()
    torch.manual_seed(seed)
    theirs = torchvision_resnet34(weights=None)
    return ours, theirs


def test_the_same_modules_in_the_same_order():
    ours, theirs = _pair()
    assert [(n, type(m).__name__) for n, m in ours.named_modules()] == \
        [(n, type(m).__name__) for n, m in theirs.named_modules()]
    for (n, a), (_, b) in zip(ours.named_modules(), theirs.named_modules()):
        assert a.extra_repr() == b.extra_repr(), n  # kernel, stride, padding, bias, features


@pytest.mark.parametrize("seed", [0, 7])
def test_the_same_seed_draws_the_same_initial_weights(seed):
    ours, theirs = _pair(seed)
    a, b = ours.state_dict(), theirs.state_dict()
    assert list(a) == list(b)
    for k in a:
        torch.testing.assert_close(a[k], b[k], atol=0, rtol=0, msg=k)
    # and the RNG is left where torchvision leaves it (what the caller draws next is the same)
    torch.manual_seed(seed)
    resnet34()
    after_ours = torch.rand(3)
    torch.manual_seed(seed)
    torchvision_resnet34(weights=None)
    assert torch.equal(after_ours, torch.rand(3))


@pytest.mark.parametrize("shape", [(2, 3, 64, 64), (3, 3, 75, 100)])
@pytest.mark.parametrize("training", [False, True])
def test_the_same_outputs_and_gradients_with_the_same_weights(shape, training):
    ours, theirs = _pair(1)
    with torch.no_grad():  # moved running statistics and affine parameters, so batch norm does real work
        for m in theirs.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.1, 0.1)
                m.running_var.uniform_(0.5, 1.5)
                m.weight.uniform_(0.5, 1.5)
                m.bias.uniform_(-0.1, 0.1)
    ours.load_state_dict(theirs.state_dict())
    ours.train(training)
    theirs.train(training)
    x = torch.randn(*shape, generator=torch.Generator().manual_seed(2))
    xa, xb = x.clone().requires_grad_(), x.clone().requires_grad_()
    ya, yb = ours(xa), theirs(xb)
    torch.testing.assert_close(ya, yb, atol=0, rtol=0)
    ya.square().sum().backward()
    yb.square().sum().backward()
    torch.testing.assert_close(xa.grad, xb.grad, atol=0, rtol=0)
    torch.testing.assert_close(ours.layer2[0].downsample[0].weight.grad, theirs.layer2[0].downsample[0].weight.grad,
                               atol=0, rtol=0)


def test_the_imagenet_weights_are_torchvisions():
    assert IMAGENET_WEIGHTS_URL == ResNet34_Weights.IMAGENET1K_V1.url


def test_opening_and_running_a_model_does_not_import_torchvision():
    code = ("import sys, torch\n"
            "import atloc.evaluate, atloc.runs.open, atloc.plots\n"
            "from atloc.models import build_model\n"
            "build_model('atloc', pretrained=False).eval()(torch.randn(1, 3, 64, 64))\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('torchvision', 'torch._dynamo')))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


@pytest.mark.parametrize("name", ["atloc", "atloc-basic", "atloc-plus"])
def test_folding_batch_norm_keeps_the_outputs(name):
    from atloc.models import build_model
    from atloc.models.resnet import fold_batch_norm

    torch.manual_seed(0)
    model = build_model(name, pretrained=False).eval()
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.2, 0.2)
                m.running_var.uniform_(0.3, 2.0)
    x = torch.randn(3, 3, 64, 80, generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        before = model(x)
        folded = fold_batch_norm(model)
        after = folded(x)
    assert folded is model and not any(isinstance(m, torch.nn.BatchNorm2d) for m in model.modules())
    torch.testing.assert_close(after, before, rtol=1e-4, atol=1e-5 * before.abs().max().item())
    with pytest.raises(ValueError, match="eval mode"):
        fold_batch_norm(build_model(name, pretrained=False).train())


def test_the_inference_copy_gives_the_outputs_and_leaves_the_model_as_it_was():
    from atloc.models import build_model
    from atloc.models.resnet import inference_copy

    torch.manual_seed(1)
    model = build_model("atloc", pretrained=False).train()
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.2, 0.2)
                m.running_var.uniform_(0.3, 2.0)
    state = {k: v.clone() for k, v in model.state_dict().items()}
    fast = inference_copy(model)
    assert model.training and not fast.training  # the model's mode is its own again
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in fast.modules())
    assert any(isinstance(m, torch.nn.BatchNorm2d) for m in model.modules())
    assert all(torch.equal(v, model.state_dict()[k]) for k, v in state.items())
    x = torch.randn(2, 3, 64, 64, generator=torch.Generator().manual_seed(4))
    with torch.no_grad():
        want = model.eval()(x)
        got = fast(x.contiguous(memory_format=torch.channels_last))
    torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-5 * want.abs().max().item())
