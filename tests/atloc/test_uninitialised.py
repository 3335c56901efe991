"""``build_model(init_weights=False)``: no random init for a model whose weights are loaded next."""

import threading

import pytest
import torch
from torch import nn

from atloc.models import MODEL_NAMES, build_model
from atloc.models.uninitialised import INIT_FUNCTIONS, without_weight_init


@pytest.mark.parametrize("name", list(MODEL_NAMES))
def test_loaded_uninitialised_model_equals_the_initialised_one(name):
    """Same outputs once the same weights are loaded (strict), and not one number drawn from torch's stream."""
    torch.manual_seed(0)
    reference = build_model(name, pretrained=False).eval()
    state = torch.random.get_rng_state()
    bare = build_model(name, pretrained=False, init_weights=False)
    assert torch.equal(torch.random.get_rng_state(), state)
    bare.load_state_dict(reference.state_dict())
    shape = (2, 3, 3, 64, 64) if name == "atloc-plus" else (2, 3, 64, 64)
    x = torch.randn(shape)
    with torch.no_grad():
        assert torch.equal(bare.eval()(x), reference(x))


def test_the_init_functions_are_restored_and_work_inside_other_threads():
    originals = {name: getattr(nn.init, name) for name in INIT_FUNCTIONS}
    assert {"kaiming_normal_", "kaiming_uniform_", "normal_", "uniform_", "zeros_", "ones_"} <= set(INIT_FUNCTIONS)
    inside, done = threading.Event(), threading.Event()
    seen = {}

    def builder():
        with without_weight_init():
            seen["skipped"] = nn.init.ones_(torch.zeros(3))
            inside.set()
            done.wait(10)

    thread = threading.Thread(target=builder)
    thread.start()
    assert inside.wait(10)
    other = nn.init.ones_(torch.zeros(3))  # this thread, while the builder is inside: its usual init
    done.set()
    thread.join()
    assert torch.equal(seen["skipped"], torch.zeros(3)) and torch.equal(other, torch.ones(3))
    assert {name: getattr(nn.init, name) for name in INIT_FUNCTIONS} == originals
    with without_weight_init():
        with without_weight_init():
            pass
        assert torch.equal(nn.init.ones_(torch.zeros(3)), torch.zeros(3))  # still skipping after the inner one
    assert {name: getattr(nn.init, name) for name in INIT_FUNCTIONS} == originals


def test_an_uninitialised_model_needs_pretrained_off():
    with pytest.raises(ValueError, match="pretrained=False"):
        build_model("atloc", pretrained="auto", init_weights=False)
