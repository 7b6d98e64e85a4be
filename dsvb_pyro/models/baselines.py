"""The supervised recurrent baselines of the paper's comparison (Section III-B)."""

from __future__ import annotations

import torch
import torch.nn as nn

from ..config import ModelConfig
from .layers import mlp


class RecurrentRegressor(nn.Module):
    """The baselines (paper III-B): GRU or LSTM with 128 hidden, then FNN {128} to the states."""

    def __init__(self, n_y: int, n_x: int, cfg: ModelConfig, kind: str = "gru"):
        super().__init__()
        cls = nn.GRU if kind == "gru" else nn.LSTM
        self.kind = kind
        self.rnn = cls(n_y, cfg.hidden, batch_first=True)
        self.head = mlp([cfg.hidden, *cfg.baseline_fnn, n_x], final_activation=False)

    def forward(self, y: torch.Tensor) -> torch.Tensor:
        out, _ = self.rnn(y)
        return self.head(out)
