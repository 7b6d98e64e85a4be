"""Posterior predictive checks, ArviZ export, calibration metrics, recalibration, the CLI."""

import dataclasses
import json

import numpy as np
import pytest
import torch

from _smoke import smoke_data, smoke_run
from dsvb_pyro import ppc
from dsvb_pyro.data.io import load_dataset
from dsvb_pyro.data.schema import Recording
from dsvb_pyro.estimator import Estimator


# ---------------------------------------------------------------------------- metrics on synthetic data
def test_coverage_of_calibrated_gaussian():
    rng = np.random.default_rng(0)
    samples = rng.standard_normal((2000, 4000))
    truth = rng.standard_normal(4000)
    for level in (0.5, 0.9, 0.95):
        assert ppc.coverage(samples, truth, level) == pytest.approx(level, abs=0.015)
        assert ppc.gaussian_coverage(np.zeros(4000), np.ones(4000), truth, level) == pytest.approx(level, abs=0.015)
    # too narrow a predictive under-covers; the mask selects elements
    assert ppc.coverage(0.5 * samples, truth, 0.9) < 0.65
    mask = np.zeros(4000, bool)
    mask[:10] = True
    inside = (np.abs(truth) <= 1.6448536) | ~mask
    assert ppc.gaussian_coverage(np.zeros(4000), np.ones(4000), truth, 0.9, mask) == pytest.approx(inside[mask].mean())


def test_crps_and_nll_known_values():
    # two samples {0, 1}, truth 0: E|X - 0| - E|X - X'| / 2 = 0.5 - 0.25
    assert ppc.crps(np.array([[0.0], [1.0]]), np.array([0.0])) == pytest.approx(0.25)
    # one sample: the absolute error
    assert ppc.crps(np.array([[2.5]]), np.array([1.0])) == pytest.approx(1.5)
    # N(0, 1) at its mean: CRPS = 2 phi(0) - 1/sqrt(pi) = 0.23369
    expected = 2 / np.sqrt(2 * np.pi) - 1 / np.sqrt(np.pi)
    rng = np.random.default_rng(1)
    assert ppc.crps(rng.standard_normal((20000, 1)), np.zeros(1)) == pytest.approx(expected, abs=0.01)
    assert ppc.gaussian_crps(0.0, 1.0, 0.0) == pytest.approx(expected, rel=1e-6)
    assert ppc.gaussian_crps(np.zeros(1), 2 * np.ones(1), np.zeros(1)) == pytest.approx(2 * expected, rel=1e-6)
    assert ppc.gaussian_nll(0.0, 1.0, 0.0) == pytest.approx(0.5 * np.log(2 * np.pi))
    assert ppc.gaussian_nll(1.0, 2.0, 3.0) == pytest.approx(0.5 + np.log(2.0) + 0.5 * np.log(2 * np.pi))


def test_ppc_pvalues_in_unit_interval():
    rng = np.random.default_rng(2)
    y_obs = rng.standard_normal((5, 30, 2))
    y_rep = rng.standard_normal((200, 5, 30, 2))
    pv = ppc.ppc_pvalues(y_rep, y_obs)
    assert set(pv) == {"mean", "std", "lag1_autocorr"}
    for v in pv.values():
        assert v.shape == (2,) and ((v >= 0) & (v <= 1)).all()
    # replicates far above the data: p(mean) = 1; identical replicates: 0.5
    assert (ppc.ppc_pvalues(y_rep + 10, y_obs)["mean"] == 1).all()
    assert (ppc.ppc_pvalues(np.repeat(y_obs[None], 3, 0), y_obs)["std"] == 0.5).all()
    ar = np.cumsum(rng.standard_normal((4, 200, 1)), axis=1)  # a random walk: autocorrelation near 1
    assert ppc.lag1_autocorrelation(ar, axis=-2).min() > 0.8
    share = ppc.predictive_interval_share(y_rep, y_obs, 0.9)
    assert share.shape == (2,) and np.all(np.abs(share - 0.9) < 0.06)


def test_std_recalibration_on_synthetic():
    rng = np.random.default_rng(3)
    samples = rng.standard_normal((500, 3000, 2))  # predictive N(0, 1) ...
    truth = rng.standard_normal((3000, 2)) * np.array([2.0, 0.5])  # ... truth N(0, 2^2) and N(0, 0.5^2)
    mask = np.ones_like(truth, bool)
    groups = {"a": (0,), "b": (1,)}
    r = ppc.StdRecalibration(0.9).fit(samples, truth, mask, groups)
    assert r.factors_["a"] == pytest.approx(2.0, rel=0.08) and r.factors_["b"] == pytest.approx(0.5, rel=0.08)
    fixed = r.apply(samples, groups)
    for j in (0, 1):
        assert ppc.coverage(fixed[..., j], truth[:, j], 0.9) == pytest.approx(0.9, abs=0.005)
    with pytest.raises(ValueError, match="not fitted"):
        ppc.StdRecalibration().apply(samples, groups)


# ---------------------------------------------------------------------------- on a smoke checkpoint
@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return smoke_run(tmp_path_factory)


@pytest.fixture(scope="module")
def cli_out(run_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("ppc_out")
    # run from elsewhere: the relative data path in the checkpoint is found above the run folder
    rc = ppc.main(["--checkpoint", str(run_dir), "--out", str(out), "--samples", "20", "--windows", "3", "--seed", "1"])
    assert rc == 0
    return out


def test_cli_netcdf_opens_with_arviz_and_has_the_groups(cli_out, run_dir):
    az = ppc._arviz()
    idata = az.from_netcdf(str(cli_out / "ppc.nc"))
    for g in ("posterior", "posterior_predictive", "observed_data", "constant_data", "prior", "prior_predictive"):
        assert g in idata.groups(), g
    loaded = Estimator.load(run_dir / "dsvb-gru")
    x = idata.posterior["x"]
    assert x.dims == ("chain", "draw", "window", "time", "state")
    assert list(x["state"].values) == list(loaded.state_names)
    assert idata.posterior_predictive["y"].dims == ("chain", "draw", "window", "time", "measurement")
    assert list(idata.observed_data["measurement"].values) == list(loaded.measurement_names)
    assert idata.observed_data["y"].dims == ("window", "time", "measurement")
    assert x.sizes["draw"] == 20 and x.sizes["time"] == loaded.preset.train.seq_len
    n_cfg = len(loaded.scenario.source) + len(loaded.scenario.target)
    assert x.sizes["window"] == 3 * n_cfg
    assert set(idata.observed_data["domain"].values.astype(str)) == {"source", "target"}
    truth = idata.constant_data["x_true"]
    assert truth.dims == ("window", "time", "state") and np.isfinite(truth.values).all()  # simulated: fully labelled
    # physical units: markers in mm, tens of mm along the finger
    assert np.nanmax(np.abs(truth.sel(state="marker_10_z").values)) > 20
    assert json.loads(idata.posterior.attrs["units"])["force_x"] == "N"


def test_cli_tables_and_figures(cli_out):
    import pandas as pd

    cal = pd.read_csv(cli_out / "calibration.csv")
    assert {"method", "domain", "group", "cover50", "cover90", "cover95", "crps", "nll"} <= set(cal.columns)
    assert set(cal["domain"]) == {"source", "target"} and set(cal["group"]) == {"force", "markers"}
    dsvb = cal[cal["method"] == "dsvb-gru"]
    assert ((dsvb[["cover50", "cover90", "cover95"]] >= 0) & (dsvb[["cover50", "cover90", "cover95"]] <= 1)).all().all()
    assert (dsvb["cover50"] <= dsvb["cover90"]).all() and (dsvb["cover90"] <= dsvb["cover95"]).all()
    gru = cal[cal["method"] == "gru"]
    assert len(gru) == 4 and gru["cover90"].isna().all() and gru["note"].str.contains("no uncertainty").all()
    md = (cli_out / "calibration.md").read_text()
    assert "no uncertainty" in md and "none (point estimate)" in md and "n/a" in md
    summary = pd.read_csv(cli_out / "ppc_summary.csv")
    for c in ("p_mean", "p_std", "p_lag1_autocorr", "in_90pct_interval"):
        assert summary[c].between(0, 1).all()
    for f in ("ppc_kde", "ppc_timeseries", "reliability", "state_bands"):
        assert (cli_out / "figures" / f"{f}.png").stat().st_size > 1000
    rec = json.loads((cli_out / "recalibration.json").read_text())
    assert set(rec["factors"]) == {"force", "markers"} and all(v > 0 for v in rec["factors"].values())


def test_cli_bad_input_exit_codes(run_dir, tmp_path, capsys):
    assert ppc.main(["--checkpoint", str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 3
    assert "does not exist" in capsys.readouterr().err
    assert ppc.main(["--checkpoint", str(run_dir / "gru"), "--out", str(tmp_path / "o")]) == 3
    assert "DSVB checkpoint" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:  # a flag value out of range: argparse, usage error
        ppc.main(["--checkpoint", str(run_dir), "--out", str(tmp_path / "o"), "--samples", "1"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--samples" in err


def test_recalibration_fitted_only_on_source(run_dir, tmp_path_factory):
    loaded = Estimator.load(run_dir / "dsvb-gru")
    ds = load_dataset(smoke_data(tmp_path_factory))
    val, _ = ppc.source_validation_windows(ds, loaded)
    assert len(val) > 0 and (val.domain == 1).all()
    assert set(val.configurations) <= set(loaded.scenario.source)
    r1, _ = ppc.fit_recalibration(loaded, ds, num_samples=10, seed=0)
    # remove every target label (and scramble target measurements): the factors do not move
    recs = dict(ds.recordings)
    for cfg in loaded.scenario.target:
        for split in ("Train", "Test"):
            r = recs[(cfg, split)]
            recs[(cfg, split)] = Recording(r.y[::-1].copy(), np.full_like(r.x, np.nan), np.zeros_like(r.mask), r.time)
    blind = dataclasses.replace(ds, recordings=recs)
    r2, _ = ppc.fit_recalibration(loaded, blind, num_samples=10, seed=0)
    assert r1.factors_ == r2.factors_ and r1.gaussian_factors_ == r2.gaussian_factors_


def test_predictive_through_pyro(run_dir):
    loaded = Estimator.load(run_dir / "dsvb-gru")
    net = loaded.method.net
    y = torch.rand(3, 7, 2).numpy()
    post = ppc.posterior_predictive(net, y, num_samples=4, seed=0, max_batch=6)  # several Predictive calls
    assert post["x"].shape == (4, 3, 7, 22) and post["y"].shape == (4, 3, 7, 2)
    again = ppc.posterior_predictive(net, y, num_samples=4, seed=0, max_batch=6)
    np.testing.assert_array_equal(post["y"], again["y"])
    prior = ppc.prior_predictive(net, num_samples=2, windows=3, steps=5, seed=0)
    assert prior["x"].shape == (2, 3, 5, 22) and prior["y"].shape == (2, 3, 5, 2)
    # stitched windows keep the whole first window and the last `stride` steps of each later one
    s = ppc.series_posterior(net, torch.rand(50, 2).numpy(), 5, seq_len=20, stride=5)
    assert s["samples"].shape == (5, 20 + 6 * 5, 22) and s["loc"].shape == (50, 22)
    w = ppc.series_posterior(net, torch.rand(50, 2).numpy(), 5, seq_len=20, whole=True)
    assert w["samples"].shape == (5, 50, 22)


def test_cli_refuses_data_that_changed_since_training(run_dir, tmp_path, capsys):
    import shutil

    copy = run_dir.parent / "run_changed"  # next to the original: the relative data path is still found above it
    shutil.copytree(run_dir, copy, dirs_exist_ok=True)
    cfg = json.loads((copy / "config.json").read_text())
    cfg["data_meta"]["simulator_version"] = "0.0.1"
    (copy / "config.json").write_text(json.dumps(cfg))
    assert ppc.main(["--checkpoint", str(copy), "--out", str(tmp_path / "o"), "--samples", "5", "--no-figures"]) == 3
    assert "not those the model was trained on" in capsys.readouterr().err
