"""Which of a network's spatial layers Grad-CAM runs on for an input size (docs/design.md §7).

The deepest of the model protocol's ``spatial_layers`` (§2.1) whose map is
at least ``GRADCAM_MIN_SIDE`` cells on both sides: AtLoc's ResNet stages,
strides 4, 8, 16, 32 rounding up, give layer1 at 32x32 crops, layer2 at
64x64 (layer4 there is 2x2, a nearly constant map), layer4 at 224 and 256;
under 25 px none reaches 7x7 and the finest is used, saying so.
MS-Transformer's are reduction_1..3.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

from torch import nn

from atloc.models import describe_family, family_layer_sizes
from atloc.runs import Run

log = logging.getLogger(__name__)

#: Grad-CAM's coarse map needs this many cells on each side to say where in the crop (ResNet's 7x7 at 224 px).
GRADCAM_MIN_SIDE = 7


@dataclass(frozen=True)
class CamLayer:
    """The spatial layer Grad-CAM runs on, its map's size, and whether it is the finest layer's fallback."""

    name: str
    size: tuple[int, int]
    fallback: bool = False

    def describe(self) -> str:
        """``layer2 (8x8)``; the fallback says it is below the rule's 7x7."""
        text = f"{self.name} ({self.size[0]}x{self.size[1]})"
        return text + f", below {GRADCAM_MIN_SIDE}x{GRADCAM_MIN_SIDE}: no layer reaches it" if self.fallback else text


_warned_fallback: set[tuple[str, int, int]] = set()


def layer_sizes(source: nn.Module | Run, height: int, width: int) -> dict[str, tuple[int, int]]:
    """Grad-CAM's candidate layers of a network (or of an opened run's, its model loaded or not), shallow to deep,
    with their maps' sizes at height x width (the model protocol's ``layer_sizes``)."""
    if isinstance(source, Run):
        if source.model is not None:
            source = source.model
        else:
            return family_layer_sizes(source.model_name, height, width)
    return source.layer_sizes(height, width)


def gradcam_layer(source: nn.Module | Run, height: int, width: int) -> CamLayer:
    """The deepest spatial layer of the network whose map is at least ``GRADCAM_MIN_SIDE`` on both sides for this
    input size (``layer_sizes``).

    AtLoc's ResNet stages: 32x32 crops: layer1 (8x8); 64x64: layer2 (8x8;
    layer3 is 4x4, layer4 2x2); 224: layer4 (7x7); 256: layer4 (8x8). Where
    none reaches it (AtLoc: inputs under 25 px, which the model refuses
    anyway) it falls back to the finest layer and says so (a warning, and
    ``CamLayer.describe``).
    """
    sizes = layer_sizes(source, height, width)
    for name in reversed(list(sizes)):
        if min(sizes[name]) >= GRADCAM_MIN_SIDE:
            return CamLayer(name, sizes[name])
    finest = next(iter(sizes))
    family = source.model_name if isinstance(source, Run) else describe_family(source)
    if (family, height, width) not in _warned_fallback:
        _warned_fallback.add((family, height, width))
        log.warning("Grad-CAM at %dx%d: no %s layer's map is %dx%d or more; using %s (%dx%d)", height, width,
                    family, GRADCAM_MIN_SIDE, GRADCAM_MIN_SIDE, finest, *sizes[finest])
    return CamLayer(finest, sizes[finest], fallback=True)
