"""The training plan of DANN-GRU: squared error on the labelled elements plus the domain classifier's
binary cross-entropy, through the gradient reversal layer (models/dann.py), in one step."""

from __future__ import annotations

import torch

from ..config import ModelConfig, TrainConfig
from ..models.dann import DANNRegressor, reversal_weight
from ..models.discriminator import domain_bce
from .regressor_plan import masked_mse


class DANNPlan:
    """One optimiser over the regressor and the classifier: loss = MSE(labelled) + domain_weight * BCE.

    The reversal layer turns the classifier's descent on the BCE into the features' ascent on it; its
    weight follows the DANN paper's schedule over the training progress (``progress``, set by the loop).
    Batches mix source and target windows as DSVB's do (``target_share``).
    """

    name = "dann"
    mixes_domains = True

    def __init__(self, n_y: int, n_x: int, model_cfg: ModelConfig, train_cfg: TrainConfig, device="cpu"):
        self.cfg = train_cfg
        self.device = torch.device(device)
        self.net = DANNRegressor(n_y, n_x, model_cfg).to(self.device)
        self.opt = torch.optim.Adam(self.net.parameters(), lr=train_cfg.lr)
        self.modules = {"net": self.net}
        self.optimizers = {"opt": self.opt}
        self.progress = 0.0  # share of the training done, in [0, 1]
        self.adversarial = True  # False: the regressor alone (fine-tuning on one domain)

    def train_step(self, b: dict) -> dict[str, float]:
        weight = reversal_weight(self.progress)
        pred, logits = self.net.predictions_and_logits(b["y"], weight)
        mse = masked_mse(pred, b["x"], b["mask"])
        one_domain = bool((b["domain"] == b["domain"][0]).all())
        if self.adversarial and not one_domain:
            bce = domain_bce(logits, b["domain"]).mean() / logits.shape[1]
            loss = mse + self.cfg.domain_weight * bce
        else:
            bce, loss = None, mse
        self.opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.net.parameters(), self.cfg.clip_norm)
        self.opt.step()
        out = {"loss": float(loss.detach()), "mse": float(mse.detach())}
        if bce is not None:
            acc = ((logits.detach() > 0).float() == b["domain"][:, None]).float().mean()
            out.update(bce=float(bce.detach()), disc_acc=float(acc), reversal=weight)
        return out

    @torch.no_grad()
    def predict(self, y: torch.Tensor) -> torch.Tensor:
        return self.net(y.to(self.device))

    @torch.no_grad()
    def hidden(self, y: torch.Tensor) -> torch.Tensor:
        """The regressor's recurrent states [B, T, H], what its domain classifier reads."""
        return self.net.regressor.rnn(y.to(self.device))[0]
