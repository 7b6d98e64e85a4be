"""Scalers of measurements and states, fitted on source training data.

* :class:`MinMaxScaler`: scikit-learn's semantics (tested against it), NaN-ignoring fit.
* :class:`StandardScaler`: standardisation in the same affine form, ``X * scale_ + min_``.
* :func:`scaler_from_dict`: a fitted scaler back from its ``to_dict()`` (checkpoints, JSON).
* :class:`Scalers` / :func:`fit_scalers`: one scaler for measurements, one for states.
  By default standardisation fitted on all source ``Train`` data, never clipped
  (``scaling="standard"``); ``"minmax"`` is min-max on the same data;
  ``"paper"`` is the published convention: min-max on the ``Train`` split of
  the *first source configuration*, clipped to [0, 1].
* :func:`describe_scaling`: the phrase that names a scaling in tables and logs.
* :func:`scale_recording`: a whole recording scaled, unlabelled states filled.
* :func:`angle_wraps` / :func:`wrap_angles`: measurement angles brought to within half a turn of their
  centre on the source Train data before scaling (``wrap``), so that an encoder counted a turn further in
  another session reads as the same angle; the measurement scaler holds them, so every consumer of its
  ``transform`` (windows, ``predict``, ``stream``, the export) applies them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from ..config import SCALINGS
from .scenarios import get_scenario
from .schema import DataError, Recording, RobotDataset
from .units import parse_unit


def wrap_angles(X, centre, period) -> np.ndarray:
    """Each column with a period above 0 moved by whole periods to within half a period of its centre.

    Parameters
    ----------
    X : array [..., n]
        Values, one column per feature.
    centre, period : array [n]
        The centre and the period of each column (period 0: the column as it is).

    Returns
    -------
    array [..., n]
        ``X - period * round((X - centre) / period)`` where the period is above 0, ``X`` elsewhere.
    """
    X = np.asarray(X, dtype=np.float64)
    period = np.asarray(period, dtype=np.float64)
    on = period > 0
    if not on.any():
        return X
    safe = np.where(on, period, 1.0)
    return np.where(on, X - safe * np.round((X - centre) / safe), X)


def angle_wraps(dataset: RobotDataset, names, configurations) -> tuple[np.ndarray, np.ndarray]:
    """(centre, period) per measurement column: the columns `names` wrapped at one turn in their own unit (2 pi rad,
    360 deg; radians where no unit is declared) around their circular mean over the Train split of
    `configurations`, at the turn that moves the fewest of those values; period 0 for the others. A DataError
    names a column that is not a measurement, or whose unit is not an angle."""
    n_y = dataset.n_y
    centre, period = np.zeros(n_y), np.zeros(n_y)
    for name in names:
        if name not in dataset.measurement_names:
            where = "a state: only measurements are wrapped" if name in dataset.state_names else "not a column"
            raise DataError(f"wrap {name!r}: {where}; the measurements are {', '.join(dataset.measurement_names)}")
        j = dataset.measurement_names.index(name)
        unit = str(dataset.measurement_units[j]).strip()
        parsed = parse_unit(unit) if unit else ("angle", 1.0)
        if parsed is None or parsed[0] != "angle":
            raise DataError(
                f"wrap {name!r}: its unit {unit!r} is not an angle (rad, deg, mrad, ...); a wrap moves values by "
                "whole turns, which only an angle has"
            )
        values = np.concatenate([dataset.get(c, "Train").y[:, j] for c in configurations])
        period[j] = 2 * math.pi / parsed[1]
        centre[j] = _wrap_centre(values[np.isfinite(values)], period[j])
    return centre, period


def _wrap_centre(values: np.ndarray, period: float) -> float:
    """The centre of a wrap: the circular mean of `values` (one mode however many turns apart its sessions
    read), taken at the turn that moves the fewest of them (the nearest to zero turns on a tie)."""
    if not values.size:
        return 0.0
    phase = values * (2 * math.pi / period)
    mean = math.atan2(float(np.mean(np.sin(phase))), float(np.mean(np.cos(phase)))) * period / (2 * math.pi)
    median_turns = round((float(np.median(values)) - mean) / period)
    candidates = [mean + period * k for k in range(median_turns - 2, median_turns + 3)]
    moved = [int(np.count_nonzero(np.abs(values - c) > period / 2)) for c in candidates]
    best = min(range(len(candidates)), key=lambda i: (moved[i], abs(candidates[i])))
    return float(candidates[best])


class MinMaxScaler:
    """Min-max scaling with scikit-learn's semantics: ``X * scale_ + min_``.

    ``scale_ = (hi - lo) / (data_max_ - data_min_)`` with constant features
    (range below 10 eps) given range 1 as in scikit-learn; NaNs are ignored in
    ``fit`` and passed through by ``transform``; ``clip=True`` clips transformed
    values to ``feature_range``. Works on arrays ``[..., n_features]``.
    """

    def __init__(self, feature_range=(0.0, 1.0), clip: bool = False):
        self.feature_range = tuple(float(v) for v in feature_range)
        self.clip = bool(clip)

    def fit(self, X, names: Sequence[str] | None = None) -> MinMaxScaler:
        lo, hi = self.feature_range
        if not lo < hi:
            raise DataError(f"feature_range minimum must be below its maximum; got {self.feature_range}")
        X = np.asarray(X, dtype=np.float64)
        X = X.reshape(-1, X.shape[-1]) if X.ndim != 2 else X
        empty = ~np.any(np.isfinite(X), axis=0)
        if empty.any():
            which = [names[j] if names is not None else j for j in np.flatnonzero(empty)]
            raise DataError(f"cannot fit the scaler: no finite value for features {which}")
        self.n_features_in_ = X.shape[1]
        self.data_min_ = np.nanmin(X, axis=0)
        self.data_max_ = np.nanmax(X, axis=0)
        self.data_range_ = self.data_max_ - self.data_min_
        rng = np.where(self.data_range_ < 10 * np.finfo(np.float64).eps, 1.0, self.data_range_)
        self.scale_ = (hi - lo) / rng
        self.min_ = lo - self.data_min_ * self.scale_
        return self

    def _check(self, X):
        if not hasattr(self, "scale_"):
            raise DataError("this MinMaxScaler is not fitted yet; call fit first")
        X = np.asarray(X)
        if X.shape[-1] != self.n_features_in_:
            raise DataError(f"scaler fitted on {self.n_features_in_} features, got an array of shape {X.shape}")
        dtype = X.dtype if np.issubdtype(X.dtype, np.floating) else np.float64
        return X.astype(np.float64, copy=False), dtype

    #: Per feature, the centre and period of :func:`wrap_angles` applied before scaling (period 0: none).
    wrap_centre_: np.ndarray | None = None
    wrap_period_: np.ndarray | None = None

    def set_wrap(self, centre, period) -> MinMaxScaler:
        """Wrap the features of a period above 0 around `centre` before every :meth:`transform`."""
        period = np.asarray(period, dtype=np.float64)
        if period.any():
            self.wrap_centre_, self.wrap_period_ = np.asarray(centre, dtype=np.float64), period
        return self

    def wrapped(self, X) -> np.ndarray:
        """`X` with the scaler's wraps applied (the values :meth:`transform` scales; `X` where none)."""
        if self.wrap_period_ is None:
            return X
        return wrap_angles(X, self.wrap_centre_, self.wrap_period_)

    def _wrap_dict(self) -> dict:
        if self.wrap_period_ is None:
            return {}
        return {"wrap_centre": self.wrap_centre_.tolist(), "wrap_period": self.wrap_period_.tolist()}

    def _restore_wrap(self, d: dict):
        if "wrap_period" in d:
            self.set_wrap(d["wrap_centre"], d["wrap_period"])
        return self

    def transform(self, X) -> np.ndarray:
        X, dtype = self._check(X)
        out = self.wrapped(X) * self.scale_ + self.min_
        if self.clip:
            out = np.clip(out, *self.feature_range)
        return out.astype(dtype, copy=False)

    def fit_transform(self, X) -> np.ndarray:
        return self.fit(X).transform(X)

    def inverse_transform(self, X) -> np.ndarray:
        X, dtype = self._check(X)
        return ((X - self.min_) / self.scale_).astype(dtype, copy=False)

    def inverse_scale(self, X) -> np.ndarray:
        """Scale a difference or standard deviation (no offset) back to data units."""
        X, dtype = self._check(X)
        return (X / self.scale_).astype(dtype, copy=False)

    def outside_share(self, X, mask=None) -> np.ndarray:
        """Per feature, the share of values (finite, and where ``mask`` is True) outside the fitted range.

        These are the values that ``clip=True`` clips, and that an unclipped scaler maps
        outside ``feature_range`` (extrapolation). NaN for a feature with no value.
        """
        X, _ = self._check(X)
        X = self.wrapped(X.reshape(-1, X.shape[-1]))
        ok = np.isfinite(X) if mask is None else (np.asarray(mask, bool).reshape(X.shape) & np.isfinite(X))
        tol = 1e-9 * np.maximum(np.abs(self.data_range_), 1.0)
        out = (X < self.data_min_ - tol) | (X > self.data_max_ + tol)
        n = ok.sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(n > 0, (out & ok).sum(axis=0) / n, np.nan)

    def to_dict(self) -> dict:
        """Plain lists, for JSON or a checkpoint; :meth:`from_dict` restores the fitted scaler."""
        d = {"feature_range": list(self.feature_range), "clip": self.clip}
        if hasattr(self, "scale_"):
            d.update({"data_min": self.data_min_.tolist(), "data_max": self.data_max_.tolist(), **self._wrap_dict()})
        return d

    @classmethod
    def from_dict(cls, d: dict) -> MinMaxScaler:
        s = cls(d["feature_range"], d["clip"])
        if "data_min" in d:
            s.fit(np.stack([np.asarray(d["data_min"], float), np.asarray(d["data_max"], float)]))
        return s._restore_wrap(d)

    def __repr__(self):
        return f"MinMaxScaler(feature_range={self.feature_range}, clip={self.clip})"


class StandardScaler(MinMaxScaler):
    """Standardisation, scikit-learn's semantics: ``(X - mean_) / scale``, as ``X * scale_ + min_``.

    The same affine form as :class:`MinMaxScaler` (so every consumer of ``scale_`` and
    ``min_`` works with either); constant features get scale 1; NaNs are ignored in
    ``fit``. It never clips; the fitted range (``data_min_``, ``data_max_``) is kept
    for :meth:`outside_share`.
    """

    def __init__(self):
        super().__init__(feature_range=(0.0, 1.0), clip=False)

    def fit(self, X, names: Sequence[str] | None = None) -> StandardScaler:
        super().fit(X, names)  # checks, the fitted range, n_features_in_
        X = np.asarray(X, dtype=np.float64)
        X = X.reshape(-1, X.shape[-1]) if X.ndim != 2 else X
        self.mean_ = np.nanmean(X, axis=0)
        self.std_ = np.nanstd(X, axis=0)
        std = np.where(self.std_ < 10 * np.finfo(np.float64).eps, 1.0, self.std_)
        self.scale_ = 1.0 / std
        self.min_ = -self.mean_ * self.scale_
        return self

    def to_dict(self) -> dict:
        d = {"kind": "standard"}
        if hasattr(self, "scale_"):
            d.update(
                {
                    "mean": self.mean_.tolist(),
                    "std": self.std_.tolist(),
                    "data_min": self.data_min_.tolist(),
                    "data_max": self.data_max_.tolist(),
                    **self._wrap_dict(),
                }
            )
        return d

    @classmethod
    def from_dict(cls, d: dict) -> StandardScaler:
        s = cls()
        if "mean" in d:
            lo, hi = np.asarray(d["data_min"], float), np.asarray(d["data_max"], float)
            MinMaxScaler.fit(s, np.stack([lo, hi]))
            s.mean_, s.std_ = np.asarray(d["mean"], float), np.asarray(d["std"], float)
            s.scale_ = 1.0 / np.where(s.std_ < 10 * np.finfo(np.float64).eps, 1.0, s.std_)
            s.min_ = -s.mean_ * s.scale_
        return s._restore_wrap(d)

    def __repr__(self):
        return "StandardScaler()"


def scaler_from_dict(d: dict) -> MinMaxScaler:
    """The fitted scaler a ``to_dict()`` describes (min-max or standard)."""
    return (StandardScaler if d.get("kind") == "standard" else MinMaxScaler).from_dict(d)


class Scalers(NamedTuple):
    """``(y, x)``: the measurement scaler and the state scaler."""

    y: MinMaxScaler
    x: MinMaxScaler


def fit_scalers(dataset: RobotDataset, scenario, scaling: str = "standard", wrap=()) -> Scalers:
    """Fit ``(y_scaler, x_scaler)`` on the source ``Train`` data of a scenario.

    ``scaling="standard"`` (the default): standardisation on all source
    configurations pooled; ``"minmax"``: min-max on all of them, not clipped;
    ``"paper"``: min-max on the first source configuration only, clipped to
    [0, 1] (the paper's published code). Without clipping, a value outside the
    fitted range is seen, and scored, as it is. State values without a label
    (NaN) are ignored.
    """
    if scaling not in SCALINGS:
        raise DataError(f"scaling must be one of {', '.join(SCALINGS)}; got {scaling!r}")
    kind, fit_on, clip = SCALINGS[scaling]
    scenario = get_scenario(scenario)
    configs = scenario.source[:1] if fit_on == "first_source" else scenario.source
    scenario.check_present(dataset, splits=("Train",), domains=("source",))
    recs = [dataset.get(c, "Train") for c in configs]
    y = np.concatenate([r.y for r in recs])
    x = np.concatenate([r.x for r in recs])
    new = StandardScaler if kind == "standard" else (lambda: MinMaxScaler(clip=clip))
    try:
        x_scaler = new().fit(x, names=dataset.state_names)
    except DataError as exc:
        hint = (
            " (try --scaling standard, which pools all source configurations)"
            if fit_on == "first_source" and len(scenario.source) > 1
            else ""
        )
        raise DataError(f"Train split of {list(configs)}: {exc}: these states have no label{hint}") from None
    centre, period = angle_wraps(dataset, wrap, configs)
    y_scaler = new().fit(wrap_angles(y, centre, period), names=dataset.measurement_names).set_wrap(centre, period)
    return Scalers(y_scaler, x_scaler)


def wrap_lines(dataset: RobotDataset, scenario, y_scaler) -> list[str]:
    """One line per wrapped measurement: its centre and half-turn, and the share of the source's and the
    target's values (Train and Test) that the wrap moves by whole turns."""
    if y_scaler.wrap_period_ is None:
        return []
    scenario = get_scenario(scenario)

    def moved(configs, j):
        values = np.concatenate(
            [dataset.get(c, split).y[:, j] for c in configs for split in ("Train", "Test") if dataset.has(c, split)]
        )
        values = values[np.isfinite(values)]
        shift = np.abs(wrap_angles(values, y_scaler.wrap_centre_[j], y_scaler.wrap_period_[j]) - values)
        return float(np.mean(shift > 1e-9 * y_scaler.wrap_period_[j])) if values.size else float("nan")

    lines = []
    for j in np.flatnonzero(y_scaler.wrap_period_ > 0):
        unit = str(dataset.measurement_units[j]).strip() or "rad"
        lines.append(
            f"wrap: {dataset.measurement_names[j]} to within {y_scaler.wrap_period_[j] / 2:.4g} {unit} of "
            f"{y_scaler.wrap_centre_[j]:.4g} {unit} (its source Train circular mean): moves "
            f"{moved(scenario.source, j):.0%} of the source's values and {moved(scenario.target, j):.0%} of the "
            "target's by whole turns"
        )
    return lines


def describe_scaling(scaling: str, scenario) -> str:
    """One phrase naming the scaler, for tables and logs: what it was fitted on and whether it clips."""
    scenario = get_scenario(scenario)
    kind, fit_on, clip = SCALINGS[scaling]
    on = (
        f"{scenario.source[0]} Train"
        if fit_on == "first_source"
        else f"all source Train data ({'+'.join(scenario.source)})"
    )
    what = "standardised (mean 0, std 1)" if kind == "standard" else "min-max"
    return f"{what} on {on}, {'clipped to [0, 1]' if clip else 'not clipped'} (--scaling {scaling})"


def scale_recording(rec: Recording, scalers, fill: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Whole-sequence scaling: ``(y [T, n_y] float32, x [T, n_x] float32, mask [T, n_x] bool)``.

    Unlabelled state values are set to ``fill`` (0, as in windows; pass ``np.nan`` to keep them NaN).
    """
    y_scaler, x_scaler = scalers
    y = y_scaler.transform(rec.y).astype(np.float32)
    x = x_scaler.transform(rec.x)
    x = np.where(rec.mask, x, fill).astype(np.float32)
    return y, x, rec.mask.copy()
