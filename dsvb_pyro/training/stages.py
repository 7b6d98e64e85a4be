"""The stages of a method's training: one call of the loop for most methods, two or three for the rest.

A trainer (trainers.py) names one of the three stage functions here:

* :func:`one_stage`: one call of the loop on the trainer's windows (DSVB: after its warm start, where
  asked); with active labelling (``label_select`` uncertain or diverse), half the epochs zero-shot, then
  the target seconds the posterior picks are labelled and training goes on;
* :func:`pretrain_then_adapt` (``dsvb-ft``): DSVB on every window (its pretraining checkpoint), then the
  adaptation on the target windows alone (:func:`adapt_on_target`);
* :func:`pretrain_then_fine_tune` (``gru-ft``, ``dann-ft``): pretraining on the trainer's windows, then
  fine-tuning on the labelled target windows (:func:`fine_tune`).

:func:`continue_training` continues a fitted model on a new target (``adapt``). Each stage is
:func:`loop.fit` with its own checkpoint, so that a run killed in any stage resumes there.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..config import ACTIVE_LABEL_SELECTIONS, TrainConfig
from ..data.schema import DataError
from .loop import FitState, expected_stage, fit, planned_epochs
from .pipeline import Prepared, fine_tune_windows, label_by_posterior, labelled_windows, unlabelled_target


def _labels_by_posterior(prep: Prepared) -> bool:
    """Active labelling: the target seconds are to be chosen by a trained posterior, and are not yet."""
    t = prep.preset.train
    return t.target_label_s > 0 and t.label_select in ACTIVE_LABEL_SELECTIONS and prep.target_labels is None


def _refuse_active_labelling(trainer, prep: Prepared) -> None:
    t = trainer.name
    raise DataError(
        f"label_select={prep.preset.train.label_select} picks the target seconds with DSVB's posterior: train dsvb "
        f"before {t} (fit --method dsvb {t}) so that {t} gets the same labels"
    )


def one_stage(trainer, label: str, plan, prep: Prepared, ck: Path | None, common: dict):
    """Train `plan` on ``trainer.windows(prep)``; returns (the last stage's state, the epochs of the stages
    before it, `prep` as trained: with the labels active labelling chose, where the trained posterior
    picked them (``pipeline.label_by_posterior``)."""
    t = prep.preset.train
    if _labels_by_posterior(prep) and not trainer.sees_every_target_label:
        if not trainer.has_posterior:
            _refuse_active_labelling(trainer, prep)
        return _actively_labelled(trainer, plan, prep, ck, common)
    epochs_before, main = 0, t
    if warm_starts(trainer, prep):
        epochs_before, main = warm_start(plan, prep, ck, common)
    try:
        state = fit(plan, trainer.windows(prep), main, checkpoint=ck, val_windows=prep.val_windows, **common)
    finally:
        if trainer.has_posterior:
            plan.release_anchor()  # an adaptation after it moves freely
    return state, epochs_before, prep


def warm_starts(trainer, prep: Prepared) -> bool:
    """Whether :func:`one_stage` begins with the warm start: DSVB asked for it, and not actively labelled
    (whose first half is zero-shot)."""
    active = _labels_by_posterior(prep) and not trainer.sees_every_target_label
    return trainer.has_posterior and prep.preset.train.warm_start and not active


def _actively_labelled(trainer, plan, prep: Prepared, ck: Path | None, common: dict):
    """Half the epochs zero-shot, then label the seconds the posterior picks and train on."""
    t = prep.preset.train
    log = common["log"]
    half = max(1, t.epochs // 2)
    ck0 = ck.with_name("checkpoint_zero_shot.pt") if ck is not None else None
    stage = log.stage
    log.begin_stage("zero-shot")
    first = fit(
        plan,
        trainer.windows(prep),
        t.replace(epochs=half, min_source_batches=t.min_source_batches // 2),
        checkpoint=ck0,
        val_windows=prep.val_windows,
        **common,
    )
    prep = label_by_posterior(plan, prep)
    log.begin_stage(stage)
    rest = t.replace(
        epochs=max(1, t.epochs - half), min_source_batches=t.min_source_batches - t.min_source_batches // 2
    )
    state = fit(plan, trainer.windows(prep), rest, checkpoint=ck, val_windows=prep.val_windows, **common)
    return state, first.epoch, prep


def pretrain_then_adapt(trainer, label: str, plan, prep: Prepared, ck: Path | None, common: dict):
    """DSVB trained into its pretraining checkpoint (:func:`one_stage`; zero-shot where the labels come after
    pretraining), then adapted on the target (:func:`adapt_on_target`). Returns as :func:`one_stage`."""
    t = prep.preset.train
    ck_main = ck.with_name("checkpoint_pretrain.pt") if ck is not None else None
    common["log"].begin_stage("pretrain")
    if t.target_label_s > 0 and not t.pretrain_labels:
        # Labels after pretraining: the first stage is zero-shot; the labelled seconds enter in the adaptation.
        zero_shot = prep if prep.target_labels is None else unlabelled_target(prep)  # active: not labelled yet
        state = fit(
            plan,
            trainer.windows(zero_shot),
            t.replace(labelled_share=0.0),
            checkpoint=ck_main,
            val_windows=zero_shot.val_windows,
            **common,
        )
        epochs_before = 0
        if _labels_by_posterior(prep):
            prep = label_by_posterior(plan, prep)
    else:
        state, epochs_before, prep = one_stage(trainer, label, plan, prep, ck_main, common)
    epochs_before += state.epoch
    return adapt_on_target(plan, prep, ck, common), epochs_before, prep


def pretrain_then_fine_tune(trainer, label: str, plan, prep: Prepared, ck: Path | None, common: dict):
    """Pretrain on ``trainer.windows(prep)``, then fine-tune on the labelled target windows (:func:`fine_tune`).
    Returns as :func:`one_stage`."""
    if _labels_by_posterior(prep):
        _refuse_active_labelling(trainer, prep)
    state, epochs_before = fine_tune(trainer, label, plan, prep, ck, common)
    return state, epochs_before, prep


def warm_start(plan, prep: Prepared, ck: Path | None, common: dict) -> tuple[int, TrainConfig]:
    """DSVB's supervised first stage: the posterior filter along its mean path (the rule it predicts with)
    trained as a regressor on the windows with labels, for the GRU's budget on the GRU's windows, and the
    prior along that path (``DSVBPlan.supervised_step`` and its ``supervised_nll``). Returns (its epochs, the
    settings of the stage after it: `joint_share` of the main stage's epochs of the full objective, at
    step size `joint_lr`, pulled back to the warm start's filter by `anchor_weight`)."""
    t = prep.preset.train
    stage = common["log"].stage
    common["log"].begin_stage("warm-start")
    plan.supervised = True
    ck_warm = ck.with_name("checkpoint_warm.pt") if ck is not None else None
    try:
        first = fit(plan, labelled_windows(prep), t, checkpoint=ck_warm, val_windows=prep.val_windows, **common)
    finally:
        plan.supervised = False
    common["log"].begin_stage(stage)
    for group in plan.opt.param_groups:  # a resumed stage restores its optimiser's own
        group["lr"] = t.joint_lr
    if t.anchor_weight > 0:  # the warm start's values, also when its finished checkpoint was loaded
        plan.anchor_filter(t.anchor_weight)
    return first.epoch, joint_stage(prep)


def joint_stage(prep: Prepared) -> TrainConfig:
    """The settings of the stage after the warm start: `joint_share` of the main stage's epochs, without the
    main stage's floor of source batches."""
    t = prep.preset.train
    n_source = int((prep.windows.domain == 1).sum())
    epochs = max(1, round(t.joint_share * planned_epochs(t, n_source)))
    return t.replace(epochs=epochs, min_source_batches=0)


def expected_first_stage(trainer, plan, prep: Prepared) -> dict:
    """How long :func:`one_stage` should take (loop.expected_stage on a throwaway `plan`): with a warm start,
    its supervised steps on the labelled windows plus the joint stage's steps of the full objective, each
    timed as it runs. Returns {"steps", "s_per_step" (their mean), "seconds"}."""
    t = prep.preset.train
    if not warm_starts(trainer, prep):
        return expected_stage(plan, trainer.windows(prep), t)
    plan.supervised = True
    try:
        warm = expected_stage(plan, labelled_windows(prep), t)
    finally:
        plan.supervised = False
    joint = expected_stage(plan, trainer.windows(prep), joint_stage(prep))
    steps, seconds = warm["steps"] + joint["steps"], warm["seconds"] + joint["seconds"]
    return {"steps": steps, "s_per_step": seconds / steps, "seconds": seconds}


def fine_tune(trainer, label: str, plan, prep: Prepared, ck: Path | None, common: dict) -> tuple[FitState, int]:
    """Pretrain on ``trainer.windows(prep)`` (gru-ft: the source windows; dann-ft: as DANN on every window),
    then fine-tune on the target windows that hold labels."""
    t = prep.preset.train
    _, target = fine_tune_windows(prep)
    if not len(target):
        raise DataError(
            f"{label} fine-tunes on labelled target seconds: give some (--target-labels SECONDS, "
            "or --set target_label_s=SECONDS in the grid)"
        )
    first = trainer.windows(prep)
    ck0 = ck.with_name("checkpoint_pretrain.pt") if ck is not None else None
    common["log"].begin_stage("pretrain")
    pre = fit(plan, first, t, checkpoint=ck0, val_windows=prep.val_windows, **common)
    plan.adversarial = False  # dann-ft: the regressor alone on the target's labels
    common["log"].begin_stage("fine-tune")
    return second_stage(plan, target, t, t.finetune_epochs, t.finetune_lr, ck, common), pre.epoch


def adapt_on_target(plan, prep: Prepared, ck: Path | None, common: dict) -> FitState:
    """Adapt a trained DSVB on every target window: the labelled seconds through their labels, the
    unlabelled windows through the ELBO alone. One domain, so no adversarial term."""
    t = prep.preset.train
    plan.adversarial = False
    target = prep.windows.subset(np.flatnonzero(prep.windows.domain == 0))
    common["log"].begin_stage("adapt")
    return second_stage(plan, target, t, t.adapt_epochs, t.adapt_lr, ck, common)


def second_stage(plan, windows, t, epochs: int, lr: float, ck: Path | None, common: dict) -> FitState:
    """Train on for `epochs` on `windows` (target windows alone: no share to give the labelled ones) at
    step size `lr`, without early stopping (no labelled target data is left to validate on)."""
    for group in plan.opt.param_groups:  # a fresh start of the optimiser's step size; a resumed one keeps its own
        group["lr"] = lr
    tune = t.replace(epochs=epochs, min_source_batches=0, patience=0, labelled_share=0.0)  # exactly `epochs`
    return fit(plan, windows, tune, checkpoint=ck, **common)


def continue_training(
    plan, prep: Prepared, has_posterior: bool, label: str, ck: Path | None, common: dict
) -> tuple[FitState, int]:
    """A fitted model on a new target (`prep`: its source and the new target): DSVB trains its objective on
    both for ``prep.preset.train.epochs``, then, where the target holds labelled seconds, adapts on it; a
    regressor is fine-tuned on the labelled target windows. Returns (state, the epochs before its stage)."""
    t = prep.preset.train
    log = common["log"]
    if has_posterior:
        plan.adversarial = True
        log.begin_stage("joint")
        labelled = prep.target_labels is not None
        ck_joint = ck.with_name("checkpoint_joint.pt") if ck is not None and labelled else ck
        state = fit(plan, prep.windows, t, checkpoint=ck_joint, val_windows=prep.val_windows, **common)
        if not labelled:
            return state, 0
        return adapt_on_target(plan, prep, ck, common), state.epoch
    _, target = fine_tune_windows(prep)
    if not len(target):
        raise DataError(f"{label} adapts on labelled target seconds only: give some (--target-labels SECONDS)")
    plan.adversarial = False
    log.begin_stage("fine-tune")
    return second_stage(plan, target, t, t.finetune_epochs, t.finetune_lr, ck, common), 0
