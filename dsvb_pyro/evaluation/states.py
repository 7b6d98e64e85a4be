"""A fitted model's predicted states as a table: one row per sample, the posterior mean, std and intervals.

The columns follow the forecasting libraries' habit, with valid Python names: ``time``, ``trial``,
``configuration`` (and ``split`` where the data have one), then for each state ``<name>_mean``,
``<name>_std`` and, for each level L (percent), ``<name>_lo_L`` and ``<name>_hi_L``, in the state's
physical unit. The std is the model's calibrated one (``Estimator.std_scale``: 1 where the run was not
recalibrated), and the intervals are Gaussian, mean +- z * std. A point-estimate model (the GRU
baselines) gives ``<name>_mean`` alone.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from .scores import gaussian_coverage, interval_score, normal_quantile


def interval_columns(name: str, level: float) -> tuple[str, str]:
    tag = f"{level:g}".replace(".", "_")
    return f"{name}_lo_{tag}", f"{name}_hi_{tag}"


def states_frame(est, dataset, levels=(90.0,), nan: str = "error") -> pd.DataFrame:
    """The predicted states of every recording of `dataset` (:class:`RobotDataset`) by the fitted `est`."""
    have, want = tuple(dataset.measurement_names), tuple(est.measurement_names)
    if have != want:  # same width, other sensors: the model would run, and its states would mean nothing
        from ..data.schema import DataError

        raise DataError(
            f"the data's measurements ({', '.join(have)}) are not the model's ({', '.join(want)}): "
            "map the same sensors, in the same order (--columns)"
        )
    parts = []
    split_col = dataset.meta.get("split_from", "column") == "column" and len({s for _, s in dataset.recordings}) > 1
    scale = np.asarray(est.std_scale, dtype=np.float64)
    half = {level: est.interval_scale(level / 100.0) for level in levels} if est.has_posterior else {}
    for (cfg, split), rec in dataset.recordings.items():
        pred = est.predict(rec.y, full=True, nan=nan)
        cols = {
            "time": rec.time,
            "trial": dataset.meta.get("trials", {}).get(cfg, cfg),
            "configuration": dataset.meta.get("configurations_of", {}).get(cfg, cfg),
        }
        if split_col:
            cols["split"] = split
        for j, name in enumerate(est.state_names):
            cols[f"{name}_mean"] = pred.loc[:, j]
            if pred.scale is not None:
                cols[f"{name}_std"] = pred.scale[:, j] * scale[j]
                for level in levels:
                    # the conformal quantile where the model was calibrated at this level, else z std
                    lo, hi = interval_columns(name, level)
                    w = half[level][j] * pred.scale[:, j]
                    cols[lo], cols[hi] = pred.loc[:, j] - w, pred.loc[:, j] + w
        parts.append(pd.DataFrame(cols))
    return pd.concat(parts, ignore_index=True)


def scores_against_labels(frame: pd.DataFrame, dataset, est, levels=(90.0,)) -> dict:
    """Where `dataset` holds state labels: per state group, the RMSE (physical units) and the share of the
    labelled states inside each level's interval. {} where nothing is labelled."""
    truth = np.concatenate([rec.x for rec in dataset.recordings.values()])
    mask = np.concatenate([rec.mask for rec in dataset.recordings.values()])
    if not mask.any():
        return {}
    loc = frame[[f"{n}_mean" for n in est.state_names]].to_numpy()
    out = {}
    for g, idx in est.state_groups.items():
        idx = list(idx)
        m = mask[:, idx]
        if not m.any():
            continue
        err = (loc[:, idx] - np.where(m, truth[:, idx], 0.0))[m]
        units = {est.state_units[i] for i in idx}
        entry = {
            "rmse": float(np.sqrt(np.mean(err**2))),
            "unit": units.pop() if len(units) == 1 else "",
            "labelled": int(m.sum()),
        }
        if est.has_posterior:
            x = np.where(m, truth[:, idx], 0.0)
            for level in levels:
                cols = [interval_columns(est.state_names[i], level) for i in idx]
                lo = frame[[c for c, _ in cols]].to_numpy()
                hi = frame[[c for _, c in cols]].to_numpy()
                entry[f"coverage_{level:g}"] = float(((x >= lo) & (x <= hi))[m].mean())
                entry[f"width_{level:g}"] = float((hi - lo)[m].mean())
                entry[f"interval_score_{level:g}"] = float(interval_score(lo, hi, x, level / 100.0)[m].mean())
        out[g] = entry
    return out


def domain_coverage(est, data, level: float = 0.9, split: str = "Test") -> dict:
    """Share of the labelled states inside the `level` interval of `est`'s encoder Gaussian along the mean
    path (its std times ``est.std_scale``: the calibrated one where the model was calibrated), per domain of
    its scenario and state group: ``{"source": {"force": 0.93, ...}, ...}``."""
    out = {}
    k = est.interval_scale(level) / normal_quantile(0.5 + level / 2)
    for domain, cfgs in (("source", est.scenario.source), ("target", est.scenario.target)):
        parts = []
        for cfg in cfgs:
            rec = data.get(cfg, split)
            pred = est.predict(rec.y)
            n = len(pred.loc)
            parts.append((pred.loc, pred.scale * k, np.where(rec.mask[:n], rec.x[:n], 0.0), rec.mask[:n]))
        loc, scale, truth, mask = (np.concatenate(a) for a in zip(*parts))
        out[domain] = {
            g: gaussian_coverage(loc[:, list(idx)], scale[:, list(idx)], truth[:, list(idx)], level, mask[:, list(idx)])
            for g, idx in est.state_groups.items()
        }
    return out


def split_scores(est, dataset, configurations, split: str = "Test", levels=(50.0, 80.0, 90.0)) -> dict:
    """:func:`scores_against_labels` on the `split` recordings of `configurations` alone: per state group the
    RMSE, and for a model with a posterior the coverage, mean width and interval score of each level."""
    from ..data.schema import RobotDataset

    recs = {k: v for k, v in dataset.recordings.items() if k[0] in configurations and k[1] == split}
    if not recs:
        return {}
    sub = RobotDataset(
        recs,
        dataset.measurement_names,
        dataset.state_names,
        dataset.measurement_units,
        dataset.state_units,
        dataset.state_groups,
        dataset.meta,
    )
    return scores_against_labels(states_frame(est, sub, levels=levels), sub, est, levels)
