"""Calibration of DSVB's state posterior: recalibration, reliability curves, the calibration table.

* :class:`StdRecalibration`: one std scale factor per state group, fitted on
  *source validation* windows (:func:`fit_recalibration`) so that their 90%
  coverage is 90%; target labels are never used.
* :func:`reliability_curve`: empirical vs nominal coverage of central intervals.
* :func:`calibration_table`: coverage, CRPS, NLL and RMSE per state group on the
  source and target test recordings, for the posterior samples, the same
  recalibrated, the mean path with the encoder std, and point-estimate baselines
  (coverage and NLL undefined; CRPS the mean absolute error).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from ..data.schema import DataError, RobotDataset
from ..data.windows import build_windows, validation_split
from .predictive import net_device, series_posterior
from .scores import (
    GaussianForecast,
    PointForecast,
    SampleForecast,
    central_interval,
    coverage,
    normal_quantile,
    score_groups,
)

RELIABILITY_LEVELS = tuple(np.round(np.arange(0.05, 1.0, 0.05), 2)) + (0.99,)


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

    def fit(
        self,
        samples: np.ndarray,
        truth: np.ndarray,
        mask: np.ndarray,
        groups: dict,
        loc=None,
        scale=None,
        fitted_on: str = "",
    ) -> StdRecalibration:
        """samples [S, ..., n_x], truth / mask [..., n_x]; optional mean-path Gaussian loc/scale [..., n_x]."""
        lo, hi = central_interval(samples, self.level)
        mean = samples.mean(0)
        truth = np.nan_to_num(np.asarray(truth, dtype=np.float64))
        with np.errstate(divide="ignore", invalid="ignore"):
            # the factor at which each element just enters the interval mean + k (q - mean)
            need = np.where(
                truth >= mean,
                (truth - mean) / np.maximum(hi - mean, 1e-12),
                (mean - truth) / np.maximum(mean - lo, 1e-12),
            )
            if loc is not None:
                z = normal_quantile((1 + self.level) / 2)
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
        return {
            "level": self.level,
            "factors": self.factors_,
            "gaussian_factors": self.gaussian_factors_,
            "fitted_on": self.fitted_on_,
        }


def source_validation_windows(dataset: RobotDataset, loaded, share: float | None = None):
    """Labelled *source* windows held out for recalibration: the validation block of the Train split.

    The same chronological block as training's early stopping (``validation_split``,
    the preset's `val_share`, or 0.1 when the preset has none: then these windows
    were also seen in training, and the returned flag `held_out` is False).
    """
    t = loaded.preset.train
    held_out = t.val_share > 0
    share = share if share is not None else (t.val_share if held_out else 0.1)
    w = build_windows(
        dataset, loaded.scenario, loaded.scalers, split="Train", length=t.seq_len, stride=t.stride, domains=("source",)
    )
    _, val = validation_split(w, share=share)
    return val, held_out


def fit_recalibration(
    loaded, dataset: RobotDataset, num_samples: int = 100, seed: int = 0, level: float = 0.9
) -> tuple[StdRecalibration, bool]:
    """Fit :class:`StdRecalibration` on the source validation windows (labelled *source* Train data only).

    Returns (the fitted recalibration, whether those windows were held out from training).
    """
    net = loaded.net
    x_scaler = loaded.scalers.x
    val, held_out = source_validation_windows(dataset, loaded)
    dev = net_device(net)
    y = torch.as_tensor(val.y, device=dev)
    vs = net.posterior_samples(y, num_samples, generator=torch.Generator(device=dev).manual_seed(seed)).cpu().numpy()
    vm = {k: v.cpu() for k, v in net.posterior_mean(y).items()}
    L = val.length
    # raw physical truth (a clipping scaler clips the windows' scaled x)
    truth_val = np.stack(
        [dataset.get(val.configurations[c], "Train").x[s : s + L] for c, s in zip(val.config, val.start)]
    )
    truth_val = np.where(val.mask, truth_val, np.nan)
    recal = StdRecalibration(level).fit(
        x_scaler.inverse_transform(vs),
        truth_val,
        val.mask,
        loaded.state_groups,
        loc=x_scaler.inverse_transform(vm["loc"].numpy()),
        scale=x_scaler.inverse_scale(vm["scale"].numpy()),
        fitted_on=f"{len(val)} source validation windows of the Train split "
        f"({'held out' if held_out else 'also used in training'})",
    )
    return recal, held_out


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
    table: object  # pandas DataFrame
    recalibration: StdRecalibration
    reliability: dict  # (domain, variant, group) -> coverage per RELIABILITY_LEVELS
    series: dict  # configuration -> dict of physical arrays for figures
    held_out: bool
    stride: int
    whole: bool
    factor_needed: dict = field(
        default_factory=dict
    )  # diagnostic: {domain: {group: std factor for 90% coverage on Test}}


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

    net = loaded.net
    y_scaler, x_scaler = loaded.scalers
    groups, units = loaded.state_groups, loaded.state_units
    t = loaded.preset.train
    stride = int(stride or t.eval_stride)
    recal, held_out = fit_recalibration(loaded, dataset, num_samples, seed + 1)
    pooled = {
        d: {k: [] for k in ("samples", "recal", "loc", "scale", "scale_recal", "truth", "mask")}
        for d in ("source", "target")
    }
    base_pooled = {lbl: {d: [] for d in ("source", "target")} for lbl in (baselines or {})}
    series = {}
    for domain, cfgs in (("source", loaded.scenario.source), ("target", loaded.scenario.target)):
        for i, cfg in enumerate(cfgs):
            rec = dataset.get(cfg, split)
            ys = y_scaler.transform(rec.y).astype(np.float32)
            post = series_posterior(
                net, ys, num_samples, t.seq_len, stride, whole, seed=seed + 100 + i + (50 if domain == "target" else 0)
            )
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
            series[cfg] = {
                "domain": domain,
                "time": rec.time[:n],
                "truth": p["truth"][-1],
                "samples": s_phys,
                "recal": p["recal"][-1],
                "loc": p["loc"][-1],
                "scale": sc,
            }
            for lbl, bm in (baselines or {}).items():
                from .point import predict_series

                pred = x_scaler.inverse_transform(
                    predict_series(bm.predict_scaled, ys, t.seq_len, stride, whole=whole)
                )[:n]
                base_pooled[lbl][domain].append(pred)
                series[cfg][lbl] = pred
    rows, reliability, needed = [], {}, {}
    label = loaded.label
    for domain in ("source", "target"):
        p = {k: np.concatenate(v, axis=1 if k in ("samples", "recal") else 0) for k, v in pooled[domain].items()}
        # Diagnostic only (uses the Test labels, never applied): the factor that would give 90% coverage here.
        needed[domain] = StdRecalibration(0.9).fit(p["samples"], p["truth"], p["mask"], groups).factors_
        variants = [
            (
                label,
                "posterior samples",
                score_groups(SampleForecast(p["samples"]), p["truth"], p["mask"], groups, units),
            ),
            (
                f"{label} recalibrated",
                "samples spread by the per-group factor fitted on source validation",
                score_groups(SampleForecast(p["recal"]), p["truth"], p["mask"], groups, units),
            ),
            (
                f"{label} mean path",
                "encoder mean fed back, encoder std (streaming estimate)",
                score_groups(GaussianForecast(p["loc"], p["scale"]), p["truth"], p["mask"], groups, units),
            ),
            (
                f"{label} mean path recalibrated",
                "encoder std times its per-group factor",
                score_groups(GaussianForecast(p["loc"], p["scale_recal"]), p["truth"], p["mask"], groups, units),
            ),
        ]
        for lbl in base_pooled:
            pred = np.concatenate(base_pooled[lbl][domain])
            variants.append(
                (
                    lbl,
                    "point estimate: no uncertainty (coverage and NLL undefined; CRPS = mean absolute error)",
                    score_groups(PointForecast(pred), p["truth"], p["mask"], groups, units),
                )
            )
        for method, note, grows in variants:
            kind = UNCERTAINTY.get(method.removeprefix(label), "none (point estimate)")
            for r in grows:
                rows.append({"method": method, "domain": domain, "uncertainty": kind, **r, "note": note})
        for g, idx in groups.items():
            idx = list(idx)
            for variant, key in (("samples", "samples"), ("recalibrated", "recal")):
                reliability[(domain, variant, g)] = reliability_curve(
                    p[key][..., idx], p["truth"][..., idx], p["mask"][..., idx]
                )
    table = pd.DataFrame(rows)
    return CalibrationResult(table, recal, reliability, series, held_out, stride, whole, needed)
