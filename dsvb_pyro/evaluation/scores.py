"""Metrics of probabilistic predictions, as pure functions over numpy arrays.

Arrays of draws have the sample axis *first* ([S, ...]); truth and masks have
the remaining shape. Where a mask is given, only its True elements count, and
NaN truth (no label) is replaced by 0 before the arithmetic so that it never
leaks into a masked-out element's neighbours.

:func:`score_groups` is the one loop that turns a forecast (draws, a Gaussian
or a point estimate) into per-state-group rows of coverage, CRPS, NLL and RMSE.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from pyro.ops.stats import crps_empirical
from scipy.stats import norm

LEVELS = (0.5, 0.9, 0.95)  # central intervals reported in the calibration table
MIN_STD = 1e-9  # floor of predictive stds: a collapsed predictive would give an infinite NLL


# ============================================================================ building blocks
def central_interval(samples: np.ndarray, level: float) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of the central `level` interval of `samples` [S, ...] (empirical quantiles over axis 0)."""
    if not 0.0 < level < 1.0:
        raise ValueError(f"interval level must be in (0, 1), got {level}")
    lo, hi = np.quantile(np.asarray(samples), [(1 - level) / 2, (1 + level) / 2], axis=0)
    return lo, hi


def masked_mean(values: np.ndarray, mask: np.ndarray | None) -> float:
    """Mean of `values` where `mask` (all of them without a mask); NaN when nothing is selected."""
    values = np.asarray(values, dtype=np.float64)
    if mask is None:
        return float(values.mean()) if values.size else float("nan")
    mask = np.broadcast_to(np.asarray(mask, dtype=bool), values.shape)
    return float(values[mask].mean()) if mask.any() else float("nan")


def normal_quantile(p: float) -> float:
    """The standard normal quantile z_p."""
    return float(norm.ppf(p))


def _filled(truth) -> np.ndarray:
    return np.nan_to_num(np.asarray(truth, dtype=np.float64))


# ============================================================================ metrics
def coverage(samples: np.ndarray, truth: np.ndarray, level: float = 0.9, mask: np.ndarray | None = None) -> float:
    """Share of `truth` [...] inside the central `level` interval of `samples` [S, ...] (where `mask`)."""
    lo, hi = central_interval(samples, level)
    truth = np.asarray(truth)
    return masked_mean((truth >= lo) & (truth <= hi), mask)


def gaussian_coverage(mean, std, truth, level: float = 0.9, mask=None) -> float:
    """Share of `truth` inside mean +- z_level * std of a Gaussian."""
    z = normal_quantile((1 + level) / 2)
    return masked_mean(np.abs(np.asarray(truth) - mean) <= z * np.asarray(std), mask)


def interval_score(lo, hi, truth, level: float = 0.9) -> np.ndarray:
    """The interval (Winkler) score of the central `level` interval [lo, hi] per element: its width plus
    2 / (1 - level) times the distance by which `truth` falls outside it (Gneiting and Raftery, 2007, eq. 43).
    Lower is better; in the units of `truth`."""
    lo, hi, x = (np.asarray(a, dtype=np.float64) for a in (lo, hi, truth))
    alpha = 1.0 - level
    return (hi - lo) + (2.0 / alpha) * (np.maximum(lo - x, 0.0) + np.maximum(x - hi, 0.0))


def crps(samples: np.ndarray, truth: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Mean CRPS of an empirical predictive `samples` [S, ...] against `truth` [...]
    (``pyro.ops.stats.crps_empirical``).

    In the units of `truth`; for a single sample it is the absolute error.
    """
    s = torch.as_tensor(np.asarray(samples, dtype=np.float64))
    return masked_mean(crps_empirical(s, torch.as_tensor(_filled(truth))).numpy(), mask)


def gaussian_crps(mean, std, truth, mask=None) -> float:
    """Closed-form CRPS of N(mean, std) (Gneiting & Raftery 2007, eq. 21), with scipy's normal pdf and cdf."""
    std = np.asarray(std, dtype=np.float64)
    z = (_filled(truth) - mean) / std
    return masked_mean(std * (z * (2 * norm.cdf(z) - 1) + 2 * norm.pdf(z) - 1 / np.sqrt(np.pi)), mask)


def gaussian_nll(mean, std, truth, mask=None) -> float:
    """Mean negative log density of `truth` under N(mean, std), per element (nats, in the units of truth)."""
    return masked_mean(-norm.logpdf(_filled(truth), loc=mean, scale=np.asarray(std, dtype=np.float64)), mask)


def rmse(pred, truth, mask=None) -> float:
    """Root mean squared error of a point prediction."""
    return float(np.sqrt(masked_mean((np.asarray(pred) - _filled(truth)) ** 2, mask)))


def predictive_interval_share(y_rep: np.ndarray, y_obs: np.ndarray, level: float = 0.9) -> np.ndarray:
    """Per measurement, the share of observed values inside the central `level` predictive interval: [n_y]."""
    lo, hi = central_interval(y_rep, level)
    inside = (y_obs >= lo) & (y_obs <= hi)
    return inside.reshape(-1, inside.shape[-1]).mean(0)


# ============================================================================ posterior predictive test statistics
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
    """Posterior predictive p-values P(T(y_rep) >= T(y_obs)) per measurement, for each statistic of
    :func:`ppc_statistics`.

    y_rep [S, W, T, n_y] replicated draws, y_obs [W, T, n_y]. Values near 0 or 1 flag a misfit.
    Ties count one half, so a statistic that the replicates reproduce exactly gives 0.5.
    """
    rep, obs = ppc_statistics(y_rep), ppc_statistics(y_obs)
    return {k: (rep[k] > obs[k]).mean(0) + 0.5 * (rep[k] == obs[k]).mean(0) for k in rep}


# ============================================================================ forecasts and the per-group loop
@dataclass(frozen=True)
class SampleForecast:
    """Draws [S, ..., n_x]: empirical coverage and CRPS; NLL of the moment-matched Gaussian; RMSE of the sample mean."""

    samples: np.ndarray

    def select(self, idx) -> SampleForecast:
        return SampleForecast(self.samples[..., idx])

    def coverage(self, truth, level, mask):
        return coverage(self.samples, truth, level, mask)

    def crps(self, truth, mask):
        return crps(self.samples, truth, mask)

    def nll(self, truth, mask):
        return gaussian_nll(self.samples.mean(0), np.maximum(self.samples.std(0), MIN_STD), truth, mask)

    def point(self):
        return self.samples.mean(0)


@dataclass(frozen=True)
class GaussianForecast:
    """N(loc, scale) per element [..., n_x]: closed-form coverage, CRPS and NLL; RMSE of loc."""

    loc: np.ndarray
    scale: np.ndarray

    def select(self, idx) -> GaussianForecast:
        return GaussianForecast(self.loc[..., idx], self.scale[..., idx])

    def _sd(self):
        return np.maximum(self.scale, MIN_STD)

    def coverage(self, truth, level, mask):
        return gaussian_coverage(self.loc, self._sd(), truth, level, mask)

    def crps(self, truth, mask):
        return gaussian_crps(self.loc, self._sd(), truth, mask)

    def nll(self, truth, mask):
        return gaussian_nll(self.loc, self._sd(), truth, mask)

    def point(self):
        return self.loc


@dataclass(frozen=True)
class PointForecast:
    """A point estimate [..., n_x]: no uncertainty, so coverage and NLL are undefined (NaN); its CRPS is the mean
    absolute error."""

    pred: np.ndarray

    def select(self, idx) -> PointForecast:
        return PointForecast(self.pred[..., idx])

    def coverage(self, truth, level, mask):
        return float("nan")

    def crps(self, truth, mask):
        return masked_mean(np.abs(self.pred - _filled(truth)), mask)

    def nll(self, truth, mask):
        return float("nan")

    def point(self):
        return self.pred


def unit_of(units, idx) -> str:
    """The unit shared by the states `idx`, or "mixed"."""
    u = {units[i] for i in idx}
    return u.pop() if len(u) == 1 else "mixed"


def score_groups(forecast, truth, mask, groups: dict, units) -> list[dict]:
    """Per state group: coverage at :data:`LEVELS`, CRPS, NLL and RMSE of `forecast` against `truth` where `mask`.

    `forecast` is a :class:`SampleForecast`, :class:`GaussianForecast` or :class:`PointForecast`
    (physical units, last axis the states); `groups` {name: state indices}, `units` per state.
    """
    rows = []
    for g, idx in groups.items():
        idx = list(idx)
        f, t, m = forecast.select(idx), truth[..., idx], mask[..., idx]
        row = {"group": g, "unit": unit_of(units, idx)}
        row |= {f"cover{int(lv * 100)}": f.coverage(t, lv, m) for lv in LEVELS}
        row |= {"crps": f.crps(t, m), "nll": f.nll(t, m), "rmse": rmse(f.point(), t, m)}
        rows.append(row)
    return rows
