"""MS-Transformer (atloc/models/ms_transformer.py) against a written-out copy of the original's forward (its
checkpoints: tests/atloc/models/test_ms_transformer_checkpoint.py).

The reference below retypes what yolish/multi-scene-pose-transformer computes
(MSTransPoseNet / EMSTransPoseNet, its DETR transformer, PositionEmbeddingLearned,
PoseRegressor, the Joiner over ``extract_endpoints``), keeping its module
structure, so its ``state_dict()`` has the original's keys, and its calls (the
NestedTensor mask, ``repeat``, the one-hot sum that picks the scene, the head
loop per frame). Only ``torch.load`` of the pickled EfficientNet-B0 is replaced
by ``EfficientNet.from_name`` (the same layers). Sizes are theirs (hidden 256,
feed-forward 256, 8 heads) with fewer layers and scenes, to stay cheap.
"""

from __future__ import annotations

import copy
from types import SimpleNamespace

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from efficientnet_pytorch import EfficientNet
from efficientnet_pytorch.utils import Conv2dStaticSamePadding
from torch import nn

from atloc.errors import AtLocError
from atloc.geometry import qexp
from atloc.models.ms_transformer import (CAMBRIDGE_CONFIG, SEVEN_SCENES_CONFIG, MSTransformer, MSTransformerConfig,
                                         native_to_log_pose, quaternion_to_log)
from atloc.models.uninitialised import without_weight_init

# ---------------------------------------------------------------- the reference (the original's code, retyped)


class RefEncoderLayer(nn.Module):
    def __init__(self, d_model, nhead, dim_feedforward, dropout):
        super().__init__()
        self.self_attn = nn.MultiheadAttention(d_model, nhead, dropout=dropout)
        self.linear1 = nn.Linear(d_model, dim_feedforward)
        self.dropout = nn.Dropout(dropout)
        self.linear2 = nn.Linear(dim_feedforward, d_model)
        self.norm1 = nn.LayerNorm(d_model)
        self.norm2 = nn.LayerNorm(d_model)
        self.dropout1 = nn.Dropout(dropout)
        self.dropout2 = nn.Dropout(dropout)

    def forward(self, src, src_key_padding_mask, pos):  # forward_pre (normalize_before True)
        src2 = self.norm1(src)
        q = k = src2 + pos
        src2 = self.self_attn(q, k, value=src2, attn_mask=None, key_padding_mask=src_key_padding_mask)[0]
        src = src + self.dropout1(src2)
        src2 = self.norm2(src)
        src2 = self.linear2(self.dropout(F.gelu(self.linear1(src2))))
        return src + self.dropout2(src2)


class RefDecoderLayer(nn.Module):
    def __init__(self, d_model, nhead, dim_feedforward, dropout):
        super().__init__()
        self.self_attn = nn.MultiheadAttention(d_model, nhead, dropout=dropout)
        self.multihead_attn = nn.MultiheadAttention(d_model, nhead, dropout=dropout)
        self.linear1 = nn.Linear(d_model, dim_feedforward)
        self.dropout = nn.Dropout(dropout)
        self.linear2 = nn.Linear(dim_feedforward, d_model)
        self.norm1 = nn.LayerNorm(d_model)
        self.norm2 = nn.LayerNorm(d_model)
        self.norm3 = nn.LayerNorm(d_model)
        self.dropout1 = nn.Dropout(dropout)
        self.dropout2 = nn.Dropout(dropout)
        self.dropout3 = nn.Dropout(dropout)

    def forward(self, tgt, memory, memory_key_padding_mask, pos, query_pos):  # forward_pre
        tgt2 = self.norm1(tgt)
        q = k = tgt2 + query_pos
        tgt2 = self.self_attn(q, k, value=tgt2, attn_mask=None, key_padding_mask=None)[0]
        tgt = tgt + self.dropout1(tgt2)
        tgt2 = self.norm2(tgt)
        tgt2 = self.multihead_attn(query=tgt2 + query_pos, key=memory + pos, value=memory, attn_mask=None,
                                   key_padding_mask=memory_key_padding_mask)[0]
        tgt = tgt + self.dropout2(tgt2)
        tgt2 = self.norm3(tgt)
        tgt2 = self.linear2(self.dropout(F.gelu(self.linear1(tgt2))))
        return tgt + self.dropout3(tgt2)


class RefEncoder(nn.Module):
    def __init__(self, layer, num_layers, norm):
        super().__init__()
        self.layers = nn.ModuleList([copy.deepcopy(layer) for _ in range(num_layers)])
        self.norm = norm

    def forward(self, src, src_key_padding_mask, pos):
        output = src
        for layer in self.layers:
            output = layer(output, src_key_padding_mask, pos)
        return self.norm(output)


class RefDecoder(nn.Module):
    def __init__(self, layer, num_layers, norm):
        super().__init__()
        self.layers = nn.ModuleList([copy.deepcopy(layer) for _ in range(num_layers)])
        self.norm = norm

    def forward(self, tgt, memory, memory_key_padding_mask, pos, query_pos):
        output = tgt
        for layer in self.layers:
            output = layer(output, memory, memory_key_padding_mask, pos, query_pos)
        return self.norm(output).unsqueeze(0)  # return_intermediate False


class RefTransformer(nn.Module):
    default_config = {"hidden_dim": 512, "nhead": 8, "num_encoder_layers": 6, "num_decoder_layers": 6,
                      "dim_feedforward": 2048, "dropout": 0.1}

    def __init__(self, config):
        super().__init__()
        config = {**self.default_config, **config}  # "nheads" in their configs is never read: "nhead" stays 8
        d, nhead = config["hidden_dim"], config["nhead"]
        ff, dropout = config["dim_feedforward"], config["dropout"]
        self.encoder = RefEncoder(RefEncoderLayer(d, nhead, ff, dropout), config["num_encoder_layers"],
                                  nn.LayerNorm(d))
        self.decoder = RefDecoder(RefDecoderLayer(d, nhead, ff, dropout), config["num_decoder_layers"],
                                  nn.LayerNorm(d))
        for p in self.parameters():
            if p.dim() > 1:
                nn.init.xavier_uniform_(p)
        self.d_model = d

    def forward(self, src, mask, query_embed, pos_embed):
        bs, c, h, w = src.shape
        src = src.flatten(2).permute(2, 0, 1)
        pos_embed = pos_embed.flatten(2).permute(2, 0, 1)
        query_embed = query_embed.unsqueeze(1).repeat(1, bs, 1)
        mask = mask.flatten(1)
        tgt = torch.zeros_like(query_embed)
        memory = self.encoder(src, mask, pos_embed)
        hs = self.decoder(tgt, memory, mask, pos_embed, query_embed)
        return hs.transpose(1, 2), memory.permute(1, 2, 0).view(bs, c, h, w)


class RefPositionEmbeddingLearned(nn.Module):
    def __init__(self, num_pos_feats):
        super().__init__()
        self.row_embed = nn.Embedding(50, num_pos_feats)
        self.col_embed = nn.Embedding(50, num_pos_feats)
        nn.init.uniform_(self.row_embed.weight)
        nn.init.uniform_(self.col_embed.weight)

    def forward(self, tensors):
        h, w = tensors.shape[-2:]
        x_emb = self.col_embed(torch.arange(w))
        y_emb = self.row_embed(torch.arange(h))
        return torch.cat([x_emb.unsqueeze(0).repeat(h, 1, 1), y_emb.unsqueeze(1).repeat(1, w, 1)],
                         dim=-1).permute(2, 0, 1).unsqueeze(0).repeat(tensors.shape[0], 1, 1, 1)


class RefBackbone(nn.Module):
    def __init__(self, body, reductions):
        super().__init__()
        self.body = body  # theirs: torch.load(efficient-net-b0.pth), a pickled EfficientNet-B0
        self.reductions = reductions
        self.num_channels = [{"reduction_3": 40, "reduction_4": 112}[r] for r in reductions]

    def forward(self, tensors, mask):
        xs = self.body.extract_endpoints(tensors)
        out = []
        for name in self.reductions:
            x = xs[name]
            out.append((x, F.interpolate(mask[None].float(), size=x.shape[-2:]).to(torch.bool)[0]))
        return out


class RefJoiner(nn.Sequential):
    def forward(self, tensors, mask):
        out, pos = [], []
        for x, m in self[0](tensors, mask):
            out.append((x, m))
            pos.append(self[1](x).to(x.dtype))
        return out, pos


class RefPoseRegressor(nn.Module):
    def __init__(self, decoder_dim, output_dim):
        super().__init__()
        self.fc_h = nn.Linear(decoder_dim, 1024)
        self.fc_o = nn.Linear(1024, output_dim)
        for p in self.parameters():
            if p.dim() > 1:
                nn.init.xavier_uniform_(p)

    def forward(self, x):
        return self.fc_o(F.gelu(self.fc_h(x)))


class RefMSTransPoseNet(nn.Module):
    def __init__(self, config):
        super().__init__()
        num_scenes = config["num_scenes"]
        self.backbone = RefJoiner(RefBackbone(EfficientNet.from_name("efficientnet-b0"), config["reduction"]),
                                  RefPositionEmbeddingLearned(config["hidden_dim"] // 2))
        self.transformer_t = RefTransformer({**config, "num_encoder_layers": config["num_t_encoder_layers"],
                                             "num_decoder_layers": config["num_t_decoder_layers"]})
        self.transformer_rot = RefTransformer({**config, "num_encoder_layers": config["num_rot_encoder_layers"],
                                               "num_decoder_layers": config["num_rot_decoder_layers"]})
        d = self.transformer_t.d_model
        self.input_proj_t = nn.Conv2d(self.backbone[0].num_channels[0], d, kernel_size=1)
        self.input_proj_rot = nn.Conv2d(self.backbone[0].num_channels[1], d, kernel_size=1)
        self.query_embed_t = nn.Embedding(num_scenes, d)
        self.query_embed_rot = nn.Embedding(num_scenes, d)
        self.log_softmax = nn.LogSoftmax(dim=1)
        self.scene_embed = nn.Linear(d * 2, 1)
        self.regressor_head_t = nn.Sequential(*[RefPoseRegressor(d, 3) for _ in range(num_scenes)])
        self.regressor_head_rot = nn.Sequential(*[RefPoseRegressor(d, 4) for _ in range(num_scenes)])

    def forward_transformers(self, data):
        samples, scene_indices = data["img"], data.get("scene")
        batch_size = samples.shape[0]
        # nested_tensor_from_tensor_list of equal-size images: the same tensor, a mask of all False
        mask = torch.ones(samples.shape[0], *samples.shape[-2:], dtype=torch.bool)
        mask[:, : samples.shape[2], : samples.shape[3]] = False
        features, pos = self.backbone(samples, mask)
        (src_t, mask_t), (src_rot, mask_rot) = features
        local_descs_t = self.transformer_t(self.input_proj_t(src_t), mask_t, self.query_embed_t.weight, pos[0])[0][0]
        local_descs_rot = self.transformer_rot(self.input_proj_rot(src_rot), mask_rot,
                                               self.query_embed_rot.weight, pos[1])[0][0]
        scene_log_distr = self.log_softmax(self.scene_embed(torch.cat((local_descs_t, local_descs_rot), dim=2))
                                           ).squeeze(2)
        _, max_indices = scene_log_distr.max(dim=1)
        if scene_indices is not None:
            max_indices = scene_indices
        w = local_descs_t * 0
        w[range(batch_size), max_indices, :] = 1
        return {"global_desc_t": torch.sum(w * local_descs_t, dim=1),
                "global_desc_rot": torch.sum(w * local_descs_rot, dim=1),
                "scene_log_distr": scene_log_distr, "max_indices": max_indices}

    def forward_heads(self, res):
        desc_t, desc_rot, max_indices = res["global_desc_t"], res["global_desc_rot"], res["max_indices"]
        expected_pose = torch.zeros((desc_t.shape[0], 7)).to(desc_t.dtype)
        for i in range(desc_t.shape[0]):
            x_t = self.regressor_head_t[max_indices[i]](desc_t[i].unsqueeze(0))
            x_rot = self.regressor_head_rot[max_indices[i]](desc_rot[i].unsqueeze(0))
            expected_pose[i, :] = torch.cat((x_t, x_rot), dim=1)
        return {"pose": expected_pose, "scene_log_distr": res["scene_log_distr"]}

    def forward(self, data):
        return self.forward_heads(self.forward_transformers(data))


class RefEMSTransPoseNet(RefMSTransPoseNet):
    def __init__(self, config):
        super().__init__(config)
        d = self.transformer_t.d_model
        self.regressor_head_t = RefPoseRegressor(d, 3)
        self.regressor_head_rot = RefPoseRegressor(d, 4)

    def forward_heads(self, res):
        pose = torch.cat((self.regressor_head_t(res["global_desc_t"]), self.regressor_head_rot(res["global_desc_rot"])),
                         dim=1)
        return {"pose": pose, "scene_log_distr": res["scene_log_distr"]}


def ref_config(variant, scenes, t_layers, rot_layers):
    """Their JSON config for a model (with its "nheads": 4, which their code never reads)."""
    return {"variant": variant, "num_scenes": scenes, "num_t_encoder_layers": t_layers[0],
            "num_t_decoder_layers": t_layers[1], "num_rot_encoder_layers": rot_layers[0],
            "num_rot_decoder_layers": rot_layers[1], "dim_feedforward": 256, "hidden_dim": 256, "dropout": 0.1,
            "nheads": 4, "reduction": ["reduction_4", "reduction_3"]}


def build_ref(config):
    return (RefEMSTransPoseNet if config["variant"] == "ems" else RefMSTransPoseNet)(config)


def ours_for(config, **override):
    return MSTransformerConfig(variant=config["variant"], num_scenes=config["num_scenes"],
                               num_t_encoder_layers=config["num_t_encoder_layers"],
                               num_t_decoder_layers=config["num_t_decoder_layers"],
                               num_rot_encoder_layers=config["num_rot_encoder_layers"],
                               num_rot_decoder_layers=config["num_rot_decoder_layers"], **override)


SMALL = {v: ref_config(v, 3, (2, 2), (1, 1)) for v in ("ems", "ms")}


# ---------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def images():
    """Two 224x224 images (their test crop), smooth enough for the backbone to see structure."""
    g = torch.Generator().manual_seed(3)
    coarse = torch.randn(2, 3, 14, 14, generator=g)
    return F.interpolate(coarse, size=(224, 224), mode="bilinear", align_corners=False) \
        + 0.3 * torch.randn(2, 3, 224, 224, generator=g)


def calibrated_ref(variant, images):
    """The reference with seeded random weights, its batch norms' statistics set from ``images`` (at random
    init with unit statistics the backbone's output is ~1e-9 and every map near uniform)."""
    torch.manual_seed(11)
    ref = build_ref(SMALL[variant]).eval()
    for bn in ref.modules():
        if isinstance(bn, nn.BatchNorm2d):
            bn.reset_running_stats()
            bn.momentum = None  # cumulative: one batch sets the statistics exactly
            bn.train()
    with torch.no_grad():
        ref.backbone[0].body.extract_endpoints(images)
    ref.eval()
    with torch.no_grad():  # a decisive scene classifier, so the argmax is a real choice
        ref.scene_embed.weight.mul_(30.0)
    return ref


def loaded(config, state):
    """Ours built without its random init (overwritten next) and loaded strictly."""
    with without_weight_init():
        model = MSTransformer(config)
    model.load_state_dict(state, strict=True)
    return model.eval()


@pytest.fixture(scope="module", params=["ems", "ms"])
def run(request, images):
    """One variant's reference and ours (the reference's weights), and the forward passes the tests compare:
    the argmax scene (the reference's last cross-attention captured by hooks) and a given scene per frame."""
    variant = request.param
    ref = calibrated_ref(variant, images)
    ours = loaded(ours_for(SMALL[variant]), ref.state_dict())
    captured = {}

    def keep(name):
        def hook(_module, _inputs, output):
            captured[name] = output[1]  # their call leaves need_weights at its default (True): (B, S, N)
        return hook

    hooks = [ref.transformer_t.decoder.layers[-1].multihead_attn.register_forward_hook(keep("t")),
             ref.transformer_rot.decoder.layers[-1].multihead_attn.register_forward_hook(keep("rot"))]
    try:
        with torch.no_grad():
            want = ref({"img": images, "scene": None})
    finally:
        for h in hooks:
            h.remove()
    chosen = want["scene_log_distr"].max(dim=1).indices
    given = (chosen + 1 + torch.arange(2)) % 3  # never the argmax, a different scene per frame
    with torch.no_grad():
        want_given = ref({"img": images, "scene": given})["pose"]
        parts = ours.forward_parts(images, all_layers=True)
        got = ours.heads(parts.desc_t, parts.desc_rot, parts.scene)
        got_given = ours.forward_native(images, scene=given)
    return SimpleNamespace(variant=variant, ref=ref, ours=ours, want=want, captured=captured, chosen=chosen,
                           given=given, want_given=want_given, parts=parts, got=got, got_given=got_given)


# ---------------------------------------------------------------- keys


def shapes(module):
    return [(k, tuple(v.shape)) for k, v in module.state_dict().items()]


@pytest.mark.parametrize("config", [SMALL["ems"], SMALL["ms"], ref_config("ems", 7, (6, 6), (4, 4)),
                                    ref_config("ms", 4, (6, 6), (6, 6))],
                         ids=["ems-small", "ms-small", "ems-7scenes", "ms-cambridge"])
def test_keys_and_shapes_are_the_originals(config):
    with torch.device("meta"):
        ref, ours = build_ref(config), MSTransformer(ours_for(config))
    assert shapes(ours) == shapes(ref)  # same keys, same shapes, same order
    keys = set(ours.state_dict())
    head = "regressor_head_t.fc_h.weight" if config["variant"] == "ems" else "regressor_head_t.0.fc_h.weight"
    assert {"backbone.0.body._conv_stem.weight", "backbone.1.row_embed.weight", "backbone.1.col_embed.weight",
            "transformer_t.encoder.norm.weight", "transformer_rot.decoder.norm.bias",
            "transformer_t.decoder.layers.0.multihead_attn.in_proj_weight", "scene_embed.weight", head} <= keys
    assert ours.state_dict()["backbone.1.row_embed.weight"].shape == (50, 128)


def test_presets_are_the_released_sizes():
    assert (SEVEN_SCENES_CONFIG.num_scenes, SEVEN_SCENES_CONFIG.num_rot_encoder_layers) == (7, 4)
    assert (CAMBRIDGE_CONFIG.num_scenes, CAMBRIDGE_CONFIG.num_rot_decoder_layers) == (4, 6)
    assert SEVEN_SCENES_CONFIG.nhead == CAMBRIDGE_CONFIG.nhead == 8
    assert SEVEN_SCENES_CONFIG.variant == "ems"


def test_backbone_pads_statically_for_224():
    body = EfficientNet.from_name("efficientnet-b0")
    convs = [m for m in body.modules() if isinstance(m, nn.Conv2d)]
    assert convs and all(isinstance(m, Conv2dStaticSamePadding) for m in convs)
    assert body._conv_stem.static_padding.padding == (0, 1, 0, 1)


# ---------------------------------------------------------------- outputs against the reference


def test_outputs_equal_the_reference(run):
    assert torch.equal(run.parts.scene, run.chosen)
    assert (run.parts.scene_log_probs - run.want["scene_log_distr"]).abs().max() < 1e-5
    assert (run.got - run.want["pose"]).abs().max() < 1e-5
    assert (run.got_given - run.want_given).abs().max() < 1e-5
    assert (run.want["pose"][0] - run.want["pose"][1]).abs().max() > 1e-2  # the two images differ
    if run.variant == "ms":  # a head per scene: the choice shows in the pose
        assert (run.want_given - run.want["pose"]).abs().max() > 1e-2


def test_a_scene_given_once_or_at_construction(run, images):
    """An int scene, per call or fixed at construction, is that scene for every frame (one image: cheaper)."""
    s = int(run.given[0])
    with torch.no_grad():
        per_call = run.ours.forward_native(images[:1], scene=s)
        with without_weight_init():
            fixed = MSTransformer(run.ours.config, scene=s).eval()
        fixed.load_state_dict(run.ours.state_dict())
        assert torch.equal(fixed(images[:1]), per_call)
        assert torch.equal(fixed.forward_parts(images[:1]).scene, torch.tensor([s]))
    assert (per_call[0] - run.want_given[0]).abs().max() < 1e-5


def test_attention_maps_are_the_references_cross_attention(run):
    parts, rows = run.parts, torch.arange(2)
    for name, got, layers, side in (("t", parts.attention_t, parts.attention_t_layers, 14),
                                    ("rot", parts.attention_rot, parts.attention_rot_layers, 28)):
        want = run.captured[name][rows, run.chosen].reshape(2, side, side)
        assert got.shape == (2, side, side)
        assert (got - want).abs().max() < 1e-6
        assert torch.allclose(got.sum(dim=(1, 2)), torch.ones(2), atol=1e-5)
        assert got.amax() * side * side > 1.5  # not uniform: the comparison means something
        assert torch.equal(layers[-1], got)
        assert (layers.sum(dim=(2, 3)) - 1).abs().max() < 1e-5
    assert parts.attention_t_layers.shape[0] == 2 and parts.attention_rot_layers.shape[0] == 1
    assert parts.backbone_t.shape == (2, 112, 14, 14) and parts.backbone_rot.shape == (2, 40, 28, 28)
    assert parts.desc_t.shape == parts.desc_rot.shape == (2, 256)


def test_four_heads_as_the_config_says_would_differ(run, images):
    """The control: with their config's "nheads": 4 actually used, the outputs move well past the tolerance."""
    four = loaded(ours_for(SMALL[run.variant], nhead=4), run.ref.state_dict())  # nhead changes no shape
    with torch.no_grad():
        assert (four.forward_native(images, scene=run.given) - run.want_given).abs().max() > 1e-3


# ---------------------------------------------------------------- bad input


def test_bad_inputs_are_one_line_errors():
    with torch.device("meta"):
        model = MSTransformer(ours_for(SMALL["ems"]))
    assert model.forward_parts(torch.zeros(1, 3, 64, 64, device="meta")).attention_t_layers is None
    for bad in (torch.zeros(3, 224, 224), torch.zeros(1, 1, 224, 224)):
        with pytest.raises(AtLocError, match=r"expected \(B, 3, H, W\)"):
            model.forward_parts(bad)
    with pytest.raises(AtLocError, match=r"input 32x416: the orientation map is 4x52, beyond the 50x50"):
        model.forward_parts(torch.zeros(1, 3, 32, 416, device="meta"))
    with pytest.raises(AtLocError, match=r"scenes \[0, 5\] are not all indices in 0..2"):
        model.forward_parts(torch.zeros(2, 3, 32, 32, device="meta"), scene=torch.tensor([0, 5]))
    with pytest.raises(AtLocError, match="scene 3 is not an index in 0..2"):
        model.forward_parts(torch.zeros(2, 3, 32, 32, device="meta"), scene=3)
    with pytest.raises(AtLocError, match="scene 3 is not an index in 0..2"):
        MSTransformer(ours_for(SMALL["ems"]), scene=3)
    with pytest.raises(AtLocError, match="variant 'xl'"):
        MSTransformerConfig(variant="xl")
    with pytest.raises(AtLocError, match="divisible by nhead 3"):
        MSTransformerConfig(nhead=3)
    with pytest.raises(AtLocError, match="num_scenes must be a positive integer"):
        MSTransformerConfig(num_scenes=0)


def test_ms_heads_need_a_scene():
    with torch.device("meta"):
        model = MSTransformer(ours_for(SMALL["ms"]))
    with pytest.raises(AtLocError, match="heads need the scene"):
        model.heads(torch.zeros(1, 256), torch.zeros(1, 256), None)


# ---------------------------------------------------------------- quaternions


def numpy_log(q):
    """v/|v| acos(w) of the unit quaternion on w >= 0, written directly."""
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    q = np.where(q[:, :1] < 0, -q, q)
    v = q[:, 1:]
    n = np.linalg.norm(v, axis=1, keepdims=True)
    return v / n * np.arccos(np.clip(q[:, :1], -1, 1))


def test_quaternion_to_log_is_the_log_on_the_upper_hemisphere():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(500, 4)) * rng.uniform(0.2, 5.0, size=(500, 1))  # any norm, either hemisphere
    got = quaternion_to_log(torch.from_numpy(q))
    assert np.abs(got.numpy() - numpy_log(q)).max() < 1e-6
    back = qexp(got).numpy()
    unit = q / np.linalg.norm(q, axis=1, keepdims=True)
    assert np.minimum(np.abs(back - unit).max(1), np.abs(back + unit).max(1)).max() < 1e-9


@pytest.mark.parametrize("w", [1.0, -1.0, 2.5])
def test_quaternion_to_log_has_finite_gradients_at_the_identity(w):
    q = torch.tensor([[w, 0.0, 0.0, 0.0]], dtype=torch.float64, requires_grad=True)
    out = quaternion_to_log(q)
    assert torch.equal(out.detach(), torch.zeros(1, 3, dtype=torch.float64))
    (grad,) = torch.autograd.grad(out[0, 0], q)
    assert torch.isfinite(grad).all()
    # d log_x / d v_x at v = 0: 1/|w| from normalising, its sign from the hemisphere
    assert grad[0, 1] == pytest.approx(1 / w)


def test_native_pose_becomes_the_projects_six():
    pose = torch.tensor([[1.0, 2.0, 3.0, -2.0, 0.0, 0.0, 2.0]])  # a 90 degree turn about z, w < 0 side
    out = native_to_log_pose(pose)
    assert torch.allclose(out, torch.tensor([[1.0, 2.0, 3.0, 0.0, 0.0, -np.pi / 4]]))
    with pytest.raises(AtLocError, match=r"expected \(\.\.\., 7\)"):
        native_to_log_pose(torch.zeros(2, 6))
