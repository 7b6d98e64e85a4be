"""What trains each method, as objects: a :class:`Trainer` carries its training plan, the windows it
sees, its stages and how it names the model it trains.

The method registry (methods.py) names a trainer for each label (``MethodSpec.trainer``); this module
holds the trainers. Code that trains, saves or names a model asks the trainer object (its
``has_posterior``, its ``windows``, its ``stages``) and never compares trainer names. A new method is a
``MethodSpec`` and, where it trains differently, one :class:`Trainer` (:func:`register`).

* ``dsvb``: the VRNN with its discriminator (dsvb_plan.DSVBPlan) on every window, in one stage;
* ``dsvb-ft``: the same, then adapted on the target windows alone (stages.pretrain_then_adapt);
* ``gru``, ``lstm``: recurrent regressors (regressor_plan.RegressorPlan) on the windows with labels;
* ``oracle``: a GRU on the source windows and every target window with its labels;
* ``gru-ft``: a GRU pretrained on the source, then fine-tuned on the labelled target seconds;
* ``dann``, ``dann-ft``: the GRU with its domain classifier (dann_plan.DANNPlan) on every window; dann-ft
  then fine-tuned as gru-ft is.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from ..config import ConfigError, ModelConfig, TrainConfig
from ..data.windows import WindowSet
from ..methods import REGISTRY, MethodSpec
from .checkpoints import check_checkpoint
from .dann_plan import DANNPlan
from .dsvb_plan import DSVBPlan
from .pipeline import Prepared, every_window, labelled_windows, oracle_windows, source_windows
from .regressor_plan import RegressorPlan
from .stages import one_stage, pretrain_then_adapt, pretrain_then_fine_tune


def _no_first_stage(label: str) -> str | None:
    return None


@dataclass(frozen=True)
class Trainer:
    """How a method trains.

    Parameters
    ----------
    name : str
        The trainer's name (``MethodSpec.trainer``; saved in ``model.pt`` as its ``method``).
    plan : callable
        ``plan(n_y, n_x, model_cfg, train_cfg, rnn, device)`` -> a training plan (an object with
        ``modules``, ``optimizers``, ``train_step(batch) -> dict`` and ``predict(y) -> x``;
        docs/architecture.md).
    windows : callable
        ``windows(prepared)`` -> the windows of its first (or only) stage.
    stages : callable
        ``stages(trainer, label, plan, prepared, checkpoint, common)`` -> (the last
        stage's state, the epochs of the stages before it, the data as trained); stages.py.
    label : callable
        ``label(rnn, train)`` -> the label of the model it trains with memory cell `rnn` and settings
        `train` (so that a model loaded from disk is named as it was trained).
    has_posterior : bool
        Its model is DSVB's: a state posterior (intervals, posterior labelling, the ELBO on new data).
    sees_every_target_label : bool
        It trains on every target label (the oracle): nothing labels seconds for it.
    first_stage : callable
        ``first_stage(label)`` -> the label whose finished run is this one's first stage (a grid reuses
        it), or None.
    """

    name: str
    plan: Callable
    windows: Callable[[Prepared], WindowSet]
    stages: Callable
    label: Callable[[str, TrainConfig], str]
    has_posterior: bool = False
    sees_every_target_label: bool = False
    first_stage: Callable[[str], str | None] = _no_first_stage


def _dsvb_label(suffix: str) -> Callable[[str, TrainConfig], str]:
    """DSVB is `dsvb+` when labels supervise its encoder mean (any alpha > 0), `-nodat` without the
    adversarial term; `suffix` names its later stages."""

    def label(rnn: str, t: TrainConfig) -> str:
        plus = "+" if t.posterior_label_weight > 0 else ""
        return f"dsvb{plus}-{rnn}" + ("-nodat" if t.adv_weight == 0 else "") + suffix

    return label


def _fixed_label(label: str) -> Callable[[str, TrainConfig], str]:
    return lambda rnn, t: label


def _dsvb_plan(n_y, n_x, model_cfg: ModelConfig, train_cfg: TrainConfig, rnn: str, device):
    return DSVBPlan(n_y, n_x, dataclasses.replace(model_cfg, rnn=rnn), train_cfg, device=device)


def _named_plan(cls, name: str, **kw):
    """The factory of `cls` plans named `name` (a checkpoint says which trainer wrote it); `kw`: e.g. the cell."""

    def plan(n_y, n_x, model_cfg: ModelConfig, train_cfg: TrainConfig, rnn: str, device):
        p = cls(n_y, n_x, model_cfg, train_cfg, device=device, **kw)
        p.name = name
        return p

    return plan


_BUILT_IN = (
    Trainer("dsvb", _dsvb_plan, every_window, one_stage, _dsvb_label(""), has_posterior=True),
    Trainer(
        "dsvb-ft",
        _dsvb_plan,
        every_window,
        pretrain_then_adapt,
        _dsvb_label("-ft"),
        has_posterior=True,
        first_stage=lambda label: label.removesuffix("-ft"),
    ),
    Trainer("gru", _named_plan(RegressorPlan, "gru", kind="gru"), labelled_windows, one_stage, _fixed_label("gru")),
    Trainer("lstm", _named_plan(RegressorPlan, "lstm", kind="lstm"), labelled_windows, one_stage, _fixed_label("lstm")),
    Trainer(
        "oracle",
        _named_plan(RegressorPlan, "oracle", kind="gru"),
        oracle_windows,
        one_stage,
        _fixed_label("oracle-gru"),
        sees_every_target_label=True,
    ),
    Trainer(
        "gru-ft",
        _named_plan(RegressorPlan, "gru-ft", kind="gru"),
        source_windows,
        pretrain_then_fine_tune,
        _fixed_label("gru-ft"),
    ),
    Trainer("dann", _named_plan(DANNPlan, "dann"), every_window, one_stage, _fixed_label("dann-gru")),
    Trainer(
        "dann-ft", _named_plan(DANNPlan, "dann-ft"), every_window, pretrain_then_fine_tune, _fixed_label("dann-gru-ft")
    ),
)
#: The trainers by name.
TRAINERS: dict[str, Trainer] = {t.name: t for t in _BUILT_IN}


def get_trainer(trainer: str | Trainer) -> Trainer:
    """The trainer of a name (a trainer names itself)."""
    if isinstance(trainer, Trainer):
        return trainer
    try:
        return TRAINERS[trainer]
    except KeyError:
        raise ConfigError(f"unknown trainer {trainer!r}; choose from {', '.join(TRAINERS)}") from None


def register(spec: MethodSpec, trainer: Trainer | None = None) -> None:
    """Add a method: its label to the registry and, where it trains differently, its trainer.

    Parameters
    ----------
    spec : MethodSpec
        Its label, trainer name, memory cell and settings.
    trainer : Trainer, optional
        Its trainer, when ``spec.trainer`` names none of :data:`TRAINERS`.
    """
    if trainer is not None:
        if trainer.name != spec.trainer:
            raise ConfigError(f"method {spec.label!r} names trainer {spec.trainer!r}, not {trainer.name!r}")
        TRAINERS[trainer.name] = trainer
    get_trainer(spec.trainer)
    REGISTRY[spec.label] = spec


def make_plan(
    trainer: str | Trainer,
    n_y: int,
    n_x: int,
    model_cfg: ModelConfig,
    train_cfg: TrainConfig,
    rnn: str = "gru",
    device="cpu",
):
    """The networks and optimisers of `trainer` (a name or a :class:`Trainer`) on `device`."""
    return get_trainer(trainer).plan(n_y, n_x, model_cfg, train_cfg, rnn, device)


def training_windows(prep: Prepared, trainer: str | Trainer) -> WindowSet:
    """The windows `trainer` trains on (its first stage's)."""
    return get_trainer(trainer).windows(prep)


def label_of(trainer: str | Trainer, rnn: str, train: TrainConfig) -> str:
    """The label of a model trained by `trainer` with memory `rnn` and settings `train`.

    DSVB is `dsvb+` when labels supervise its encoder mean (any alpha > 0), `-nodat` without
    the adversarial term and `-ft` when adapted on the target; every other trainer names one label
    (the oracle names its GRU).
    """
    return get_trainer(trainer).label(rnn, train)


def pretrained_label(label: str) -> str | None:
    """The label whose finished training is the first stage of `label` (dsvb+-gru for dsvb+-gru-ft), or None."""
    spec = REGISTRY.get(label)
    return get_trainer(spec.trainer).first_stage(label) if spec is not None else None


def check_resumable(prep: Prepared, trainer: str | Trainer, rnn: str, out_dir: Path) -> None:
    """Before anything trains: the checkpoint in `out_dir` (if any) can resume `trainer` (see
    checkpoints.check_checkpoint)."""
    ck = Path(out_dir) / "checkpoint.pt"
    if ck.exists():
        ds = prep.dataset
        check_checkpoint(ck, make_plan(trainer, ds.n_y, ds.n_x, prep.preset.model, prep.preset.train, rnn=rnn))
