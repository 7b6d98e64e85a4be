"""Metrics of probabilistic predictions (dsvb_pyro.evaluation.scores) and the std recalibration, on synthetic data."""

import math

import numpy as np
import pytest
import torch
from pyro.ops.stats import crps_empirical
from scipy.stats import norm

from dsvb_pyro.evaluation import scores
from dsvb_pyro.evaluation.calibration import StdRecalibration


def test_coverage_of_calibrated_gaussian():
    rng = np.random.default_rng(0)
    samples = rng.standard_normal((2000, 4000))
    truth = rng.standard_normal(4000)
    for level in (0.5, 0.9, 0.95):
        assert scores.coverage(samples, truth, level) == pytest.approx(level, abs=0.015)
        assert scores.gaussian_coverage(np.zeros(4000), np.ones(4000), truth, level) == pytest.approx(level, abs=0.015)
    # too narrow a predictive under-covers; the mask selects elements
    assert scores.coverage(0.5 * samples, truth, 0.9) < 0.65
    mask = np.zeros(4000, bool)
    mask[:10] = True
    inside = (np.abs(truth) <= 1.6448536) | ~mask
    assert scores.gaussian_coverage(np.zeros(4000), np.ones(4000), truth, 0.9, mask) == pytest.approx(
        inside[mask].mean()
    )


def test_crps_and_nll_known_values():
    # two samples {0, 1}, truth 0: E|X - 0| - E|X - X'| / 2 = 0.5 - 0.25
    assert scores.crps(np.array([[0.0], [1.0]]), np.array([0.0])) == pytest.approx(0.25)
    # one sample: the absolute error
    assert scores.crps(np.array([[2.5]]), np.array([1.0])) == pytest.approx(1.5)
    # N(0, 1) at its mean: CRPS = 2 phi(0) - 1/sqrt(pi) = 0.23369
    expected = 2 / np.sqrt(2 * np.pi) - 1 / np.sqrt(np.pi)
    rng = np.random.default_rng(1)
    assert scores.crps(rng.standard_normal((20000, 1)), np.zeros(1)) == pytest.approx(expected, abs=0.01)
    assert scores.gaussian_crps(0.0, 1.0, 0.0) == pytest.approx(expected, rel=1e-6)
    assert scores.gaussian_crps(np.zeros(1), 2 * np.ones(1), np.zeros(1)) == pytest.approx(2 * expected, rel=1e-6)
    assert scores.gaussian_nll(0.0, 1.0, 0.0) == pytest.approx(0.5 * np.log(2 * np.pi))
    assert scores.gaussian_nll(1.0, 2.0, 3.0) == pytest.approx(0.5 + np.log(2.0) + 0.5 * np.log(2 * np.pi))


def test_ppc_pvalues_in_unit_interval():
    rng = np.random.default_rng(2)
    y_obs = rng.standard_normal((5, 30, 2))
    y_rep = rng.standard_normal((200, 5, 30, 2))
    pv = scores.ppc_pvalues(y_rep, y_obs)
    assert set(pv) == {"mean", "std", "lag1_autocorr"}
    for v in pv.values():
        assert v.shape == (2,) and ((v >= 0) & (v <= 1)).all()
    # replicates far above the data: p(mean) = 1; identical replicates: 0.5
    assert (scores.ppc_pvalues(y_rep + 10, y_obs)["mean"] == 1).all()
    assert (scores.ppc_pvalues(np.repeat(y_obs[None], 3, 0), y_obs)["std"] == 0.5).all()
    ar = np.cumsum(rng.standard_normal((4, 200, 1)), axis=1)  # a random walk: autocorrelation near 1
    assert scores.lag1_autocorrelation(ar, axis=-2).min() > 0.8
    share = scores.predictive_interval_share(y_rep, y_obs, 0.9)
    assert share.shape == (2,) and np.all(np.abs(share - 0.9) < 0.06)


def test_std_recalibration_on_synthetic():
    rng = np.random.default_rng(3)
    samples = rng.standard_normal((500, 3000, 2))  # predictive N(0, 1) ...
    truth = rng.standard_normal((3000, 2)) * np.array([2.0, 0.5])  # ... truth N(0, 2^2) and N(0, 0.5^2)
    mask = np.ones_like(truth, bool)
    groups = {"a": (0,), "b": (1,)}
    r = StdRecalibration(0.9).fit(samples, truth, mask, groups)
    assert r.factors_["a"] == pytest.approx(2.0, rel=0.08) and r.factors_["b"] == pytest.approx(0.5, rel=0.08)
    fixed = r.apply(samples, groups)
    for j in (0, 1):
        assert scores.coverage(fixed[..., j], truth[:, j], 0.9) == pytest.approx(0.9, abs=0.005)
    with pytest.raises(ValueError, match="not fitted"):
        StdRecalibration().apply(samples, groups)


def _gaussian_crps_formula(mu, sd, y):
    # Gneiting & Raftery (2007), eq. 21, with the normal pdf and cdf written out
    z = (y - mu) / sd
    pdf = np.exp(-0.5 * z**2) / np.sqrt(2 * np.pi)
    cdf = 0.5 * (1 + np.vectorize(math.erf)(z / np.sqrt(2)))
    return sd * (z * (2 * cdf - 1) + 2 * pdf - 1 / np.sqrt(np.pi))


def test_library_scores_equal_the_formulas():
    rng = np.random.default_rng(4)
    mu, sd, y = rng.normal(size=50), rng.uniform(0.1, 3.0, 50), rng.normal(scale=2.0, size=50)
    # Gaussian CRPS (scipy's pdf / cdf) = the closed form = the empirical CRPS of many draws
    assert scores.gaussian_crps(mu, sd, y) == pytest.approx(_gaussian_crps_formula(mu, sd, y).mean(), rel=1e-12)
    draws = mu + sd * rng.standard_normal((20000, 50))
    empirical = crps_empirical(torch.as_tensor(draws), torch.as_tensor(y)).numpy()
    np.testing.assert_allclose(empirical, _gaussian_crps_formula(mu, sd, y), rtol=0.03, atol=0.005)
    assert scores.crps(draws, y) == pytest.approx(empirical.mean(), rel=1e-12)
    # Gaussian NLL (scipy's logpdf) = the formula
    nll = 0.5 * ((y - mu) / sd) ** 2 + np.log(sd) + 0.5 * np.log(2 * np.pi)
    assert scores.gaussian_nll(mu, sd, y) == pytest.approx(nll.mean(), rel=1e-12)
    # normal quantiles (scipy) = torch's inverse cdf; central intervals = numpy's linear quantiles
    for p in (0.55, 0.75, 0.95, 0.975, 0.995):
        z = torch.distributions.Normal(0.0, 1.0).icdf(torch.tensor(p, dtype=torch.float64)).item()
        assert scores.normal_quantile(p) == pytest.approx(z, rel=1e-12)
        assert scores.normal_quantile(p) == pytest.approx(norm.ppf(p), rel=0)
    lo, hi = scores.central_interval(draws, 0.9)
    srt = np.sort(draws, axis=0)
    pos = 0.05 * (len(draws) - 1)
    k, w = int(pos), pos - int(pos)
    np.testing.assert_allclose(lo, (1 - w) * srt[k] + w * srt[k + 1], rtol=1e-12)
    assert (hi > lo).all()


def test_one_scoring_loop_for_samples_gaussians_and_points():
    rng = np.random.default_rng(5)
    truth = rng.normal(size=(300, 3))
    truth[::7, 1] = np.nan  # unlabelled
    mask = np.isfinite(truth)
    groups, units = {"a": (0, 1), "b": (2,)}, ("mm", "mm", "N")
    draws = rng.normal(size=(400, 300, 3))
    rows = scores.score_groups(scores.SampleForecast(draws), truth, mask, groups, units)
    assert [r["group"] for r in rows] == ["a", "b"] and [r["unit"] for r in rows] == ["mm", "N"]
    idx, m = [0, 1], mask[:, [0, 1]]
    assert rows[0]["cover90"] == scores.coverage(draws[..., idx], truth[:, idx], 0.9, m)
    assert rows[0]["crps"] == scores.crps(draws[..., idx], truth[:, idx], m)
    assert rows[0]["nll"] == scores.gaussian_nll(draws.mean(0)[:, idx], draws.std(0)[:, idx], truth[:, idx], m)
    assert rows[0]["rmse"] == pytest.approx(np.sqrt(np.mean((draws.mean(0)[:, idx][m] - truth[:, idx][m]) ** 2)))
    loc, scale = np.zeros((300, 3)), np.ones((300, 3))
    g = scores.score_groups(scores.GaussianForecast(loc, scale), truth, mask, groups, units)[1]
    assert g["cover50"] == scores.gaussian_coverage(loc[:, 2], scale[:, 2], truth[:, 2], 0.5, mask[:, 2])
    assert g["crps"] == scores.gaussian_crps(loc[:, 2], scale[:, 2], truth[:, 2], mask[:, 2])
    p = scores.score_groups(scores.PointForecast(loc), truth, mask, groups, units)[0]
    assert np.isnan([p["cover50"], p["cover90"], p["cover95"], p["nll"]]).all()
    assert p["crps"] == pytest.approx(np.abs(truth[:, idx][m]).mean()) and p["rmse"] == pytest.approx(
        np.sqrt((truth[:, idx][m] ** 2).mean())
    )
    assert scores.unit_of(units, (0, 2)) == "mixed"
