"""What is in a data set, before anything is trained: sampling, label coverage, ranges, overlap.

Plain pandas tables, one function each, for ``python -m dsvb_pyro.describe`` and notebooks:

* :func:`sampling_table`: per configuration and split, samples, duration, rate, regularity.
* :func:`coverage_table`: per state and configuration, the share of samples with a label.
* :func:`range_table`: per measurement and state, min and max in each configuration.
* :func:`outside_table`: for a scenario, the share of each target measurement and labelled
  state outside the source range, against what each scaling is fitted on.
* :func:`shifted_measurements`: the target measurements that look like the source's moved by a
  near-constant offset (an encoder a turn off, a re-zeroed sensor).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..config import SCALINGS
from .scenarios import Scenario
from .schema import SPLITS, DataError, RobotDataset
from .timing import sampling


def _recordings(dataset: RobotDataset, cfg: str):
    return [dataset.get(cfg, s) for s in SPLITS if dataset.has(cfg, s)]


def sampling_table(dataset: RobotDataset) -> pd.DataFrame:
    rows = []
    for (cfg, split), rec in dataset.recordings.items():
        s = sampling(rec)
        rows.append(
            {
                "configuration": cfg,
                "split": split,
                "samples": s.samples,
                "duration (s)": s.duration,
                "rate (Hz)": s.rate,
                "interval min..max (s)": f"{s.min_interval:.4g}..{s.max_interval:.4g}",
                "regular": "yes" if s.regular else f"no ({100 * s.irregular_share:.1f} % off)",
                "labelled": float(rec.mask.mean()) if rec.mask.size else float("nan"),
            }
        )
    return pd.DataFrame(rows)


def coverage_table(dataset: RobotDataset) -> pd.DataFrame:
    """Rows: states; columns: configurations; values: share of the configuration's samples labelled (both splits)."""
    out = {}
    for cfg in dataset.configurations:
        mask = np.concatenate([r.mask for r in _recordings(dataset, cfg)])
        out[cfg] = mask.mean(axis=0)
    return pd.DataFrame(out, index=pd.Index(dataset.state_names, name="state"))


def _with_unit(name: str, unit: str) -> str:
    return f"{name} [{unit}]" if unit else name


def range_table(dataset: RobotDataset) -> pd.DataFrame:
    """Rows: measurements then states (with units); columns: configurations; values ``min..max`` (both splits)."""
    rows, index = [], []
    kinds = (
        ("measurement", dataset.measurement_names, dataset.measurement_units, "y"),
        ("state", dataset.state_names, dataset.state_units, "x"),
    )
    for kind, names, units, attr in kinds:
        for j, (name, unit) in enumerate(zip(names, units)):
            row = {}
            for cfg in dataset.configurations:
                v = np.concatenate([getattr(r, attr)[:, j] for r in _recordings(dataset, cfg)])
                v = v[np.isfinite(v)]
                row[cfg] = f"{v.min():.4g}..{v.max():.4g}" if len(v) else "no label"
            rows.append(row)
            index.append((kind, _with_unit(name, unit)))
    return pd.DataFrame(rows, index=pd.MultiIndex.from_tuples(index, names=("kind", "name")))


def outside_table(dataset: RobotDataset, scenario: Scenario) -> pd.DataFrame:
    """Share of the target's values (Train and Test, labelled states only) outside the source Train range.

    One column per set of configurations a scaling is fitted on (all source
    configurations, or the first one only): the values that scaler would clip or
    extrapolate (``outside_share`` of the scaler itself). Rows: measurements then states.
    """
    from .scaling import fit_scalers

    def pooled(attr):
        return np.concatenate(
            [getattr(dataset.get(c, s), attr) for c in scenario.target for s in SPLITS if dataset.has(c, s)]
        )

    y, x, mask = pooled("y"), pooled("x"), pooled("mask")
    by_fit = {}  # configurations fitted on -> the scalings fitted on them
    for scaling, (_, fit_on, _) in SCALINGS.items():
        by_fit.setdefault(fit_on, []).append(scaling)
    cols = {}
    for fit_on, scalings in by_fit.items():
        src = scenario.source[:1] if fit_on == "first_source" else scenario.source
        label = f"outside {'+'.join(src)} Train (--scaling {', '.join(scalings)})"
        try:
            y_scaler, x_scaler = fit_scalers(dataset, scenario, scaling=scalings[0])
        except DataError:  # a state without a label there: that scaling cannot be fitted at all
            cols[label] = np.full(dataset.n_y + dataset.n_x, np.nan)
            continue
        cols[label] = np.concatenate([y_scaler.outside_share(y), x_scaler.outside_share(x, mask)])
    index = [("measurement", _with_unit(n, u)) for n, u in zip(dataset.measurement_names, dataset.measurement_units)]
    index += [("state", _with_unit(n, u)) for n, u in zip(dataset.state_names, dataset.state_units)]
    return pd.DataFrame(cols, index=pd.MultiIndex.from_tuples(index, names=("kind", "name")))


#: The quantiles (percent) whose differences between target and source say whether a measurement moved
#: as a whole; a shift counts where it is ``SHIFT_OVER_SPREAD`` times the spread of those differences and
#: larger than the source's middle half.
SHIFT_QUANTILES = (5, 25, 50, 75, 95)
SHIFT_OVER_SPREAD = 2.0


def shifted_measurements(dataset: RobotDataset, scenario: Scenario) -> list[dict]:
    """The target measurements whose values look like the source Train values moved by a near-constant offset.

    For each measurement, the 5, 25, 50, 75 and 95 % quantiles of the target's Train values minus the
    source Train's: where they all differ by about the same amount (their median at least
    ``SHIFT_OVER_SPREAD`` times their spread) and by more than the source's interquartile range, the
    measurement is listed with ``name``, ``unit``, ``offset`` (the median difference), ``low``/``high`` (the
    smallest and largest difference), ``iqr`` (the source's) and ``turns`` (the offset in whole turns of 2 pi
    where it is within 0.15 of one, else None: an angle counted a turn further).
    """
    out = []
    for j, (name, unit) in enumerate(zip(dataset.measurement_names, dataset.measurement_units)):
        src = np.concatenate([dataset.get(c, "Train").y[:, j] for c in scenario.source])
        tgt = np.concatenate([dataset.get(c, "Train").y[:, j] for c in scenario.target])
        src, tgt = src[np.isfinite(src)], tgt[np.isfinite(tgt)]
        if src.size < 2 or tgt.size < 2:
            continue
        d = np.percentile(tgt, SHIFT_QUANTILES) - np.percentile(src, SHIFT_QUANTILES)
        iqr = float(np.subtract(*np.percentile(src, (75, 25))))
        offset, spread = float(np.median(d)), float(d.max() - d.min())
        if abs(offset) > SHIFT_OVER_SPREAD * spread and abs(offset) > iqr:
            turns = offset / (2 * np.pi)
            whole = round(turns)
            out.append(
                {
                    "name": name,
                    "unit": unit,
                    "offset": offset,
                    "low": float(d.min()),
                    "high": float(d.max()),
                    "iqr": iqr,
                    "turns": int(whole) if whole != 0 and abs(turns - whole) <= 0.15 else None,
                }
            )
    return out
