"""The non-local self-attention block over the 2048-d feature (docs/design.md §2)."""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn


#: How the block starts: ``paper`` as the AtLoc release (its W initialised like every layer: kaiming-normal from
#: random init, PyTorch's default with ImageNet weights); ``identity`` as the non-local networks paper
#: (Wang et al., CVPR 2018, §4.1): W (weight and bias) zero, so the block passes its input through unchanged.
ATTENTION_INITS = ("paper", "identity")


class AttentionBlock(nn.Module):
    """Non-local attention on a feature vector, as in the original AtLoc release.

    The C-dimensional vector is embedded three times to C/n values that are
    treated as C/n one-dimensional "positions"; their outer-product affinity
    ``S = phi(x) theta(x)^T`` (C/n x C/n), softmaxed over the last axis,
    mixes ``g(x)``; the result is projected back to C and added to x.
    No 1/sqrt(d) scale and no normalisation layer, matching the paper's code.

    Keys ``g``, ``theta``, ``phi``, ``W`` follow the original release.
    """

    def __init__(self, in_channels: int = 2048, reduction: int = 8):
        super().__init__()
        inner = in_channels // reduction
        self.in_channels, self.inner = in_channels, inner
        self.g = nn.Linear(in_channels, inner)
        self.theta = nn.Linear(in_channels, inner)
        self.phi = nn.Linear(in_channels, inner)
        self.W = nn.Linear(inner, in_channels)

    def zero_output(self) -> None:
        """Zero the output projection W (weight and bias): the block is then the identity, W(y) + x = x."""
        nn.init.zeros_(self.W.weight)
        nn.init.zeros_(self.W.bias)

    def forward_with_attention(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, C) -> attended feature (B, C), attention matrix (B, C/n, C/n) (rows sum to 1)."""
        g = self.g(x).unsqueeze(-1)  # (B, C/n, 1)
        theta = self.theta(x).unsqueeze(1)  # (B, 1, C/n)
        phi = self.phi(x).unsqueeze(-1)  # (B, C/n, 1)
        attention = torch.softmax(phi @ theta, dim=-1)  # (B, C/n, C/n)
        y = (attention @ g).squeeze(-1)  # (B, C/n)
        return self.W(y) + x, attention

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, C) -> (B, C)."""
        return self.forward_with_attention(x)[0]


#: The per-frame summaries ``attention_statistics`` returns.
ATTENTION_SUMMARIES = ("row_entropy", "row_max", "branch_ratio")

#: ln 256: the entropy of a uniform row of the 256x256 attention (nats).
UNIFORM_ROW_ENTROPY = math.log(256)


def attention_statistics(attention: torch.Tensor, encoder: torch.Tensor, attended: torch.Tensor
                         ) -> dict[str, torch.Tensor]:
    """Per-frame summaries of the attention (the explain layer and training diagnostics share them).

    Args:
        attention: (B, K, K) row-softmaxed attention (rows sum to 1).
        encoder: (B, C) the block's input x.
        attended: (B, C) the block's output W(y) + x.
    Returns (each (B,) float64):
        ``row_entropy``: mean entropy of a row in nats (ln K for a uniform row, 0 for one-hot);
        ``row_max``: mean of each row's largest weight (1/K uniform, 1 one-hot);
        ``branch_ratio``: |W(y)| / |x|, how much the branch changes the feature.
    """
    rows = attention.double()
    entropy = -(rows * rows.clamp_min(1e-300).log()).sum(dim=-1).mean(dim=-1)
    row_max = rows.max(dim=-1).values.mean(dim=-1)
    x = encoder.double()
    branch = (attended.double() - x).norm(dim=1) / x.norm(dim=1).clamp_min(1e-12)
    return {"row_entropy": entropy, "row_max": row_max, "branch_ratio": branch}


def mean_statistics(stats: dict[str, torch.Tensor | np.ndarray]) -> dict[str, float]:
    """Means over frames of ``attention_statistics``'s summaries, as floats (the training diagnostics)."""
    return {k: float(np.asarray(stats[k], dtype=np.float64).mean()) for k in ATTENTION_SUMMARIES}
