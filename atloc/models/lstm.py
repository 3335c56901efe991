"""The four-directional LSTM of the paper's ablation (``atloc-lstm``, docs/design.md §2)."""

from __future__ import annotations

import torch
from torch import nn


class FourDirectionalLSTM(nn.Module):
    """Bidirectional LSTMs over the rows and columns of the feature viewed as a grid.

    The C-d feature is viewed as ``seq_size x (C / seq_size)`` (32 x 64 for
    C = 2048); one bidirectional LSTM runs over its rows (input 64), one over
    its columns (input 32). The four final hidden states are concatenated to
    ``4 * hidden_size`` (1024). Initial states are zeros (the original drew
    random ones on every call, making the model non-deterministic).

    Keys ``lstm_rightleft``, ``lstm_downup`` follow the original release.
    """

    def __init__(self, seq_size: int = 32, origin_feat_size: int = 2048, hidden_size: int = 256):
        super().__init__()
        self.seq_size = seq_size
        self.feat_size = origin_feat_size // seq_size
        self.hidden_size = hidden_size
        self.lstm_rightleft = nn.LSTM(self.feat_size, hidden_size, batch_first=True, bidirectional=True)
        self.lstm_downup = nn.LSTM(self.seq_size, hidden_size, batch_first=True, bidirectional=True)

    @property
    def out_features(self) -> int:
        return 4 * self.hidden_size

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, C) -> (B, 4 * hidden_size)."""
        rows = x.reshape(x.shape[0], self.seq_size, self.feat_size)
        cols = rows.transpose(1, 2)
        _, (h_rows, _) = self.lstm_rightleft(rows)  # zero initial state
        _, (h_cols, _) = self.lstm_downup(cols)
        return torch.cat([h_rows[0], h_rows[1], h_cols[0], h_cols[1]], dim=1)
