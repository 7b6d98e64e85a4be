"""The experiment grid (`python -m dsvb_pyro.experiment`) on the smoke preset: CSV, resume, failures, summary,
figures."""

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dsvb_pyro import experiment
from dsvb_pyro.data.simulator import ensure_simulated
from dsvb_pyro.experiments import ExperimentError
from dsvb_pyro.experiments.executors import local_results
from dsvb_pyro.experiments.figures import make_figures
from dsvb_pyro.experiments.grid import run_grid
from dsvb_pyro.experiments.presets import parse_overrides, preset_label, resolve_preset
from dsvb_pyro.experiments.run import run_one
from dsvb_pyro.experiments.store import COLUMNS, append_rows, check_same_data, done_keys, read_runs, run_dir, runs_of
from dsvb_pyro.experiments.tables import paper_table, ratio_table, summary_stem, write_summary
from dsvb_pyro.methods import DSVB_PLUS_ALPHA

EXPECTED = {
    "scenario",
    "method",
    "seed",
    "domain",
    "rmse",
    "rmse_force",
    "rmse_markers",
    "rmse_force_phys",
    "rmse_markers_phys",
    "preset",
    "target_label_s",
    "label_select",
    "labelled_share",
    "wall_s",
    "epochs",
}


@pytest.fixture(scope="module")
def grid(smoke_grid):
    return smoke_grid


def test_grid_writes_rows_histories_models_and_figures(grid):
    assert grid["rc"] == 0
    df = pd.read_csv(grid["csv"])
    assert EXPECTED <= set(df.columns)
    assert len(df) == 4
    assert set(zip(df.method, df.domain)) == {(m, d) for m in ("gru", "dsvb-gru") for d in ("source", "target")}
    assert (
        (df.scenario == 1).all()
        and (df.seed == 0).all()
        and (df.preset == "smoke+scaling=paper").all()
        and (df.epochs == 2).all()
    )
    assert (df.target_label_s == 0.0).all() and (df.label_select == "first").all() and (df.labelled_share == 0.0).all()
    assert np.isfinite(
        df[["rmse", "rmse_force", "rmse_markers", "rmse_force_phys", "rmse_markers_phys", "wall_s"]].to_numpy()
    ).all()
    for m in ("gru", "dsvb-gru"):
        d = run_dir(grid["out"], "smoke+scaling=paper", 1, m, 0)
        hist = json.loads((d / "history.json").read_text())
        assert len(hist) == 2 and (d / "model.pt").exists()
        if m == "dsvb-gru":
            assert {"elbo", "kl", "nll_label", "bce", "disc_acc"} <= set(hist[0])
        # the CSV holds what the saved run's metrics say
        metrics = json.loads((d / "metrics.json").read_text())
        row = df[(df.method == m) & (df.domain == "target")].iloc[0]
        assert row.rmse == pytest.approx(metrics["target"]["rmse"])
    # coverage of the encoder's 90 % interval: DSVB rows only, a share
    cov = df[["coverage90_force", "coverage90_markers"]]
    assert cov[df.method == "gru"].isna().all().all()
    assert ((cov[df.method == "dsvb-gru"] >= 0) & (cov[df.method == "dsvb-gru"] <= 1)).all().all()
    for name in ("fig3_force_tip_smoke.png", "fig4_tsne_smoke.png", "training_curves_smoke.png"):
        assert (grid["fig"] / name).stat().st_size > 1000
    md = (grid["csv"].parent / "runs_summary.md").read_text()
    assert "| dsvb-gru" in md and "S1 target/GRU" in md
    assert "\\begin{tabular}" in (grid["csv"].parent / "runs_summary.tex").read_text()


def test_second_invocation_skips_finished_runs(grid, capsys):
    before = grid["csv"].read_text()
    assert experiment.main(grid["argv"] + ["--no-figures"]) == 0
    assert grid["csv"].read_text() == before
    assert "0 runs to do, 2 already in" in capsys.readouterr().out


def test_runs_on_other_data_are_not_added_to_the_csv(grid, tmp_path, capsys):
    """One CSV, one data set: the rows say which simulator made their data, and a grid on other data is refused."""
    df = pd.read_csv(grid["csv"])
    from dsvb_pyro.data.simulator import SIMULATOR_VERSION

    assert set(df.simulator.astype(str)) == {SIMULATOR_VERSION}
    assert f"Data of simulator {SIMULATOR_VERSION}; seeds 0;" in (grid["csv"].parent / "runs_summary.md").read_text()
    older = tmp_path / "older.csv"
    df.assign(simulator="1.1.0").to_csv(older, index=False)
    argv = [a if a != str(grid["csv"]) else str(older) for a in grid["argv"]] + ["--no-figures"]
    assert experiment.main(argv) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert (
        len(err) == 1
        and f"holds runs on data of simulator 1.1.0; these data are simulator {SIMULATOR_VERSION}" in err[0]
    )
    df.drop(columns="simulator").to_csv(older, index=False)  # a CSV of dsvb_pyro < 0.3.0 cannot tell
    assert experiment.main(argv) == 3
    assert "unknown (rows written before dsvb_pyro 0.3.0)" in capsys.readouterr().err
    # rows on a user's table (no simulator: an empty cell) accept more runs on such data, not on simulated data
    user = tmp_path / "user.csv"
    df.assign(simulator="").to_csv(user, index=False)
    check_same_data(user, "")
    with pytest.raises(ExperimentError, match="holds runs on data of simulator none \\(not simulated\\)"):
        check_same_data(user, SIMULATOR_VERSION)


def test_failed_run_is_reported_and_the_grid_goes_on(grid, capsys):
    csv = grid["root"] / "fail" / "runs.csv"
    out = grid["root"] / "fail_runs"
    res = run_grid(
        [1],
        ["no-such-method", "gru"],
        [3],
        preset="smoke",
        workers=1,
        csv_path=csv,
        out=out,
        data=grid["data"],
        progress=False,
    )
    assert res["failed"] == ["S1 no-such-method seed 3"] and res["done"] == 1
    df = pd.read_csv(csv)
    assert set(df.method) == {"gru"} and len(df) == 2
    assert "unknown method 'no-such-method'" in (out / "failures.log").read_text()
    assert "FAILED S1 no-such-method seed 3" in capsys.readouterr().out
    # the CLI refuses unknown methods up front, with argparse's one-line error
    with pytest.raises(SystemExit):
        experiment.main(["--methods", "no-such-method"])


def test_interrupting_the_local_pool_ends_its_workers(grid, tmp_path):
    """Closing the local executor mid-grid (as Ctrl-C does) ends its workers at once: their runs do not finish."""
    import multiprocessing as mp
    import time

    before = set(mp.active_children())
    long = {
        "scenario": 1,
        "method": "dsvb-gru",
        "seed": 0,
        "preset": "smoke+epochs=500",
        "data": str(grid["data"]),
        "dir": str(tmp_path / "long"),
        "workers": 2,
    }
    bad = {**long, "method": "no-such-method", "dir": str(tmp_path / "bad")}
    runs = local_results([long, bad], 2)
    sp, res = next(runs)  # the bad run fails at once, while the long one trains
    assert sp["method"] == "no-such-method" and "unknown method" in res["error"]
    runs.close()

    def ours():
        return [p for p in mp.active_children() if p not in before]

    deadline = time.monotonic() + 30
    while ours() and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not ours()
    assert not (tmp_path / "long" / "metrics.json").exists()


def test_a_grid_run_starts_after_its_first_stage_in_the_same_grid(grid, tmp_path):
    """dsvb+-gru-ft waits for the grid's dsvb+-gru of its cell (it resumes from that run instead of training
    the same first stage beside it); a first stage outside the grid holds nothing back."""
    from dsvb_pyro.experiments.grid import grid_specs

    labelled = "fast+target_label_s=30.0"
    specs, _ = grid_specs([1], ["dsvb+-gru", "dsvb+-gru-ft", "gru"], [0], labelled, tmp_path, tmp_path / "o", set(), 2)
    by = {sp["method"]: sp for sp in specs}
    assert by["dsvb+-gru-ft"]["after"] == by["dsvb+-gru"]["dir"]
    assert by["dsvb+-gru"]["after"] is None and by["gru"]["after"] is None
    after, _ = grid_specs(
        [1], ["dsvb+-gru", "dsvb+-gru-ft"], [0], labelled + "+pretrain_labels=False", tmp_path, tmp_path / "o", set(), 2
    )
    assert [sp["after"] for sp in after] == [None, None]  # its first stage is the zero-shot run: another grid
    # The local pool: the second run fails at once, but only after the first has finished.
    first = {
        "scenario": 1,
        "method": "gru",
        "seed": 0,
        "preset": "smoke",
        "data": str(grid["data"]),
        "dir": str(tmp_path / "first"),
        "workers": 2,
    }
    second = {**first, "method": "no-such-method", "dir": str(tmp_path / "second"), "after": first["dir"]}
    order = [(sp["dir"], "rows" in res) for sp, res in local_results([second, first], 2)]
    assert order == [(first["dir"], True), (second["dir"], False)]


def test_figures_draw_the_runs_the_csv_lists(grid, tmp_path):
    """The figures' runs come from the CSV: its (method, seed) per scenario; saved runs it does not list are not
    drawn."""
    df = pd.read_csv(grid["csv"])
    assert runs_of(df, "smoke+scaling=paper", 1) == {"dsvb-gru": [0], "gru": [0]}
    assert runs_of(df, "smoke+scaling=paper", 2) == {} and runs_of(df, "fast", 1) == {}
    said = []
    empty = tmp_path / "empty_runs.csv"
    df.iloc[:0].to_csv(empty, index=False)
    written = make_figures(
        empty, grid["out"], tmp_path / "fig", "smoke+scaling=paper", [1], grid["data"], say=said.append
    )
    assert written == [] and "Fig. 3 and t-SNE skipped" in said[0]


def test_summary_mean_std_and_ratios_match_hand_computation(tmp_path):
    vals = {  # (method, domain) -> rmse per seed
        ("gru", "source"): [0.10, 0.12, 0.14],
        ("gru", "target"): [0.30, 0.20, 0.40],
        ("dsvb-gru", "source"): [0.11, 0.13, 0.15],
        ("dsvb-gru", "target"): [0.15, 0.18, 0.12],
    }
    rows = [
        {
            "scenario": 2,
            "method": m,
            "seed": s,
            "domain": d,
            "rmse": v,
            "rmse_force": v / 2,
            "rmse_markers": v,
            "preset": "fast",
            "wall_s": 10.0,
            "epochs": 25,
        }
        for (m, d), vs in vals.items()
        for s, v in enumerate(vs)
    ]
    csv = tmp_path / "runs.csv"
    append_rows(csv, rows)
    s = write_summary(csv)
    assert s["md"] == tmp_path / "runs_summary.md"
    long = s["long"]
    for (m, d), vs in vals.items():
        r = long[(long.method == m) & (long.domain == d)].iloc[0]
        mean = sum(vs) / 3
        std = math.sqrt(sum((v - mean) ** 2 for v in vs) / 2)
        assert r.n == 3 and r.rmse_mean == pytest.approx(mean) and r.rmse_std == pytest.approx(std)
    t1 = paper_table(long, "fast")
    assert t1.loc["gru", "S2 target"] == "0.3000 ± 0.1000"
    assert t1.loc["dsvb-gru", "S2 source"] == "0.1300 ± 0.0200"
    rt = ratio_table(long, "fast")
    assert rt.loc["dsvb-gru", "S2 target/GRU"] == pytest.approx(0.15 / 0.30, abs=1e-3)
    assert rt.loc["gru", "S2 target/source"] == pytest.approx(0.30 / 0.12, abs=1e-3)
    assert rt.loc["dsvb-gru", "S2 source/GRU"] == pytest.approx(0.13 / 0.12, abs=1e-3)
    md = s["md"].read_text()
    assert "0.3000 ± 0.1000" in md and "S2: DSVB-GRU target/GRU 0.500" in md and ": met" in md
    assert "0.3000 $\\pm$ 0.1000" in s["tex"].read_text()
    # resumability keys come from the CSV (and the alpha each run trained with: 0 for these)
    assert done_keys(csv) == {(2, m, k, "fast", 0.0) for m in ("gru", "dsvb-gru") for k in range(3)}


def test_a_dsvb_plus_row_of_an_older_version_is_alpha_10_and_not_a_finished_alpha_100_run(tmp_path):
    """`dsvb+-gru` means alpha 100; rows written before 0.5.0 without an alpha in the preset ran alpha 10:
    the CSV reads them so, and the grid does not take them for finished runs of alpha 100."""
    from dsvb_pyro.experiments.grid import grid_specs
    from dsvb_pyro.experiments.store import run_alpha

    rows = [
        {"scenario": 1, "method": "dsvb+-gru", "seed": 0, "domain": d, "rmse": 0.1, "preset": "fast", "version": v}
        for v in ("0.3.3",)
        for d in ("source", "target")
    ]
    csv = tmp_path / "runs.csv"
    append_rows(csv, rows)
    assert set(read_runs(csv)["alpha"]) == {10.0}
    assert run_alpha("dsvb+-gru", "fast") == 100.0 and run_alpha("dsvb+-gru", "fast+posterior_label_weight=3.0") == 3.0
    specs, skipped = grid_specs([1], ["dsvb+-gru"], [0], "fast", tmp_path, tmp_path / "out", done_keys(csv), 1)
    assert skipped == 0 and len(specs) == 1


def test_training_overrides_name_the_preset_column(capsys):
    label = preset_label("fast", parse_overrides(["target_share=0.3", "adv_weight=10"]))
    assert label == "fast+adv_weight=10.0+target_share=0.3"
    p = resolve_preset(label)
    assert p.train.adv_weight == 10.0 and p.train.target_share == 0.3 and p.train.stride == 10
    assert experiment.main(["--set", "no_such=1", "--summary-only"]) == 3
    assert "not a training or model setting" in capsys.readouterr().err
    assert experiment.main(["--set", "target_share=2", "--summary-only"]) == 3
    assert "target_share must be in [0, 1)" in capsys.readouterr().err


def test_summary_is_named_after_its_csv(tmp_path):
    """A development CSV next to the evaluation one must not overwrite table1.md."""
    assert summary_stem(tmp_path / "table1_runs.csv") == tmp_path / "table1"
    assert summary_stem(tmp_path / "dev_runs.csv") == tmp_path / "dev"
    assert summary_stem(tmp_path / "dev.csv") == tmp_path / "dev_summary"
    assert summary_stem(tmp_path / "_runs.csv") == tmp_path / "_runs_summary"


def test_grid_scaling_and_windows_name_the_preset_column(tmp_path):
    """The grid scales as fit does unless told otherwise (--scaling paper: the paper's), and windows in seconds are
    recorded in samples."""
    from dsvb_pyro.cli.requests import request_from
    from dsvb_pyro.experiment import build_parser
    from dsvb_pyro.workflows.experiment import ExperimentRequest, _window_settings

    args = build_parser().parse_args([])
    assert args.scaling == "standard"
    assert build_parser().parse_args(["--scaling", "paper"]).scaling == "paper"
    assert resolve_preset("fast+scaling=paper").train.scaling == "paper"
    assert resolve_preset("fast").train.scaling == "standard"  # the preset alone: fit's default
    args = build_parser().parse_args(["--window", "50", "--stride", "5", "--eval-stride", "2"])
    assert _window_settings(request_from(args, ExperimentRequest)) == {"seq_len": 50, "stride": 5, "eval_stride": 2}
    ensure_simulated(tmp_path / "d", train_len=300, test_len=100, progress=False)
    args = build_parser().parse_args(
        ["--window", "8s", "--stride", "1s", "--data", str(tmp_path / "d"), "--no-progress"]
    )
    assert _window_settings(request_from(args, ExperimentRequest)) == {"seq_len": 80, "stride": 10}  # the PSF: 10 Hz


def test_set_overrides_training_and_model_settings():
    over = parse_overrides(["adv_weight=10", "decoder_memory=false"])
    assert over == {"adv_weight": 10.0, "decoder_memory": False}
    label = preset_label("fast", over)
    assert label == "fast+adv_weight=10.0+decoder_memory=False"
    preset = resolve_preset(label)  # the CSV's preset column names the settings it ran with
    assert preset.train.adv_weight == 10.0 and preset.model.decoder_memory is False
    for bad in ("rnn=lstm", "decoder_memory=maybe", "adv_weight=ten", "nosuch=1"):
        with pytest.raises(ExperimentError, match=bad.split("=")[0]):
            parse_overrides([bad])


def test_ray_executor_gives_the_local_executors_rows(grid, tmp_path):
    """--executor ray: each run a Ray task on a local Ray (2 CPUs); the driver writes the CSV; same rows as local."""
    pytest.importorskip("ray", reason="the ray extra is not installed (pip install -e '.[ray]'); CI installs it")
    csv = tmp_path / "ray_runs.csv"
    res = run_grid(
        [1],
        ["gru", "dsvb-gru"],
        [0],
        preset="smoke+scaling=paper",
        workers=2,
        csv_path=csv,
        out=tmp_path / "runs",
        data=grid["data"],
        progress=False,
        executor="ray",
        ray_options={"num_cpus": 2, "object_store_memory": 100 * 2**20},
    )
    assert res["done"] == 2 and not res["failed"]
    key = ["method", "domain"]
    ours = pd.read_csv(csv).sort_values(key).reset_index(drop=True)
    local = pd.read_csv(grid["csv"]).sort_values(key).reset_index(drop=True)
    metrics = ["rmse", "rmse_force", "rmse_markers", "rmse_force_phys", "rmse_markers_phys"]
    pd.testing.assert_frame_equal(ours[key + metrics + ["epochs"]], local[key + metrics + ["epochs"]])
    # resuming skips what the CSV holds, whichever executor wrote it
    again = run_grid(
        [1],
        ["gru", "dsvb-gru"],
        [0],
        preset="smoke+scaling=paper",
        workers=2,
        csv_path=csv,
        out=tmp_path / "runs",
        data=grid["data"],
        progress=False,
        executor="ray",
        ray_options={"num_cpus": 2, "object_store_memory": 100 * 2**20},
    )
    assert again["done"] == 0 and again["skipped"] == 2


def test_ray_options_need_the_ray_executor(capsys):
    rc = experiment.main(
        [
            "--preset",
            "smoke",
            "--scenarios",
            "1",
            "--methods",
            "gru",
            "--seeds",
            "0",
            "--gpus-per-task",
            "1",
            "--csv",
            "/nonexistent/x.csv",
            "--no-figures",
        ]
    )
    assert rc == 3 and "need --executor ray" in capsys.readouterr().err


def test_dsvb_plus_is_dsvb_with_labels_on_the_encoder_mean(grid, tmp_path):
    from dsvb_pyro.estimator import Estimator

    spec = {
        "scenario": 1,
        "method": "dsvb+-gru",
        "seed": 0,
        "preset": "smoke+scaling=paper",
        "data": str(grid["data"]),
        "dir": str(tmp_path / "plus"),
        "workers": 1,
    }
    res = run_one(spec)
    assert "rows" in res, res.get("error")
    assert [r["method"] for r in res["rows"]] == ["dsvb+-gru", "dsvb+-gru"]
    loaded = Estimator.load(tmp_path / "plus")
    assert loaded.label == "dsvb+-gru" and loaded.net.posterior_label_weight == DSVB_PLUS_ALPHA
    assert "dsvb+-gru" not in experiment.build_parser().parse_args([]).methods  # opt-in: not in the Table I default


def test_set_takes_precedence_over_the_method_own_setting(grid, tmp_path, capsys):
    """`--set posterior_label_weight=3` trains dsvb+-gru at alpha 3 (the preset column says so), not at the
    method's alpha; an override that would make a method another one is refused before any run starts."""
    from dsvb_pyro.estimator import Estimator

    spec = {
        "scenario": 1,
        "method": "dsvb+-gru",
        "seed": 0,
        "preset": "smoke+posterior_label_weight=3.0+scaling=paper",
        "data": str(grid["data"]),
        "dir": str(tmp_path / "alpha3"),
        "workers": 1,
    }
    res = run_one(spec)
    assert "rows" in res, res.get("error")
    loaded = Estimator.load(tmp_path / "alpha3")
    assert loaded.label == "dsvb+-gru" and loaded.net.posterior_label_weight == 3.0 != DSVB_PLUS_ALPHA
    for setting, method, trained in (
        ("adv_weight=10", "dsvb-gru-nodat", "dsvb-gru"),
        ("posterior_label_weight=0", "dsvb+-gru", "dsvb-gru"),
    ):
        rc = experiment.main(
            [
                "--preset",
                "smoke",
                "--scenarios",
                "1",
                "--methods",
                "gru",
                method,
                "--seeds",
                "0",
                "--set",
                setting,
                "--csv",
                str(tmp_path / "x.csv"),
                "--data",
                str(grid["data"]),
                "--out",
                str(tmp_path / "refused"),
                "--no-figures",
                "--no-progress",
            ]
        )
        err = capsys.readouterr().err
        assert rc == 3 and f"would train {method} as {trained}" in err, err
    assert not (tmp_path / "x.csv").exists() and not (tmp_path / "refused").exists()


def test_labelled_seconds_and_selection_are_columns_of_their_own(grid, tmp_path):
    """A run given target labels records the budget and the selection as columns; a CSV written before
    those columns existed gets them, on reading, from the preset label that names the same settings."""
    spec = {
        "scenario": 1,
        "method": "gru",
        "seed": 0,
        "preset": "smoke+labelled_share=0.25+label_select=random+scaling=paper+target_label_s=5.0",
        "data": str(grid["data"]),
        "dir": str(tmp_path / "labelled"),
        "workers": 1,
    }
    res = run_one(spec)
    assert "rows" in res, res.get("error")
    assert {(r["target_label_s"], r["label_select"], r["labelled_share"]) for r in res["rows"]} == {
        (5.0, "random", 0.25)
    }
    csv = tmp_path / "new.csv"
    append_rows(csv, res["rows"])
    assert list(pd.read_csv(csv).columns) == list(COLUMNS)
    old = tmp_path / "old.csv"
    df = pd.read_csv(grid["csv"]).drop(columns=["target_label_s", "label_select", "labelled_share"])
    df.loc[0, "preset"] = "smoke+scaling=paper+target_label_s=30.0"
    df.to_csv(old, index=False)
    back = read_runs(old)
    assert back.loc[0, "target_label_s"] == 30.0 and back.loc[1, "target_label_s"] == 0.0
    assert (back.label_select == "first").all() and (back.labelled_share == 0.0).all()


def test_coverage_column_is_the_share_inside_the_encoder_interval(grid):
    """The grid's coverage of a DSVB run is the share of labelled Test states within loc +- 1.645 scale of
    the saved model's predictions, computed here by hand; a point-estimate model has no interval."""
    from dsvb_pyro.data.io import load_dataset
    from dsvb_pyro.data.schema import DataError
    from dsvb_pyro.estimator import Estimator

    data = load_dataset(grid["data"])
    model = Estimator.load(run_dir(grid["out"], "smoke+scaling=paper", 1, "dsvb-gru", 0))
    inside, masks = [], []
    for cfg in model.scenario.target:
        rec = data.get(cfg, "Test")
        pred = model.predict(rec.y)
        n = len(pred.loc)
        inside.append(np.abs(rec.x[:n] - pred.loc) <= 1.6448536 * pred.scale)
        masks.append(rec.mask[:n])
    inside, masks = np.concatenate(inside), np.concatenate(masks)
    idx = list(model.state_groups["force"])
    by_hand = inside[:, idx][masks[:, idx]].mean()
    df = pd.read_csv(grid["csv"])
    row = df[(df.method == "dsvb-gru") & (df.domain == "target")].iloc[0]
    assert row.coverage90_force == pytest.approx(by_hand, abs=1e-6)
    # the 50 % and 80 % intervals cover less than the 90 % one; the width and the interval score are the
    # 90 % interval's, in newtons: the width z * 2 std, the score the width plus 2 / 0.1 times each miss
    assert row.coverage50_force < row.coverage80_force < row.coverage90_force + 1e-9
    x = np.concatenate([data.get(c, "Test").x for c in model.scenario.target])[:, idx]
    preds = [model.predict(data.get(c, "Test").y) for c in model.scenario.target]
    loc = np.concatenate([p.loc for p in preds])[:, idx]
    half = 1.6448536 * np.concatenate([p.scale for p in preds])[:, idx]
    m = masks[:, idx]
    lo, hi = loc - half, loc + half
    score = (hi - lo) + 20.0 * np.clip(lo - x, 0, None) + 20.0 * np.clip(x - hi, 0, None)
    assert row.width90_force == pytest.approx((hi - lo)[m].mean(), rel=1e-4)
    assert row.interval_score90_force == pytest.approx(score[m].mean(), rel=1e-4)
    assert np.isnan(df[(df.method == "gru") & (df.domain == "target")].iloc[0].width90_force)
    assert model.coverage(data, level=0.99)["target"]["force"] >= by_hand  # a wider interval covers no less
    with pytest.raises(DataError, match="point estimate"):
        Estimator.load(run_dir(grid["out"], "smoke+scaling=paper", 1, "gru", 0)).coverage(data)


def test_appending_to_a_csv_without_the_coverage_columns_widens_it(grid, tmp_path):
    """Rows with coverage appended to a CSV written before those columns existed keep their values: the
    file is rewritten with every column, the old rows' coverage left empty and their numbers unchanged."""
    old = tmp_path / "old.csv"
    before = pd.read_csv(grid["csv"]).drop(columns=["coverage90_force", "coverage90_markers"])
    before.to_csv(old, index=False)
    row = {**before.iloc[1].to_dict(), "seed": 7, "coverage90_force": 0.25, "coverage90_markers": 0.5}
    append_rows(old, [row])
    after = pd.read_csv(old)
    assert set(COLUMNS) <= set(after.columns) and len(after) == len(before) + 1
    assert after["coverage90_force"].iloc[:-1].isna().all() and after["coverage90_force"].iloc[-1] == 0.25
    pd.testing.assert_frame_equal(after.iloc[:-1][list(before.columns)], before, check_dtype=False)


@pytest.mark.parametrize(
    "preset, first_preset",
    [
        ("smoke+scaling=paper", "smoke+scaling=paper"),
        # labels after pretraining: the first stage is the zero-shot run of the preset without the label settings
        ("smoke+adapt_epochs=2+pretrain_labels=False+scaling=paper+target_label_s=5.0", "smoke+scaling=paper"),
    ],
)
def test_adapted_dsvb_starts_from_the_finished_dsvb_run_of_the_same_cell(
    grid, tmp_path, monkeypatch, preset, first_preset
):
    """dsvb+-gru-ft after dsvb+-gru in the same grid folder resumes from that run's last checkpoint instead
    of training its first stage again, and gives the rows of a dsvb+-gru-ft run that trained it itself."""
    from dsvb_pyro.training import dsvb_plan, regressor_plan  # noqa: F401

    steps = []
    original = dsvb_plan.DSVBPlan.train_step
    monkeypatch.setattr(
        dsvb_plan.DSVBPlan, "train_step", lambda self, b: steps.append(self.adversarial) or original(self, b)
    )

    def run(out, method, preset=preset):
        spec = {
            "scenario": 1,
            "method": method,
            "seed": 0,
            "preset": preset,
            "data": str(grid["data"]),
            "dir": str(run_dir(out, preset, 1, method, 0)),
            "workers": 1,
        }
        res = run_one(spec)
        assert "rows" in res, res.get("error")
        return pd.DataFrame(res["rows"])

    run(tmp_path / "a", "dsvb+-gru", first_preset)
    steps.clear()
    reused = run(tmp_path / "a", "dsvb+-gru-ft")
    assert steps and not any(steps)  # the adaptation's steps only
    steps.clear()
    alone = run(tmp_path / "b", "dsvb+-gru-ft")
    assert any(steps) and not all(steps)  # both stages
    cols = [
        "domain",
        "rmse",
        "rmse_force_phys",
        "rmse_markers_phys",
        "coverage90_force",
        "coverage90_markers",
        "epochs",
    ]
    pd.testing.assert_frame_equal(reused[cols], alone[cols])


@pytest.mark.parametrize("select", ["uncertain", "diverse"])
def test_gru_gets_the_seconds_the_adapted_dsvb_labels_after_pretraining(grid, tmp_path, select):
    """With an active selection and the labels after pretraining, the GRUs of a cell are given the seconds
    dsvb+-gru-ft labels, chosen by the cell's zero-shot dsvb+-gru; without that run the GRU's row is an
    error that names it."""
    import json

    preset = f"smoke+adapt_epochs=2+label_select={select}+pretrain_labels=False+scaling=paper+target_label_s=5.0"

    def run(out, method, preset=preset):
        d = run_dir(out, preset, 1, method, 0)
        res = run_one(
            {
                "scenario": 1,
                "method": method,
                "seed": 0,
                "preset": preset,
                "data": str(grid["data"]),
                "dir": str(d),
                "workers": 1,
            }
        )
        return res, d

    res, _ = run(tmp_path, "dsvb+-gru", "smoke+scaling=paper")
    assert "rows" in res, res.get("error")
    chosen = {}
    for method in ("dsvb+-gru-ft", "gru", "gru-ft"):
        res, d = run(tmp_path, method)
        assert "rows" in res, res.get("error")
        chosen[method] = json.loads((d / "metrics.json").read_text())["target_labels"]
    assert chosen["dsvb+-gru-ft"]["select"] == select and chosen["gru"] == chosen["dsvb+-gru-ft"] == chosen["gru-ft"]
    res, _ = run(tmp_path / "empty", "gru")
    assert "holds no finished run" in res["error"] and "dsvb+-gru" in res["error"]


def test_a_grid_on_a_table_of_ones_own_gives_paired_ratios_and_keeps_one_table_per_csv(tmp_path, capsys):
    from dsvb_pyro.experiments.store import read_runs

    root = Path(__file__).resolve().parents[1] / "docs" / "examples"
    out = tmp_path / "grid"
    table = ["--data", str(root / "arm.csv"), "--columns", str(root / "arm.toml")]
    argv = [*table, "--source", "free_12", "free_23", "--target", "load_12", "--methods", "gru", "dsvb+"]
    rest = ["--seeds", "0", "1", "--preset", "smoke", "--out", str(out), "--no-progress", "--workers", "1"]
    assert experiment.main([*argv, *rest]) == 0
    printed = capsys.readouterr().out
    rows = read_runs(out / "runs.csv")
    assert set(rows["scenario"].astype(int)) == {0} and set(rows["scenario_name"]) == {"arm"}
    assert len(rows) == 2 * 2 * 2  # methods x seeds x domains
    assert "dsvb+-gru / gru, target (all states, scaled):" in printed and "(2 seeds)" in printed
    # its summary is the table's: no Table I of the paper, no simulator state group left empty
    summary = (out / "runs_summary.md").read_text()
    assert summary.startswith("# Measured runs") and "### Scaled RMSE (all states)" in summary
    assert "Table I" not in summary and "force states" not in summary and "marker states" not in summary
    # another table into the same CSV would mix two robots' means
    other = tmp_path / "other.csv"
    other.write_bytes((root / "arm.csv").read_bytes())
    assert experiment.main(["--data", str(other), *argv[2:], *rest]) == 3
    assert "holds a grid on another table" in capsys.readouterr().err
    # a table needs both sides, and its data
    assert experiment.main([*table, "--source", "free_12", *rest]) == 3
    assert "needs both --source and --target" in capsys.readouterr().err
    assert experiment.main([*argv, "--target", "nope", *rest]) == 3
    assert "nope" in capsys.readouterr().err
