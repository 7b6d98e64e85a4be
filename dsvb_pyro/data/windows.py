"""Windows of scaled recordings, the validation block, and stitching predictions back.

* :func:`make_windows` / :func:`build_windows`: windows ``[W, L, d]`` (length 100,
  stride 1 by default) of every configuration of a scenario.
* :class:`WindowSet`: the windows plus per-window domain label
  (**1.0 = source, 0.0 = target**), configuration index and start sample.
  States are scaled, NaN (no label) replaced by 0, and ``mask`` says which
  elements are labelled. Target windows carry no labels (mask all False, x 0)
  unless ``label_target=True`` (the oracle baseline, or evaluation on Test).
* :func:`validation_split`: a held-out chronological *source* block for early stopping.
* :func:`stitch_windows`: predictions of overlapping windows back to one series.

Shapes are ``[window, time, dim]`` throughout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from .scaling import scale_recording
from .scenarios import get_scenario
from .schema import DataError, RobotDataset

SOURCE, TARGET = 1.0, 0.0  # domain labels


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

    def subset(self, idx) -> WindowSet:
        """The windows at ``idx`` (indices or a boolean mask), same ``configurations``."""
        idx = np.asarray(idx)
        if idx.dtype == bool:
            idx = np.flatnonzero(idx)
        idx = idx.astype(np.int64)
        return WindowSet(
            self.y[idx],
            self.x[idx],
            self.mask[idx],
            self.domain[idx],
            self.config[idx],
            self.configurations,
            None if self.start is None else self.start[idx],
        )

    def of_configuration(self, name: str) -> WindowSet:
        if name not in self.configurations:
            raise DataError(f"no configuration {name!r} in these windows; have {self.configurations}")
        return self.subset(self.config == self.configurations.index(name))

    def concat(self, *others: WindowSet) -> WindowSet:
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
                yw,
                xw,
                mw,
                np.full(n, SOURCE if source else TARGET),
                np.full(n, k),
                configs,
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
