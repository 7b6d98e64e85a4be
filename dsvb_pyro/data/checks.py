"""Values a robot cannot produce, refused where the data are read, each in one line naming the column,
the configuration and the row.

* :func:`check_plausible`: a value further from its column's median than ``1e6`` times the column's
  robust scale (1.4826 times its median absolute deviation, or its standard deviation where most values
  are equal), or beyond a user-set ``max_abs``: a unit slip, a sensor fault or a corrupt file, never a
  state to learn.
* :func:`near_constant`: the source columns whose standard deviation is below ``1e-6`` of their mean
  magnitude: standardising by it would blow the target's values up by a million or more.
  :func:`drop_columns` removes such measurement columns (``--drop-constant``).

* :func:`finite_measurements`: measurements handed to a model (``Estimator.predict``): a NaN is refused,
  or, with ``nan="ffill"``, takes the last finite value before it; never a silent NaN state.

(Infinite values and non-finite measurements are refused by the readers and ``schema.Recording``.)
"""

from __future__ import annotations

import numpy as np

from .schema import SPLITS, DataError, RobotDataset

PLAUSIBLE_SCALES = 1e6
CONSTANT_SHARE = 1e-6


def robust_scale(values: np.ndarray) -> float:
    """1.4826 * MAD of the finite `values`; their std where that is 0; 1 where they are all equal."""
    v = values[np.isfinite(values)]
    if v.size == 0:
        return 1.0
    mad = 1.4826 * float(np.median(np.abs(v - np.median(v))))
    if mad > 0:
        return mad
    sd = float(v.std())
    return sd if sd > 0 else max(abs(float(v[0])), 1.0)


def _columns(dataset: RobotDataset):
    """(kind, column index, name, array getter) of every measurement and state."""
    for j, name in enumerate(dataset.measurement_names):
        yield "measurement", j, name, lambda rec, j=j: rec.y[:, j]
    for j, name in enumerate(dataset.state_names):
        yield "state", j, name, lambda rec, j=j: np.where(rec.mask[:, j], rec.x[:, j], np.nan)


def check_plausible(dataset: RobotDataset, max_abs: float | None = None) -> None:
    """DataError for the first value of `dataset` beyond what a robot can produce (see the module docstring)."""
    for kind, _, name, get in _columns(dataset):
        parts = {key: get(rec) for key, rec in dataset.recordings.items()}
        pooled = np.concatenate(list(parts.values()))
        finite = pooled[np.isfinite(pooled)]
        if finite.size == 0:
            continue
        centre, scale = float(np.median(finite)), robust_scale(finite)
        for (cfg, split), v in parts.items():
            with np.errstate(invalid="ignore"):
                beyond = np.abs(v - centre) > PLAUSIBLE_SCALES * scale
                over = np.abs(v) > max_abs if max_abs is not None else np.zeros_like(beyond)
            bad = np.flatnonzero(beyond | over)
            if bad.size:
                i = int(bad[0])
                why = (
                    f"beyond --max-abs {max_abs:g}"
                    if over[i]
                    else f"{abs(v[i] - centre) / scale:.3g} times the column's robust scale ({scale:.3g}) from its "
                    f"median ({centre:.4g})"
                )
                raise DataError(
                    f"{kind} {name!r} holds {v[i]:.6g} in configuration {cfg!r} ({split}), sample {i}: {why}, "
                    f"not a value a robot produces ({bad.size} such values); check the units, or the file"
                )


def near_constant(dataset: RobotDataset, configurations) -> list[tuple[str, str, float, float]]:
    """(kind, name, std, mean magnitude) of each measurement and state whose Train values over `configurations`
    have a standard deviation below ``CONSTANT_SHARE`` of their mean magnitude (and above 0: an exactly
    constant column is scaled by 1, harmlessly)."""
    out = []
    for kind, _, name, get in _columns(dataset):
        parts = [get(dataset.get(c, s)) for c in configurations for s in SPLITS[:1] if dataset.has(c, s)]
        v = np.concatenate(parts) if parts else np.array([])
        v = v[np.isfinite(v)]
        if v.size < 2:
            continue
        sd, mag = float(v.std()), float(np.abs(v).mean())
        if 0 < sd < CONSTANT_SHARE * mag:
            out.append((kind, name, sd, mag))
    return out


def drop_columns(dataset: RobotDataset, measurements) -> RobotDataset:
    """`dataset` without the named measurement columns."""
    from dataclasses import replace

    drop = set(measurements)
    keep = [j for j, n in enumerate(dataset.measurement_names) if n not in drop]
    if not keep:
        raise DataError(f"no measurement left after dropping {sorted(drop)}")
    recs = {k: replace(r, y=r.y[:, keep]) for k, r in dataset.recordings.items()}
    meta = dict(dataset.meta, dropped_measurements=sorted(drop))
    return RobotDataset(
        recs,
        [dataset.measurement_names[j] for j in keep],
        dataset.state_names,
        [dataset.measurement_units[j] for j in keep],
        dataset.state_units,
        dataset.state_groups,
        meta,
    )


NAN_POLICIES = ("error", "ffill")


def plausible_for_model(y: np.ndarray, y_scaled: np.ndarray, names) -> None:
    """Refuse measurements that a model's scaler puts further than PLAUSIBLE_SCALES of its scales from its
    centre: the rule training applies to its own data, applied to what reaches a trained model (a unit
    slip, a sensor fault). A shifted but plausible range (an encoder a full turn off) passes."""
    far = np.abs(np.asarray(y_scaled, dtype=np.float64)) > PLAUSIBLE_SCALES
    if far.any():
        idx = tuple(int(i) for i in np.argwhere(far)[0])
        name = names[idx[-1]] if len(names) == y.shape[-1] else "?"
        raise DataError(
            f"measurement {name} = {float(np.asarray(y)[idx]):.4g} at index {list(idx)} is "
            f"{abs(float(np.asarray(y_scaled)[idx])):.3g} times the model's scale from its training centre (at most "
            f"{PLAUSIBLE_SCALES:g}): a unit slip or a sensor fault; check the units the model was trained in"
        )


def finite_measurements(y: np.ndarray, nan: str, names) -> np.ndarray:
    """`y` with no NaN: refused (``nan="error"``) or each NaN the last finite value before it along time."""
    if nan not in NAN_POLICIES:
        raise DataError(f"nan must be one of {', '.join(NAN_POLICIES)}, got {nan!r}")
    if np.isinf(y).any():
        idx = tuple(int(i) for i in np.argwhere(np.isinf(y))[0])
        raise DataError(f"measurements hold inf at index {list(idx)} ({names[idx[-1]]}); measurements must be finite")
    if not np.isnan(y).any():
        return y
    if nan == "error":
        idx = tuple(int(i) for i in np.argwhere(np.isnan(y))[0])
        raise DataError(
            f"measurements hold NaN at index {list(idx)} ({names[idx[-1]] if y.shape[-1] == len(names) else '?'}; "
            f"{int(np.isnan(y).any(axis=-1).sum())} samples in all): pass nan='ffill' to carry the last value forward"
        )
    import pandas as pd

    flat = y.reshape(-1, y.shape[-2], y.shape[-1]) if y.ndim == 3 else y[None]
    filled = np.stack([pd.DataFrame(w).ffill().bfill().to_numpy() for w in flat])
    if np.isnan(filled).any():
        raise DataError("a measurement holds no finite value at all: nothing to carry forward")
    return filled.reshape(y.shape)
