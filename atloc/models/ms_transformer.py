"""MS-Transformer: multi-scene absolute pose regression with transformers, written here as a PyTorch module.

Shavit, Ferens and Keller, *Learning Multi-Scene Absolute Pose Regression with
Transformers*, ICCV 2021 (arXiv 2103.11468); the authors' code is
github.com/yolish/multi-scene-pose-transformer (``MSTransPoseNet``,
``EMSTransPoseNet``). This module is our own code; its state-dict keys are
the original's, so a ``state_dict`` their ``main.py`` saved
(``torch.save(model.state_dict(), ...)``) loads with ``strict=True``
(``atloc.models.ms_transformer_checkpoint``).

The network (eval mode), for a batch of ImageNet-normalised images (B, 3, H, W):

1. **Backbone** (``backbone.0.body``): lukemelas' ``efficientnet_pytorch``
   EfficientNet-B0 (their requirements pin 0.7.1; they ``torch.load`` a whole
   pickled model and call ``extract_endpoints``). ``reduction_4`` (112
   channels, stride 16) feeds the position branch, ``reduction_3`` (40
   channels, stride 8) the orientation branch (their config ``"reduction":
   ["reduction_4", "reduction_3"]``). One learned position embedding
   (``backbone.1``, ``row_embed``/``col_embed``: ``Embedding(50, d/2)``) serves
   both maps: channel ``c < d/2`` is the column's, ``c >= d/2`` the row's, so a
   map may be at most 50x50 (an image at most about 400x400).
2. **Two transformers** (``transformer_t``, ``transformer_rot``; DETR's,
   pre-norm, GELU, dropout 0.1): the map through a 1x1 ``input_proj``, an
   encoder (final LayerNorm), and a decoder (final LayerNorm) whose
   ``num_scenes`` queries (``query_embed_t``/``_rot``) start from zeros. Each
   gives one d-vector per scene: (B, S, d).
3. **Scene choice**: ``scene_embed`` (``Linear(2d, 1)``) on the two
   descriptors of each scene, log-softmax over the scenes; the argmax scene's
   descriptors go on (the original's ``forward(data)`` takes ground-truth
   scenes instead when ``data["scene"]`` is given; its test loop sets None).
4. **Heads**: ``PoseRegressor`` = ``Linear(d, 1024)``, GELU, ``Linear(1024,
   out)``. EMS-TransPoseNet (``variant="ems"``, the model their 7-Scenes and
   Cambridge configs and README train and test) shares one head per branch;
   MS-TransPoseNet (``variant="ms"``) has one per scene and uses the chosen
   scene's.
5. **Output** (B, 7): [t (3) in metres, q (4) unnormalised, w first]. The
   project's models give (B, 6) [t, log q]: ``native_to_log_pose``.

Sizes: hidden 256, feed-forward 256, 8 heads; layers (encoder/decoder) 6/6
for position and 4/4 (7-Scenes, 7 scenes) or 6/6 (Cambridge, 4 scenes) for
orientation (``SEVEN_SCENES_CONFIG``, ``CAMBRIDGE_CONFIG``).
``atloc.models.ms_transformer_checkpoint.ms_transformer_config_from_state_dict``
reads every size but ``nhead`` from a state dict (the attention weights' shapes do not depend on it).

**Fidelity notes.**

- *Heads*: their configs say ``"nheads": 4``, but their ``Transformer``
  reads ``config["nhead"]``, absent, so its default 8 is what every released
  model was trained with; we default to 8.
- *Scene indices*: their dataset numbers scenes by ``np.unique`` of the
  label file's scene names, i.e. sorted: ``SEVEN_SCENES`` and
  ``CAMBRIDGE_FOUR`` give index -> name for their 7-Scenes and four-scene
  Cambridge models.
- *Padding*: ``EfficientNet.from_name("efficientnet-b0")`` (what we build;
  nothing is downloaded) and ``from_pretrained`` (which calls ``from_name``
  and then loads weights) give the same layers: every convolution is a
  ``Conv2dStaticSamePadding`` whose ``ZeroPad2d`` was computed for the B0
  image size 224 (stride-2 convs pad (0, 1) at k=3 and (1, 2) at k=5). A
  pickle of that model carries these modules, so ours pads as theirs at any
  input size. The padding equals TensorFlow's 'SAME' (the package's dynamic
  padding) when every stride-2 conv sees an even side: for ``reduction_3``
  when H and W are multiples of 8, for ``reduction_4`` multiples of 16
  (224x224, 240x320, 256x256 measured equal; at 230x230 the maps are 28 and
  14 instead of 29 and 15). Their test transform gives 224x224.
- *Test transform* (their ``util/utils.py``, ``test_transforms['baseline']``):
  resize the short side to 256 (``TEST_RESIZE``), centre crop 224
  (``TEST_CROP``), ToTensor, ImageNet mean/std (``IMAGENET_MEAN``,
  ``IMAGENET_STD``). Their errors: position L2, orientation
  ``2 acos(|<q_hat/|q_hat|, q/|q|>|)`` in degrees, summarised by
  ``np.nanmedian``; they also log per-image inference time in ms.
- *Mask*: theirs pads the batch into a NestedTensor whose mask is all False
  for equal-size images; a key-padding mask of all False changes nothing, so
  ours passes none.
- *Differences*: the scene may be fixed at construction (``scene=``) or per
  call; all layers' cross-attention weights are returned
  (``forward_parts``). Everything else (dropout positions, initialisation:
  Xavier on the transformers' and heads' matrices, uniform position tables)
  follows theirs.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import NamedTuple

import torch
import torch.nn.functional as F
from efficientnet_pytorch import EfficientNet
from torch import nn

from atloc.errors import AtLocError
from atloc.geometry import qlog

#: Index -> scene of their 7-Scenes model (``np.unique`` of 7scenes_all_scenes.csv's names).
SEVEN_SCENES = ("chess", "fire", "heads", "office", "pumpkin", "redkitchen", "stairs")
#: Index -> scene of their Cambridge model (``np.unique`` of cambridge_four_scenes.csv's names).
CAMBRIDGE_FOUR = ("KingsCollege", "OldHospital", "ShopFacade", "StMarysChurch")
#: The two networks: one pose head per branch shared by all scenes, or one per scene.
VARIANTS = {"ems": "EMSTransPoseNet (shared heads)", "ms": "MSTransPoseNet (a head per scene)"}
#: The endpoints of EfficientNet-B0 each branch reads, and their channels.
REDUCTION_T, REDUCTION_ROT = "reduction_4", "reduction_3"
CHANNELS_T, CHANNELS_ROT = 112, 40
#: Rows (and columns) of the learned position tables: the largest map side.
POSITION_TABLE = 50
HEAD_WIDTH = 1024
#: Their test transform: resize the short side, centre crop, ImageNet normalisation.
TEST_RESIZE, TEST_CROP = 256, 224
IMAGENET_MEAN, IMAGENET_STD = (0.485, 0.456, 0.406), (0.229, 0.224, 0.225)


@dataclass(frozen=True)
class MSTransformerConfig:
    """The sizes of an MS-Transformer. Defaults: the released 7-Scenes EMS model."""

    variant: str = "ems"
    num_scenes: int = 7
    hidden_dim: int = 256
    dim_feedforward: int = 256
    #: 8 in every released model (module docstring: the config's "nheads" was never read)
    nhead: int = 8
    num_t_encoder_layers: int = 6
    num_t_decoder_layers: int = 6
    num_rot_encoder_layers: int = 4
    num_rot_decoder_layers: int = 4
    dropout: float = 0.1
    #: outputs of EfficientNet's unused ImageNet classifier (``_fc``), kept so the keys match
    backbone_classes: int = 1000

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise AtLocError(f"MSTransformerConfig: variant {self.variant!r} is not one of {', '.join(VARIANTS)}")
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name not in ("variant", "dropout") and (not isinstance(value, int) or value < 1):
                raise AtLocError(f"MSTransformerConfig: {f.name} must be a positive integer, got {value!r}")
        if self.hidden_dim % 2 or self.hidden_dim % self.nhead:
            raise AtLocError(f"MSTransformerConfig: hidden_dim {self.hidden_dim} must be even and divisible "
                             f"by nhead {self.nhead}")
        if not 0.0 <= self.dropout < 1.0:
            raise AtLocError(f"MSTransformerConfig: dropout must be in [0, 1), got {self.dropout!r}")


SEVEN_SCENES_CONFIG = MSTransformerConfig()
CAMBRIDGE_CONFIG = MSTransformerConfig(num_scenes=4, num_rot_encoder_layers=6, num_rot_decoder_layers=6)


class MSTransformerParts(NamedTuple):
    """One forward pass, piece by piece (h16, w16: the stride-16 map; h8, w8: the stride-8 map; L: decoder layers).

    backbone_t: (B, 112, h16, w16) ``reduction_4``; backbone_rot: (B, 40, h8, w8) ``reduction_3``.
    desc_t, desc_rot: (B, d) the chosen scene's decoder outputs.
    scene_log_probs: (B, S) log-softmax over the scenes; scene: (B,) long, the chosen scene.
    attention_t: (B, h16, w16), attention_rot: (B, h8, w8): the last decoder layer's cross-attention of the
    chosen scene's query over the map, averaged over heads (each sums to 1).
    attention_t_layers, attention_rot_layers: (L, B, h, w) every decoder layer's, when asked for, else None.
    """

    backbone_t: torch.Tensor
    backbone_rot: torch.Tensor
    desc_t: torch.Tensor
    desc_rot: torch.Tensor
    scene_log_probs: torch.Tensor
    scene: torch.Tensor
    attention_t: torch.Tensor
    attention_rot: torch.Tensor
    attention_t_layers: torch.Tensor | None = None
    attention_rot_layers: torch.Tensor | None = None


# ---------------------------------------------------------------- layers


def _xavier_matrices(module: nn.Module) -> None:
    """Xavier-uniform on every parameter with more than one dimension, as their transformer and heads start."""
    for p in module.parameters():
        if p.dim() > 1:
            nn.init.xavier_uniform_(p)


class _EncoderLayer(nn.Module):
    """Pre-norm self-attention then feed-forward, each added back. Keys as DETR's encoder layer."""

    def __init__(self, d: int, nhead: int, ff: int, dropout: float):
        super().__init__()
        self.self_attn = nn.MultiheadAttention(d, nhead, dropout=dropout)
        self.linear1 = nn.Linear(d, ff)
        self.dropout = nn.Dropout(dropout)
        self.linear2 = nn.Linear(ff, d)
        self.norm1 = nn.LayerNorm(d)
        self.norm2 = nn.LayerNorm(d)
        self.dropout1 = nn.Dropout(dropout)
        self.dropout2 = nn.Dropout(dropout)

    def forward(self, src: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        """src, pos: (N, B, d) -> (N, B, d). Positions go into queries and keys, not values."""
        h = self.norm1(src)
        qk = h + pos
        # no weights asked for: torch's fused attention, which never holds the (B, heads, N, N) matrix (the
        # orientation map's 784 positions: 20 MB a frame); the same sums to float rounding
        src = src + self.dropout1(self.self_attn(qk, qk, h, need_weights=False)[0])
        h = self.norm2(src)
        return src + self.dropout2(self.linear2(self.dropout(F.gelu(self.linear1(h)))))


class _DecoderLayer(nn.Module):
    """Pre-norm self-attention over the queries, cross-attention to the map, feed-forward; keys as DETR's."""

    def __init__(self, d: int, nhead: int, ff: int, dropout: float):
        super().__init__()
        self.self_attn = nn.MultiheadAttention(d, nhead, dropout=dropout)
        self.multihead_attn = nn.MultiheadAttention(d, nhead, dropout=dropout)
        self.linear1 = nn.Linear(d, ff)
        self.dropout = nn.Dropout(dropout)
        self.linear2 = nn.Linear(ff, d)
        self.norm1 = nn.LayerNorm(d)
        self.norm2 = nn.LayerNorm(d)
        self.norm3 = nn.LayerNorm(d)
        self.dropout1 = nn.Dropout(dropout)
        self.dropout2 = nn.Dropout(dropout)
        self.dropout3 = nn.Dropout(dropout)

    def forward(self, tgt: torch.Tensor, memory: torch.Tensor, pos: torch.Tensor,
                query_pos: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """tgt, query_pos: (S, B, d); memory, pos: (N, B, d) -> (S, B, d) and the cross-attention (B, S, N).

        The weights are nn.MultiheadAttention's own (need_weights, averaged over heads), the call theirs made.
        """
        h = self.norm1(tgt)
        q = h + query_pos
        tgt = tgt + self.dropout1(self.self_attn(q, q, h, need_weights=False)[0])
        h = self.norm2(tgt)
        out, weights = self.multihead_attn(h + query_pos, memory + pos, memory, need_weights=True)
        tgt = tgt + self.dropout2(out)
        h = self.norm3(tgt)
        return tgt + self.dropout3(self.linear2(self.dropout(F.gelu(self.linear1(h))))), weights


class _Encoder(nn.Module):
    def __init__(self, n: int, d: int, nhead: int, ff: int, dropout: float):
        super().__init__()
        self.layers = nn.ModuleList(_EncoderLayer(d, nhead, ff, dropout) for _ in range(n))
        self.norm = nn.LayerNorm(d)  # theirs keeps it with pre-norm

    def forward(self, src: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        """(N, B, d), (N, B, d) -> (N, B, d)."""
        for layer in self.layers:
            src = layer(src, pos)
        return self.norm(src)


class _Decoder(nn.Module):
    def __init__(self, n: int, d: int, nhead: int, ff: int, dropout: float):
        super().__init__()
        self.layers = nn.ModuleList(_DecoderLayer(d, nhead, ff, dropout) for _ in range(n))
        self.norm = nn.LayerNorm(d)

    def forward(self, queries: torch.Tensor, memory: torch.Tensor,
                pos: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """queries: (S, B, d); memory, pos: (N, B, d) -> (S, B, d) and every layer's cross-attention (L, B, S, N)."""
        tgt = torch.zeros_like(queries)
        weights = []
        for layer in self.layers:
            tgt, w = layer(tgt, memory, pos, queries)
            weights.append(w)
        return self.norm(tgt), torch.stack(weights)


class _Transformer(nn.Module):
    """Encoder over a feature map, decoder of one query per scene."""

    def __init__(self, d: int, nhead: int, ff: int, n_encoder: int, n_decoder: int, dropout: float):
        super().__init__()
        self.encoder = _Encoder(n_encoder, d, nhead, ff, dropout)
        self.decoder = _Decoder(n_decoder, d, nhead, ff, dropout)
        _xavier_matrices(self)

    def forward(self, src: torch.Tensor, pos: torch.Tensor,
                queries: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """src, pos: (B, d, h, w); queries: (S, d) -> descriptors (B, S, d), cross-attention (L, B, S, h*w)."""
        b = src.shape[0]
        src = src.flatten(2).permute(2, 0, 1)  # (h*w, B, d): positions row-major, as theirs
        pos = pos.flatten(2).permute(2, 0, 1)
        memory = self.encoder(src, pos)
        out, weights = self.decoder(queries.unsqueeze(1).expand(-1, b, -1), memory, pos)
        return out.transpose(0, 1), weights


class _PoseHead(nn.Module):
    """Their PoseRegressor: Linear(d, 1024), GELU, Linear(1024, out). (B, d) -> (B, out)."""

    def __init__(self, d: int, out: int):
        super().__init__()
        self.fc_h = nn.Linear(d, HEAD_WIDTH)
        self.fc_o = nn.Linear(HEAD_WIDTH, out)
        _xavier_matrices(self)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc_o(F.gelu(self.fc_h(x)))


class _Body(nn.Module):
    """EfficientNet-B0 under the attribute ``body``, giving the two endpoints the branches read."""

    def __init__(self, classes: int):
        super().__init__()
        self.body = _efficientnet_b0(classes)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, 3, H, W) -> reduction_4 (B, 112, ~H/16, ~W/16), reduction_3 (B, 40, ~H/8, ~W/8)."""
        ends = self.body.extract_endpoints(x)
        return ends[REDUCTION_T], ends[REDUCTION_ROT]


class _Positions(nn.Module):
    """Learned absolute positions: a column table and a row table, concatenated per cell."""

    def __init__(self, rows: int, half: int):
        super().__init__()
        self.row_embed = nn.Embedding(rows, half)
        self.col_embed = nn.Embedding(rows, half)
        nn.init.uniform_(self.row_embed.weight)
        nn.init.uniform_(self.col_embed.weight)

    def forward(self, feature: torch.Tensor) -> torch.Tensor:
        """(B, C, h, w) -> (B, d, h, w): channels [:d/2] the column's entry, [d/2:] the row's."""
        b, _, h, w = feature.shape
        cols = self.col_embed.weight[:w].unsqueeze(0).expand(h, w, -1)
        rows = self.row_embed.weight[:h].unsqueeze(1).expand(h, w, -1)
        pos = torch.cat([cols, rows], dim=-1).permute(2, 0, 1)
        return pos.unsqueeze(0).expand(b, -1, -1, -1).to(feature.dtype)


def _efficientnet_b0(classes: int) -> nn.Module:
    # from_name: the layers from_pretrained builds (static same-padding for 224), without a download
    return EfficientNet.from_name("efficientnet-b0", num_classes=classes)


# ---------------------------------------------------------------- the network


class MSTransformer(nn.Module):
    """MS-Transformer / EMS-Transformer (module docstring), keys equal to the original's.

    scene: the scene index every call uses unless the call names one; None chooses by the scene classifier.
    """

    def __init__(self, config: MSTransformerConfig = SEVEN_SCENES_CONFIG, scene: int | None = None):
        super().__init__()
        c = self.config = config
        self.scene = None if scene is None else _scene_index(scene, c.num_scenes)
        d = c.hidden_dim
        # registration order = theirs, so state_dict() lists the keys in the original's order
        self.backbone = nn.ModuleList([_Body(c.backbone_classes), _Positions(POSITION_TABLE, d // 2)])
        self.transformer_t = _Transformer(d, c.nhead, c.dim_feedforward, c.num_t_encoder_layers,
                                          c.num_t_decoder_layers, c.dropout)
        self.transformer_rot = _Transformer(d, c.nhead, c.dim_feedforward, c.num_rot_encoder_layers,
                                            c.num_rot_decoder_layers, c.dropout)
        self.input_proj_t = nn.Conv2d(CHANNELS_T, d, kernel_size=1)
        self.input_proj_rot = nn.Conv2d(CHANNELS_ROT, d, kernel_size=1)
        self.query_embed_t = nn.Embedding(c.num_scenes, d)
        self.query_embed_rot = nn.Embedding(c.num_scenes, d)
        self.scene_embed = nn.Linear(2 * d, 1)
        if c.variant == "ems":
            self.regressor_head_t = _PoseHead(d, 3)
            self.regressor_head_rot = _PoseHead(d, 4)
        else:
            self.regressor_head_t = nn.ModuleList(_PoseHead(d, 3) for _ in range(c.num_scenes))
            self.regressor_head_rot = nn.ModuleList(_PoseHead(d, 4) for _ in range(c.num_scenes))

    def forward(self, x: torch.Tensor, scene: int | torch.Tensor | None = None) -> torch.Tensor:
        """``forward_native``: (B, 3, H, W) -> (B, 7)."""
        return self.forward_native(x, scene)

    def forward_native(self, x: torch.Tensor, scene: int | torch.Tensor | None = None) -> torch.Tensor:
        """(B, 3, H, W) -> (B, 7) [t (3), q (4), w first, unnormalised], the original's ``pose``."""
        parts = self.forward_parts(x, scene)
        return self.heads(parts.desc_t, parts.desc_rot, parts.scene)

    def forward_parts(self, x: torch.Tensor, scene: int | torch.Tensor | None = None,
                      all_layers: bool = False) -> MSTransformerParts:
        """(B, 3, H, W) -> ``MSTransformerParts``. scene: an index, a (B,) tensor of indices, or None (the
        construction's scene, else the classifier's argmax). all_layers: also every decoder layer's maps."""
        if x.ndim != 4 or x.shape[1] != 3:
            raise AtLocError(f"MS-Transformer input: expected (B, 3, H, W) images, got shape {tuple(x.shape)}")
        feat_t, feat_rot = self.backbone[0](x)
        for name, f in (("position", feat_t), ("orientation", feat_rot)):
            if max(f.shape[-2:]) > POSITION_TABLE:
                raise AtLocError(f"MS-Transformer input {x.shape[-2]}x{x.shape[-1]}: the {name} map is "
                                 f"{f.shape[-2]}x{f.shape[-1]}, beyond the {POSITION_TABLE}x{POSITION_TABLE} "
                                 "learned position table")
        descs_t, attn_t = self.transformer_t(self.input_proj_t(feat_t), self.backbone[1](feat_t),
                                             self.query_embed_t.weight)
        descs_rot, attn_rot = self.transformer_rot(self.input_proj_rot(feat_rot), self.backbone[1](feat_rot),
                                                   self.query_embed_rot.weight)
        log_probs = F.log_softmax(self.scene_embed(torch.cat([descs_t, descs_rot], dim=2)).squeeze(2), dim=1)
        chosen = self._chosen(log_probs, scene)
        rows = torch.arange(x.shape[0], device=x.device)
        maps_t = attn_t[:, rows, chosen].unflatten(-1, feat_t.shape[-2:])  # (L, B, h16, w16)
        maps_rot = attn_rot[:, rows, chosen].unflatten(-1, feat_rot.shape[-2:])
        return MSTransformerParts(feat_t, feat_rot, descs_t[rows, chosen], descs_rot[rows, chosen], log_probs,
                                  chosen, maps_t[-1], maps_rot[-1],
                                  maps_t if all_layers else None, maps_rot if all_layers else None)

    def heads(self, desc_t: torch.Tensor, desc_rot: torch.Tensor, scene: torch.Tensor | None) -> torch.Tensor:
        """desc_t, desc_rot: (B, d); scene: (B,) long (unused by EMS, may be None there) -> (B, 7)."""
        if self.config.variant == "ems":
            return torch.cat([self.regressor_head_t(desc_t), self.regressor_head_rot(desc_rot)], dim=1)
        if scene is None:
            raise AtLocError("MS-Transformer (ms variant): heads need the scene of every frame")
        scene = _scene_tensor(scene, desc_t.shape[0], self.config.num_scenes, desc_t.device)
        out = desc_t.new_empty(desc_t.shape[0], 7)
        for s in scene.unique().tolist():  # one head per scene present: frames grouped by scene
            idx = (scene == s).nonzero().squeeze(1)
            out[idx] = torch.cat([self.regressor_head_t[s](desc_t[idx]), self.regressor_head_rot[s](desc_rot[idx])],
                                 dim=1)
        return out

    def _chosen(self, log_probs: torch.Tensor, scene: int | torch.Tensor | None) -> torch.Tensor:
        """(B, S), the call's scene -> (B,) long: the call's, else the construction's, else the argmax."""
        if scene is None:
            scene = self.scene
        if scene is None:
            return log_probs.max(dim=1).indices  # first maximum on ties, as theirs
        return _scene_tensor(scene, log_probs.shape[0], self.config.num_scenes, log_probs.device)


def _scene_index(scene: int, num_scenes: int) -> int:
    if isinstance(scene, bool) or not isinstance(scene, int) or not 0 <= scene < num_scenes:
        raise AtLocError(f"MS-Transformer: scene {scene!r} is not an index in 0..{num_scenes - 1}")
    return scene


def _scene_tensor(scene: int | torch.Tensor, batch: int, num_scenes: int, device: torch.device) -> torch.Tensor:
    """An index or a (B,) tensor of indices -> (B,) long on ``device``, each checked against ``num_scenes``."""
    if not isinstance(scene, torch.Tensor):
        return torch.full((batch,), _scene_index(scene, num_scenes), dtype=torch.long, device=device)
    if scene.shape != (batch,) or scene.is_floating_point() or scene.is_complex():
        raise AtLocError(f"MS-Transformer: scenes must be ({batch},) integers, got {scene.dtype} {tuple(scene.shape)}")
    if batch and (int(scene.min()) < 0 or int(scene.max()) >= num_scenes):
        raise AtLocError(f"MS-Transformer: scenes {scene.tolist()} are not all indices in 0..{num_scenes - 1}")
    return scene.to(device=device, dtype=torch.long)


# ---------------------------------------------------------------- poses


def quaternion_to_log(q: torch.Tensor) -> torch.Tensor:
    """(..., 4) quaternion, w first, any norm -> (..., 3) log-quaternion ``acos(w) v / |v|`` of q/|q| on w >= 0.

    ``atloc.geometry.qlog`` (torch, differentiable, stable as |v| -> 0, gradients finite at the identity).
    """
    return qlog(q)


def native_to_log_pose(pose: torch.Tensor) -> torch.Tensor:
    """The original's (..., 7) [t, q] -> the project's (..., 6) [t, log q]."""
    if pose.shape[-1:] != (7,):
        raise AtLocError(f"MS-Transformer pose: expected (..., 7) [t, q], got shape {tuple(pose.shape)}")
    return torch.cat([pose[..., :3], quaternion_to_log(pose[..., 3:])], dim=-1)
