"""The ResNet34 encoder and its ImageNet weights.

The network is torchvision's ResNet34, written out in ``atloc.models.resnet``
(importing torchvision costs seconds). torchvision keeps downloaded weights in
the torch hub cache (``torch.hub.get_dir()/checkpoints/resnet34-b627a593.pth``). Nothing is ever
downloaded here: ``pretrained="auto"`` uses that file when present and falls
back to random init with one warning; ``True`` fails naming the file and
folder; ``False`` never looks.
"""

from __future__ import annotations

import logging
import warnings
from pathlib import Path
from typing import Literal, Union

import torch
from torch import nn
from atloc.errors import AtLocError, first_line
from atloc.models.torch_file import read_torch_file
from atloc.models.resnet import ResNet, resnet34

log = logging.getLogger(__name__)

Pretrained = Union[bool, Literal["auto"]]
#: torchvision's ``ResNet34_Weights.IMAGENET1K_V1.url`` (tests/atloc/test_resnet.py holds them equal).
IMAGENET_WEIGHTS_URL = "https://download.pytorch.org/models/resnet34-b627a593.pth"


def imagenet_weights_path() -> Path:
    """Where torchvision keeps (or would download) the ImageNet ResNet34 weights."""
    return Path(torch.hub.get_dir()) / "checkpoints" / Path(IMAGENET_WEIGHTS_URL).name


_warned_random_init = False


def _resolve_pretrained(pretrained: Pretrained) -> Path | None:
    """The weights file to load, or None for random init."""
    global _warned_random_init
    if pretrained is False or pretrained in ("off", "false"):
        return None
    path = imagenet_weights_path()
    if path.is_file():
        return path
    if pretrained is True or pretrained == "on":
        raise AtLocError(
            f"ImageNet ResNet34 weights not found: expected {path.name} in {path.parent} "
            f"(download {IMAGENET_WEIGHTS_URL} there, or use pretrained='auto'/False)"
        )
    if pretrained != "auto":
        raise ValueError(f"pretrained must be True, False or 'auto', got {pretrained!r}")
    if not _warned_random_init:
        warnings.warn(
            f"ImageNet ResNet34 weights not in {path.parent} ({path.name}); the encoder starts from random init",
            stacklevel=3,
        )
        _warned_random_init = True
    return None


def build_resnet34(pretrained: Pretrained = "auto") -> tuple[ResNet, bool]:
    """torchvision's ResNet34 (``atloc.models.resnet``); returns (model, whether ImageNet weights were loaded)."""
    path = _resolve_pretrained(pretrained)
    net = resnet34()
    if path is not None:
        state = read_torch_file(path, "ResNet34 ImageNet weights")  # weights only: a pickle's code never runs
        try:
            net.load_state_dict(state)
        except Exception as exc:  # another architecture
            raise AtLocError(f"{path}: cannot load as ResNet34 ImageNet weights ({first_line(exc)})") from None
        log.info("ResNet34 encoder initialised from %s", path)
    return net, path is not None


def encoder_trunk(net: ResNet, feat_dim: int) -> ResNet:
    """Turn a ResNet into the AtLoc encoder: global average pool, then ``Linear(512, feat_dim)``.

    The original release kept the torchvision module and swapped its
    classifier, so state-dict keys stay ``feature_extractor.conv1.*``, ...,
    ``feature_extractor.fc.*``.
    """
    net.avgpool = nn.AdaptiveAvgPool2d(1)
    net.fc = nn.Linear(net.fc.in_features, feat_dim)
    return net
