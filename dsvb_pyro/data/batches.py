"""Torch glue for a :class:`~dsvb_pyro.data.windows.WindowSet`: a Dataset and a domain-mixing batch sampler.

* :class:`WindowDataset`: the windows as float32 tensors, indexed one by one or a batch at once.
* :class:`DomainMixBatchSampler`: batches with a fixed share of target windows,
  deterministic given a seed and the epoch.

The only module of the data layer that imports torch.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from .schema import DataError
from .windows import SOURCE, TARGET, WindowSet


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

    ``labelled`` (a boolean per window) and ``labelled_share``: a few labelled
    target windows would otherwise be drawn as rarely as any target window (30 labelled
    seconds touch 2 % of the `fast` preset's target windows); with ``labelled_share > 0``
    ``round(labelled_share * batch_size)`` windows of every batch come from the
    labelled target windows (successive permutations, cycled), taken out of the
    batch's target part when that is large enough, else out of its source part.
    With ``labelled_share=0`` (default) the batches are exactly those without it.

    Deterministic given ``seed`` and the epoch: epoch ``e`` is shuffled with
    ``numpy.random.default_rng([seed, e])``; :meth:`set_epoch` sets ``e``, and
    each iteration otherwise advances it by one.
    """

    def __init__(
        self,
        domain,
        batch_size: int,
        target_share: float = 0.5,
        seed: int = 0,
        drop_last: bool = True,
        labelled=None,
        labelled_share: float = 0.0,
    ):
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
        if not 0.0 <= labelled_share < 1.0:
            raise DataError(f"labelled_share must be in [0, 1); got {labelled_share}")
        self.labelled_idx = self.target_idx[:0]
        self.n_labelled_per_batch = 0
        if labelled_share > 0:
            labelled = np.asarray(labelled if labelled is not None else np.zeros(len(domain), bool), bool).reshape(-1)
            if labelled.shape != domain.shape:
                raise DataError(f"labelled has {labelled.size} entries for {domain.size} windows")
            self.labelled_idx = np.flatnonzero(labelled & (domain == TARGET))
            if len(self.labelled_idx):
                n_lab = max(1, int(round(labelled_share * self.batch_size)))
                from_target = min(n_lab, self.n_target_per_batch)
                self.n_target_per_batch -= from_target
                self.n_source_per_batch -= n_lab - from_target
                self.n_labelled_per_batch = n_lab
                if self.n_source_per_batch < 1:
                    raise DataError(
                        f"labelled_share={labelled_share} and target_share={target_share} with batch_size={batch_size} "
                        "leave no source window per batch"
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
        nl = self.n_labelled_per_batch
        lab = self._draw(rng, self.labelled_idx, n_batches * nl) if nl else self.labelled_idx[:0]
        for b in range(n_batches):
            s = src[b * ns : (b + 1) * ns]
            n_t = nt if len(s) == ns else int(round(nt * len(s) / ns))
            n_l = nl if len(s) == ns else int(round(nl * len(s) / ns))
            t = tgt[b * nt : b * nt + n_t]
            labelled = lab[b * nl : b * nl + n_l]
            yield [int(i) for i in s] + [int(i) for i in t] + [int(i) for i in labelled]
