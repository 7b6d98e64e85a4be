"""The training plan of the recurrent regressors (the paper's GRU and LSTM baselines, the oracle, the
fine-tuned GRU): squared error on the labelled elements only (paper III-B)."""

from __future__ import annotations

import torch

from ..config import ModelConfig, TrainConfig
from ..models.baselines import RecurrentRegressor


def masked_mse(pred: torch.Tensor, truth: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean squared error over the labelled elements (`mask` True); 0 where there is none."""
    m = mask.float()
    return ((pred - truth) ** 2 * m).sum() / m.sum().clamp_min(1.0)


class RegressorPlan:
    """GRU/LSTM trained with MSE on the labelled elements only (paper III-B)."""

    def __init__(
        self, n_y: int, n_x: int, model_cfg: ModelConfig, train_cfg: TrainConfig, kind: str = "gru", device="cpu"
    ):
        self.name = kind
        self.cfg = train_cfg
        self.device = torch.device(device)
        self.net = RecurrentRegressor(n_y, n_x, model_cfg, kind=kind).to(self.device)
        self.opt = torch.optim.Adam(self.net.parameters(), lr=train_cfg.lr)
        self.modules = {"net": self.net}
        self.optimizers = {"opt": self.opt}

    def train_step(self, b: dict) -> dict[str, float]:
        loss = masked_mse(self.net(b["y"]), b["x"], b["mask"])
        self.opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.net.parameters(), self.cfg.clip_norm)
        self.opt.step()
        mse = float(loss.detach())
        return {"loss": mse, "mse": mse}

    @torch.no_grad()
    def predict(self, y: torch.Tensor) -> torch.Tensor:
        return self.net(y.to(self.device))

    @torch.no_grad()
    def hidden(self, y: torch.Tensor) -> torch.Tensor:
        """The recurrent states [B, T, H] the head reads the states from."""
        return self.net.rnn(y.to(self.device))[0]
