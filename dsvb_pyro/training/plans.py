"""Which training plan trains which trainer of the registry (methods.TRAINERS), on which device.

A plan holds a method's networks and optimisers and knows one training step:

* ``dsvb_plan.DSVBPlan``: the SVI step on the VRNN and the discriminator's step (dsvb, dsvb-ft);
* ``regressor_plan.RegressorPlan``: squared error on the labels (gru, lstm, oracle, gru-ft);
* ``dann_plan.DANNPlan``: squared error and the reversed domain loss (dann, dann-ft).
"""

from __future__ import annotations

import dataclasses

from ..config import ConfigError, ModelConfig, TrainConfig
from ..methods import TRAINERS
from .dann_plan import DANNPlan
from .dsvb_plan import DSVBPlan
from .regressor_plan import RegressorPlan


def make_plan(
    trainer: str, n_y: int, n_x: int, model_cfg: ModelConfig, train_cfg: TrainConfig, rnn: str = "gru", device="cpu"
):
    """The networks and optimisers of `trainer` on `device`: ``dsvb`` and ``dsvb-ft`` (memory `rnn`), ``gru``,
    ``lstm``; ``oracle`` and ``gru-ft`` are GRUs (the caller gives them their target labels); ``dann`` and
    ``dann-ft`` the GRU with its domain classifier."""
    if trainer in ("dsvb", "dsvb-ft"):  # dsvb-ft: the caller adapts it on the target after training
        return DSVBPlan(n_y, n_x, dataclasses.replace(model_cfg, rnn=rnn), train_cfg, device=device)
    if trainer in ("gru", "lstm"):
        return RegressorPlan(n_y, n_x, model_cfg, train_cfg, kind=trainer, device=device)
    if trainer in ("oracle", "gru-ft"):
        plan = RegressorPlan(n_y, n_x, model_cfg, train_cfg, kind="gru", device=device)
        plan.name = trainer
        return plan
    if trainer in ("dann", "dann-ft"):
        plan = DANNPlan(n_y, n_x, model_cfg, train_cfg, device=device)
        plan.name = trainer
        return plan
    raise ConfigError(f"unknown trainer {trainer!r}; choose one of {', '.join(TRAINERS)}")
