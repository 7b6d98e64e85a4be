"""Conformal intervals: split conformal on held-out labelled seconds, and its online update while streaming.

Offline (:func:`conformal_quantile`, :func:`blocked_scores`): the score of a labelled state is its
normalised error |x - mean| / std along the model's mean path. Split conformal takes, per state group,
the ceil((n + 1) level)-th smallest score of n held-out ones; the interval mean +- q std then covers a
new exchangeable state with probability at least `level`. Samples of a robot's recording are not
exchangeable (neighbours share their errors), so the held-out seconds are cut into blocks of
`block_s` seconds and n counts blocks, not samples: the quantile is that of the pooled scores at
level (n + 1) / n, the correction of n exchangeable draws (blocked split conformal; the average share
of a new block's states inside is then about level). With fewer blocks than level / (1 - level) the
quantile is refused as the unblocked one would be infinite.

Online (:class:`OnlineScale`): each revealed label moves the log of a group's interval scale by
gamma (miss - (1 - level)), the quantile-tracking update of adaptive conformal inference (Gibbs and
Candès, 2021; Angelopoulos, Candès and Tibshirani, 2023). It moves only when a label arrives, so a long
gap between labels leaves the scale where it was; its long-run miss rate is 1 - level for any sequence.

MAPIE and crepes were weighed and not used: both wrap scikit-learn regressors and would pull
scikit-learn in for what here is one order statistic, and neither cuts time series into blocks for the
rank correction.
"""

from __future__ import annotations

import math

import numpy as np

from ..data.schema import DataError

LEVELS = (0.5, 0.8, 0.9, 0.95)  # the levels a calibration keeps a quantile for


def conformal_quantile(scores: np.ndarray, level: float, n: int | None = None) -> float:
    """The split-conformal quantile of `scores` at `level`.

    Parameters
    ----------
    scores : array
        Non-negative scores of the held-out labelled states (NaN ignored).
    level : float
        Coverage in (0, 1).
    n : int, optional
        The number of exchangeable units the scores come from (blocks); default: one per score.

    Returns
    -------
    float
        With one unit per score, the ceil((n + 1) level)-th smallest; with `n` blocks, the smallest score
        whose pooled empirical distribution function reaches level (n + 1) / n.
    """
    s = np.asarray(scores, dtype=np.float64).ravel()
    s = s[np.isfinite(s)]
    if not 0 < level < 1:
        raise DataError(f"conformal level must be in (0, 1), got {level}")
    blocks = n is not None
    n = s.size if n is None else int(n)
    if s.size == 0 or n < 1:
        raise DataError("conformal quantile: no held-out labelled state to calibrate on")
    rank = math.ceil((n + 1) * level)
    if rank > n:
        raise DataError(
            f"conformal quantile at {level:g}: {n} held-out block(s) are too few (at least "
            f"{math.ceil(level / (1 - level))} are needed); hold out more labelled seconds"
        )
    # one unit per score: the rank's order statistic. Blocks of several scores: the pooled scores' quantile at
    # level (n + 1) / n, the same correction without rounding it to a whole block (which, with few blocks,
    # would give the largest score of them all)
    share = level * (n + 1) / n if blocks else rank / n
    return float(np.quantile(s, min(share, 1.0), method="inverted_cdf"))


def calibrate_groups(scores: dict, blocks: dict, levels=LEVELS) -> dict:
    """Per state group, the conformal quantile at each level: {group: {level: q}}.

    `scores` {group: [N] scores}, `blocks` {group: number of blocks they come from}. A level whose quantile
    needs more blocks than there are is left out; a group with none left raises.
    """
    out = {}
    for g, s in scores.items():
        qs = {}
        for lv in levels:
            try:
                qs[lv] = conformal_quantile(s, lv, blocks[g])
            except DataError as e:
                last = e
        if not qs:
            raise DataError(f"state group {g!r}: {last}")
        out[g] = qs
    return out


class OnlineScale:
    """A per-group interval scale that learns from labels as they arrive (adaptive conformal inference).

    Parameters
    ----------
    groups : dict
        {group: state indices}.
    level : float
        The coverage the intervals aim at.
    gamma : float
        Step of the log scale per label.
    z : float
        The half-width of the interval in stds at scale 1 (the calibrated quantile, or the Gaussian's).
    """

    def __init__(self, groups: dict, level: float = 0.9, gamma: float = 0.05, z: float | None = None):
        from scipy.stats import norm

        if not 0 < level < 1:
            raise DataError(f"online interval level must be in (0, 1), got {level}")
        if not (math.isfinite(gamma) and gamma > 0):
            raise DataError(f"online interval step gamma must be > 0, got {gamma}")
        self.groups = {g: list(idx) for g, idx in groups.items()}
        self.level, self.gamma = float(level), float(gamma)
        self.z = float(norm.ppf(0.5 + level / 2)) if z is None else float(z)
        self.log_scale = {g: 0.0 for g in self.groups}
        self.labels = {g: 0 for g in self.groups}
        self.misses = {g: 0 for g in self.groups}

    def factor(self, n_x: int) -> np.ndarray:
        """[n_x] the multiplier of each state's std, as the revealed labels have set it."""
        k = np.ones(n_x)
        for g, idx in self.groups.items():
            k[idx] = math.exp(self.log_scale[g])
        return k

    def update(self, mean: np.ndarray, std: np.ndarray, observed: np.ndarray) -> None:
        """One revealed state (NaN where not observed) against the estimate that did not know it."""
        for g, idx in self.groups.items():
            obs = np.asarray(observed, dtype=np.float64)[idx]
            seen = np.isfinite(obs)
            if not seen.any():
                continue
            half = self.z * math.exp(self.log_scale[g]) * np.asarray(std, dtype=np.float64)[idx][seen]
            miss = np.abs(obs[seen] - np.asarray(mean, dtype=np.float64)[idx][seen]) > half
            # one step per state of the group seen at this row
            for m in miss:
                self.log_scale[g] += self.gamma * (float(m) - (1 - self.level))
                self.labels[g] += 1
                self.misses[g] += int(m)
