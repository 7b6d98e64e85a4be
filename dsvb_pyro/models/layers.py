"""The building blocks of the VRNN: fully connected networks, Gaussian heads and the recurrent memory.

Shapes: ``[batch, time, dim]`` for sequences, ``[batch, dim]`` for one step.
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F


def mlp(sizes: list[int], final_activation: bool = True, relu: bool = True) -> nn.Sequential:
    """Linear layers with ReLU between them (and after the last one if `final_activation`); with `relu=False`,
    the linear layers alone."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if relu and (final_activation or i < len(sizes) - 2):
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class GaussianHead(nn.Module):
    """FNN -> (mean, standard deviation) of a diagonal Gaussian; the std is softplus + floor."""

    def __init__(self, in_dim: int, hidden: tuple[int, ...], out_dim: int, min_scale: float):
        super().__init__()
        self.body = mlp([in_dim, *hidden])
        width = hidden[-1] if hidden else in_dim
        self.loc = nn.Linear(width, out_dim)
        self.raw_scale = nn.Linear(width, out_dim)
        self.min_scale = min_scale

    def forward(self, inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        z = self.body(inputs)
        return self.loc(z), F.softplus(self.raw_scale(z)) + self.min_scale

    def affine_layers(self) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """(weight, bias) of every layer, ReLU between them; the loc and scale outputs merged into the last
        (the fused filter's layout, models/fused.py)."""
        hidden = [(m.weight, m.bias) for m in self.body if isinstance(m, nn.Linear)]
        out = (torch.cat([self.loc.weight, self.raw_scale.weight]), torch.cat([self.loc.bias, self.raw_scale.bias]))
        return [*hidden, out]


class Memory(nn.Module):
    """phi_rnn (paper eq. (8)): h_n = RNN([phi_y(y_{n-1}), phi_x(x_{n-1})], h_{n-1}), GRU or LSTM.

    Holds one single-layer ``nn.GRU``/``nn.LSTM``: ``sequence`` runs it in one call over a
    known input sequence; ``step`` applies the same weights to one step (the
    guide's loop, where x_{n-1} is only known once it has been sampled).
    The state is a tensor for GRU and a pair (h, c) for LSTM; ``hidden`` returns h.
    """

    def __init__(self, kind: str, in_dim: int, hidden: int):
        super().__init__()
        self.kind = kind
        self.hidden_size = hidden
        cls = nn.GRU if kind == "gru" else nn.LSTM
        self.rnn = cls(in_dim, hidden, batch_first=True)

    def initial_state(self, batch: int, like: torch.Tensor):
        h = like.new_zeros(batch, self.hidden_size)
        return h if self.kind == "gru" else (h, h.clone())

    @staticmethod
    def hidden(state) -> torch.Tensor:
        return state if isinstance(state, torch.Tensor) else state[0]

    def step(self, inputs: torch.Tensor, state):
        r = self.rnn
        if self.kind == "gru":
            return torch.gru_cell(inputs, state, r.weight_ih_l0, r.weight_hh_l0, r.bias_ih_l0, r.bias_hh_l0)
        return torch.lstm_cell(inputs, state, r.weight_ih_l0, r.weight_hh_l0, r.bias_ih_l0, r.bias_hh_l0)

    def sequence(self, inputs: torch.Tensor) -> torch.Tensor:
        """Hidden states h_0..h_{T-1} for inputs [B, T, in_dim], starting from zeros."""
        out, _ = self.rnn(inputs)
        return out
