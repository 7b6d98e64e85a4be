"""Training: the SVI loop of DSVB with its adversarial step, the baselines' MSE loop,
atomic checkpoints every epoch, resume, early stopping on *source* validation.

One loop (:func:`fit`) serves every method; a method is a small object with
`modules`, `optimizers`, `train_step(batch) -> dict` and `predict(y) -> x`.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyro
import pyro.util
import torch
from tqdm.auto import tqdm

from .atomic import atomic_write
from .config import LR_SCHEDULES, ConfigError, ModelConfig, TrainConfig
from .data.batches import DomainMixBatchSampler
from .data.windows import WindowSet
from .data.schema import provenance_differences
from .models.dsvb import DSVB
from .models.elbo import MeanFieldELBO
from .methods import TRAINERS
from .models.baselines import RecurrentRegressor
from .models.discriminator import domain_bce
from .models.fused import fused_enabled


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


# ---------------------------------------------------------------------------- methods
class DSVBMethod:
    """Alternating steps (paper eq. (13)): an SVI step on the VRNN, then a discriminator step."""

    name = "dsvb"
    reuse_adversarial_gradients = True  # False: always run the discriminator again in its own step
    # False: no adversarial term and no discriminator step (adapting on one domain, where both mean nothing)
    adversarial = True
    # Pyro's and torch's checks of every distribution's arguments and values (scale > 0, values real): run
    # at every site of every step, they took about 5 % of a training step (docs/benchmarks.md). Training
    # turns them off: the networks' scales are softplus + min_scale, the data are checked on loading, and a
    # non-finite loss still stops the run (``fit``). True: check at every step, e.g. while debugging a model.
    validate_distributions = False

    def __init__(self, n_y: int, n_x: int, model_cfg: ModelConfig, train_cfg: TrainConfig, device="cpu"):
        self.cfg = train_cfg
        self.device = torch.device(device)
        self.net = DSVB(n_y, n_x, model_cfg, adv_weight=train_cfg.adv_weight,
                        posterior_label_weight=train_cfg.posterior_label_weight,
                        label_scale=train_cfg.label_scale).to(self.device)
        self.elbo = MeanFieldELBO(num_particles=train_cfg.num_particles)
        self.opt = torch.optim.Adam(self.net.vrnn.parameters(), lr=train_cfg.lr)
        self.disc_opt = torch.optim.Adam(self.net.discriminator.parameters(), lr=train_cfg.disc_lr)
        self.modules = {"net": self.net}
        self.optimizers = {"opt": self.opt, "disc_opt": self.disc_opt}

    def train_step(self, b: dict) -> dict[str, float]:
        B, T, _ = b["y"].shape
        scale = 1.0 / (B * T)  # per window-step, so clipping at 5 means the same at any batch size
        domain = b["domain"] if self.net.adv_weight > 0 and self.adversarial else None
        # One particle: the adversarial factor scored the guide's path with the discriminator's
        # current weights, which is what the discriminator step below learns on, so its
        # gradient is reused (see DSVB.keep_adversarial_gradients) instead of recomputed.
        reuse = (domain is not None and self.cfg.num_particles == 1 and self.reuse_adversarial_gradients
                 and fused_enabled(self.device))
        self.net.keep_adversarial_gradients = reuse
        self.net.last_adversarial = None
        with pyro.validation_enabled(self.validate_distributions):
            loss = self.elbo.differentiable_loss(
                self.net.model, self.net.guide, b["y"], b["x"], b["mask"], domain, scale=scale
            )
        self.opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.net.vrnn.parameters(), self.cfg.clip_norm)
        self.opt.step()
        terms = self._terms()
        loglik, label_nll, post = terms["loglik"], terms.get("label_nll", 0.0), terms.get("posterior_label", 0.0)
        post_metric = {"posterior_label": post} if self.net.posterior_label_weight > 0 else {}
        if not self.adversarial:
            kl = float(loss.detach()) + loglik - label_nll - post  # loss = -(loglik - kl - label_nll - post) * scale
            return {"loss": float(loss.detach()), "elbo": loglik - kl, "kl": kl, "nll_label": label_nll, **post_metric}
        # The discriminator learns on detached posterior samples of the same batch.
        self.disc_opt.zero_grad()
        if reuse and self.net.last_adversarial is not None:
            # d(VRNN loss)/dw = -adv_weight * scale * d(sum of BCE)/dw; the discriminator's loss is sum of BCE / (B T).
            leaves, logits = self.net.last_adversarial
            factor = -1.0 / (self.net.adv_weight * scale * B * T)
            for name, p in self.net.discriminator.named_parameters():
                g = leaves[name].grad
                p.grad = None if g is None else g * factor
            with torch.no_grad():
                disc_loss = domain_bce(logits, b["domain"]).mean() / T
        else:
            logits = self.net.discriminator(self.net.last_path)
            disc_loss = domain_bce(logits, b["domain"]).mean() / T
            disc_loss.backward()
        self.net.keep_adversarial_gradients, self.net.last_adversarial = False, None
        torch.nn.utils.clip_grad_norm_(self.net.discriminator.parameters(), self.cfg.clip_norm)
        self.disc_opt.step()
        bce = terms.get("bce", float("nan"))
        adv = self.net.adv_weight * bce if domain is not None else 0.0
        # loss = -(loglik - kl - label_nll + adv - post) * scale, all terms already scaled
        kl = float(loss.detach()) + loglik - label_nll + adv - post
        acc = ((logits.detach() > 0).float() == b["domain"][:, None]).float().mean()
        return {
            "loss": float(loss.detach()), "elbo": loglik - kl, "kl": kl, "nll_label": label_nll,
            **post_metric,
            "bce": float(disc_loss.detach()), "disc_acc": float(acc),
        }

    def _terms(self) -> dict[str, float]:
        """The loss's terms of the last step, scaled as the loss is, read from the ELBO's model trace (the
        last particle's): loglik, and where their sites exist label_nll, posterior_label and bce (the
        adversarial factor over its weight)."""
        nodes = self.elbo.last_model_trace.nodes
        total = lambda name: float(nodes[name]["log_prob_sum"].detach())  # noqa: E731
        terms = {"loglik": total("y")}
        if "labels" in nodes:
            terms["label_nll"] = -total("labels")
        if "posterior_labels" in nodes:
            terms["posterior_label"] = -total("posterior_labels")
        if "adversarial" in nodes:
            terms["bce"] = total("adversarial") / self.net.adv_weight
        return terms

    def predict(self, y: torch.Tensor) -> torch.Tensor:
        return self.net.posterior_mean(y.to(self.device))["loc"]


class BaselineMethod:
    """GRU/LSTM trained with MSE on the labelled elements only (paper III-B)."""

    def __init__(self, n_y: int, n_x: int, model_cfg: ModelConfig, train_cfg: TrainConfig, kind: str = "gru", device="cpu"):
        self.name = kind
        self.cfg = train_cfg
        self.device = torch.device(device)
        self.net = RecurrentRegressor(n_y, n_x, model_cfg, kind=kind).to(self.device)
        self.opt = torch.optim.Adam(self.net.parameters(), lr=train_cfg.lr)
        self.modules = {"net": self.net}
        self.optimizers = {"opt": self.opt}

    def train_step(self, b: dict) -> dict[str, float]:
        pred = self.net(b["y"])
        m = b["mask"].float()
        loss = ((pred - b["x"]) ** 2 * m).sum() / m.sum().clamp_min(1.0)
        self.opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.net.parameters(), self.cfg.clip_norm)
        self.opt.step()
        mse = float(loss.detach())
        return {"loss": mse, "mse": mse}

    @torch.no_grad()
    def predict(self, y: torch.Tensor) -> torch.Tensor:
        return self.net(y.to(self.device))


def make_method(method: str, n_y: int, n_x: int, model_cfg: ModelConfig, train_cfg: TrainConfig, rnn: str = "gru",
                device="cpu"):
    """The networks and optimisers of a trainer (methods.TRAINERS) on `device`: `dsvb` (memory `rnn`), `gru`,
    `lstm`; `oracle` and `gru-ft` are GRUs (the caller gives them their target labels)."""
    if method in ("dsvb", "dsvb-ft"):  # dsvb-ft: the caller adapts it on the target after training
        return DSVBMethod(n_y, n_x, dataclasses.replace(model_cfg, rnn=rnn), train_cfg, device=device)
    if method in ("gru", "lstm"):
        return BaselineMethod(n_y, n_x, model_cfg, train_cfg, kind=method, device=device)
    if method in ("oracle", "gru-ft"):
        m = BaselineMethod(n_y, n_x, model_cfg, train_cfg, kind="gru", device=device)
        m.name = method
        return m
    raise ConfigError(f"unknown trainer {method!r}; choose one of {', '.join(TRAINERS)}")


# ---------------------------------------------------------------------------- checkpoints
def _rng_state() -> dict:
    """Pyro's RNG state (torch, Python, numpy), with numpy's key array as a tensor so that the
    checkpoint loads with ``torch.load(weights_only=True)``."""
    s = pyro.util.get_rng_state()
    name, keys, pos, has_gauss, cached = s["numpy"]
    return {"torch": s["torch"], "numpy": (name, torch.from_numpy(keys.astype(np.int64)), int(pos), int(has_gauss), float(cached)),
            "python": s["random"]}


def _set_rng_state(s: dict) -> None:
    name, keys, pos, has_gauss, cached = s["numpy"]
    pyro.util.set_rng_state({
        "torch": s["torch"],
        "random": tuple(tuple(x) if isinstance(x, list) else x for x in s["python"]),
        "numpy": (name, keys.numpy().astype(np.uint32), pos, has_gauss, cached),
    })


def save_atomic(obj, path: Path) -> None:
    """torch.save to a temporary file, then rename: a crash never leaves half a checkpoint."""
    with atomic_write(path) as tmp:
        torch.save(obj, tmp)


def load_checkpoint(path: Path) -> dict:
    return torch.load(path, map_location="cpu", weights_only=True)


# ---------------------------------------------------------------------------- the loop
@dataclass
class FitState:
    epoch: int = 0  # epochs completed
    history: list = field(default_factory=list)
    best_val: float = float("inf")
    best_epoch: int = -1
    best_weights: dict | None = None
    stale: int = 0


@torch.no_grad()
def validation_rmse(method, windows: WindowSet, batch: int = 512) -> float:
    """RMSE on the labelled elements of (source) validation windows, scaled units."""
    err2, count = 0.0, 0.0
    for i in range(0, len(windows), batch):
        y = torch.as_tensor(windows.y[i : i + batch])
        pred = method.predict(y).cpu().numpy()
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


def fit(
    method,
    windows: WindowSet,
    train_cfg: TrainConfig,
    seed: int = 0,
    checkpoint: Path | None = None,
    resume: bool = False,
    val_windows: WindowSet | None = None,
    progress: bool = True,
    data_provenance: dict | None = None,
) -> FitState:
    """Train `method` on `windows` for `train_cfg.epochs` epochs, or more on few windows (:func:`planned_epochs`).

    DSVB batches mix source and target windows (`target_share`); baselines get
    only windows with labels (the caller passes source windows, or source +
    labelled target windows for the oracle). A checkpoint is written atomically
    after every epoch; with `resume=True` training continues from it, so that a
    run killed mid-epoch loses at most that epoch and ends as an uninterrupted
    run with the same seed would.
    `data_provenance` (``schema.provenance`` of the data) is stored in the
    checkpoint; resuming on data that differ from it is refused, so a changed
    simulator or seed never continues, or silently reuses, a model of other data.
    """
    seed_everything(seed)
    share = train_cfg.target_share if method.name == "dsvb" else 0.0
    # Baselines draw every window alike (all count as source) unless labelled target windows get a share;
    # so does every method on windows of one domain (dsvb-ft's adaptation on the target).
    one_domain = len(np.unique(windows.domain)) < 2
    alike = one_domain or (method.name != "dsvb" and not train_cfg.labelled_share)
    domain = np.ones(len(windows), dtype=np.float32) if alike else windows.domain
    labelled = windows.mask.any(axis=(1, 2)) if train_cfg.labelled_share else None  # a pass over every label: only when used
    sampler = DomainMixBatchSampler(domain, train_cfg.batch_size, target_share=share, seed=seed, drop_last=False,
                                    labelled=labelled, labelled_share=train_cfg.labelled_share)
    epochs = planned_epochs(train_cfg, int((domain == 1).sum()))  # the windows each epoch passes over once
    state = FitState()
    if resume and checkpoint is not None and Path(checkpoint).exists():
        ck = load_checkpoint(checkpoint)
        if "data" not in ck and data_provenance:
            problem = "does not record which data it was trained on (written by dsvb_pyro < 0.3.0)"
        else:
            differences = provenance_differences(ck.get("data") or {}, data_provenance or {})
            problem = f"was trained on other data ({'; '.join(differences)})" if differences else ""
        if problem:
            raise ConfigError(f"checkpoint {checkpoint} {problem}: delete it or train into another folder")
        for k, mod in method.modules.items():
            mod.load_state_dict(ck["modules"][k])
        for k, opt in method.optimizers.items():
            opt.load_state_dict(ck["optimizers"][k])
        s = ck["state"]
        state = FitState(s["epoch"], list(s["history"]), s["best_val"], s["best_epoch"], s["best_weights"], s["stale"])
        _set_rng_state(ck["rng"])
    else:
        for opt in method.optimizers.values():  # the stage's step size, which the schedule scales
            for group in opt.param_groups:
                group["initial_lr"] = group["lr"]
    steps_done = 0
    for epoch in range(state.epoch, epochs):
        if train_cfg.lr_schedule != "constant":  # from the epoch alone, so that a resumed run continues it exactly
            for opt in method.optimizers.values():
                for group in opt.param_groups:
                    group["lr"] = group.setdefault("initial_lr", group["lr"]) * lr_factor(train_cfg.lr_schedule, epoch, epochs)
        sampler.set_epoch(epoch)
        batches = list(sampler)
        if train_cfg.max_steps_per_epoch:
            batches = batches[: train_cfg.max_steps_per_epoch]
        sums: dict[str, float] = {}
        bar = tqdm(batches, desc=f"{method.name} epoch {epoch + 1}/{epochs}", disable=not progress, leave=False)
        for idx in bar:
            metrics = method.train_step(_batch_tensors(windows, idx, getattr(method, "device", "cpu")))
            for k, v in metrics.items():
                if not np.isfinite(v) and k != "bce":
                    hint = ("; DSVBMethod.validate_distributions = True checks every site's arguments at each step and "
                            "names the first bad one" if not getattr(method, "validate_distributions", True) else "")
                    raise FloatingPointError(f"{method.name}: non-finite {k} at epoch {epoch + 1}{hint}")
                sums[k] = sums.get(k, 0.0) + v
            bar.set_postfix({k: f"{v:.3g}" for k, v in metrics.items() if k != "loss"}, refresh=False)
            steps_done += 1
        record = {"epoch": epoch + 1, "steps": len(batches), **{k: v / max(len(batches), 1) for k, v in sums.items()}}
        if val_windows is not None and len(val_windows):
            record["val_rmse"] = validation_rmse(method, val_windows)
            if record["val_rmse"] < state.best_val:
                state.best_val, state.best_epoch, state.stale = record["val_rmse"], epoch + 1, 0
                state.best_weights = {k: {n: t.clone() for n, t in m.state_dict().items()} for k, m in method.modules.items()}
            else:
                state.stale += 1
        state.history.append(record)
        state.epoch = epoch + 1
        if progress:
            shown = ", ".join(f"{k} {v:.4g}" for k, v in record.items() if k not in ("epoch", "steps", "loss"))
            tqdm.write(f"{method.name} epoch {epoch + 1}/{epochs}: {shown}", file=sys.stderr)
        if checkpoint is not None:
            save_atomic(
                {
                    "modules": {k: m.state_dict() for k, m in method.modules.items()},
                    "optimizers": {k: o.state_dict() for k, o in method.optimizers.items()},
                    "state": state.__dict__,
                    "rng": _rng_state(),
                    "data": data_provenance or {},
                },
                checkpoint,
            )
        if train_cfg.patience and state.stale >= train_cfg.patience:
            if progress:
                tqdm.write(f"{method.name}: early stop at epoch {epoch + 1} (best source validation at {state.best_epoch})", file=sys.stderr)
            break
    if state.best_weights is not None:
        for k, m in method.modules.items():
            m.load_state_dict(state.best_weights[k])
    return state
