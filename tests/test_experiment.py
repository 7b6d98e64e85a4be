"""The experiment grid (`python -m dsvb_pyro.experiment`) on the smoke preset: CSV, resume, failures, summary,
figures."""

import json
import math
import re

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
def grid(tmp_path_factory):
    root = tmp_path_factory.mktemp("experiment")
    data = root / "data"
    ensure_simulated(data, train_len=600, test_len=200, progress=False)
    paths = {
        "root": root,
        "data": data,
        "csv": root / "results" / "runs.csv",
        "out": root / "runs",
        "fig": root / "figures",
    }
    argv = [
        "--scenarios",
        "1",
        "--methods",
        "gru",
        "dsvb-gru",
        "--seeds",
        "0",
        "--preset",
        "smoke",
        "--workers",
        "1",
        "--csv",
        str(paths["csv"]),
        "--out",
        str(paths["out"]),
        "--figures",
        str(paths["fig"]),
        "--data",
        str(data),
        "--no-progress",
        "--tsne-points",
        "60",
    ]
    paths["argv"] = argv
    paths["rc"] = experiment.main(argv)
    return paths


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
    """The grid scales as the paper does unless told otherwise, and windows in seconds are recorded in samples."""
    from dsvb_pyro.cli.requests import request_from
    from dsvb_pyro.experiment import build_parser
    from dsvb_pyro.workflows.experiment import ExperimentRequest, _window_settings

    args = build_parser().parse_args([])
    assert args.scaling == "paper"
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


def _benchmark(name: str):
    """Import benchmarks/<name>.py (the folder is not a package)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_decoder_check_reads_a_grid_run(grid, capsys):
    """benchmarks/decoder_check.py on a saved smoke DSVB run: one line per domain, finite numbers."""
    mod = _benchmark("decoder_check")
    run = run_dir(grid["out"], "smoke+scaling=paper", 1, "dsvb-gru", 0)
    rows = mod.check(str(run), str(grid["data"]), stride=20)
    assert [r["domain"] for r in rows] == ["source", "target"]
    assert all(np.isfinite([r[k] for k in ("posterior", "truth", "shuffled", "constant")]).all() for r in rows)
    with pytest.raises(SystemExit, match="needs a DSVB run"):
        mod.check(str(run_dir(grid["out"], "smoke+scaling=paper", 1, "gru", 0)), str(grid["data"]))


def test_step_profile_splits_a_step_into_its_outermost_calls_and_the_python_between(capsys):
    """benchmarks/step_time.py's --profile table: a step of one product, one nested call and a 20-ms
    Python pause shows the product and the outer call (not the product inside it), and the pause between calls."""
    import time

    import torch

    mod = _benchmark("step_time")
    a, bias = torch.rand(64, 64), torch.rand(64)

    def step():
        a.mm(a)
        torch.nn.functional.linear(a, a, bias)  # aten::linear calls aten::addmm inside
        time.sleep(0.02)

    mod.print_profile(step, 3)
    out = capsys.readouterr().out
    lines = {line.split("ms")[1].strip(): float(line.split("ms")[0]) for line in out.splitlines()[1:]}
    assert {"aten::mm", "aten::linear"} <= set(lines), out
    assert not any(name.startswith("aten::addmm") for name in lines), out  # nested: inside aten::linear
    assert lines["between calls (Python, Pyro)"] >= 19.0, out
    wall = float(out.splitlines()[0].split(": ")[1].split(" ms")[0])
    assert wall >= 20.0 and abs(sum(lines.values()) - wall) < 0.5, out


def test_per_configuration_reads_the_grid(grid, capsys):
    """benchmarks/per_configuration.py: one line per scenario x method found, every configuration named."""
    mod = _benchmark("per_configuration")
    values = mod.collect(grid["out"], "smoke+scaling=paper", 1, "gru")
    assert set(values) == {"osc_tip_30", "rand_tip_30", "osc_rand_30", "rand_rand_60"}
    assert all(len(v) == 1 and np.isfinite(v).all() for v in values.values())
    assert mod.main(["--out", str(grid["out"]), "--preset", "smoke+scaling=paper", "--scenarios", "1"]) == 0
    out = capsys.readouterr().out
    assert "S1 gru" in out and "S1 dsvb-gru" in out and "rand_rand_60" in out
    assert mod.main(["--out", str(grid["out"]), "--preset", "nosuch"]) == 1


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


def _grid_row(scenario, method, seed, domain, seconds, force, markers, share=0.0, select="first"):
    preset = (
        "fast"
        + (f"+label_select={select}" if select != "first" else "")
        + (f"+labelled_share={share}" if share else "")
        + "+scaling=standard"
        + (f"+target_label_s={seconds:.1f}" if seconds else "")
    )
    return {
        "scenario": scenario,
        "method": method,
        "seed": seed,
        "domain": domain,
        "preset": preset,
        "target_label_s": float(seconds),
        "label_select": select,
        "labelled_share": share,
        "rmse_force_phys": force,
        "rmse_markers_phys": markers,
    }


def test_label_efficiency_report_computes_gaps_and_ratios_from_the_rows(tmp_path):
    """benchmarks/label_efficiency.py on constructed rows: the gap closed, the ratio to the best GRU and the
    zero-shot ratios are what the numbers give by hand, and only seeds both methods have count."""
    le = _benchmark("label_efficiency")
    rows = []
    for seed in (0, 1):
        for domain in ("source", "target"):
            rows.append(_grid_row(1, "gru", seed, domain, 0, 1.0 if domain == "target" else 0.1, 10.0))
            rows.append(_grid_row(1, "oracle-gru", seed, domain, 0, 0.2, 2.0))
            rows.append(_grid_row(1, "gru", seed, domain, 30, 0.6, 6.0))
            rows.append(_grid_row(1, "gru-ft", seed, domain, 30, 0.5 + 0.1 * seed, 8.0))
            rows.append(_grid_row(1, "dsvb+-gru", seed, domain, 30, 0.3, 4.0))
            rows.append(_grid_row(1, "gru", seed, domain, 30, 0.4, 7.0, share=0.25))  # a GRU given the same labels
            rows.append(_grid_row(1, "gru", seed, domain, 30, 0.5, 5.0, select="random"))  # other labels: not a rival
            rows.append(_grid_row(1, "dsvb+-gru", seed, domain, 30, 0.25, 4.0, select="random"))
        rows.append(_grid_row(1, "dsvb+-gru", seed, "source", 0, 0.12, 11.0))
        rows.append(_grid_row(1, "dsvb+-gru", seed, "target", 0, 0.9, 9.0))
    rows.append(_grid_row(1, "gru", 2, "source", 0, 5.0, 50.0))  # no DSVB+ seed 2: left out of the ratios
    rows.append(_grid_row(1, "gru", 2, "target", 0, 1.0, 10.0))
    csv = tmp_path / "labels_runs.csv"
    pd.DataFrame(rows).to_csv(csv, index=False)
    rt = le.ratios(csv).set_index("seconds")
    zs = rt.loc[0.0]
    assert zs.seeds == "0, 1" and rt.loc[30.0, "source force"] == pytest.approx(0.3 / 0.6)
    assert zs["source force"] == pytest.approx(1.2) and zs["source markers"] == pytest.approx(1.1)
    assert zs["target force"] == pytest.approx(0.9) and zs["target markers"] == pytest.approx(0.9)
    table = le.gap_table(le.summary(le.runs(csv)))
    rand = table[table["select"] == "random"].set_index("method")
    assert float(rand.loc["dsvb+-gru", "force / best GRU"]) == pytest.approx(0.25 / 0.5, abs=0.005)  # the random GRU
    gaps = table[table["select"] == "first"].set_index("method")
    # force: zero-shot GRU 1.0, oracle 0.2; DSVB+ 0.3 closes (1.0 - 0.3) / 0.8 of the gap; the best GRU is the
    # GRU with a labelled share on the forces (0.4), the plain GRU on the markers (6.0)
    assert (
        gaps.loc["dsvb+-gru", "force gap closed"] == "88 %"
        and gaps.loc["gru, labelled_share=0.25", "force gap closed"] == "75 %"
    )
    assert float(gaps.loc["dsvb+-gru", "force / best GRU"]) == pytest.approx(0.3 / 0.4, abs=0.005)
    assert float(gaps.loc["dsvb+-gru", "markers / best GRU"]) == pytest.approx(4.0 / 6.0, abs=0.005)
    assert (
        le.main(
            ["--csv", str(csv), "--figure", str(tmp_path / "le.png"), "--selection-figure", str(tmp_path / "sel.png")]
        )
        == 0
    )
    assert (tmp_path / "le.png").stat().st_size > 1000 and (tmp_path / "sel.png").stat().st_size > 1000
    # coverage: only the rows that record it, in per cent, mean +- sd over seeds
    df = pd.DataFrame(rows)
    df["coverage90_force"] = [0.8 + 0.1 * r["seed"] if r["method"] == "dsvb+-gru" else np.nan for r in rows]
    df["coverage90_markers"] = df["coverage90_force"] / 2
    df.to_csv(csv, index=False)
    cov = le.coverage_table(le.runs(csv)).set_index(["select", "seconds", "method"])
    assert list(cov.index) == [("first", 0.0, "dsvb+-gru"), ("first", 30.0, "dsvb+-gru"), ("random", 30.0, "dsvb+-gru")]
    cell = cov.loc[("first", 30.0, "dsvb+-gru")]
    assert cell["force covered"] == "85.0 ± 7.1 %" and cell["seeds"] == 2


def test_label_efficiency_figure_gives_a_method_one_colour_in_every_panel(tmp_path):
    """A method that runs in one scenario only (here the GRUs of scenario 3) keeps the colour it has where
    more methods ran, and the legend names every method once."""
    import matplotlib.pyplot as plt

    le = _benchmark("label_efficiency")
    rows = []
    for scenario, methods in ((1, ("dsvb+-gru", "gru", "gru-ft")), (3, ("gru", "gru-ft"))):
        for method in methods:
            for seconds in (0, 30):
                if seconds or method == "gru":
                    rows.append(_grid_row(scenario, method, 0, "target", seconds, 0.5, 5.0))
    csv = tmp_path / "labels_runs.csv"
    pd.DataFrame(rows).to_csv(csv, index=False)
    plt.close("all")
    le.figure(le.summary(le.runs(csv)), tmp_path / "le.png")
    fig = plt.figure(plt.get_fignums()[-1])
    colours = {}
    for ax in fig.axes:
        for bars in ax.containers:
            colours.setdefault(bars.get_label(), set()).add(bars.lines[0].get_color())
    assert set(colours) == {"dsvb+-gru", "gru", "gru-ft"} and all(len(c) == 1 for c in colours.values()), colours
    assert len(set.union(*colours.values())) == 3
    names = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert sorted(n for n in names if n in colours) == ["dsvb+-gru", "gru", "gru-ft"] and len(names) == len(set(names))
    plt.close("all")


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


def test_adaptation_probe_trains_only_what_its_variant_names(grid, capsys):
    """benchmarks/adaptation_probe.py on the grid's DSVB run: `encoder` moves the encoder's weights and no
    other; the labelled variant on a zero-shot run says there is nothing to train on."""
    import torch

    from dsvb_pyro.estimator import Estimator

    probe = _benchmark("adaptation_probe")
    run = run_dir(grid["out"], "smoke+scaling=paper", 1, "dsvb-gru", 0)
    before = Estimator.load(run).net.vrnn.state_dict()
    moved = {}
    original = probe.fit

    def spy(method, *args, **kwargs):
        state = original(method, *args, **kwargs)
        moved.update({k: not torch.equal(v, before[k]) for k, v in method.net.vrnn.state_dict().items()})
        return state

    probe.fit = spy
    try:
        result = probe.main(
            [str(run), "--data", str(grid["data"]), "--variant", "encoder", "--epochs", "1", "--lr", "1e-2"]
        )
    finally:
        probe.fit = original
    assert result["windows"] > 0 and set(result["after"]) == {"source", "target"}
    assert any(moved[k] for k in moved if k.startswith("encoder.")) and not any(
        moved[k] for k in moved if not k.startswith("encoder.")
    )
    with pytest.raises(SystemExit, match="no target window holds a label"):
        probe.main([str(run), "--data", str(grid["data"]), "--variant", "labelled", "--epochs", "1"])


def test_test_time_rule_probe_reads_the_encoder_as_the_package_does_and_the_prior_otherwise(grid):
    """benchmarks/test_time_rule.py: its encoder rule gives the package's own Test RMSE; its prior rule
    is the prior mean f_prior(h_n) along the same path of encoder means."""
    import torch

    from dsvb_pyro.data.io import load_dataset
    from dsvb_pyro.estimator import Estimator

    probe = _benchmark("test_time_rule")
    run = run_dir(grid["out"], "smoke+scaling=paper", 1, "dsvb-gru", 0)
    model, data = Estimator.load(run), load_dataset(grid["data"])
    errs = probe.main([str(run), "--data", str(grid["data"])])[0]
    own = model.evaluate(data)
    assert errs["encoder"]["target force"] == pytest.approx(own["target"]["rmse_force_phys"], rel=1e-6)
    assert errs["encoder"]["source markers"] == pytest.approx(own["source"]["rmse_markers_phys"], rel=1e-6)
    y = torch.randn(3, model.preset.train.seq_len, model.net.vrnn.n_y)
    vrnn = model.net.vrnn
    with torch.no_grad():
        _, _, _, h = vrnn.filter(y, sample=False)
        torch.testing.assert_close(probe.rule_predictor(model, "prior")(y), vrnn.prior(h)[0])
    assert errs["prior"]["target force"] != errs["encoder"]["target force"]


def test_time_to_model_lever_and_stability_benchmarks_run_on_the_smoke_preset(tmp_path, capsys):
    """benchmarks/time_to_model.py --lever trains DSVB+ once more with the lever and compares it with DSVB+;
    benchmarks/stability.py trains each seed and two roundings of seed 0 per method, one CSV row each, its
    preset column naming the --set settings."""
    ttm = _benchmark("time_to_model")
    ttm.main(["--preset", "smoke", "--threads", "1", "--lever", "adv_every=2,disc_hidden=8"])
    out = capsys.readouterr().out
    assert re.search(r"lever adv_every=2,disc_hidden=8: wall \d+\.\d\d of dsvb\+'s", out), out
    assert re.search(r"ratio dsvb\+/gru wall: \d+\.\d\d", out), out
    st = _benchmark("stability")
    assert st.spread([1.0, 1.0]) == 0.0 and st.spread([1.0, 3.0]) == pytest.approx(1.0)
    rows = tmp_path / "rows.csv"
    st.main(
        ["--preset", "smoke", "--threads", "1", "--seeds", "0", "1", "--set", "average_last=0.5", "--csv", str(rows)]
    )
    out = capsys.readouterr().out
    table = pd.read_csv(rows)
    assert set(table["preset"]) == {"smoke+average_last=0.5"}  # the settings the rows trained with
    # per method: seeds 0 and 1 on the fused path, then seed 0 on the plain path (1 thread: no second count)
    assert list(table["method"]) == ["gru"] * 3 + ["dsvb+"] * 3
    assert list(table["path"]) == ["fused", "fused", "plain"] * 2
    assert np.isfinite(table[["source", "target"]].to_numpy()).all()
    assert re.search(r"spread dsvb\+/gru: seeds source \d+\.\d\d target \d+\.\d\d; rounding source", out), out
    alone = tmp_path / "alone.csv"
    st.main(["--preset", "smoke", "--threads", "1", "--seeds", "0", "--methods", "gru", "--csv", str(alone)])
    out = capsys.readouterr().out
    assert list(pd.read_csv(alone)["method"]) == ["gru", "gru"] and "spread dsvb+/gru" not in out


def test_small_gap_benchmark_appends_a_row_per_run_resumes_and_sums_up_the_rows(tmp_path, capsys):
    """benchmarks/small_gap.py: one CSV row per method and seed, a second call runs nothing, and its summary
    is the oracle gap and DSVB+'s paired ratios to the GRU computed from those rows."""
    sg = _benchmark("small_gap")
    rows = tmp_path / "rows.csv"
    argv = ["--preset", "smoke", "--threads", "1", "--seeds", "0", "1", "--csv", str(rows)]
    sg.main(argv)
    out = capsys.readouterr().out
    table = pd.read_csv(rows)
    assert sorted(zip(table["method"], table["seed"])) == sorted(
        (m, s) for m in ("gru", "oracle-gru", "dsvb+") for s in (0, 1)
    )
    assert ((table["domain_gap"] >= 0) & (table["domain_gap"] <= 1)).all()
    sg.main(argv)
    again = capsys.readouterr().out
    assert len(pd.read_csv(rows)) == 6 and " seed 0: " not in again  # nothing trained twice
    gap = (table.set_index(["method", "seed"])["target"]).unstack(0)
    ratio = float(np.exp(np.mean(np.log(gap["dsvb+"] / gap["gru"]))))
    assert f"target {ratio:.2f}x [" in again and "oracle gap: gru target / oracle target" in out


def test_paired_seeds_benchmark_appends_rows_resumes_and_pairs_the_ratios_by_seed(tmp_path, capsys):
    """benchmarks/paired_seeds.py: one CSV row per method and seed under the split's name, a second call
    trains nothing, and its summary is the paired ratio computed from those rows."""
    ps = _benchmark("paired_seeds")
    rows = tmp_path / "rows.csv"
    argv = ["--name", "toy", "--preset", "smoke", "--threads", "1", "--seeds", "0", "1", "--csv", str(rows)]
    ps.main(argv)
    table = pd.read_csv(rows)
    assert sorted(zip(table["method"], table["seed"])) == [("dsvb+", 0), ("dsvb+", 1), ("gru", 0), ("gru", 1)]
    assert set(table["name"]) == {"toy"} and set(table["preset"]) == {"smoke"}
    capsys.readouterr()
    ps.main(argv)
    again = capsys.readouterr().out
    assert len(pd.read_csv(rows)) == 4 and " seed 0: " not in again  # nothing trained twice
    by = table.set_index(["method", "seed"])["target"].unstack(0)
    ratio = float(np.exp(np.mean(np.log(by["dsvb+"] / by["gru"]))))
    assert "dsvb+/gru source " in again and f"target {ratio:.2f}x [" in again
