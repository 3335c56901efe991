"""``attention_init``: the identity start of the non-local block, and the paper's start left as it was."""

from __future__ import annotations

import pytest
import torch

from atloc.errors import AtLocError, CheckpointError
from atloc.models import build_model, load_original_checkpoint
from atloc.runs.config import TrainConfig


@pytest.mark.parametrize("shape", [(3, 3, 32, 32), (2, 3, 64, 48), (1, 3, 40, 72)])
def test_identity_init_passes_the_encoder_feature_through_exactly(shape):
    torch.manual_seed(1)
    model = build_model("atloc", pretrained=False, attention_init="identity").eval()
    x = torch.randn(*shape) * 3
    with torch.no_grad():
        f = model.forward_features(x)
    assert torch.equal(f.attended, f.encoder)
    assert f.attention is not None and torch.allclose(f.attention.sum(-1), torch.ones(()), atol=1e-5)
    # and so the pose is the heads on the encoder feature
    with torch.no_grad():
        torch.testing.assert_close(model(x), model.pose_from_features(f.encoder), rtol=0, atol=0)


def test_identity_init_changes_only_the_output_projection():
    torch.manual_seed(7)
    paper = build_model("atloc", pretrained=False)
    torch.manual_seed(7)
    identity = build_model("atloc", pretrained=False, attention_init="identity")
    assert identity.attention_init == "identity" and paper.attention_init == "paper"
    p, i = paper.state_dict(), identity.state_dict()
    assert p.keys() == i.keys()
    for key in p:
        if key.startswith("att.W."):
            assert torch.count_nonzero(i[key]) == 0, key
        else:
            assert torch.equal(p[key], i[key]), key
    assert torch.count_nonzero(p["att.W.weight"]) > 0  # (its bias starts at 0 in both, as every bias)
    # the paper's start has a branch as big as the feature (W kaiming-initialised, as the release)
    with torch.no_grad():
        f = paper.eval().forward_features(torch.randn(4, 3, 32, 32))
    assert ((f.attended - f.encoder).norm(dim=1) / f.encoder.norm(dim=1)).mean() > 0.5


def test_atloc_plus_identity_init_and_heads_on_any_leading_shape():
    torch.manual_seed(2)
    plus = build_model("atloc-plus", pretrained=False, attention_init="identity").eval()
    x = torch.randn(2, 3, 3, 32, 32)
    with torch.no_grad():
        f = plus.forward_features(x)
        assert torch.equal(f.attended, f.encoder)
        torch.testing.assert_close(plus.pose_from_features(f.attended), plus(x), rtol=0, atol=0)


def test_identity_init_is_refused_for_models_without_attention():
    for name in ("atloc-basic", "atloc-lstm"):
        with pytest.raises(ValueError, match="applies to atloc, atloc-plus only"):
            build_model(name, pretrained=False, attention_init="identity")
    with pytest.raises(ValueError, match="unknown attention_init 'zero'"):
        build_model("atloc", pretrained=False, attention_init="zero")
    cfg = TrainConfig(model="atloc-basic", attention_init="identity")
    with pytest.raises(AtLocError, match="--attention-init identity: applies to atloc and atloc-plus only"):
        cfg.validate()


def test_config_records_the_init_and_old_configs_read_as_paper(tmp_path):
    cfg = TrainConfig(attention_init="identity")
    cfg.save(tmp_path / "config.json")
    assert TrainConfig.load(tmp_path / "config.json").attention_init == "identity"
    old = cfg.to_dict()
    del old["attention_init"]
    assert TrainConfig.from_dict(old).attention_init == "paper"


def test_load_original_checkpoint_accepts_the_init(tmp_path):
    torch.manual_seed(3)
    trained = build_model("atloc", pretrained=False, attention_init="identity")
    with torch.no_grad():  # as if trained: W no longer zero
        trained.att.W.weight.normal_(0, 0.01)
    path = tmp_path / "identity.pth.tar"
    torch.save({"epoch": 3, "model_state_dict": trained.state_dict()}, path)
    x = torch.randn(2, 3, 32, 32)
    for init in ("paper", "identity"):
        ck = load_original_checkpoint(path, attention_init=init)
        assert ck.model.attention_init == init
        with torch.no_grad():
            torch.testing.assert_close(ck.model.eval()(x), trained.eval()(x))
    basic = tmp_path / "basic.pth.tar"
    torch.save({"model_state_dict": build_model("atloc-basic", pretrained=False).state_dict()}, basic)
    with pytest.raises(CheckpointError, match="basic.pth.tar: attention_init 'identity' applies to"):
        load_original_checkpoint(basic, attention_init="identity")
