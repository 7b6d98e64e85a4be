"""Scaling, windows, domain-mixed batches and stitching, as in the paper's public code.

* :class:`MinMaxScaler`: scikit-learn's semantics (tested against it), NaN-ignoring fit.
* :class:`StandardScaler`: standardisation in the same affine form.
* :func:`fit_scalers`: one scaler for measurements, one for states. By default
  standardisation fitted on all source ``Train`` data, never clipped
  (``scaling="standard"``); ``"minmax"`` is min-max on the same data;
  ``"paper"`` is the published convention: min-max on the ``Train`` split of
  the *first source configuration*, clipped to [0, 1].
* :func:`make_windows` / :func:`build_windows`: windows ``[W, L, d]`` (length 100,
  stride 1 by default) of every configuration of a scenario.
* :class:`WindowSet`: the windows plus per-window domain label
  (**1.0 = source, 0.0 = target**), configuration index and start sample.
  States are scaled, NaN (no label) replaced by 0, and ``mask`` says which
  elements are labelled. Target windows carry no labels (mask all False, x 0)
  unless ``label_target=True`` (the oracle baseline, or evaluation on Test).
* :func:`validation_split`: a held-out chronological *source* block for early stopping.
* :class:`WindowDataset`, :class:`DomainMixBatchSampler`: torch glue.
* :func:`stitch_windows`: predictions of overlapping windows back to one series.

Shapes are ``[window, time, dim]`` throughout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np
import torch
from numpy.lib.stride_tricks import sliding_window_view

from ..config import SCALINGS
from .scenarios import get_scenario
from .schema import DataError, Recording, RobotDataset

SOURCE, TARGET = 1.0, 0.0  # domain labels


# ---------------------------------------------------------------------------------------------- scaling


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

    def fit(self, X, names: Sequence[str] | None = None) -> "MinMaxScaler":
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

    def transform(self, X) -> np.ndarray:
        X, dtype = self._check(X)
        out = X * self.scale_ + self.min_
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
        X = X.reshape(-1, X.shape[-1])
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
            d.update({"data_min": self.data_min_.tolist(), "data_max": self.data_max_.tolist()})
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "MinMaxScaler":
        s = cls(d["feature_range"], d["clip"])
        if "data_min" in d:
            s.fit(np.stack([np.asarray(d["data_min"], float), np.asarray(d["data_max"], float)]))
        return s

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

    def fit(self, X, names: Sequence[str] | None = None) -> "StandardScaler":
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
            d.update({"mean": self.mean_.tolist(), "std": self.std_.tolist(),
                      "data_min": self.data_min_.tolist(), "data_max": self.data_max_.tolist()})
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "StandardScaler":
        s = cls()
        if "mean" in d:
            lo, hi = np.asarray(d["data_min"], float), np.asarray(d["data_max"], float)
            MinMaxScaler.fit(s, np.stack([lo, hi]))
            s.mean_, s.std_ = np.asarray(d["mean"], float), np.asarray(d["std"], float)
            s.scale_ = 1.0 / np.where(s.std_ < 10 * np.finfo(np.float64).eps, 1.0, s.std_)
            s.min_ = -s.mean_ * s.scale_
        return s

    def __repr__(self):
        return "StandardScaler()"


def scaler_from_dict(d: dict) -> MinMaxScaler:
    """The fitted scaler a ``to_dict()`` describes (min-max or standard)."""
    return (StandardScaler if d.get("kind") == "standard" else MinMaxScaler).from_dict(d)


class Scalers(NamedTuple):
    """``(y, x)``: the measurement scaler and the state scaler."""

    y: MinMaxScaler
    x: MinMaxScaler


def fit_scalers(dataset: RobotDataset, scenario, scaling: str = "standard") -> Scalers:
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
        hint = " (try --scaling standard, which pools all source configurations)" if fit_on == "first_source" and len(scenario.source) > 1 else ""
        raise DataError(f"Train split of {list(configs)}: {exc}: these states have no label{hint}") from None
    y_scaler = new().fit(y, names=dataset.measurement_names)
    return Scalers(y_scaler, x_scaler)


def describe_scaling(scaling: str, scenario) -> str:
    """One phrase naming the scaler, for tables and logs: what it was fitted on and whether it clips."""
    scenario = get_scenario(scenario)
    kind, fit_on, clip = SCALINGS[scaling]
    on = f"{scenario.source[0]} Train" if fit_on == "first_source" else f"all source Train data ({'+'.join(scenario.source)})"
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


# ---------------------------------------------------------------------------------------------- windows


def make_windows(array, length: int, stride: int = 1, name: str | None = None) -> np.ndarray:
    """Windows ``[W, length, d]`` of a sequence ``[T, d]`` starting at ``0, stride, 2*stride, ...``.

    ``W = (T - length) // stride + 1``; trailing samples that do not fill a
    window at the stride are dropped. A writable copy. ``name`` (e.g. the
    configuration) appears in the error for a sequence shorter than the window.
    """
    a = np.asarray(array)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2:
        raise DataError(f"make_windows expects a [T, d] array; got shape {a.shape}")
    length, stride = int(length), int(stride)
    if length < 1 or stride < 1:
        raise DataError(f"window length and stride must be positive; got length={length}, stride={stride}")
    if a.shape[0] < length:
        what = f"configuration {name!r}" if name else "sequence"
        raise DataError(f"{what}: sequence of length {a.shape[0]} is shorter than the window length {length}")
    w = sliding_window_view(a, length, axis=0)[::stride]  # [W, d, L]
    # np.array copies (ascontiguousarray would return the read-only view when stride == length).
    return np.array(w.transpose(0, 2, 1), order="C", copy=True)


@dataclass
class WindowSet:
    """Windows of several configurations, ready for training.

    y [W, L, n_y] float32 (scaled); x [W, L, n_x] float32 (scaled, 0 where unlabelled);
    mask [W, L, n_x] bool (True = label used); domain [W] float32 (1 = source,
    0 = target); config [W] int64, an index into ``configurations``; start [W]
    int64, the first sample of each window in its recording (or None).
    """

    y: np.ndarray
    x: np.ndarray
    mask: np.ndarray
    domain: np.ndarray
    config: np.ndarray
    configurations: tuple[str, ...]
    start: np.ndarray | None = None

    def __post_init__(self):
        self.y = np.asarray(self.y, dtype=np.float32)
        self.x = np.asarray(self.x, dtype=np.float32)
        self.mask = np.asarray(self.mask, dtype=bool)
        self.domain = np.asarray(self.domain, dtype=np.float32).reshape(-1)
        self.config = np.asarray(self.config, dtype=np.int64).reshape(-1)
        self.configurations = tuple(self.configurations)
        if self.start is not None:
            self.start = np.asarray(self.start, dtype=np.int64).reshape(-1)
        n = self.y.shape[0]
        if self.y.ndim != 3 or self.x.ndim != 3 or self.y.shape[:2] != self.x.shape[:2]:
            raise DataError(f"windows must be y [W, L, n_y], x [W, L, n_x]; got {self.y.shape} and {self.x.shape}")
        if self.mask.shape != self.x.shape:
            raise DataError(f"mask shape {self.mask.shape} differs from x shape {self.x.shape}")
        for nm in ("domain", "config") + (("start",) if self.start is not None else ()):
            if getattr(self, nm).shape != (n,):
                raise DataError(f"{nm} must have shape ({n},); got {getattr(self, nm).shape}")
        if n and (self.config.min() < 0 or self.config.max() >= len(self.configurations)):
            raise DataError(f"config indices out of range for configurations {self.configurations}")

    def __len__(self) -> int:
        return int(self.y.shape[0])

    @property
    def length(self) -> int:
        """Window length L."""
        return int(self.y.shape[1])

    @property
    def n_source(self) -> int:
        return int(np.sum(self.domain == SOURCE))

    @property
    def n_target(self) -> int:
        return int(np.sum(self.domain == TARGET))

    def subset(self, idx) -> "WindowSet":
        """The windows at ``idx`` (indices or a boolean mask), same ``configurations``."""
        idx = np.asarray(idx)
        if idx.dtype == bool:
            idx = np.flatnonzero(idx)
        idx = idx.astype(np.int64)
        return WindowSet(
            self.y[idx], self.x[idx], self.mask[idx], self.domain[idx], self.config[idx], self.configurations,
            None if self.start is None else self.start[idx],
        )

    def of_configuration(self, name: str) -> "WindowSet":
        if name not in self.configurations:
            raise DataError(f"no configuration {name!r} in these windows; have {self.configurations}")
        return self.subset(self.config == self.configurations.index(name))

    def concat(self, *others: "WindowSet") -> "WindowSet":
        """Concatenate window sets (``a.concat(b, c)`` or ``WindowSet.concat(a, b, c)``).

        ``configurations`` becomes the union in first-seen order; indices are remapped.
        """
        sets = (self,) + others
        configurations = tuple(dict.fromkeys(c for s in sets for c in s.configurations))
        if len({(s.y.shape[1], s.y.shape[2], s.x.shape[2]) for s in sets}) > 1:
            raise DataError(f"cannot concatenate windows of different shapes: {[s.y.shape[1:] for s in sets]}")
        remap = [np.array([configurations.index(c) for c in s.configurations], dtype=np.int64) for s in sets]
        start = None if any(s.start is None for s in sets) else np.concatenate([s.start for s in sets])
        return WindowSet(
            np.concatenate([s.y for s in sets]),
            np.concatenate([s.x for s in sets]),
            np.concatenate([s.mask for s in sets]),
            np.concatenate([s.domain for s in sets]),
            np.concatenate([r[s.config] if len(s) else s.config for r, s in zip(remap, sets)]),
            configurations,
            start,
        )


def build_windows(
    dataset: RobotDataset,
    scenario,
    scalers,
    split: str = "Train",
    length: int = 100,
    stride: int = 1,
    domains=("source", "target"),
    label_target: bool = False,
) -> WindowSet:
    """Scaled windows of every configuration of ``domains`` (source first, then target) for ``split``.

    Source windows keep the data set's label mask; target windows get mask all
    False and x all 0 (labels withheld: not even the values are there) unless
    ``label_target=True``: for the oracle baseline, and for *evaluation* on the
    Test split, where the target labels are the ground truth to compare with.
    ``configurations`` of the result lists the configurations in that order.
    """
    scenario = get_scenario(scenario)
    configs = scenario.configurations_of(domains)
    if not configs:
        raise DataError("build_windows: no domain selected")
    scenario.check_present(dataset, splits=(split,), domains=domains)
    parts = []
    for k, cfg in enumerate(configs):
        source = cfg in scenario.source
        y, x, mask = scale_recording(dataset.get(cfg, split), scalers)
        yw = make_windows(y, length, stride, name=f"{cfg} ({split})")
        xw = make_windows(x, length, stride)
        mw = make_windows(mask, length, stride)
        if not source and not label_target:
            mw[:] = False  # labels withheld: no label value reaches the model either
            xw[:] = 0.0
        n = yw.shape[0]
        parts.append(
            WindowSet(
                yw, xw, mw, np.full(n, SOURCE if source else TARGET), np.full(n, k), configs,
                np.arange(n, dtype=np.int64) * int(stride),
            )
        )
    return parts[0].concat(*parts[1:])


def validation_split(windows: WindowSet, share: float = 0.1, only_source: bool = True) -> tuple[WindowSet, WindowSet]:
    """Split off a held-out validation set for early stopping: ``(train, validation)``.

    For each source configuration (each configuration if ``only_source=False``),
    the last ``round(share * n)`` windows in time (at least one when ``share > 0``)
    form the validation block; the training windows that overlap that block
    (start + L > first validation start) are dropped, so no sample is both
    trained and validated on. Target windows stay in ``train`` untouched
    (``only_source=True``): the validation set is labelled source data, the
    quantity early stopping can honestly monitor. Deterministic (no
    randomness: a chronological block is what avoids leakage between
    neighbouring, overlapping windows). Needs ``windows.start`` (set by
    :func:`build_windows`) and windows from a single split.
    """
    if not 0.0 <= share < 1.0:
        raise DataError(f"validation share must be in [0, 1); got {share}")
    if windows.start is None:
        raise DataError("validation_split needs window start indices (windows.start); use build_windows")
    keep = np.ones(len(windows), dtype=bool)
    val = np.zeros(len(windows), dtype=bool)
    if share > 0:
        L = windows.length
        for k, cfg in enumerate(windows.configurations):
            members = windows.config == k
            if only_source:
                members &= windows.domain == SOURCE
            idx = np.flatnonzero(members)
            if len(idx) == 0:
                continue
            idx = idx[np.argsort(windows.start[idx], kind="stable")]
            n_val = max(1, int(round(share * len(idx))))
            v = idx[len(idx) - n_val :]
            cut = windows.start[v[0]]
            rest = idx[: len(idx) - n_val]
            overlapping = rest[windows.start[rest] + L > cut]
            if len(overlapping) == len(rest):
                raise DataError(
                    f"configuration {cfg!r}: too few windows ({len(idx)}) for a validation share of {share} with "
                    f"window length {L}: no training window would remain; use a smaller share or window"
                )
            val[v] = True
            keep[v] = False
            keep[overlapping] = False
    return windows.subset(keep), windows.subset(val)


# ---------------------------------------------------------------------------------------------- torch


class WindowDataset(torch.utils.data.Dataset):
    """A :class:`WindowSet` as a torch Dataset of dicts ``{"y", "x", "mask", "domain"}`` (float32 tensors).

    ``mask`` is 1.0 where the label is used; ``domain`` is a scalar, 1.0 = source.
    :meth:`batch` returns the same dict for many indices at once (faster than collation).
    """

    def __init__(self, windows: WindowSet):
        self.windows = windows
        self.tensors = {
            "y": torch.from_numpy(windows.y),
            "x": torch.from_numpy(windows.x),
            "mask": torch.from_numpy(windows.mask.astype(np.float32)),
            "domain": torch.from_numpy(windows.domain),
        }

    def __len__(self) -> int:
        return len(self.windows)

    def __getitem__(self, i) -> dict[str, torch.Tensor]:
        return {k: v[i] for k, v in self.tensors.items()}

    def batch(self, idx) -> dict[str, torch.Tensor]:
        idx = torch.as_tensor(np.asarray(idx, dtype=np.int64))
        return {k: v.index_select(0, idx) for k, v in self.tensors.items()}


class DomainMixBatchSampler(torch.utils.data.Sampler):
    """Batches of window indices with a fixed share of target windows.

    Each batch holds ``n_target = round(target_share * batch_size)`` target
    windows and ``batch_size - n_target`` source windows. An epoch is
    ``ceil(n_source / n_source_per_batch)`` batches: every source window once per
    epoch (a fresh permutation each epoch); target windows are drawn without
    replacement from successive permutations of the target pool, which is
    cycled when it is the smaller pool. With ``target_share=0`` or no target
    windows: plain shuffled source batches.

    ``drop_last=True`` (default): never a short batch; the last batch's source
    part is completed from the next permutation of the source pool, so a few
    source windows appear twice in that epoch. ``drop_last=False``: the last
    batch holds only the remaining source windows (its target part shrunk to
    keep the share).

    Deterministic given ``seed`` and the epoch: epoch ``e`` is shuffled with
    ``numpy.random.default_rng([seed, e])``; :meth:`set_epoch` sets ``e``, and
    each iteration otherwise advances it by one.
    """

    def __init__(self, domain, batch_size: int, target_share: float = 0.5, seed: int = 0, drop_last: bool = True):
        if isinstance(domain, WindowSet):
            domain = domain.domain
        domain = np.asarray(domain).reshape(-1)
        self.source_idx = np.flatnonzero(domain == SOURCE)
        self.target_idx = np.flatnonzero(domain == TARGET)
        other = len(domain) - len(self.source_idx) - len(self.target_idx)
        if other:
            raise DataError(f"domain labels must be 1 (source) or 0 (target); {other} windows have other values")
        if len(self.source_idx) == 0:
            raise DataError("DomainMixBatchSampler: no source windows (domain == 1)")
        self.batch_size = int(batch_size)
        if self.batch_size < 1:
            raise DataError(f"batch_size must be positive; got {batch_size}")
        if not 0.0 <= target_share < 1.0:
            raise DataError(f"target_share must be in [0, 1); got {target_share}")
        self.target_share = float(target_share)
        self.n_target_per_batch = int(round(target_share * self.batch_size)) if len(self.target_idx) else 0
        self.n_source_per_batch = self.batch_size - self.n_target_per_batch
        if self.n_source_per_batch < 1:
            raise DataError(
                f"target_share={target_share} with batch_size={batch_size} leaves no source window per batch"
            )
        self.seed = int(seed)
        self.drop_last = bool(drop_last)
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return math.ceil(len(self.source_idx) / self.n_source_per_batch)

    @staticmethod
    def _draw(rng, pool: np.ndarray, n: int) -> np.ndarray:
        reps = math.ceil(n / len(pool)) if n else 0
        return np.concatenate([pool[rng.permutation(len(pool))] for _ in range(reps)] or [pool[:0]])[:n]

    def __iter__(self):
        epoch = self.epoch
        self.epoch += 1
        rng = np.random.default_rng([self.seed, epoch])
        n_batches = len(self)
        ns, nt = self.n_source_per_batch, self.n_target_per_batch
        n_src = len(self.source_idx)
        src = self.source_idx[rng.permutation(n_src)]
        if self.drop_last and n_batches * ns > n_src:
            src = np.concatenate([src, self._draw(rng, self.source_idx, n_batches * ns - n_src)])
        tgt = self._draw(rng, self.target_idx, n_batches * nt) if nt else self.target_idx[:0]
        for b in range(n_batches):
            s = src[b * ns : (b + 1) * ns]
            n_t = nt if len(s) == ns else int(round(nt * len(s) / ns))
            t = tgt[b * nt : b * nt + n_t]
            yield [int(i) for i in s] + [int(i) for i in t]


# ---------------------------------------------------------------------------------------------- stitching


def stitch_windows(pred, stride: int = 1) -> np.ndarray:
    """Predictions of overlapping windows ``[W, L, ...]`` back to one series ``[T, ...]``.

    The paper's convention: the whole first window, then the last ``stride``
    steps of each later window, so ``T = L + (W - 1) * stride`` (``L + W - 1``
    for stride 1). Inverse of :func:`make_windows` with the same stride
    (up to trailing samples that did not fill a window).
    """
    p = np.asarray(pred)
    stride = int(stride)
    if p.ndim < 2:
        raise DataError(f"stitch_windows expects [W, L, ...]; got shape {p.shape}")
    W, L = p.shape[:2]
    if W == 0:
        raise DataError("stitch_windows: no windows")
    if not 1 <= stride <= L:
        raise DataError(f"stride must be in [1, window length {L}]; got {stride}")
    return np.concatenate([p[0], p[1:, L - stride :].reshape((W - 1) * stride, *p.shape[2:])], axis=0)
