"""Ratios of two methods' errors, paired by seed, with a 95 % interval: what a claim about methods rests on.

For each seed both methods ran, the ratio of their RMSEs; the claim is the geometric mean of these
ratios with the interval of a paired t-test on their logarithms (Student's t, n - 1 degrees of freedom).
"Better" only where the whole interval lies below 1, "worse" where it lies above, "level" otherwise (and
"n/a" with a single seed, which gives no interval).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.stats import t as student_t


@dataclass(frozen=True)
class Ratio:
    ratio: float
    lo: float
    hi: float
    n: int

    @property
    def verdict(self) -> str:
        if self.n < 2 or not math.isfinite(self.lo):
            return "n/a"
        if self.hi < 1:
            return "better"
        if self.lo > 1:
            return "worse"
        return "level"

    def text(self, digits: int = 2) -> str:
        if not math.isfinite(self.ratio):
            return "n/a"
        if self.n < 2:
            return f"{self.ratio:.{digits}f}x (1 seed)"
        return f"{self.ratio:.{digits}f}x [{self.lo:.{digits}f}, {self.hi:.{digits}f}]"


def paired_ratio(method: dict[int, float], baseline: dict[int, float], level: float = 0.95) -> Ratio:
    """The geometric mean of method/baseline over the seeds both hold (seed -> RMSE), with its `level` interval."""
    seeds = sorted(
        s
        for s in method
        if s in baseline
        and method[s] > 0
        and baseline[s] > 0
        and math.isfinite(method[s])
        and math.isfinite(baseline[s])
    )
    if not seeds:
        return Ratio(float("nan"), float("nan"), float("nan"), 0)
    logs = np.log([method[s] / baseline[s] for s in seeds])
    mean = float(logs.mean())
    if len(logs) < 2:
        return Ratio(math.exp(mean), float("nan"), float("nan"), 1)
    half = float(student_t.ppf(0.5 + level / 2, len(logs) - 1) * logs.std(ddof=1) / math.sqrt(len(logs)))
    return Ratio(math.exp(mean), math.exp(mean - half), math.exp(mean + half), len(logs))


def spread(values) -> float:
    """The spread of a set of errors as the coefficient of variation (sample std over mean); NaN below 2."""
    v = np.asarray([x for x in values if math.isfinite(x)], dtype=np.float64)
    return float(v.std(ddof=1) / v.mean()) if len(v) > 1 and v.mean() > 0 else float("nan")
