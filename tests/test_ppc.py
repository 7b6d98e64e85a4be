"""Posterior predictive checks, ArviZ export, calibration and the CLI, on a smoke checkpoint."""

import dataclasses
import json

import numpy as np
import pytest
import torch

from dsvb_pyro import ppc
from dsvb_pyro.data.io import load_dataset
from dsvb_pyro.data.schema import Recording
from dsvb_pyro.estimator import Estimator
from dsvb_pyro.evaluation import calibration, predictive
from dsvb_pyro.evaluation.arviz_export import import_arviz


# ---------------------------------------------------------------------------- on a smoke checkpoint
@pytest.fixture(scope="module")
def run_dir(smoke_run):
    return smoke_run


@pytest.fixture(scope="module")
def cli_out(run_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("ppc_out")
    # run from elsewhere: the relative data path in the checkpoint is found above the run folder
    rc = ppc.main(["--checkpoint", str(run_dir), "--out", str(out), "--samples", "20", "--windows", "3", "--seed", "1"])
    assert rc == 0
    return out


def test_cli_netcdf_opens_with_arviz_and_has_the_groups(cli_out, run_dir):
    az = import_arviz()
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


def test_recalibration_fitted_only_on_source(run_dir, smoke_data_dir):
    loaded = Estimator.load(run_dir / "dsvb-gru")
    ds = load_dataset(smoke_data_dir)
    val, _ = calibration.source_validation_windows(ds, loaded)
    assert len(val) > 0 and (val.domain == 1).all()
    assert set(val.configurations) <= set(loaded.scenario.source)
    r1, _ = calibration.fit_recalibration(loaded, ds, num_samples=10, seed=0)
    # remove every target label (and scramble target measurements): the factors do not move
    recs = dict(ds.recordings)
    for cfg in loaded.scenario.target:
        for split in ("Train", "Test"):
            r = recs[(cfg, split)]
            recs[(cfg, split)] = Recording(r.y[::-1].copy(), np.full_like(r.x, np.nan), np.zeros_like(r.mask), r.time)
    blind = dataclasses.replace(ds, recordings=recs)
    r2, _ = calibration.fit_recalibration(loaded, blind, num_samples=10, seed=0)
    assert r1.factors_ == r2.factors_ and r1.gaussian_factors_ == r2.gaussian_factors_


def test_predictive_through_pyro(run_dir):
    loaded = Estimator.load(run_dir / "dsvb-gru")
    net = loaded.net
    y = torch.rand(3, 7, 2).numpy()
    post = predictive.posterior_predictive(net, y, num_samples=4, seed=0, max_batch=6)  # several Predictive calls
    assert post["x"].shape == (4, 3, 7, 22) and post["y"].shape == (4, 3, 7, 2)
    again = predictive.posterior_predictive(net, y, num_samples=4, seed=0, max_batch=6)
    np.testing.assert_array_equal(post["y"], again["y"])
    prior = predictive.prior_predictive(net, num_samples=2, windows=3, steps=5, seed=0)
    assert prior["x"].shape == (2, 3, 5, 22) and prior["y"].shape == (2, 3, 5, 2)
    # stitched windows keep the whole first window and the last `stride` steps of each later one
    s = predictive.series_posterior(net, torch.rand(50, 2).numpy(), 5, seq_len=20, stride=5)
    assert s["samples"].shape == (5, 20 + 6 * 5, 22) and s["loc"].shape == (50, 22)
    w = predictive.series_posterior(net, torch.rand(50, 2).numpy(), 5, seq_len=20, whole=True)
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


@pytest.fixture(scope="module")
def two_models_idata(run_dir, smoke_data_dir, tmp_path_factory):
    """InferenceData of the smoke DSVB-GRU and of a smoke DSVB-LSTM fitted on the same data, on the same test
    windows."""
    from dsvb_pyro import fit
    from dsvb_pyro.evaluation.arviz_export import to_inference_data

    other = tmp_path_factory.mktemp("lstm_run") / "run"
    data = smoke_data_dir
    assert (
        fit.main(
            [
                "--preset",
                "smoke",
                "--method",
                "dsvb",
                "--rnn",
                "lstm",
                "--data",
                str(data),
                "--out",
                str(other),
                "--no-progress",
            ]
        )
        == 0
    )
    ds = load_dataset(data)
    out = {}
    for name, model_dir in (("gru", run_dir / "dsvb-gru"), ("lstm", other / "dsvb-lstm")):
        loaded = Estimator.load(model_dir)
        win = predictive.ppc_windows(ds, loaded, "Test", 2)
        post = predictive.posterior_predictive(loaded.net, win.y_scaled, num_samples=30, seed=0)
        out[name] = to_inference_data(loaded, win, post)
        if name == "gru":
            out["gru_parts"] = (loaded, post)
    return out


def test_log_likelihood_group_for_loo_and_compare(two_models_idata, cli_out, smoke_data_dir):
    az = import_arviz()
    idata = two_models_idata["gru"]
    ll, obs = idata.log_likelihood["y"], idata.observed_data["y"]
    assert ll.dims == ("chain", "draw") + obs.dims and ll.sizes["draw"] == 30
    for d in obs.dims:
        assert (ll[d].values == obs[d].values).all()
    assert (ll["domain"].values == obs["domain"].values).all() and np.isfinite(ll.values).all()
    # the density of the physical y: the scaled density plus log |dy_scaled / dy| per measurement
    loaded, post = two_models_idata["gru_parts"]
    log_a = -np.log(loaded.scalers.y.inverse_scale(np.ones(len(loaded.measurement_names))))
    np.testing.assert_allclose(ll.values[0], post["log_likelihood"] + log_a, rtol=1e-12)
    # pointwise values sum to the likelihood site's log density of each window (draw 0)
    from pyro import poutine

    win = predictive.ppc_windows(load_dataset(smoke_data_dir), loaded, "Test", 2)
    y, x = torch.as_tensor(win.y_scaled), torch.as_tensor(post["x"][0])
    tr = poutine.trace(poutine.condition(loaded.net.model, data={"x": x})).get_trace(y)
    site = tr.nodes["y"]["fn"].log_prob(y).detach().double().numpy()
    np.testing.assert_allclose(post["log_likelihood"][0].sum((-2, -1)), site, rtol=1e-5)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # few draws: Pareto k warnings
        loo = az.loo(idata, pointwise=True)
        assert np.isfinite(loo.elpd_loo) and loo.n_data_points == obs.size
        table = az.compare({"a": two_models_idata["gru"], "b": two_models_idata["lstm"]})
    assert set(table.index) == {"a", "b"} and np.isfinite(table["elpd_loo"]).all()
    # the CLI's netCDF carries the group too
    saved = az.from_netcdf(str(cli_out / "ppc.nc"))
    assert "log_likelihood" in saved.groups() and saved.log_likelihood["y"].dims == (
        "chain",
        "draw",
        "window",
        "time",
        "measurement",
    )


def test_model_folders_are_found_by_label_in_fit_and_grid_layouts(tmp_path):
    """A fit run folder: the paper's DSVB first, then DSVB+, and the baselines named by their labels;
    a grid's seed folder: its sibling seeds are other runs of the same method, not baselines."""
    from dsvb_pyro.evaluation.model_folders import find_model_dirs

    for sub in (
        "run/dsvb+-gru",
        "run/gru",
        "run/oracle-gru",
        "run/notes",
        "grid/dsvb+-gru/seed0",
        "grid/dsvb+-gru/seed1",
    ):
        (tmp_path / sub).mkdir(parents=True)
        (tmp_path / sub / "model.pt").write_bytes(b"")
    dsvb, baselines = find_model_dirs(tmp_path / "run")
    assert dsvb.name == "dsvb+-gru" and set(baselines) == {"gru", "oracle-gru"}
    (tmp_path / "run" / "dsvb-gru").mkdir()
    (tmp_path / "run" / "dsvb-gru" / "model.pt").write_bytes(b"")
    assert find_model_dirs(tmp_path / "run")[0].name == "dsvb-gru"
    dsvb, baselines = find_model_dirs(tmp_path / "grid" / "dsvb+-gru" / "seed0")
    assert dsvb.name == "seed0" and baselines == {}


def test_ppc_takes_the_model_as_the_other_commands_do():
    """`--model` as in predict, stream, adapt and export; `--checkpoint` stays its other name."""
    from pathlib import Path

    assert ppc.build_parser().parse_args(["--model", "x", "--out", "y"]).model == Path("x")
    assert ppc.build_parser().parse_args(["--checkpoint", "x", "--out", "y"]).model == Path("x")
