"""The non-local self-attention block over the 2048-d feature (DESIGN §2)."""

from __future__ import annotations

import torch
from torch import nn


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
