"""The training loop that serves every method: batches, steps, epochs, checkpoints, resume, early stopping.

A method's *training plan* (``trainers.make_plan``: ``dsvb_plan``, ``regressor_plan``, ``dann_plan``) is a
small object with `modules`, `optimizers`, `train_step(batch) -> dict` and `predict(y) -> x`; :func:`fit`
runs it over the windows for its epochs, writes an atomic checkpoint after every epoch (``--resume``
continues from it exactly), logs each epoch (``logs.EpochLog``: history.json, TensorBoard) and, with
validation windows, keeps the best weights and stops when they stop improving.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyro
import torch
from tqdm.auto import tqdm

from ..config import LR_SCHEDULES, ConfigError, TrainConfig
from ..data.batches import DomainMixBatchSampler
from ..data.schema import provenance_differences
from ..data.windows import WindowSet
from .checkpoints import load_checkpoint, rng_state, save_atomic, set_rng_state


def seed_everything(seed: int) -> None:
    """One seed for numpy, torch, Python's random and Pyro."""
    pyro.set_rng_seed(seed)  # seeds random, numpy and torch


def _batch_tensors(windows: WindowSet, idx, device) -> dict[str, torch.Tensor]:
    idx = np.asarray(idx)
    return {
        "y": torch.as_tensor(windows.y[idx], device=device),
        "x": torch.as_tensor(windows.x[idx], device=device),
        "mask": torch.as_tensor(windows.mask[idx], device=device),
        "domain": torch.as_tensor(windows.domain[idx], device=device),
    }


@dataclass
class FitState:
    epoch: int = 0  # epochs completed
    history: list = field(default_factory=list)
    best_val: float = float("inf")
    best_epoch: int = -1
    best_weights: dict | None = None
    stale: int = 0
    averaged: dict | None = None  # running mean of the end-of-epoch weights (average_last)
    n_averaged: int = 0


@torch.no_grad()
def validation_rmse(plan, windows: WindowSet, batch: int = 512) -> float:
    """RMSE on the labelled elements of (source) validation windows, scaled units."""
    err2, count = 0.0, 0.0
    for i in range(0, len(windows), batch):
        y = torch.as_tensor(windows.y[i : i + batch])
        pred = plan.predict(y).cpu().numpy()
        m = windows.mask[i : i + batch]
        err2 += float((((pred - windows.x[i : i + batch]) ** 2) * m).sum())
        count += float(m.sum())
    return float(np.sqrt(err2 / max(count, 1.0)))


def lr_factor(schedule: str, epoch: int, epochs: int) -> float:
    """The step size of (0-based) `epoch` of `epochs` over the stage's own: 1 for "constant";
    (1 + cos(pi * epoch / epochs)) / 2 for "cosine" (1 at the first epoch, about (pi / 2 / epochs)^2 at the last)."""
    if schedule == "constant":
        return 1.0
    if schedule == "cosine":
        return 0.5 * (1.0 + math.cos(math.pi * epoch / epochs))
    raise ConfigError(f"lr_schedule must be one of {', '.join(LR_SCHEDULES)}, got {schedule!r}")


def source_batches(train_cfg: TrainConfig, n_source: int) -> int:
    """Batches of `batch_size` that one pass over `n_source` source windows makes (a partial one counts)."""
    return max(math.ceil(n_source / train_cfg.batch_size), 1)


def planned_epochs(train_cfg: TrainConfig, n_source: int) -> int:
    """The epochs of a training stage on `n_source` source windows: `epochs`, or more where that many passes
    make fewer than `min_source_batches` :func:`source_batches`. The count is in full batches for every
    method, so DSVB (half of each batch target) and the GRU train the same epochs, as they do on the
    default data."""
    return max(train_cfg.epochs, math.ceil(train_cfg.min_source_batches / source_batches(train_cfg, n_source)))


def averaged_epochs(train_cfg: TrainConfig, epochs: int) -> int:
    """How many of a stage's `epochs` last epochs `average_last` averages: its share, at least one (0: none)."""
    return min(epochs, max(1, round(train_cfg.average_last * epochs))) if train_cfg.average_last else 0


def weights_now(modules: dict) -> dict:
    """A copy of every module's weights as they are now (state dicts of cloned tensors)."""
    return {k: {n: t.clone() for n, t in m.state_dict().items()} for k, m in modules.items()}


@torch.no_grad()
def running_mean(mean: dict | None, modules: dict, n: int) -> dict:
    """The mean of n end-of-epoch weights from that of the first n - 1 (`mean`, None for n = 1) and the
    modules' weights now; integer buffers (counters) take the latest value."""
    if mean is None:
        return weights_now(modules)
    for k, w in ((k, m.state_dict()) for k, m in modules.items()):
        for name, t in w.items():
            if t.is_floating_point():
                mean[k][name] += (t - mean[k][name]) / n
            else:
                mean[k][name] = t.detach().clone()
    return mean


def mixes_domains(plan) -> bool:
    """Whether `plan` learns from both domains in each batch (DSVB, DANN): its batches then mix source and
    target windows at ``target_share``; every other plan sees its windows alike."""
    return bool(getattr(plan, "mixes_domains", False))


def batches_of(plan, windows: WindowSet, train_cfg: TrainConfig, seed: int = 0):
    """(the batch sampler, the epochs) `fit` trains `plan` on `windows` with: the batches of an epoch and
    how many epochs the stage plans."""
    mixing = mixes_domains(plan)
    share = train_cfg.target_share if mixing else 0.0
    # Regressors draw every window alike (all count as source) unless labelled target windows get a share;
    # so does every plan on windows of one domain (an adaptation on the target).
    one_domain = len(np.unique(windows.domain)) < 2
    alike = one_domain or (not mixing and not train_cfg.labelled_share)
    domain = np.ones(len(windows), dtype=np.float32) if alike else windows.domain
    labelled = (
        windows.mask.any(axis=(1, 2)) if train_cfg.labelled_share else None
    )  # a pass over every label: only when used
    sampler = DomainMixBatchSampler(
        domain,
        train_cfg.batch_size,
        target_share=share,
        seed=seed,
        drop_last=False,
        labelled=labelled,
        labelled_share=train_cfg.labelled_share,
    )
    return sampler, planned_epochs(train_cfg, int((domain == 1).sum()))  # the windows each epoch passes over once


def expected_stage(plan, windows: WindowSet, train_cfg: TrainConfig, timed: int = 3) -> dict:
    """How long `fit` of `plan` on `windows` should take: `timed` optimiser steps timed (after one untimed,
    which pays for first-call costs) on a plan of its own, times the steps the stage plans.

    The plan's weights are changed by the steps: pass a throwaway one. Returns {"steps", "s_per_step",
    "seconds"}."""
    sampler, epochs = batches_of(plan, windows, train_cfg)
    sampler.set_epoch(0)
    batches = list(sampler)
    device = getattr(plan, "device", "cpu")
    pyro.clear_param_store()
    plan.step, plan.progress = 0, 0.0
    plan.train_step(_batch_tensors(windows, batches[0], device))
    t0 = time.perf_counter()
    for i in range(timed):
        plan.step = i + 1
        plan.train_step(_batch_tensors(windows, batches[(i + 1) % len(batches)], device))
    per_step = (time.perf_counter() - t0) / timed
    pyro.clear_param_store()
    steps = epochs * len(batches)
    return {"steps": steps, "s_per_step": per_step, "seconds": steps * per_step}


def fit(
    plan,
    windows: WindowSet,
    train_cfg: TrainConfig,
    seed: int = 0,
    checkpoint: Path | None = None,
    resume: bool = False,
    val_windows: WindowSet | None = None,
    progress: bool = True,
    data_provenance: dict | None = None,
    log=None,
) -> FitState:
    """Train `plan` (a method's training plan) on `windows` for `train_cfg.epochs` epochs, or more on few windows
    (:func:`planned_epochs`).

    DSVB and DANN batches mix source and target windows (`target_share`); regressors get
    only windows with labels (the caller passes source windows, or source +
    labelled target windows for the oracle). A checkpoint is written atomically
    after every epoch; with `resume=True` training continues from it, so that a
    run killed mid-epoch loses at most that epoch and ends as an uninterrupted
    run with the same seed would.
    `data_provenance` (``schema.provenance`` of the data) is stored in the
    checkpoint; resuming on data that differ from it is refused, so a changed
    simulator or seed never continues, or silently reuses, a model of other data.
    `log` (``logs.EpochLog``) receives every epoch's record. Pyro's global parameter store is
    cleared first: the networks are the plan's own modules, and a fit never sees another's parameters.
    """
    seed_everything(seed)
    pyro.clear_param_store()
    sampler, epochs = batches_of(plan, windows, train_cfg, seed)
    state = FitState()
    if resume and checkpoint is not None and Path(checkpoint).exists():
        ck = load_checkpoint(checkpoint)
        if "data" not in ck and data_provenance:
            problem = "does not record which data it was trained on"
        else:
            differences = provenance_differences(ck.get("data") or {}, data_provenance or {})
            problem = f"was trained on other data ({'; '.join(differences)})" if differences else ""
        if problem:
            raise ConfigError(f"checkpoint {checkpoint} {problem}: delete it or train into another folder")
        for k, mod in plan.modules.items():
            mod.load_state_dict(ck["modules"][k])
        for k, opt in plan.optimizers.items():
            opt.load_state_dict(ck["optimizers"][k])
        s = ck["state"]
        state = FitState(**{**s, "history": list(s["history"])})  # fields an older checkpoint lacks: their defaults
        set_rng_state(ck["rng"])
        if log is not None:
            log.restore(state.history)
    else:
        for opt in plan.optimizers.values():  # the stage's step size, which the schedule scales
            for group in opt.param_groups:
                group["initial_lr"] = group["lr"]
    wall0 = state.history[-1].get("wall_s", 0.0) if state.history else 0.0
    t0 = time.perf_counter()
    for epoch in range(state.epoch, epochs):
        if train_cfg.lr_schedule != "constant":  # from the epoch alone, so that a resumed run continues it exactly
            for opt in plan.optimizers.values():
                for group in opt.param_groups:
                    group["lr"] = group.setdefault("initial_lr", group["lr"]) * lr_factor(
                        train_cfg.lr_schedule, epoch, epochs
                    )
        sampler.set_epoch(epoch)
        batches = list(sampler)
        sums: dict[str, float] = {}
        counts: dict[str, int] = {}  # a term that only some steps report (adv_every) is averaged over those
        steps_before = sum(int(r.get("steps", 0)) for r in state.history)
        shown_val = (
            {"val_rmse": f"{state.history[-1]['val_rmse']:.3g}"}
            if state.history and "val_rmse" in state.history[-1]
            else {}
        )
        bar = tqdm(batches, desc=f"{plan.name} epoch {epoch + 1}/{epochs}", disable=not progress, leave=False)
        for i, idx in enumerate(bar):
            plan.progress = (epoch + i / max(len(batches), 1)) / epochs  # for plans with a schedule (DANN)
            plan.step = steps_before + i  # for plans that act on every k-th step (DSVB's adv_every)
            metrics = plan.train_step(_batch_tensors(windows, idx, getattr(plan, "device", "cpu")))
            for k, v in metrics.items():
                if not np.isfinite(v) and k != "bce":
                    hint = (
                        "; DSVBPlan.validate_distributions = True checks every site's arguments at each step and "
                        "names the first bad one"
                        if not getattr(plan, "validate_distributions", True)
                        else ""
                    )
                    raise FloatingPointError(f"{plan.name}: non-finite {k} at epoch {epoch + 1}{hint}")
                sums[k] = sums.get(k, 0.0) + v
                counts[k] = counts.get(k, 0) + 1
            bar.set_postfix({**{k: f"{v:.3g}" for k, v in metrics.items() if k != "loss"}, **shown_val}, refresh=False)
        record = {"epoch": epoch + 1, "steps": len(batches), **{k: v / counts[k] for k, v in sums.items()}}
        if val_windows is not None and len(val_windows):
            record["val_rmse"] = validation_rmse(plan, val_windows)
            if record["val_rmse"] < state.best_val:
                state.best_val, state.best_epoch, state.stale = record["val_rmse"], epoch + 1, 0
                state.best_weights = weights_now(plan.modules)
            else:
                state.stale += 1
        if epoch >= epochs - averaged_epochs(train_cfg, epochs):
            state.n_averaged += 1
            state.averaged = running_mean(state.averaged, plan.modules, state.n_averaged)
        record["wall_s"] = wall0 + time.perf_counter() - t0
        state.history.append(record)
        state.epoch = epoch + 1
        if progress:
            shown = ", ".join(
                f"{k} {v:.4g}" for k, v in record.items() if k not in ("epoch", "steps", "loss", "wall_s")
            )
            tqdm.write(f"{plan.name} epoch {epoch + 1}/{epochs}: {shown}", file=sys.stderr)
        if checkpoint is not None:
            save_atomic(
                {
                    "modules": {k: m.state_dict() for k, m in plan.modules.items()},
                    "optimizers": {k: o.state_dict() for k, o in plan.optimizers.items()},
                    "state": state.__dict__,
                    "rng": rng_state(),
                    "data": data_provenance or {},
                },
                checkpoint,
            )
        if log is not None:
            log.epoch(record)
        if train_cfg.patience and state.stale >= train_cfg.patience:
            if progress:
                tqdm.write(
                    f"{plan.name}: early stop at epoch {epoch + 1} (best validation at {state.best_epoch})",
                    file=sys.stderr,
                )
            break
    final = state.averaged if state.averaged is not None else state.best_weights
    if state.averaged is not None and state.best_weights is not None:
        # both choose: the tail average where the validation windows score it no worse than the best epoch
        load_weights(plan, state.averaged)
        averaged_val = validation_rmse(plan, val_windows)
        if averaged_val > state.best_val:
            final = state.best_weights
    if final is not None:
        load_weights(plan, final)
    return state


def load_weights(plan, weights: dict) -> None:
    for k, m in plan.modules.items():
        m.load_state_dict(weights[k])
