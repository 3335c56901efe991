"""How attributions become maps: |.| maximised over the colour channels and scaled per frame (docs/design.md §7).

Every method's absolute map is divided by its frame's maximum (``normalise_maps``), the release's is min-max
scaled as the release did (``min_max_maps``), and a signed map is the channel sum divided by its largest |.|
(``signed_maps``). Stored maps keep each frame's least and largest |attribution| beside them, so the scaling can be
undone (``explain.saliency.raw_maps``).
"""

from __future__ import annotations

import torch


def normalise_maps(raw: torch.Tensor) -> torch.Tensor:
    """(N, H, W) non-negative -> (N, H, W) in [0, 1], each frame divided by its maximum (all-zero stays 0).

    Examples:
        >>> normalise_maps(torch.tensor([[[1.0, 4.0]], [[0.0, 0.0]]])).tolist()
        [[[0.25, 1.0]], [[0.0, 0.0]]]
    """
    peak = raw.flatten(1).amax(dim=1).clamp_min(torch.finfo(raw.dtype).tiny)
    return (raw / peak[:, None, None]).clamp(0, 1)


def min_max_maps(raw: torch.Tensor) -> torch.Tensor:
    """(N, H, W) -> (N, H, W) in [0, 1]: each frame's (raw - min) / (max - min), the release's normalisation.

    A flat frame (max == min), which the release would turn into NaN (0 / 0), is all 0.

    Examples:
        >>> min_max_maps(torch.tensor([[[1.0, 3.0, 2.0]], [[5.0, 5.0, 5.0]]])).tolist()
        [[[0.0, 1.0, 0.5]], [[0.0, 0.0, 0.0]]]
    """
    flat = raw.flatten(1)
    low = flat.amin(dim=1)[:, None, None]
    span = flat.amax(dim=1)[:, None, None] - low
    scaled = (raw - low) / span.clamp_min(torch.finfo(raw.dtype).tiny)
    return torch.where(span > 0, scaled, torch.zeros_like(raw)).clamp(0, 1)


def signed_maps(attr: torch.Tensor) -> torch.Tensor:
    """(B, C, H, W) signed attributions -> (B, H, W) in [-1, 1]: the channel sum divided by its largest |.|.

    Examples:
        >>> signed_maps(torch.tensor([[[[1.0, -2.0]], [[1.0, 0.0]]]])).tolist()
        [[[1.0, -1.0]]]
    """
    total = attr.sum(dim=1)
    peak = total.abs().flatten(1).amax(dim=1).clamp_min(torch.finfo(total.dtype).tiny)
    return (total / peak[:, None, None]).clamp(-1, 1)
