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

Online (:class:`OnlineScale`): the revealed labels set a group's interval scale as they arrive, by the
conformal quantile of the last labels' scores, corrected by adaptive conformal inference (each label moves
its log by gamma (miss - (1 - level)); Gibbs and Candès, 2021; Angelopoulos, Candès and Tibshirani,
2023), and shaped by the time since a state's last label (the correction a label carries makes the error
small just after it). It moves only when a label arrives, so a long gap between labels leaves the scale
where it was.

MAPIE and crepes were weighed and not used: both wrap scikit-learn regressors and would pull
scikit-learn in for what here is one order statistic, and neither cuts time series into blocks for the
rank correction.
"""

from __future__ import annotations

import math

import numpy as np

from ..data.schema import DataError
from ..models.onestep import MAX_RHO  # the exported step carries a label by the same rule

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
    """A per-group interval scale that learns from labels as they arrive while streaming.

    The multiplier of a state's std is ``q * exp(theta) * profile(tau)``, per state group:

    * ``q``, windowed conformal: the quantile at `level` of the normalised scores |x - mean| / (z std
      profile) of the last `window` labels (each label one block, with the blocked correction of
      :func:`conformal_quantile`; 1 before any label), so a scale far off is put right by the first labels;
    * ``theta``, adaptive conformal inference (Gibbs and Candès, 2021): each labelled state moves it by
      gamma (miss - (1 - level)), so the long-run miss rate is 1 - level whatever the scores do;
    * ``profile(tau)``, the time since the state's last label (tau rows): a label's correction is carried
      into the estimates after it, so the error just after a label is that of the estimate's error then
      minus most of it again. With the network's error b (x minus its estimate without the correction, in
      its stds) correlated rho(tau) over tau rows and the carried share d(tau), the error's variance is that
      of b times 1 + d^2 - 2 d rho. rho is estimated from the labels themselves (the regression of b at a
      label on b at the one before, pooled over the group's states and every pair of labels since
      ``reset``) at the gap between labels, and taken as no higher at shorter lags (rho(tau) =
      rho(gap)^max(tau / gap, 1)), which keeps the intervals just after a label on the safe side. The
      profile is kept above `floor`, and is 1 until two labels of the state's group have estimated rho,
      before the state's first label of a sequence, and without a carried correction (decay 0).

    The carried share follows the same sums (:meth:`carry`): ``r^(1 / gap)`` per row, the best linear
    forecast of b from the last label's b if b is an AR(1) whose correlation over the gap is r, where that
    keeps more than `decay` does. r is the lower end of rho's 95 % interval over n pairs of labelled rows,
    ``tanh(atanh(rho) - 2 / sqrt(n - 3))`` (Fisher's z; none below 4 pairs): a correction is kept longer
    only where the labels show beyond doubt that the error lasts (a sensor offset, for minutes). They
    cannot show an error to end sooner than `decay` says, for they see it once a gap: an error gone by the
    next label may have gone within a row or just before the label, so there the share stays `decay`.
    ``models.onestep.OneStep`` keeps the same sums in its state, so the exported step carries a label as
    ``streaming.StateEstimator`` does.

    The scale moves only when a label arrives, so a long gap leaves q and theta where they were.

    Parameters
    ----------
    groups : dict
        {group: state indices}.
    level : float
        The coverage the intervals aim at.
    gamma : float
        Step of theta (the log scale) per labelled state.
    z : float
        The half-width of the interval in stds at scale 1 (the calibrated quantile, or the Gaussian's).
    decay : float
        Per-row share of the carried correction kept at the least, and before the labels have told the
        error's correlation (0: no carried correction at all; the profile is then 1).
    window : int
        Labels whose scores set the windowed quantile.
    floor : float
        The smallest profile.
    learn_carry : bool
        Whether the carried share follows the labels' correlation (:meth:`carry`) or stays `decay`.
    """

    def __init__(
        self,
        groups: dict,
        level: float = 0.9,
        gamma: float = 0.05,
        z: float | None = None,
        decay: float = 0.0,
        window: int = 100,
        floor: float = 0.1,
        learn_carry: bool = True,
    ):
        from collections import deque

        from scipy.stats import norm

        if not 0 < level < 1:
            raise DataError(f"online interval level must be in (0, 1), got {level}")
        if not (math.isfinite(gamma) and gamma > 0):
            raise DataError(f"online interval step gamma must be > 0, got {gamma}")
        if not 0 <= decay < 1:
            raise DataError(f"online interval: the carried correction's decay per row must be in [0, 1), got {decay}")
        if int(window) < 1:
            raise DataError(f"online interval window must be at least 1 label, got {window}")
        self.groups = {g: list(idx) for g, idx in groups.items()}
        self.level, self.gamma, self.decay, self.floor = float(level), float(gamma), float(decay), float(floor)
        self.learn_carry = bool(learn_carry)
        self.z = float(norm.ppf(0.5 + level / 2)) if z is None else float(z)
        self.log_scale = {g: 0.0 for g in self.groups}
        self.labels = {g: 0 for g in self.groups}
        self.misses = {g: 0 for g in self.groups}
        self.scores = {g: deque(maxlen=int(window)) for g in self.groups}  # one array per label
        n_x = 1 + max((max(idx) for idx in self.groups.values() if idx), default=0)
        # per state, over the pairs of consecutive labels: sum of b_before b_now, of b_before^2, of the gaps, pairs
        self.pair_sums = np.zeros((4, n_x))
        self.since = np.full(n_x, np.inf)  # rows since each state's last label (inf: none yet)
        self.last_error = np.full(n_x, np.nan)  # b at each state's last label, in its stds
        self._cached = None  # _per_state(), dropped when a label arrives

    def new_sequence(self) -> None:
        """A new sequence starts: no state has a label in it yet (the profile is 1 again, no pair spans the two);
        the scores, the sums of the pairs and theta are kept."""
        self.since[:] = np.inf
        self.last_error[:] = np.nan

    def _quantile(self, g) -> float:
        """The windowed conformal quantile of group `g`'s scores (1 before any label; their largest while too few
        labels give a rank)."""
        if not self.scores[g]:
            return 1.0
        pooled, n = np.concatenate(self.scores[g]), len(self.scores[g])
        if math.ceil((n + 1) * self.level) > n:
            return float(np.max(pooled))
        return conformal_quantile(pooled, self.level, n)

    def correlation(self, g) -> tuple[float, float] | None:
        """(rho, gap): the correlation of the network's normalised error from one label of group `g` to the next,
        and their mean gap in rows (over every pair of labels since ``reset``); None before a state's second label."""
        sxy, sxx, gaps, pairs = self.pair_sums[:, self.groups[g]].sum(1)
        if pairs == 0:
            return None
        return (float(np.clip(sxy / sxx, 0.0, 1.0)) if sxx > 0 else 0.0), float(gaps / pairs)

    def carry(self, n_x: int) -> np.ndarray:
        """[n_x] the share of a label's correction each state keeps from one row to the next: r^(1 / gap) of its
        group (r: the lower end of rho's 95 % interval) where that is more than `decay`, `decay` otherwise (and
        always, with ``learn_carry=False``; 0 everywhere without a carried correction)."""
        return self._per_state()[3][:n_x]

    def _share(self, idx) -> float:
        """:meth:`carry` of the states `idx` of one group."""
        if self.decay == 0 or not self.learn_carry:
            return self.decay
        sxy, sxx, gaps, pairs = self.pair_sums[:, idx].sum(1)
        labels = pairs / len(idx)
        if sxx == 0 or labels <= 3:
            return self.decay
        rho = min(max(sxy / sxx, 0.0), MAX_RHO)
        sure = math.tanh(math.atanh(rho) - 2.0 / math.sqrt(labels - 3))  # what the labels show beyond doubt
        return max(sure ** (pairs / gaps), self.decay) if sure > 0 else self.decay

    def _per_state(self) -> tuple:
        """(q exp(theta), rho, gap, carried share) of each state's group, [n_x] each (rho NaN before it is
        estimated); set again only after a label (every row reads them)."""
        if self._cached is None:
            n = len(self.since)
            base, rho, gap, share = np.ones(n), np.full(n, np.nan), np.ones(n), np.full(n, self.decay)
            for g, idx in self.groups.items():
                base[idx] = self._quantile(g) * math.exp(self.log_scale[g])
                est = self.correlation(g)
                if est is not None:
                    rho[idx], gap[idx] = est
                share[idx] = self._share(idx)
            self._cached = (base, rho, gap, share)
        return self._cached

    def _profile(self, idx, tau: np.ndarray) -> np.ndarray:
        """The profile of states `idx` at `tau` rows after their last label."""
        if self.decay == 0:
            return np.ones(len(tau))
        _, rho, gap, share = self._per_state()
        rho, gap = rho[idx], gap[idx]
        known = np.isfinite(tau) & np.isfinite(rho)  # a label of the sequence, and a correlation to go by
        tau = np.where(known, tau, 0.0)
        d = share[idx] ** tau  # the share of the label's correction still carried
        rho = np.where(known, rho, 0.0) ** np.maximum(tau / gap, 1.0)
        return np.where(known, np.sqrt(np.maximum(1 + d**2 - 2 * d * rho, self.floor**2)), 1.0)

    def factor(self, n_x: int) -> np.ndarray:
        """[n_x] the multiplier of each state's std for the next row, as the revealed labels have set it."""
        base = self._per_state()[0]
        return (base * self._profile(slice(None), self.since + 1))[:n_x]

    def update(self, mean: np.ndarray, std: np.ndarray, observed, raw: np.ndarray | None = None) -> None:
        """One row passes: `observed` its revealed states (NaN where not observed; None: no label), scored against
        the estimate `mean` [n_x] that did not know them, with the model's `std` [n_x] (before this scale);
        `raw` is that estimate without the carried correction (default: `mean`)."""
        obs = None if observed is None else np.asarray(observed, dtype=np.float64)
        if obs is None or not np.isfinite(obs).any():
            self.since += 1
            return
        mean, std = np.asarray(mean, dtype=np.float64), np.asarray(std, dtype=np.float64)
        raw = mean if raw is None else np.asarray(raw, dtype=np.float64)
        base = self._per_state()[0]
        for g, idx in self.groups.items():
            idx = np.asarray(idx, dtype=int)
            s = idx[np.isfinite(obs[idx])]
            if not len(s):
                continue
            err = np.abs(obs[s] - mean[s])
            unit = self.z * std[s] * self._profile(s, self.since[s] + 1)
            miss = err > unit * base[s]
            b = (obs[s] - raw[s]) / std[s]
            prev = np.isfinite(self.last_error[s])
            if prev.any():
                before, now = self.last_error[s][prev], b[prev]
                gaps = (self.since[s] + 1)[prev]
                self.pair_sums[:, s[prev]] += np.stack([before * now, before**2, gaps, np.ones_like(gaps)])
            self.scores[g].append(err / unit)
            self.last_error[s] = b
            for m in miss:  # one step per state of the group seen at this row
                self.log_scale[g] += self.gamma * (float(m) - (1 - self.level))
                self.labels[g] += 1
                self.misses[g] += int(m)
        self._cached = None
        self.since = np.where(np.isfinite(obs), 0.0, self.since + 1)
