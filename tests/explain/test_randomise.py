"""Model-parameter randomisation: the named stages and only those take a fresh init, seeded, the model untouched."""

from __future__ import annotations

import pytest
import torch

import explain.randomise as rnd
from atloc.models import build_model

ATLOC_STAGES = ["heads", "attention", "fc", "layer4", "layer3", "layer2", "layer1", "conv1"]


@pytest.fixture(scope="module")
def trained_like():
    """An AtLoc whose weights are not those of any seed's init (as after training)."""
    torch.manual_seed(123)
    model = build_model("atloc", pretrained=False)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(0.01 * torch.randn_like(p))
        for name, b in model.named_buffers():
            if name.endswith("running_mean"):
                b.add_(0.1)
    return model.eval()


def test_stages_of_each_family_top_down():
    assert rnd.model_stages(build_model("atloc", pretrained=False)) == ATLOC_STAGES
    assert rnd.model_stages(build_model("atloc-basic", pretrained=False)) == [s for s in ATLOC_STAGES
                                                                             if s != "attention"]
    assert rnd.model_stages(build_model("atloc-lstm", pretrained=False))[:2] == ["heads", "lstm"]
    assert rnd.model_stages(build_model("atloc-plus", pretrained=False)) == ATLOC_STAGES


def test_the_stages_cover_every_weight_and_buffer_once(trained_like):
    keys = [k for s in rnd.model_stages(trained_like) for k in rnd.stage_keys(trained_like, s)]
    assert sorted(keys) == sorted(trained_like.state_dict()) and len(keys) == len(set(keys))


@pytest.mark.parametrize("mode,depth", [("cascade", 1), ("cascade", 3), ("cascade", 8), ("independent", 2),
                                        ("independent", 8)])
def test_randomisation_changes_the_named_stages_and_only_those(trained_like, mode, depth):
    r = rnd.Randomisation(mode, depth, seed=4)
    before = {k: v.clone() for k, v in trained_like.state_dict().items()}
    out = rnd.randomised_copy(trained_like, r).state_dict()
    fresh = rnd.fresh_model(trained_like, 4).state_dict()
    chosen = set(r.stages(ATLOC_STAGES))
    assert chosen == (set(ATLOC_STAGES[:depth]) if mode == "cascade" else {ATLOC_STAGES[depth - 1]})
    for stage in ATLOC_STAGES:
        for key in rnd.stage_keys(trained_like, stage):
            if stage in chosen:
                assert torch.equal(out[key], fresh[key]), key
                if out[key].is_floating_point() and "running_var" not in key and out[key].numel() > 1:
                    assert not torch.equal(out[key], before[key]), key
            else:
                assert torch.equal(out[key], before[key]), key
    for key, value in trained_like.state_dict().items():  # the model itself is untouched
        assert torch.equal(value, before[key]), key


def test_the_full_cascade_is_the_fresh_network_and_seeds_repeat(trained_like):
    x = torch.randn(2, 3, 32, 32)
    full = rnd.randomised_copy(trained_like, rnd.Randomisation("cascade", 8, seed=7))
    fresh = rnd.fresh_model(trained_like, 7).eval()
    with torch.no_grad():
        torch.testing.assert_close(full(x), fresh(x))
        again = rnd.randomised_copy(trained_like, rnd.Randomisation("cascade", 8, seed=7))
        torch.testing.assert_close(again(x), full(x))
        other = rnd.randomised_copy(trained_like, rnd.Randomisation("cascade", 8, seed=8))
        assert not torch.allclose(other(x), full(x))


def test_fresh_init_is_trainings_init_and_leaves_torchs_random_state(trained_like):
    state = torch.get_rng_state()
    fresh = rnd.fresh_model(trained_like, 5).state_dict()
    assert torch.equal(torch.get_rng_state(), state)
    torch.manual_seed(5)
    start = build_model("atloc", pretrained=False).state_dict()  # what `atloc train --seed 5 --pretrained off` builds
    for key in start:
        assert torch.equal(fresh[key], start[key]), key


def test_bad_randomisations_are_one_line_errors():
    from atloc.errors import AtLocError

    with pytest.raises(AtLocError, match="depth 9: the model has stages 1..8"):
        rnd.Randomisation("cascade", 9).stages(ATLOC_STAGES)
    with pytest.raises(AtLocError, match="mode 'sideways'"):
        rnd.Randomisation("sideways", 1).stages(ATLOC_STAGES)
