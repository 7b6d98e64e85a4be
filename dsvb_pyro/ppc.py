"""Posterior predictive checks, ArviZ export and calibration of DSVB's state posterior.

* **Predictive sampling** through ``pyro.infer.Predictive``: with the guide and
  ``observe_y=False`` (:func:`posterior_predictive`: latent states x from the
  guide, replicated measurements y from the likelihood along each sampled
  path), and with the model alone and ``y=None`` (:func:`prior_predictive`).
  Windows are repeated ``S`` times along the batch and sampled in one call per
  chunk (the sequence sites hold one path each, so draws are batched as windows).
* **ArviZ** (:func:`to_inference_data`): groups ``posterior`` (x: chain, draw,
  window, time, state), ``posterior_predictive`` and ``observed_data`` (y:
  window, time, measurement), ``prior`` / ``prior_predictive``, and
  ``constant_data`` with the true states ``x_true`` where known (NaN elsewhere),
  all in physical units, saved as netCDF.
* **PPC statistics** (:func:`ppc_summary`): the share of observed measurements
  inside the central 90% predictive interval, and posterior predictive p-values
  P(T(y_rep) >= T(y)) of the mean, std and lag-1 autocorrelation per measurement.
* **Calibration** (:func:`calibration_table`): empirical coverage of central
  50/90/95% intervals per state group, CRPS (``pyro.ops.stats.crps_empirical``),
  Gaussian NLL, on source test and target test; the GRU baseline is a point
  estimate (coverage and NLL undefined; its CRPS is its mean absolute error).
  :class:`StdRecalibration`: one std scale factor per group fitted on *source
  validation* windows so that their 90% coverage is 90% (target labels are never used).

Metrics are plain functions of (samples, truth, mask) over numpy arrays whose
*first* axis is the sample axis. The CLI: ``python -m dsvb_pyro.ppc --checkpoint DIR --out DIR``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time as _time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyro
import torch
from pyro.infer import Predictive
from pyro.ops.stats import crps_empirical

from .data.preprocessing import build_windows, make_windows, validation_split
from .atomic import write_json
from .data.schema import DataError, RobotDataset, provenance_differences
from .data_options import add_trust_option
from .exits import Parser, EPILOG, guarded, int_range, positive_int, seed_type

LEVELS = (0.5, 0.9, 0.95)
RELIABILITY_LEVELS = tuple(np.round(np.arange(0.05, 1.0, 0.05), 2)) + (0.99,)


def _arviz():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)  # ArviZ 0.x announces its 1.0 refactor on import
        import arviz as az
    return az


# ============================================================================ metrics
def central_interval(samples: np.ndarray, level: float) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of the central `level` interval of `samples` [S, ...] (empirical quantiles over axis 0)."""
    if not 0.0 < level < 1.0:
        raise ValueError(f"interval level must be in (0, 1), got {level}")
    lo, hi = np.quantile(np.asarray(samples), [(1 - level) / 2, (1 + level) / 2], axis=0)
    return lo, hi


def _masked_mean(values: np.ndarray, mask: np.ndarray | None) -> float:
    values = np.asarray(values, dtype=np.float64)
    if mask is None:
        return float(values.mean()) if values.size else float("nan")
    mask = np.broadcast_to(np.asarray(mask, dtype=bool), values.shape)
    return float(values[mask].mean()) if mask.any() else float("nan")


def coverage(samples: np.ndarray, truth: np.ndarray, level: float = 0.9, mask: np.ndarray | None = None) -> float:
    """Share of `truth` [...] inside the central `level` interval of `samples` [S, ...] (where `mask`)."""
    lo, hi = central_interval(samples, level)
    truth = np.asarray(truth)
    return _masked_mean((truth >= lo) & (truth <= hi), mask)


def gaussian_coverage(mean, std, truth, level: float = 0.9, mask=None) -> float:
    """Share of `truth` inside mean +- z_level * std of a Gaussian."""
    z = _normal_quantile((1 + level) / 2)
    return _masked_mean(np.abs(np.asarray(truth) - mean) <= z * np.asarray(std), mask)


def crps(samples: np.ndarray, truth: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Mean CRPS of an empirical predictive `samples` [S, ...] against `truth` [...] (``pyro.ops.stats.crps_empirical``).

    In the units of `truth`; for a single sample it is the absolute error.
    """
    t = torch.as_tensor(np.asarray(truth, dtype=np.float64))
    s = torch.as_tensor(np.asarray(samples, dtype=np.float64))
    t = torch.nan_to_num(t)  # unlabelled elements are masked out below
    return _masked_mean(crps_empirical(s, t).numpy(), mask)


def gaussian_crps(mean, std, truth, mask=None) -> float:
    """Closed-form CRPS of N(mean, std) (Gneiting & Raftery 2007, eq. 21)."""
    std = np.asarray(std, dtype=np.float64)
    z = (np.nan_to_num(np.asarray(truth, dtype=np.float64)) - mean) / std
    t = torch.as_tensor(z)
    pdf = torch.exp(-0.5 * t**2) / math.sqrt(2 * math.pi)
    cdf = 0.5 * (1 + torch.erf(t / math.sqrt(2)))
    val = std * (z * (2 * cdf.numpy() - 1) + 2 * pdf.numpy() - 1 / math.sqrt(math.pi))
    return _masked_mean(val, mask)


def gaussian_nll(mean, std, truth, mask=None) -> float:
    """Mean negative log density of `truth` under N(mean, std), per element (nats, in the units of truth)."""
    std = np.asarray(std, dtype=np.float64)
    r = (np.nan_to_num(np.asarray(truth, dtype=np.float64)) - mean) / std
    return _masked_mean(0.5 * r**2 + np.log(std) + 0.5 * math.log(2 * math.pi), mask)


def _normal_quantile(p: float) -> float:
    return float(torch.distributions.Normal(0.0, 1.0).icdf(torch.tensor(float(p), dtype=torch.float64)))


def lag1_autocorrelation(y: np.ndarray, axis: int = -2) -> np.ndarray:
    """Lag-1 autocorrelation along `axis` (time), per remaining element."""
    y = np.moveaxis(np.asarray(y, dtype=np.float64), axis, -1)
    d = y - y.mean(-1, keepdims=True)
    num = (d[..., 1:] * d[..., :-1]).sum(-1)
    den = (d**2).sum(-1)
    return np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)


def ppc_statistics(y: np.ndarray) -> dict[str, np.ndarray]:
    """Test statistics of measurement windows [..., W, T, n_y], per measurement: mean, std, lag-1 autocorrelation.

    Mean and std pool all windows and steps; the autocorrelation is averaged over windows.
    """
    y = np.asarray(y, dtype=np.float64)
    flat = y.reshape(*y.shape[:-3], -1, y.shape[-1])
    return {"mean": flat.mean(-2), "std": flat.std(-2), "lag1_autocorr": lag1_autocorrelation(y, axis=-2).mean(-2)}


def ppc_pvalues(y_rep: np.ndarray, y_obs: np.ndarray) -> dict[str, np.ndarray]:
    """Posterior predictive p-values P(T(y_rep) >= T(y_obs)) per measurement, for each statistic of :func:`ppc_statistics`.

    y_rep [S, W, T, n_y] replicated draws, y_obs [W, T, n_y]. Values near 0 or 1 flag a misfit.
    Ties count one half, so a statistic that the replicates reproduce exactly gives 0.5.
    """
    rep, obs = ppc_statistics(y_rep), ppc_statistics(y_obs)
    return {k: (rep[k] > obs[k]).mean(0) + 0.5 * (rep[k] == obs[k]).mean(0) for k in rep}


def predictive_interval_share(y_rep: np.ndarray, y_obs: np.ndarray, level: float = 0.9) -> np.ndarray:
    """Per measurement, the share of observed values inside the central `level` predictive interval: [n_y]."""
    lo, hi = central_interval(y_rep, level)
    inside = (y_obs >= lo) & (y_obs <= hi)
    return inside.reshape(-1, inside.shape[-1]).mean(0)


# ============================================================================ sampling
def _chunks(total: int, size: int):
    for i in range(0, total, size):
        yield i, min(total, i + size)


@torch.no_grad()
def posterior_predictive(net, y_scaled: np.ndarray, num_samples: int, seed: int = 0, max_batch: int = 4096) -> dict[str, np.ndarray]:
    """Posterior predictive draws for scaled windows y [W, T, n_y], through ``pyro.infer.Predictive`` with the guide.

    Returns scaled ``x`` [S, W, T, n_x] (the guide's paths) and ``y`` [S, W, T, n_y]
    (measurements replicated from the likelihood along each path, ``observe_y=False``).
    """
    y = torch.as_tensor(np.asarray(y_scaled), dtype=torch.float32)
    W = y.shape[0]
    pyro.set_rng_seed(seed)
    predictive = Predictive(net.model, guide=net.guide, num_samples=1, return_sites=("x", "y"))
    per = max(1, max_batch // max(W, 1))  # draws per Predictive call
    xs, ys = [], []
    for a, b in _chunks(num_samples, per):
        rep = y.repeat(b - a, 1, 1)  # row s * W + w is draw s of window w
        out = predictive(rep, observe_y=False)
        xs.append(out["x"][0].reshape(b - a, W, *out["x"].shape[2:]))
        ys.append(out["y"][0].reshape(b - a, W, *out["y"].shape[2:]))
    return {"x": torch.cat(xs).numpy(), "y": torch.cat(ys).numpy()}


@torch.no_grad()
def prior_predictive(net, num_samples: int, windows: int, steps: int, seed: int = 0, max_batch: int = 4096) -> dict[str, np.ndarray]:
    """Prior predictive draws of the model alone (``y=None``): scaled ``x`` [S, W, T, n_x] and ``y`` [S, W, T, n_y]."""
    pyro.set_rng_seed(seed)
    predictive = Predictive(net.model, num_samples=1, return_sites=("x", "y"))
    n = num_samples * windows
    xs, ys = [], []
    for a, b in _chunks(n, max_batch):
        out = predictive(None, batch=b - a, steps=steps)
        xs.append(out["x"][0])
        ys.append(out["y"][0])
    x, y = torch.cat(xs), torch.cat(ys)
    return {"x": x.reshape(num_samples, windows, *x.shape[1:]).numpy(), "y": y.reshape(num_samples, windows, *y.shape[1:]).numpy()}


@torch.no_grad()
def series_posterior(
    net,
    y_scaled: np.ndarray,
    num_samples: int,
    seq_len: int,
    stride: int = 1,
    whole: bool = False,
    seed: int = 0,
    max_batch: int = 8192,
) -> dict[str, np.ndarray]:
    """State posterior along a scaled measurement series [T, n_y], scaled units.

    `whole=False` (the paper's convention): windows of `seq_len` at `stride`, each
    filtered from a fresh memory, stitched like :func:`stitch_windows` (the whole
    first window, then the last `stride` steps of each later window), keeping
    only the stitched steps so that memory stays [S, T', n_x]. `whole=True`:
    one pass over the whole sequence. Returns ``samples`` [S, T', n_x]
    (``DSVB.posterior_samples``) and the mean path's ``loc``, ``scale`` [T', n_x]
    (``DSVB.posterior_mean``: the encoder mean fed back, and the encoder std).
    """
    g = torch.Generator().manual_seed(int(seed))
    y_scaled = np.asarray(y_scaled, dtype=np.float32)
    if whole:
        y = torch.as_tensor(y_scaled[None])
        s = net.posterior_samples(y, num_samples, generator=g)[:, 0]
        pm = net.posterior_mean(y)
        return {"samples": s.numpy(), "loc": pm["loc"][0].numpy(), "scale": pm["scale"][0].numpy()}
    windows = make_windows(y_scaled, seq_len, stride)
    W, L = windows.shape[:2]
    per = max(1, max_batch // num_samples)
    samples, locs, scales = [], [], []
    for a, b in _chunks(W, per):
        yw = torch.as_tensor(windows[a:b])
        s = net.posterior_samples(yw, num_samples, generator=g)  # [S, b, L, n_x]
        pm = net.posterior_mean(yw)
        for w in range(b - a):
            keep = slice(0, L) if a + w == 0 else slice(L - stride, L)
            samples.append(s[:, w, keep])
            locs.append(pm["loc"][w, keep])
            scales.append(pm["scale"][w, keep])
    return {"samples": torch.cat(samples, 1).numpy(), "loc": torch.cat(locs).numpy(), "scale": torch.cat(scales).numpy()}


def summarize_samples(samples: np.ndarray, interval: float = 0.9) -> dict[str, np.ndarray]:
    """Mean, std and the central `interval` bounds (`lo`, `hi`) over the sample axis 0."""
    lo, hi = np.quantile(samples, [(1 - interval) / 2, (1 + interval) / 2], axis=0)
    return {"mean": samples.mean(0), "std": samples.std(0), "lo": lo, "hi": hi}


# ============================================================================ windows for the PPC
@dataclass
class PPCWindows:
    """Test windows for the predictive checks: scaled and physical y, true states, where they come from."""

    y_scaled: np.ndarray  # [W, T, n_y] as the model sees them (scaled; clipped where the scaler clips)
    y: np.ndarray  # [W, T, n_y] the same in physical units
    x_true: np.ndarray  # [W, T, n_x] physical, NaN where unknown
    configuration: np.ndarray  # [W] str
    domain: np.ndarray  # [W] "source" / "target"
    start: np.ndarray  # [W] first sample in the recording
    time_s: np.ndarray  # [W, T] recording time in seconds


def ppc_windows(dataset: RobotDataset, loaded, split: str = "Test", per_configuration: int = 8, length: int | None = None) -> PPCWindows:
    """Up to `per_configuration` evenly spaced non-overlapping windows of each source and target configuration."""
    y_scaler, _ = loaded.scalers
    L = int(length or loaded.preset.train.seq_len)
    parts = {k: [] for k in ("y_scaled", "y", "x_true", "configuration", "domain", "start", "time_s")}
    for domain, cfgs in (("source", loaded.scenario.source), ("target", loaded.scenario.target)):
        for cfg in cfgs:
            rec = dataset.get(cfg, split)
            n_avail = rec.length // L
            if n_avail < 1:
                raise DataError(f"configuration {cfg!r} ({split}): {rec.length} samples, shorter than the window length {L}")
            k = min(per_configuration, n_avail)
            starts = np.unique(np.linspace(0, n_avail - 1, k).round().astype(int)) * L
            ys = y_scaler.transform(rec.y).astype(np.float32)
            for s in starts:
                sl = slice(s, s + L)
                parts["y_scaled"].append(ys[sl])
                parts["y"].append(y_scaler.inverse_transform(ys[sl]))
                parts["x_true"].append(np.where(rec.mask[sl], rec.x[sl], np.nan))
                parts["configuration"].append(cfg)
                parts["domain"].append(domain)
                parts["start"].append(int(s))
                parts["time_s"].append(rec.time[sl])
    return PPCWindows(**{k: np.asarray(v) for k, v in parts.items()})


# ============================================================================ ArviZ
def to_inference_data(loaded, windows: PPCWindows, post: dict, prior: dict | None = None):
    """An ArviZ ``InferenceData`` in physical units from scaled posterior/prior predictive draws.

    Groups: posterior (x), posterior_predictive (y), observed_data (y), prior (x) and
    prior_predictive (y) if `prior`, constant_data (x_true, NaN where no label).
    Dims chain (1), draw, window, time, state / measurement; coordinates name the
    states and measurements, and the windows carry configuration, domain and start.
    """
    import xarray as xr

    az = _arviz()
    y_scaler, x_scaler = loaded.scalers
    states, meas = list(loaded.state_names), list(loaded.measurement_names)
    W, T = windows.y.shape[:2]
    win = {
        "window": np.arange(W),
        "configuration": ("window", windows.configuration.astype(str)),
        "domain": ("window", windows.domain.astype(str)),
        "start": ("window", windows.start.astype(np.int64)),
    }
    base = {**win, "time": np.arange(T), "state": states, "measurement": meas}

    def ds(name, values, dims, unit_names, units, chain=True):
        values = np.asarray(values, dtype=np.float32)
        if chain:
            values = values[None]
            dims = ("chain", "draw") + dims
        coords = {k: v for k, v in base.items() if (k in dims) or (isinstance(v, tuple) and v[0] in dims)}
        if chain:
            coords |= {"chain": [0], "draw": np.arange(values.shape[1])}
        da = xr.DataArray(values, dims=dims, coords=coords, name=name)
        return xr.Dataset({name: da}, attrs={"units": json.dumps(dict(zip(unit_names, units)))})

    x_units = list(loaded.state_units)
    y_units = list(getattr(loaded, "measurement_units", ()) or [""] * len(meas))
    groups = {
        "posterior": ds("x", x_scaler.inverse_transform(post["x"]), ("window", "time", "state"), states, x_units),
        "posterior_predictive": ds("y", y_scaler.inverse_transform(post["y"]), ("window", "time", "measurement"), meas, y_units),
        "observed_data": ds("y", windows.y, ("window", "time", "measurement"), meas, y_units, chain=False),
        "constant_data": ds("x_true", windows.x_true, ("window", "time", "state"), states, x_units, chain=False),
    }
    groups["constant_data"]["time_s"] = xr.DataArray(windows.time_s, dims=("window", "time"))
    if prior is not None:
        pw = prior["x"].shape[1]
        pbase = {"window": np.arange(pw), "time": np.arange(prior["x"].shape[2]), "state": states, "measurement": meas}
        for group, name, vals, dims, units in (
            ("prior", "x", x_scaler.inverse_transform(prior["x"]), ("window", "time", "state"), x_units),
            ("prior_predictive", "y", y_scaler.inverse_transform(prior["y"]), ("window", "time", "measurement"), y_units),
        ):
            coords = {k: v for k, v in pbase.items() if k in dims} | {"chain": [0], "draw": np.arange(vals.shape[0])}
            da = xr.DataArray(np.asarray(vals, np.float32)[None], dims=("chain", "draw") + dims, coords=coords, name=name)
            groups[group] = xr.Dataset({name: da}, attrs={"units": json.dumps(dict(zip(states if name == "x" else meas, units)))})
    idata = az.InferenceData(**groups)
    return idata


# ============================================================================ calibration
@dataclass
class StdRecalibration:
    """Post-hoc recalibration: one std scale factor per state group.

    Posterior samples are spread about their mean by ``factor_[group]``
    (x' = mean + k (x - mean)), which scales their std and every central interval
    by k. `fit` picks, per group, the smallest k at which the central `level`
    interval covers a share `level` of the labelled elements it is given:
    *source validation* windows, never target labels.
    """

    level: float = 0.9
    factors_: dict = field(default_factory=dict)
    gaussian_factors_: dict = field(default_factory=dict)
    fitted_on_: str = ""

    def fit(self, samples: np.ndarray, truth: np.ndarray, mask: np.ndarray, groups: dict, loc=None, scale=None, fitted_on: str = "") -> "StdRecalibration":
        """samples [S, ..., n_x], truth / mask [..., n_x]; optional mean-path Gaussian loc/scale [..., n_x]."""
        lo, hi = central_interval(samples, self.level)
        mean = samples.mean(0)
        truth = np.nan_to_num(np.asarray(truth, dtype=np.float64))
        with np.errstate(divide="ignore", invalid="ignore"):
            # the factor at which each element just enters the interval mean + k (q - mean)
            need = np.where(truth >= mean, (truth - mean) / np.maximum(hi - mean, 1e-12), (mean - truth) / np.maximum(mean - lo, 1e-12))
            if loc is not None:
                z = _normal_quantile((1 + self.level) / 2)
                need_g = np.abs(truth - loc) / (z * np.asarray(scale))
        for g, idx in groups.items():
            idx = list(idx)
            m = np.asarray(mask, dtype=bool)[..., idx]
            if not m.any():
                raise DataError(f"recalibration: no labelled element of state group {g!r} in the fitting windows")
            self.factors_[g] = float(np.quantile(need[..., idx][m], self.level))
            if loc is not None:
                self.gaussian_factors_[g] = float(np.quantile(need_g[..., idx][m], self.level))
        self.fitted_on_ = fitted_on
        return self

    def _check(self):
        if not self.factors_:
            raise DataError("this StdRecalibration is not fitted yet; call fit on source validation windows")

    def apply(self, samples: np.ndarray, groups: dict) -> np.ndarray:
        self._check()
        mean = samples.mean(0, keepdims=True)
        k = np.ones(samples.shape[-1])
        for g, idx in groups.items():
            k[list(idx)] = self.factors_[g]
        return mean + (samples - mean) * k

    def apply_scale(self, scale: np.ndarray, groups: dict) -> np.ndarray:
        """The mean-path Gaussian's std times its own per-group factor."""
        self._check()
        k = np.ones(scale.shape[-1])
        for g, idx in groups.items():
            k[list(idx)] = self.gaussian_factors_.get(g, 1.0)
        return scale * k

    def to_dict(self) -> dict:
        return {"level": self.level, "factors": self.factors_, "gaussian_factors": self.gaussian_factors_, "fitted_on": self.fitted_on_}


def source_validation_windows(dataset: RobotDataset, loaded, share: float | None = None):
    """Labelled *source* windows held out for recalibration: the validation block of the Train split.

    The same chronological block as training's early stopping (``validation_split``,
    the preset's `val_share`, or 0.1 when the preset has none: then these windows
    were also seen in training, and the returned flag `held_out` is False).
    """
    t = loaded.preset.train
    held_out = t.val_share > 0
    share = share if share is not None else (t.val_share if held_out else 0.1)
    w = build_windows(dataset, loaded.scenario, loaded.scalers, split="Train", length=t.seq_len, stride=t.stride, domains=("source",))
    _, val = validation_split(w, share=share)
    return val, held_out


def fit_recalibration(loaded, dataset: RobotDataset, num_samples: int = 100, seed: int = 0, level: float = 0.9) -> tuple[StdRecalibration, bool]:
    """Fit :class:`StdRecalibration` on the source validation windows (labelled *source* Train data only).

    Returns (the fitted recalibration, whether those windows were held out from training).
    """
    net = loaded.method.net
    x_scaler = loaded.scalers.x
    val, held_out = source_validation_windows(dataset, loaded)
    y = torch.as_tensor(val.y)
    vs = net.posterior_samples(y, num_samples, generator=torch.Generator().manual_seed(seed)).numpy()
    vm = net.posterior_mean(y)
    L = val.length
    # raw physical truth (a clipping scaler clips the windows' scaled x)
    truth_val = np.stack([dataset.get(val.configurations[c], "Train").x[s : s + L] for c, s in zip(val.config, val.start)])
    truth_val = np.where(val.mask, truth_val, np.nan)
    recal = StdRecalibration(level).fit(
        x_scaler.inverse_transform(vs), truth_val, val.mask, loaded.state_groups,
        loc=x_scaler.inverse_transform(vm["loc"].numpy()), scale=x_scaler.inverse_scale(vm["scale"].numpy()),
        fitted_on=f"{len(val)} source validation windows of the Train split ({'held out' if held_out else 'also used in training'})",
    )
    return recal, held_out


def score_samples(samples_phys, truth_phys, mask, groups, units) -> list[dict]:
    """Coverage (LEVELS), CRPS, Gaussian NLL (moment-matched) and RMSE of the sample mean, per state group."""
    mean, std = samples_phys.mean(0), np.maximum(samples_phys.std(0), 1e-9)
    rows = []
    for g, idx in groups.items():
        idx = list(idx)
        s, t, m = samples_phys[..., idx], truth_phys[..., idx], mask[..., idx]
        row = {"group": g, "unit": _unit(units, idx)}
        for lv in LEVELS:
            row[f"cover{int(lv * 100)}"] = coverage(s, t, lv, m)
        row["crps"] = crps(s, t, m)
        row["nll"] = gaussian_nll(mean[..., idx], std[..., idx], t, m)
        row["rmse"] = float(np.sqrt(_masked_mean((mean[..., idx] - np.nan_to_num(t)) ** 2, m)))
        rows.append(row)
    return rows


def score_gaussian(loc_phys, scale_phys, truth_phys, mask, groups, units) -> list[dict]:
    rows = []
    for g, idx in groups.items():
        idx = list(idx)
        mu, sd, t, m = loc_phys[..., idx], np.maximum(scale_phys[..., idx], 1e-9), truth_phys[..., idx], mask[..., idx]
        row = {"group": g, "unit": _unit(units, idx)}
        for lv in LEVELS:
            row[f"cover{int(lv * 100)}"] = gaussian_coverage(mu, sd, t, lv, m)
        row["crps"] = gaussian_crps(mu, sd, t, m)
        row["nll"] = gaussian_nll(mu, sd, t, m)
        row["rmse"] = float(np.sqrt(_masked_mean((mu - np.nan_to_num(t)) ** 2, m)))
        rows.append(row)
    return rows


def score_point(pred_phys, truth_phys, mask, groups, units) -> list[dict]:
    rows = []
    for g, idx in groups.items():
        idx = list(idx)
        err = pred_phys[..., idx] - np.nan_to_num(truth_phys[..., idx])
        m = mask[..., idx]
        row = {"group": g, "unit": _unit(units, idx)}
        row |= {f"cover{int(lv * 100)}": float("nan") for lv in LEVELS}
        row |= {"crps": _masked_mean(np.abs(err), m), "nll": float("nan"), "rmse": float(np.sqrt(_masked_mean(err**2, m)))}
        rows.append(row)
    return rows


def _unit(units, idx) -> str:
    u = {units[i] for i in idx}
    return u.pop() if len(u) == 1 else "mixed"


def reliability_curve(samples, truth, mask, levels=RELIABILITY_LEVELS) -> np.ndarray:
    """Empirical coverage of the central interval at each nominal level."""
    return np.array([coverage(samples, truth, lv, mask) for lv in levels])


UNCERTAINTY = {
    "": "posterior samples",
    " recalibrated": "posterior samples, recalibrated",
    " mean path": "encoder Gaussian",
    " mean path recalibrated": "encoder Gaussian, recalibrated",
}


@dataclass
class CalibrationResult:
    table: "object"  # pandas DataFrame
    recalibration: StdRecalibration
    reliability: dict  # (domain, variant, group) -> coverage per RELIABILITY_LEVELS
    series: dict  # configuration -> dict of physical arrays for figures
    held_out: bool
    stride: int
    whole: bool
    factor_needed: dict = field(default_factory=dict)  # diagnostic: {domain: {group: std factor for 90% coverage on Test}}


def calibration_table(
    loaded,
    dataset: RobotDataset,
    num_samples: int = 100,
    seed: int = 0,
    stride: int | None = None,
    whole: bool = False,
    baselines: dict | None = None,
    split: str = "Test",
) -> CalibrationResult:
    """Calibration of the state posterior on source and target `split` recordings, per state group.

    Rows: DSVB's posterior samples (``posterior_samples``), the same after
    :class:`StdRecalibration` fitted on source validation windows, the mean path
    with the encoder std (the streaming estimate), and each baseline in
    `baselines` ({label: Estimator}) as a point estimate without uncertainty.
    """
    import pandas as pd

    net = loaded.method.net
    y_scaler, x_scaler = loaded.scalers
    groups, units = loaded.state_groups, loaded.state_units
    t = loaded.preset.train
    stride = int(stride or t.eval_stride)
    recal, held_out = fit_recalibration(loaded, dataset, num_samples, seed + 1)
    pooled = {d: {k: [] for k in ("samples", "recal", "loc", "scale", "scale_recal", "truth", "mask")} for d in ("source", "target")}
    base_pooled = {lbl: {d: [] for d in ("source", "target")} for lbl in (baselines or {})}
    series = {}
    for domain, cfgs in (("source", loaded.scenario.source), ("target", loaded.scenario.target)):
        for i, cfg in enumerate(cfgs):
            rec = dataset.get(cfg, split)
            ys = y_scaler.transform(rec.y).astype(np.float32)
            post = series_posterior(net, ys, num_samples, t.seq_len, stride, whole, seed=seed + 100 + i + (50 if domain == "target" else 0))
            n = post["samples"].shape[1]
            s_phys = x_scaler.inverse_transform(post["samples"])
            p = pooled[domain]
            p["samples"].append(s_phys)
            p["recal"].append(recal.apply(s_phys, groups))
            p["loc"].append(x_scaler.inverse_transform(post["loc"]))
            sc = x_scaler.inverse_scale(post["scale"])
            p["scale"].append(sc)
            p["scale_recal"].append(recal.apply_scale(sc, groups))
            p["truth"].append(np.where(rec.mask[:n], rec.x[:n], np.nan))
            p["mask"].append(rec.mask[:n])
            series[cfg] = {"domain": domain, "time": rec.time[:n], "truth": p["truth"][-1], "samples": s_phys, "recal": p["recal"][-1],
                           "loc": p["loc"][-1], "scale": sc}
            for lbl, bm in (baselines or {}).items():
                from .evaluate import predict_series

                pred = x_scaler.inverse_transform(predict_series(bm.predict_scaled, ys, t.seq_len, stride, whole=whole))[:n]
                base_pooled[lbl][domain].append(pred)
                series[cfg][lbl] = pred
    rows, reliability, needed = [], {}, {}
    label = f"dsvb-{loaded.rnn}"
    for domain in ("source", "target"):
        p = {k: np.concatenate(v, axis=1 if k in ("samples", "recal") else 0) for k, v in pooled[domain].items()}
        # Diagnostic only (uses the Test labels, never applied): the factor that would give 90% coverage here.
        needed[domain] = StdRecalibration(0.9).fit(p["samples"], p["truth"], p["mask"], groups).factors_
        variants = [
            (label, "posterior samples", score_samples(p["samples"], p["truth"], p["mask"], groups, units)),
            (f"{label} recalibrated", "samples spread by the per-group factor fitted on source validation",
             score_samples(p["recal"], p["truth"], p["mask"], groups, units)),
            (f"{label} mean path", "encoder mean fed back, encoder std (streaming estimate)",
             score_gaussian(p["loc"], p["scale"], p["truth"], p["mask"], groups, units)),
            (f"{label} mean path recalibrated", "encoder std times its per-group factor",
             score_gaussian(p["loc"], p["scale_recal"], p["truth"], p["mask"], groups, units)),
        ]
        for lbl in base_pooled:
            pred = np.concatenate(base_pooled[lbl][domain])
            variants.append((lbl, "point estimate: no uncertainty (coverage and NLL undefined; CRPS = mean absolute error)",
                             score_point(pred, p["truth"], p["mask"], groups, units)))
        for method, note, grows in variants:
            kind = UNCERTAINTY.get(method.removeprefix(label), "none (point estimate)")
            for r in grows:
                rows.append({"method": method, "domain": domain, "uncertainty": kind, **r, "note": note})
        for g, idx in groups.items():
            idx = list(idx)
            for variant, key in (("samples", "samples"), ("recalibrated", "recal")):
                reliability[(domain, variant, g)] = reliability_curve(p[key][..., idx], p["truth"][..., idx], p["mask"][..., idx])
    table = pd.DataFrame(rows)
    return CalibrationResult(table, recal, reliability, series, held_out, stride, whole, needed)


def ppc_summary(idata, level: float = 0.9) -> "object":
    """Per measurement: share of observed values in the predictive `level` interval, p-values of mean, std, lag-1 autocorrelation.

    Per domain (source / target windows) and for all windows.
    """
    import pandas as pd

    y_rep = idata.posterior_predictive["y"].stack(sample=("chain", "draw")).transpose("sample", "window", "time", "measurement").values
    y_obs = idata.observed_data["y"].transpose("window", "time", "measurement").values
    dom = idata.observed_data["domain"].values.astype(str)
    meas = [str(m) for m in idata.observed_data["measurement"].values]
    rows = []
    for d in ("all", "source", "target"):
        sel = np.ones(len(dom), bool) if d == "all" else dom == d
        if not sel.any():
            continue
        share = predictive_interval_share(y_rep[:, sel], y_obs[sel], level)
        pv = ppc_pvalues(y_rep[:, sel], y_obs[sel])
        for j, m in enumerate(meas):
            rows.append({"windows": d, "measurement": m, f"in_{int(level * 100)}pct_interval": share[j],
                         **{f"p_{k}": float(v[j]) for k, v in pv.items()}})
    return pd.DataFrame(rows)


# ============================================================================ loading
def _markdown(frame, floatfmt=".3f") -> str:
    """A markdown table; floats with `floatfmt`, NaN (undefined, e.g. a point estimate's coverage) as n/a."""
    fmt = lambda v: (("n/a" if math.isnan(v) else f"{v:{floatfmt}}") if isinstance(v, float) else str(v))  # noqa: E731
    cols = list(frame.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---:" if frame[c].dtype.kind == "f" else ":---" for c in cols) + "|"]
    lines += ["| " + " | ".join(fmt(v) for v in row) + " |" for row in frame.itertuples(index=False)]
    return "\n".join(lines)


def find_model_dirs(checkpoint: Path) -> tuple[Path, dict[str, Path]]:
    """(the DSVB model folder, {label: baseline model folder}) for a run folder or a model folder."""
    checkpoint = Path(checkpoint)
    if not checkpoint.exists():
        raise FileNotFoundError(f"checkpoint {checkpoint} does not exist")
    if checkpoint.is_file():
        checkpoint = checkpoint.parent
    if (checkpoint / "model.pt").is_file():
        dsvb_dir, run_dir = checkpoint, checkpoint.parent
    else:
        found = sorted(p.parent for p in checkpoint.glob("dsvb-*/model.pt"))
        if not found:
            raise FileNotFoundError(f"{checkpoint} holds no model.pt and no dsvb-*/model.pt (give a run folder of `python -m dsvb_pyro.fit` or its dsvb-gru folder)")
        dsvb_dir, run_dir = found[0], checkpoint
    baselines = {p.parent.name: p.parent for p in sorted(run_dir.glob("*/model.pt")) if p.parent != dsvb_dir and not p.parent.name.startswith("dsvb")}
    return dsvb_dir, baselines


def run_config(model_dir: Path) -> dict:
    """The run's config.json beside `model_dir` ({} if there is none); DataError naming it if it is unreadable."""
    config = Path(model_dir).parent / "config.json"
    if not config.is_file():
        return {}
    try:
        d = json.loads(config.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise DataError(f"{config}: not readable JSON ({type(exc).__name__}: {exc})") from None
    if not isinstance(d, dict):
        raise DataError(f"{config}: holds a {type(d).__name__}, not the run's configuration")
    return d


def data_mismatch(dataset: RobotDataset, model_dir: Path) -> list[str]:
    """How `dataset` differs from the data the run was trained on, per the run's config.json (simulated data: version, seed, lengths, parameters)."""
    trained = run_config(model_dir).get("data_meta") or {}
    return provenance_differences(trained, dataset.meta)


def resolve_dataset(loaded, model_dir: Path, data: Path | None = None, progress: bool = False,
                    trust_pickle: bool | None = None) -> tuple[RobotDataset, str]:
    """The data a checkpoint was trained on: `data` if given, else the path in its meta.

    A relative path is looked up from the working directory, then from the run
    folder and its parents. Simulated PSF data that are absent are simulated
    again with the preset's parameters (``ensure_simulated``, deterministic).
    """
    from .data.io import load_dataset
    from .data.tidy import ColumnMapping

    cols = loaded.meta.get("columns")
    mapping = ColumnMapping.from_dict(cols) if cols else None
    if data is not None:
        ds = load_dataset(data, mapping, trust_pickle=trust_pickle)
        for problem in data_mismatch(ds, model_dir):
            print(f"warning: {data}: {problem}", file=sys.stderr)
        return ds, str(data)
    raw = loaded.meta.get("data")
    if not raw:
        raise DataError(f"the checkpoint in {model_dir} does not say which data it was trained on; pass --data PATH")
    p = Path(raw)
    candidates = [p] if p.is_absolute() else [p] + [parent / p for parent in Path(model_dir).resolve().parents]
    for c in candidates:
        if c.exists():
            ds = load_dataset(c, mapping, trust_pickle=trust_pickle)
            problems = data_mismatch(ds, model_dir)
            if problems:
                raise DataError(f"the data at {c} are not those the model was trained on ({'; '.join(problems)}); "
                                "pass --data PATH to use these (or other) data anyway")
            return ds, str(c)
    simulated = (run_config(model_dir).get("data_meta") or {}).get("source") == "simulator" or p.name.startswith("psf_sim")
    if simulated and mapping is None:
        from .data.simulator import ensure_simulated

        d = loaded.preset.data
        ds = ensure_simulated(p, seed=d.sim_seed, train_len=d.train_len, test_len=d.test_len, progress=progress)
        problems = data_mismatch(ds, model_dir)
        if problems:
            raise DataError(f"data {raw!r} not found, and simulating them again gives other data ({'; '.join(problems)}); "
                            "pass --data PATH")
        return ds, str(p)
    raise DataError(f"data {raw!r} named by the checkpoint not found (looked in the working directory and above {model_dir}); pass --data PATH")


# ============================================================================ the run
def run_ppc(
    checkpoint,
    out,
    data=None,
    num_samples: int = 100,
    windows: int = 8,
    seed: int = 0,
    stride: int | None = None,
    whole: bool = False,
    figures: bool = True,
    progress: bool = False,
    trust_pickle: bool | None = None,
) -> dict:
    """Everything the CLI writes: netCDF, PPC summary, calibration table, recalibration factors, figures.

    Returns a dict of paths and the tables (pandas).
    """
    from .estimator import Estimator

    if num_samples < 2:
        raise DataError(f"--samples must be >= 2, got {num_samples}")
    if windows < 1:
        raise DataError(f"--windows must be >= 1, got {windows}")
    if stride is not None and stride < 1:
        raise DataError(f"--stride must be >= 1, got {stride}")
    t0 = _time.perf_counter()
    dsvb_dir, baseline_dirs = find_model_dirs(Path(checkpoint))
    loaded = Estimator.load(dsvb_dir)
    if not loaded.has_posterior:
        raise DataError(f"{dsvb_dir} holds a {loaded.label!r} model; the predictive checks need a DSVB checkpoint")
    dataset, data_path = resolve_dataset(loaded, dsvb_dir, data, progress=progress, trust_pickle=trust_pickle)
    if tuple(dataset.state_names) != tuple(loaded.state_names) or tuple(dataset.measurement_names) != tuple(loaded.measurement_names):
        raise DataError(f"data {data_path} have states/measurements {dataset.state_names[:3]}.../{dataset.measurement_names}, "
                        f"the model {loaded.state_names[:3]}.../{loaded.measurement_names}")
    loaded.scenario.check_present(dataset)
    baselines = {}
    for lbl, d in baseline_dirs.items():
        try:
            baselines[lbl] = Estimator.load(d)
        except Exception as exc:  # a broken sibling should not stop the checks of the DSVB model
            print(f"warning: skipping baseline {d.name}: {' '.join(str(exc).split())}", file=sys.stderr)
    out = Path(out)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    net = loaded.method.net
    net.eval()

    from tqdm.auto import tqdm

    stages = ["posterior predictive", "prior predictive", "calibration"] + (["figures"] if figures else [])
    bar = tqdm(total=len(stages), desc="ppc", unit="stage", file=sys.stderr, disable=not progress, leave=False)

    def stage(i: int) -> None:
        if i:
            bar.update(1)
        if i < len(stages):
            bar.set_description(f"ppc: {stages[i]} ({num_samples} draws)")

    stage(0)
    win = ppc_windows(dataset, loaded, "Test", windows)
    post = posterior_predictive(net, win.y_scaled, num_samples, seed=seed)
    stage(1)
    prior = prior_predictive(net, num_samples, len(win.y), win.y.shape[1], seed=seed + 1)
    idata = to_inference_data(loaded, win, post, prior)
    idata.attrs.update({"checkpoint": str(dsvb_dir), "data": data_path, "seed": seed, "scenario": loaded.scenario.name,
                        "note": "physical units; observed y are the measurements as the model sees them (scaled, clipped to the source range where the scaler clips, mapped back)"})
    nc = out / "ppc.nc"
    idata.to_netcdf(str(nc))
    summary = ppc_summary(idata)
    summary.to_csv(out / "ppc_summary.csv", index=False)
    (out / "ppc_summary.md").write_text(_markdown(summary) + "\n")

    stage(2)
    cal = calibration_table(loaded, dataset, num_samples, seed, stride=stride, whole=whole, baselines=baselines)
    stage(3)
    cal.table.to_csv(out / "calibration.csv", index=False)
    scope = "whole sequences" if whole else f"windows of {loaded.preset.train.seq_len} at stride {cal.stride}, stitched"
    head = (f"Calibration of the state posterior on the Test split ({scope}; {num_samples} samples; seed {seed}); "
            f"checkpoint {dsvb_dir}; recalibration fitted on {cal.recalibration.fitted_on_}\n\n")
    (out / "calibration.md").write_text(head + _markdown(cal.table.drop(columns=["note"])) + "\n\nNotes:\n\n"
                                        + "\n".join(f"- {m}: {n}" for m, n in dict(zip(cal.table["method"], cal.table["note"])).items()) + "\n")
    write_json(out / "recalibration.json", cal.recalibration.to_dict())
    paths = {"netcdf": nc, "ppc_summary": out / "ppc_summary.csv", "calibration": out / "calibration.csv",
             "calibration_md": out / "calibration.md", "recalibration": out / "recalibration.json"}
    if figures:
        from . import plots

        plt = plots._ppc_pyplot()

        figs = {
            "ppc_kde": plots.plot_ppc_density(idata),
            "ppc_timeseries": plots.plot_ppc_timeseries(idata),
            "reliability": plots.plot_reliability(cal.reliability, RELIABILITY_LEVELS),
            "state_bands": plots.plot_state_bands(cal.series, loaded.state_names, loaded.state_units, loaded.state_groups),
        }
        for name, fig in figs.items():
            p = out / "figures" / f"{name}.png"
            fig.savefig(p, dpi=110, bbox_inches="tight")
            plt.close(fig)
            paths[name] = p
        stage(4)
    bar.close()
    write_json(out / "ppc.json", {
        "checkpoint": str(dsvb_dir), "data": data_path, "samples": num_samples, "windows_per_configuration": windows, "seed": seed,
        "stride": cal.stride, "whole": whole, "recalibration": cal.recalibration.to_dict(),
        "recalibration_held_out": cal.held_out,
        "diagnostic_factor_for_90pct_on_test": cal.factor_needed, "seconds": round(_time.perf_counter() - t0, 1),
        "files": {k: str(v) for k, v in paths.items()},
    })
    return {"paths": paths, "idata": idata, "summary": summary, "calibration": cal, "loaded": loaded}


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="python -m dsvb_pyro.ppc", description="Posterior predictive checks and calibration of a trained DSVB model.",
                                epilog=EPILOG)
    p.add_argument("--checkpoint", type=Path, required=True, help="a run folder of `python -m dsvb_pyro.fit` or its dsvb-gru/dsvb-lstm model folder")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--data", type=Path, help="data set (default: the one the checkpoint names; simulated PSF data are re-simulated if absent)")
    p.add_argument("--samples", type=int_range(2), default=100, help="posterior / predictive draws, >= 2 (default 100)")
    p.add_argument("--windows", type=positive_int, default=8, help="test windows per configuration in the netCDF (default 8)")
    p.add_argument("--stride", type=positive_int, help="stride of the calibration test windows (default: the preset's eval_stride)")
    p.add_argument("--whole", action="store_true", help="calibrate on whole test sequences instead of stitched windows")
    p.add_argument("--seed", type=seed_type, default=0, help="seed of the draws (default 0)")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_trust_option(p)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if "OMP_NUM_THREADS" not in os.environ:
        torch.set_num_threads(1)  # small recurrent steps: one thread is faster than two on a busy 2-core CPU
    return guarded(lambda: _main(args))


def _main(args) -> int:
    if args.out.exists() and not args.out.is_dir():
        raise DataError(f"--out {args.out}: is a file, not a folder")
    res = run_ppc(args.checkpoint, args.out, args.data, args.samples, args.windows, args.seed, args.stride, args.whole,
                  figures=not args.no_figures, progress=not args.no_progress, trust_pickle=True if args.trust_pickle else None)
    cal = res["calibration"]
    pd_opts = {"float_format": lambda v: f"{v:.3f}"}
    print(f"posterior predictive checks ({args.samples} draws) of {res['paths']['netcdf'].parent}:")
    print(res["summary"].to_string(index=False, **pd_opts))
    print()
    print(f"calibration on the Test split (recalibration fitted on {cal.recalibration.fitted_on_}; factors {json.dumps({k: round(v, 3) for k, v in cal.recalibration.factors_.items()})})")
    print("diagnostic (Test labels, not applied): std factor that would give 90% coverage: "
          + "; ".join(f"{d} {json.dumps({k: round(v, 2) for k, v in f.items()})}" for d, f in cal.factor_needed.items()))
    cols = ["method", "domain", "group", "unit", "cover50", "cover90", "cover95", "crps", "nll", "rmse", "uncertainty"]
    print(cal.table[cols].to_string(index=False, na_rep="n/a", **pd_opts))
    print()
    for k, v in res["paths"].items():
        print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
