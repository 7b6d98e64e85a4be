"""The domain discriminator of the adversarial term (paper eqs. (12)-(13)) and its binary cross-entropy."""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from ..config import ModelConfig
from .fused import _FusedGRU, fused_enabled
from .layers import mlp


class Discriminator(nn.Module):
    """Domain classifier phi_disc (paper eq. (12)): GRU over the latent sequence, then FNN {128, 1}.

    Returns per-step logits [B, T] of P(source | x_<=n).
    """

    def __init__(self, n_x: int, cfg: ModelConfig):
        super().__init__()
        self.rnn = nn.GRU(n_x, cfg.disc_hidden, batch_first=True)
        self.head = mlp([cfg.disc_hidden, *cfg.disc_fnn, 1], final_activation=False)

    def forward(self, x: torch.Tensor, fused: bool | None = None) -> torch.Tensor:
        """`fused` (default: the backend's, models/backend.py): the GRU as ``fused._FusedGRU``, else ``nn.GRU``."""
        if fused is None:
            fused = fused_enabled(x.device)
        if fused:
            r = self.rnn
            xt = x.transpose(0, 1).contiguous()
            out = _FusedGRU.apply(xt, r.weight_ih_l0, r.weight_hh_l0, r.bias_ih_l0, r.bias_hh_l0).transpose(0, 1)
        else:
            out, _ = self.rnn(x)
        return self.head(out).squeeze(-1)


def domain_bce(logits: torch.Tensor, domain: torch.Tensor) -> torch.Tensor:
    """Binary cross-entropy per window, summed over time: logits [B, T], domain [B] (1 source, 0 target)."""
    target = domain[:, None].expand_as(logits)
    return F.binary_cross_entropy_with_logits(logits, target, reduction="none").sum(-1)
