"""DANN on the GRU regressor (Ganin & Lempitsky, 2015): the standard domain-adversarial baseline.

The regressor is the paper's GRU baseline (models/baselines.py). A domain classifier reads its hidden
state at every step through a gradient reversal layer: the classifier learns to tell source from target
windows, and the reversed gradient pushes the GRU's features to make that impossible, while the head
regresses the states from the same features on the labelled elements.
"""

from __future__ import annotations

import math

import torch
import torch.nn as nn

from ..config import ModelConfig
from .baselines import RecurrentRegressor
from .layers import mlp


class _ReverseGradient(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, weight):
        ctx.weight = weight
        return x.view_as(x)

    @staticmethod
    def backward(ctx, grad):
        return -ctx.weight * grad, None


def reverse_gradient(x: torch.Tensor, weight: float) -> torch.Tensor:
    """The identity forward; the gradient times -`weight` backward (the gradient reversal layer)."""
    return _ReverseGradient.apply(x, float(weight))


def reversal_weight(progress: float, gamma: float = 10.0) -> float:
    """The DANN paper's schedule of the reversal weight: 2 / (1 + exp(-gamma p)) - 1 at training progress
    p in [0, 1], from 0 at the start (the classifier learns first) towards 1."""
    p = min(max(float(progress), 0.0), 1.0)
    return 2.0 / (1.0 + math.exp(-gamma * p)) - 1.0


class DANNRegressor(nn.Module):
    """The GRU regressor with a domain classifier on its hidden states.

    ``forward(y)`` gives the state predictions [B, T, n_x] (the regressor alone);
    ``features_and_logits(y, weight)`` gives them with the classifier's per-step logits [B, T] of
    P(source), read through the reversal layer of weight `weight`.
    """

    def __init__(self, n_y: int, n_x: int, cfg: ModelConfig):
        super().__init__()
        self.regressor = RecurrentRegressor(n_y, n_x, cfg, kind="gru")
        self.classifier = mlp([cfg.hidden, *cfg.disc_fnn, 1], final_activation=False)

    def forward(self, y: torch.Tensor) -> torch.Tensor:
        return self.regressor(y)

    def predictions_and_logits(self, y: torch.Tensor, weight: float) -> tuple[torch.Tensor, torch.Tensor]:
        h, _ = self.regressor.rnn(y)
        logits = self.classifier(reverse_gradient(h, weight)).squeeze(-1)
        return self.regressor.head(h), logits
