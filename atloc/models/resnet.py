"""ResNet34 as torchvision builds it, without importing torchvision.

``import torchvision`` imports ``torch._dynamo`` (through ``torchvision.ops``),
seconds on top of torch's own import (docs/benchmarks.md), paid by every
process that opens a model (``atloc eval``, each analysis, the app) though
none of them uses anything of torchvision but this network. So the network
is written out here, module for module as torchvision 0.29's
``resnet34()``: the same parameter names (its ImageNet weights, the release's
checkpoints and ours load unchanged), the same modules created in the same
order and initialised alike (the same seed gives the same weights), the same
forward pass. ``tests/atloc/test_resnet.py`` holds it to torchvision's
on all three.
"""

from __future__ import annotations

import copy

import torch
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_weights

#: Blocks per stage of ResNet34.
RESNET34_LAYERS = (3, 4, 6, 3)
#: The four stages, shallow to deep (strides 4, 8, 16, 32).
RESNET_STAGES = ("layer1", "layer2", "layer3", "layer4")


def resnet_map_size(height: int, width: int, layer: str) -> tuple[int, int]:
    """(h, w) of a torchvision ResNet stage's output for a height x width input.

    conv1 (7x7, stride 2, padding 3) and the max pool (3x3, 2, 1) lead to
    layer1 (/4); layer2..4 each halve again (3x3, stride 2, padding 1), so
    every step rounds up: 64 -> 16, 8, 4, 2; 224 -> 56, 28, 14, 7.
    """
    if layer not in RESNET_STAGES:
        raise ValueError(f"layer {layer!r} does not exist; layers: {', '.join(RESNET_STAGES)}")

    def halve(n: int, kernel: int, pad: int) -> int:
        return (n + 2 * pad - kernel) // 2 + 1

    sides = []
    for n in (height, width):
        n = halve(halve(n, 7, 3), 3, 1)
        for _ in range(RESNET_STAGES.index(layer)):
            n = halve(n, 3, 1)
        sides.append(n)
    return sides[0], sides[1]


class BasicBlock(nn.Module):
    """Two 3x3 convolutions with batch norm and a shortcut (a strided 1x1 convolution where the shape changes)."""

    expansion = 1

    def __init__(self, inplanes: int, planes: int, stride: int = 1, downsample: nn.Module | None = None):
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, kernel_size=3, stride=stride, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(planes, planes, kernel_size=3, stride=1, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.downsample = downsample
        self.stride = stride

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        out += x if self.downsample is None else self.downsample(x)
        return self.relu(out)


class ResNet(nn.Module):
    """(B, 3, H, W) -> (B, num_classes): stem, four stages of ``BasicBlock``, global average pool, ``fc``."""

    def __init__(self, layers: tuple[int, ...] = RESNET34_LAYERS, num_classes: int = 1000):
        super().__init__()
        self.inplanes = 64
        self.conv1 = nn.Conv2d(3, 64, kernel_size=7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        self.layer1 = self._make_layer(64, layers[0])
        self.layer2 = self._make_layer(128, layers[1], stride=2)
        self.layer3 = self._make_layer(256, layers[2], stride=2)
        self.layer4 = self._make_layer(512, layers[3], stride=2)
        self.avgpool = nn.AdaptiveAvgPool2d((1, 1))
        self.fc = nn.Linear(512 * BasicBlock.expansion, num_classes)
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.constant_(m.weight, 1)
                nn.init.constant_(m.bias, 0)

    def _make_layer(self, planes: int, blocks: int, stride: int = 1) -> nn.Sequential:
        downsample = None
        if stride != 1 or self.inplanes != planes * BasicBlock.expansion:
            # built before the block's own convolutions, as torchvision does (the random init draws in this order)
            downsample = nn.Sequential(
                nn.Conv2d(self.inplanes, planes * BasicBlock.expansion, kernel_size=1, stride=stride, bias=False),
                nn.BatchNorm2d(planes * BasicBlock.expansion))
        layers = [BasicBlock(self.inplanes, planes, stride, downsample)]
        self.inplanes = planes * BasicBlock.expansion
        layers += [BasicBlock(self.inplanes, planes) for _ in range(1, blocks)]
        return nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        x = self.layer4(self.layer3(self.layer2(self.layer1(x))))
        return self.fc(torch.flatten(self.avgpool(x), 1))


def resnet34() -> ResNet:
    """torchvision's ``resnet34(weights=None)``."""
    return ResNet(RESNET34_LAYERS)


def fold_batch_norm(model: nn.Module) -> nn.Module:
    """Fold each batch norm of every ``ResNet`` inside ``model`` into the convolution before it, in place.

    For inference only (``model`` must be in eval mode: the folded affine map
    is the one the running statistics give). The outputs equal the unfolded
    model's to float rounding; each convolution then writes its output once
    instead of convolution and normalisation passing over it in turn.
    Returns ``model``.
    """
    def fold(conv: nn.Conv2d, bn: nn.BatchNorm2d) -> nn.Conv2d:
        # torch's fuse_conv_bn_eval, less its deep copy of the convolution (this one is replaced anyway)
        conv.weight, conv.bias = fuse_conv_bn_weights(conv.weight, conv.bias, bn.running_mean, bn.running_var,
                                                      bn.eps, bn.weight, bn.bias)
        return conv

    if model.training:
        raise ValueError("fold_batch_norm needs a model in eval mode (it folds the running statistics)")
    for net in [m for m in model.modules() if isinstance(m, ResNet)]:
        net.conv1, net.bn1 = fold(net.conv1, net.bn1), nn.Identity()
        for block in (b for stage in (net.layer1, net.layer2, net.layer3, net.layer4) for b in stage):
            block.conv1, block.bn1 = fold(block.conv1, block.bn1), nn.Identity()
            block.conv2, block.bn2 = fold(block.conv2, block.bn2), nn.Identity()
            if block.downsample is not None:
                conv, bn = block.downsample
                block.downsample = nn.Sequential(fold(conv, bn), nn.Identity())
    return model


def inference_copy(model: nn.Module) -> nn.Module:
    """A copy of ``model`` for forward passes without gradients: eval mode, batch norm folded
    (``fold_batch_norm``), weights channels-last; give it channels-last batches. Its outputs equal the model's to
    float rounding (within 1e-3 at 256 px). At 256 px a forward pass costs about 11% less than the model's
    (docs/benchmarks.md). ``model`` is left as it was."""
    was_training = model.training
    model.eval()
    try:
        fast = copy.deepcopy(model)
    finally:
        model.train(was_training)
    return fold_batch_norm(fast).to(memory_format=torch.channels_last)
