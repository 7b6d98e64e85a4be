"""Conformal intervals: the split-conformal quantile, its blocks, and the online scale of a stream."""

import math

import numpy as np
import pytest

from dsvb_pyro.data.labelling import blocks_of
from dsvb_pyro.data.schema import DataError
from dsvb_pyro.evaluation.conformal import OnlineScale, conformal_quantile
from dsvb_pyro.evaluation.scores import interval_score
from dsvb_pyro.evaluation.target_intervals import auto_block_s


def test_the_quantile_is_the_ceil_n_plus_1_level_th_smallest_score():
    scores = np.arange(1.0, 21.0)  # 20 scores
    assert conformal_quantile(scores, 0.9) == 19.0  # ceil(21 * 0.9) = 19
    assert conformal_quantile(scores, 0.5) == 11.0  # ceil(21 * 0.5) = 11
    # counted in 10 blocks, the pooled scores' quantile at 0.9 * 11 / 10 = 0.99: the correction of 10 draws
    assert conformal_quantile(np.arange(1.0, 101.0), 0.9, n=10) == 99.0
    assert conformal_quantile(np.arange(1.0, 101.0), 0.9, n=50) == 92.0  # 0.9 * 51 / 50 = 0.918
    with pytest.raises(DataError, match="too few"):
        conformal_quantile(scores, 0.9, n=8)  # ceil(9 * 0.9) = 9 > 8: the interval would be infinite


def test_the_quantile_of_normal_errors_is_the_normal_quantile():
    scores = np.abs(np.random.default_rng(0).standard_normal(200_000))
    assert conformal_quantile(scores, 0.9) == pytest.approx(1.6449, abs=0.01)
    assert conformal_quantile(scores, 0.5) == pytest.approx(0.6745, abs=0.01)


def test_a_new_exchangeable_score_falls_inside_with_the_promised_probability():
    # with n = 19 scores the 0.9 quantile is the 18th smallest: a new draw falls below it with probability 18/20
    rng = np.random.default_rng(1)
    draws = rng.exponential(size=(40_000, 20))
    q = np.array([conformal_quantile(d[:19], 0.9) for d in draws])
    assert np.mean(draws[:, 19] <= q) == pytest.approx(0.9, abs=0.005)


def test_blocks_cut_each_labelled_run_and_never_span_two():
    t = np.arange(0, 10.0, 0.1)
    keep = (t < 2.45) | ((t > 5.0) & (t < 5.95))
    b = blocks_of(t, keep, 1.0)
    assert (b[~keep] == -1).all()
    assert sorted(set(b[keep])) == [0, 1, 2, 3]  # [0, 1), [1, 2), [2, 2.4], then the second run's one block
    assert set(b[(t > 5.0) & (t < 5.95)]) == {3}
    # few held-out seconds: shorter blocks, so that a 0.9 interval has the 9 blocks its rank needs
    assert auto_block_s({"a": [(0.0, 30.0)]}) == 1.0
    assert auto_block_s({"a": [(0.0, 2.0)], "b": [(1.0, 3.0)]}) == pytest.approx(0.4)


def test_the_online_scale_reaches_the_target_coverage_under_a_known_miscalibration():
    # the model says std 1; its errors have std 3: at scale 1 its 90 % intervals cover 41 %
    rng = np.random.default_rng(2)
    online = OnlineScale({"tip": [0, 1]}, level=0.9, gamma=0.05)
    misses = []
    for _ in range(3000):
        truth = 3.0 * rng.standard_normal(2)
        k = online.factor(2)
        misses.append(np.abs(truth) > online.z * k)
        online.update(np.zeros(2), np.ones(2), truth)
    assert online.factor(2)[0] == pytest.approx(3.0, rel=0.25)
    assert np.mean(misses[-1500:]) == pytest.approx(0.1, abs=0.02)
    # a row without a label leaves the scale where it was
    before = online.log_scale["tip"]
    online.update(np.zeros(2), np.ones(2), np.full(2, np.nan))
    assert online.log_scale["tip"] == before


def test_the_online_scale_puts_a_far_too_narrow_interval_right_within_a_few_labels():
    # std 20 times too small (the zero-shot intervals of a shifted target): a step of gamma alone would need
    # about 70 labels per state; the windowed quantile of the labels' scores needs a few
    rng = np.random.default_rng(3)
    online = OnlineScale({"tip": [0, 1]}, level=0.9, gamma=0.05)
    for _ in range(12):
        online.update(np.zeros(2), np.ones(2), 20.0 * rng.standard_normal(2))
    assert 15.0 < online.factor(2)[0] < 60.0
    hits = []
    for _ in range(2000):
        truth = 20.0 * rng.standard_normal(2)
        hits.append(np.abs(truth) <= online.z * online.factor(2))
        online.update(np.zeros(2), np.ones(2), truth)
    assert np.mean(hits) == pytest.approx(0.9, abs=0.03)


def _persistent_stream(
    rho_row: float, decay: float, rows: int = 20000, every: int = 50, seed: int = 4, learn_carry: bool = True
):
    """A state whose error is an AR(1) of correlation `rho_row` per row (std 1), streamed with a label every
    `every` rows and its correction carried by the share ``carry`` says (`decay` per row until two labels tell
    it), as StateEstimator carries it: per row (time since the last label, error, the interval's half-width)."""
    rng = np.random.default_rng(seed)
    online = OnlineScale({"s": [0]}, level=0.9, gamma=0.05, decay=decay, learn_carry=learn_carry)
    b, offset, out = 0.0, 0.0, []
    for t in range(rows):
        b = rho_row * b + np.sqrt(1 - rho_row**2) * rng.standard_normal()
        offset *= online.carry(1)[0]
        raw, truth = 0.0, b  # the network's estimate is 0; its error is b
        mean = raw + offset
        half = online.z * online.factor(1)[0]
        label = t % every == every - 1
        out.append((online.since[0] + 1, truth - mean, half))
        online.update(np.array([mean]), np.ones(1), np.array([truth]) if label else None, np.array([raw]))
        if label:
            offset = truth - raw
    return online, np.array(out)


def test_the_online_scale_narrows_the_interval_after_a_label_where_the_error_persists():
    decay = 0.5 ** (1 / 50)
    online, rows = _persistent_stream(rho_row=0.999, decay=decay)
    rho, gap = online.correlation("s")
    assert gap == 50 and rho == pytest.approx(0.999**50, abs=0.05)  # estimated from the labels alone
    since, err, half = rows[len(rows) // 2 :].T
    scored = since < 50  # the labelled rows themselves are output as the label
    early, late = scored & (since <= 10), scored & (since >= 40)
    # the carried correction is near right through the gap: the intervals are far narrower than the network's
    # error alone would need (its std is 1, so 1.645 at 90 %)
    assert half[early].mean() < 0.5 * 1.6449 and half[late].mean() < 0.5 * 1.6449
    # and the narrower intervals still cover in each stretch (just after a label they stay on the safe side: the
    # correlation is known at the gap between labels alone, and is taken as no higher at shorter lags)
    assert np.mean(np.abs(err[late]) <= half[late]) == pytest.approx(0.9, abs=0.05)
    assert np.mean(np.abs(err[early]) <= half[early]) >= 0.9


def test_the_online_scale_keeps_the_interval_where_the_error_does_not_persist():
    # errors independent from row to row: a label says nothing of the next row, and the profile must not shrink
    online, rows = _persistent_stream(rho_row=0.0, decay=0.5 ** (1 / 50))
    assert online.correlation("s")[0] < 0.1
    since, err, half = rows[len(rows) // 2 :].T
    scored = since < 50
    early = scored & (since <= 10)
    assert np.mean(np.abs(err[early]) <= half[early]) >= 0.85


def test_the_carried_share_is_learned_from_the_labels_where_the_error_lasts_longer_than_the_half_life():
    # an AR(1) error of correlation rho per row, a label every 50 rows: the labels tell rho(50) = rho^50, and the
    # share kept per row is rho^(50 / 50) where that is above the half-life's (50 rows: 0.986 per row)
    half_life = 0.5 ** (1 / 50)
    for rho_row in (0.9995, 0.999):
        online, _ = _persistent_stream(rho_row=rho_row, decay=half_life, rows=5000)
        assert online.carry(1)[0] == pytest.approx(rho_row, abs=0.002)
    for rho_row in (0.9, 0.0):  # an error gone by the next label: when it went, the labels cannot tell
        online, _ = _persistent_stream(rho_row=rho_row, decay=half_life, rows=5000)
        assert online.carry(1)[0] == pytest.approx(half_life)
    assert OnlineScale({"s": [0]}, decay=half_life).carry(1)[0] == pytest.approx(half_life)  # before any label
    fixed, _ = _persistent_stream(rho_row=0.9995, decay=half_life, rows=5000, learn_carry=False)
    assert fixed.carry(1)[0] == pytest.approx(half_life)
    assert np.all(OnlineScale({"s": [0]}, decay=0.0).carry(1) == 0.0)


def test_a_learned_carry_keeps_a_lasting_error_and_makes_the_estimates_after_a_label_better():
    # the error in the 25 rows after a label, the correction carried by the learned share against the
    # half-life's (50 rows): far smaller where the error lasts far longer (a sensor offset), the same elsewhere
    def early_rmse(rho_row, learn):
        _, rows = _persistent_stream(rho_row=rho_row, decay=0.5 ** (1 / 50), rows=20000, learn_carry=learn)
        since, err, _ = rows[len(rows) // 2 :].T
        early = (since >= 1) & (since <= 25)
        return np.sqrt(np.mean(err[early] ** 2))

    assert early_rmse(0.9999, True) < 0.5 * early_rmse(0.9999, False)
    assert early_rmse(0.9, True) == pytest.approx(early_rmse(0.9, False))


def test_the_interval_score_is_the_width_plus_the_penalty_outside():
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([1.0, 1.0, 1.0])
    x = np.array([0.5, 1.5, -2.0])
    s = interval_score(lo, hi, x, 0.9)
    assert s == pytest.approx([1.0, 1.0 + 20 * 0.5, 1.0 + 20 * 2.0])
    assert math.isclose(interval_score(0.0, 2.0, 1.0, 0.5), 2.0)


def test_a_new_sequence_keeps_the_learned_scale_and_forgets_the_time_since_the_label():
    online, _ = _persistent_stream(rho_row=0.999, decay=0.5 ** (1 / 50), rows=2000)
    online.update(np.zeros(1), np.ones(1), np.array([0.3]), np.zeros(1))  # a label on the last row
    just_after, base = online.factor(1)[0], online._per_state()[0][0]
    assert just_after < 0.6 * base  # the profile narrows the row after a label
    online.new_sequence()
    assert online.factor(1)[0] == pytest.approx(base)  # no label in the new sequence yet: profile 1
