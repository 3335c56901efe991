"""MS-Transformer's checkpoints (atloc/models/ms_transformer_checkpoint.py): sizes read back from a state dict,
keys checked, files read as data (the network itself: tests/atloc/models/test_ms_transformer.py)."""

from __future__ import annotations

import pickle

import pytest
import torch

from atloc.errors import CheckpointError
from atloc.models.ms_transformer import CAMBRIDGE_CONFIG, SEVEN_SCENES_CONFIG, MSTransformer, MSTransformerConfig
from atloc.models.ms_transformer_checkpoint import (check_ms_transformer_state_dict, load_ms_transformer_state_dict,
                                                    ms_transformer_config_from_state_dict,
                                                    ms_transformer_from_checkpoint)
from atloc.models.resnet import resnet34

from tests.atloc.models.test_ms_transformer import SMALL, ours_for


@pytest.mark.parametrize("config", [SEVEN_SCENES_CONFIG, CAMBRIDGE_CONFIG,
                                    MSTransformerConfig(variant="ms", num_scenes=11, num_t_encoder_layers=3,
                                                        num_t_decoder_layers=5, num_rot_encoder_layers=2,
                                                        num_rot_decoder_layers=1, hidden_dim=64, dim_feedforward=96)])
def test_config_is_read_back_from_a_state_dict(config):
    with torch.device("meta"):
        sd = MSTransformer(config).state_dict()
    assert ms_transformer_config_from_state_dict(sd) == config
    check_ms_transformer_state_dict(sd, config)


def test_a_state_dict_of_another_family_is_named_as_such():
    with torch.device("meta"):
        sd = resnet34().state_dict()
    with pytest.raises(CheckpointError, match=r"^not an MS-Transformer checkpoint: .*keys start conv1.weight"):
        ms_transformer_config_from_state_dict(sd)


@pytest.fixture(scope="module")
def small_state():
    torch.manual_seed(5)
    return MSTransformer(ours_for(SMALL["ms"])).state_dict()


def one_line(exc):
    text = str(exc.value)
    assert "\n" not in text
    return text


def test_a_saved_state_dict_loads(tmp_path, small_state):
    path = tmp_path / "ms_final.pth"
    torch.save({f"module.{k}": v for k, v in small_state.items()}, path)  # as saved from DataParallel
    state = load_ms_transformer_state_dict(path)
    assert list(state) == list(small_state)
    assert all(torch.equal(state[k], small_state[k]) for k in state)
    model = ms_transformer_from_checkpoint(path, scene=1)
    assert not model.training and model.scene == 1 and model.config == ours_for(SMALL["ms"])
    assert all(torch.equal(v, small_state[k]) for k, v in model.state_dict().items())


class Payload:
    """Any class: a pickle that names it would run code when loaded."""


def test_a_pickle_with_code_is_refused(tmp_path):
    path = tmp_path / "whole_model.pth"
    torch.save({"model": Payload()}, path)
    with pytest.raises(CheckpointError) as exc:
        load_ms_transformer_state_dict(path)
    assert one_line(exc).startswith(f"{path}: not loaded: holds Python objects beyond tensors")
    path.write_bytes(pickle.dumps({"a": 1}))  # a plain pickle, not a file torch.save wrote
    with pytest.raises(CheckpointError, match=str(path)):
        load_ms_transformer_state_dict(path)
    with pytest.raises(CheckpointError, match="no such checkpoint file"):
        load_ms_transformer_state_dict(tmp_path / "absent.pth")


def test_missing_and_extra_keys_are_named(tmp_path, small_state):
    path = tmp_path / "ms.pth"
    cut = {k: v for k, v in small_state.items() if not k.startswith("transformer_rot.decoder.norm.")}
    torch.save(cut, path)
    with pytest.raises(CheckpointError) as exc:
        load_ms_transformer_state_dict(path)
    text = one_line(exc)
    assert text.startswith(f"{path}: keys do not fit an MS-Transformer (ms, 3 scenes): 2 missing "
                           "(transformer_rot.decoder.norm.weight, transformer_rot.decoder.norm.bias)")
    torch.save({**small_state, "regressor_head_t.0.fc_h_prior.weight": torch.zeros(1024, 512),
                "pose_token": torch.zeros(1)}, path)
    with pytest.raises(CheckpointError) as exc:
        load_ms_transformer_state_dict(path)
    assert "2 unexpected (regressor_head_t.0.fc_h_prior.weight, pose_token)" in one_line(exc)
    torch.save({**small_state, "scene_embed.weight": torch.zeros(1, 256)}, path)
    with pytest.raises(CheckpointError) as exc:
        load_ms_transformer_state_dict(path)
    assert "1 misshapen (scene_embed.weight (1, 256) not (1, 512))" in one_line(exc)
    torch.save({k: v for k, v in small_state.items() if not k.startswith("regressor_head")}, path)
    with pytest.raises(CheckpointError, match=r"without regressor_head_t\.fc_h\.weight \(EMS\)"):
        load_ms_transformer_state_dict(path)
