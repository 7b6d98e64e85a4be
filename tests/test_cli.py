"""End-to-end runs of `python -m dsvb_pyro.fit` on tiny presets, and its errors."""

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from fresh_env import new_user_env


def run_fit(args, cwd, timeout=300):
    return subprocess.run(
        [sys.executable, "-m", "dsvb_pyro.fit", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=new_user_env(cwd),
    )


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    """`python -m dsvb_pyro.fit --preset smoke` as a process of its own (its output and exit code)."""
    cwd = tmp_path_factory.mktemp("cli")
    out = cwd / "run"
    r = run_fit(["--preset", "smoke", "--out", str(out), "--no-progress"], cwd)
    return r, out, cwd


def test_smoke_run_writes_models_config_and_metrics(cli_run):
    r, out, cwd = cli_run
    assert r.returncode == 0, r.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics["results"]) == {"dsvb+-gru", "gru"}  # the default: DSVB+ beside the GRU
    for label in ("dsvb+-gru", "gru"):
        for domain in ("source", "target"):
            assert np.isfinite(metrics["results"][label][domain]["rmse"])
        assert (out / label / "model.pt").exists()
    config = json.loads((out / "config.json").read_text())
    assert config["preset"]["name"] == "smoke" and config["seed"] == 0
    assert config["data_meta"]["seed"] == 0  # provenance of the simulated data
    assert (cwd / "data" / "psf_sim_600_200" / "psf.parquet").exists()
    # the table and where things went
    assert "dsvb+-gru" in r.stdout and "target" in r.stdout and "metrics.json" in r.stdout
    # one line on what one seed lets the user conclude, with the ratios it rests on
    line = next(ln for ln in r.stdout.splitlines() if ln.startswith("dsvb+-gru / gru error"))
    ratio = metrics["results"]["dsvb+-gru"]["target"]["rmse"] / metrics["results"]["gru"]["target"]["rmse"]
    assert f"target {ratio:.2f}x" in line and "one seed" in line and "--seeds 0 1 2 3 4" in line


def test_early_stopping_flags_run(cli_run):
    _, _, cwd = cli_run
    out = cwd / "es"
    r = run_fit(
        [
            "--preset",
            "smoke",
            "--method",
            "gru",
            "--set",
            "val_share=0.2",
            "--set",
            "patience=1",
            "--epochs",
            "6",
            "--out",
            str(out),
            "--no-progress",
        ],
        cwd,
    )
    assert r.returncode == 0, r.stderr
    config = json.loads((out / "config.json").read_text())
    assert config["preset"]["train"]["val_share"] == 0.2 and config["preset"]["train"]["patience"] == 1
    run = json.loads((out / "metrics.json").read_text())["runs"]["gru"]
    # the source validation RMSE picked the weights (when to stop is tested in test_train.py)
    assert 1 <= run["best_epoch"] <= run["epochs_completed"] <= 6


def test_decoder_without_memory_flag_reaches_the_saved_model(cli_run):
    _, _, cwd = cli_run
    out = cwd / "nomem"
    r = run_fit(
        [
            "--preset",
            "smoke",
            "--method",
            "dsvb",
            "--set",
            "decoder_memory=false",
            "--epochs",
            "1",
            "--out",
            str(out),
            "--no-progress",
        ],
        cwd,
    )
    assert r.returncode == 0, r.stderr
    assert json.loads((out / "config.json").read_text())["preset"]["model"]["decoder_memory"] is False
    from dsvb_pyro.estimator import Estimator

    vrnn = Estimator.load(out / "dsvb-gru").net.vrnn
    assert vrnn.decoder.body[0].weight.shape[1] == vrnn.cfg.x_encoding[-1]  # the decoder reads phi_x(x) only


def test_resume_of_a_finished_run_gives_the_same_metrics(cli_run):
    r, out, cwd = cli_run
    before = json.loads((out / "metrics.json").read_text())["results"]
    r2 = run_fit(["--preset", "smoke", "--out", str(out), "--no-progress", "--resume"], cwd)
    assert r2.returncode == 0, r2.stderr
    after = json.loads((out / "metrics.json").read_text())["results"]
    assert before == after


@pytest.mark.parametrize(
    "args, needle, code",
    [
        (["--scenario", "9"], "scenario", 3),
        (["--data", "does_not_exist.csv"], "does_not_exist.csv", 3),
        (["--epochs", "0"], "epochs", 2),  # a flag value out of range is a usage error
        (["--source", "osc_tip_30", "--target", "no_such_config"], "no_such_config", 3),
        (["--source", "osc_tip_30"], "--target", 3),
        (["--set", "patience=2"], "val_share", 3),
    ],
)
def test_bad_input_gives_one_clear_line(cli_run, args, needle, code):
    _, _, cwd = cli_run
    r = run_fit(["--preset", "smoke", "--no-progress", "--out", str(cwd / "bad"), *args], cwd)
    assert r.returncode == code
    assert "Traceback" not in r.stderr
    lines = [line for line in r.stderr.strip().splitlines() if line.strip()]
    assert len(lines) == 1 and needle in lines[0], r.stderr


def test_bad_flag_is_an_argparse_error(tmp_path):
    r = run_fit(["--preset", "nope"], tmp_path)
    assert r.returncode == 2 and "invalid choice" in r.stderr and "Traceback" not in r.stderr


def test_tidy_table_of_another_robot_runs_end_to_end_without_python(tmp_path):
    """A 3-measurement, 2-state robot in a CSV with a TOML column mapping, labels missing in one configuration."""
    rng = np.random.default_rng(0)
    rows = []
    for cfg, gain in (("a", 1.0), ("b", 1.2), ("c", 0.8)):
        t = np.arange(400) * 0.05
        u = np.sin(t * rng.uniform(0.5, 1.5)) + 0.1 * rng.normal(size=t.size)
        s1 = np.convolve(u, np.ones(5) / 5, mode="same") * gain
        s2 = np.cumsum(u) * 0.01
        frame = pd.DataFrame(
            {
                "robot_cfg": cfg,
                "t": t,
                "u": u,
                "m1": s1 + 0.01 * rng.normal(size=t.size),
                "m2": u**2,
                "s1": s1,
                "s2": s2,
            }
        )
        if cfg == "c":
            frame[["s1", "s2"]] = np.nan  # never labelled
        rows.append(frame)
    pd.concat(rows).to_csv(tmp_path / "robot.csv", index=False)
    (tmp_path / "robot.toml").write_text(
        'measurements = ["u", "m1", "m2"]\nstates = ["s1", "s2"]\nconfiguration = "robot_cfg"\ntime = "t"\nsplit = '
        '""\ntest_share = 0.25\n'
    )
    r = run_fit(
        [
            "--data",
            "robot.csv",
            "--columns",
            "robot.toml",
            "--source",
            "a",
            "b",
            "--target",
            "c",
            "--preset",
            "smoke",
            "--method",
            "dsvb",
            "gru",
            "--out",
            "out",
            "--no-progress",
        ],
        tmp_path,
    )
    assert r.returncode == 0, r.stderr
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())["results"]
    assert np.isfinite(metrics["gru"]["source"]["rmse"])
    # target c has no labels at all: its RMSE is undefined, and says so (null in strict JSON, a note under the table)
    assert metrics["gru"]["target"]["rmse"] is None
    assert "note: target: no labelled state in the Test split (c), RMSE not defined" in r.stdout


def test_progress_and_epoch_lines_go_to_stderr_results_to_stdout(cli_run, capsys):
    from dsvb_pyro import fit

    _, _, cwd = cli_run
    import os

    old = os.getcwd()
    os.chdir(cwd)
    try:
        assert fit.main(["--preset", "smoke", "--method", "gru", "--epochs", "1", "--out", str(cwd / "streams")]) == 0
    finally:
        os.chdir(old)
    cap = capsys.readouterr()
    assert "gru epoch 1/1:" in cap.err and "epoch 1/1" not in cap.out
    assert "RMSE on the Test split" in cap.out and "RMSE on the Test split" not in cap.err


def _example_commands(epilog: str) -> list[list[str]]:
    """The `dsvb ...` commands of a --help example, continuation lines joined and comments dropped."""
    import shlex

    text = epilog.split("exit codes:")[0].replace("\\\n", " ")
    return [shlex.split(ln.strip(), comments=True)[1:] for ln in text.splitlines() if ln.strip().startswith("dsvb ")]


@pytest.mark.parametrize(
    "modules,expect",
    [
        (("convert",), ["simulate", "convert", "fit"]),
        (("fit",), ["fit", "fit", "fit"]),
        (("describe",), ["describe"]),
        (("predict", "export"), ["fit", "predict", "export"]),
        (("ppc",), ["fit", "ppc"]),
        (("experiment",), ["experiment", "experiment", "experiment"]),
        (("report",), ["report"]),
    ],
)
def test_every_help_example_runs_as_written(tmp_path, modules, expect, monkeypatch, capsys):
    """Each command's --help example, run line by line in an empty folder that sees the repository's docs/
    (fit on the smoke preset)."""
    import importlib
    from pathlib import Path

    (tmp_path / "docs").symlink_to(Path(__file__).resolve().parents[1] / "docs")
    commands = [c for m in modules for c in _example_commands(importlib.import_module(f"dsvb_pyro.{m}").EXAMPLE)]
    assert [c[0] for c in commands] == expect
    from dsvb_pyro.cli import dispatch

    for argv in commands:  # in this process, as the `dsvb` entry point runs them (a process each: mostly imports)
        if argv[0] == "fit":
            argv = [*argv, "--preset", "smoke", "--no-progress"]
        monkeypatch.chdir(tmp_path)
        capsys.readouterr()
        rc = dispatch.main(argv)
        assert rc == 0, (argv, capsys.readouterr().err[-3000:])


_REQUESTS = {
    "fit": "FitRequest",
    "describe": "DescribeRequest",
    "adapt": "AdaptRequest",
    "experiment": "ExperimentRequest",
    "convert": "ConvertRequest",
    "export": "ExportRequest",
    "ppc": "PPCRequest",
    "predict": "PredictRequest",
    "report": "ReportRequest",
    "simulate": "SimulateRequest",
    "stream": "StreamRequest",
}
#: Options a command handles itself before its workflow runs (describe's positional file is its --data;
#: convert --list prints the topics and stops).
_COMMAND_ONLY = {"describe": {"file"}, "convert": {"list"}}


@pytest.mark.parametrize("command", sorted(_REQUESTS))
def test_each_option_of_a_command_is_a_field_of_its_workflows_request_and_back(command):
    """The command line fills the workflow's typed request field by field (cli/requests.py): an option
    without its field would be dropped silently, a field without its option would be out of reach."""
    import dataclasses
    import importlib
    import typing

    request = getattr(importlib.import_module(f"dsvb_pyro.workflows.{command}"), _REQUESTS[command])
    options = {a.dest for a in importlib.import_module(f"dsvb_pyro.{command}").build_parser()._actions}
    options -= {"help", "version", *_COMMAND_ONLY.get(command, ())}
    hints, fields = typing.get_type_hints(request), set()
    for f in dataclasses.fields(request):
        nested = hints[f.name]
        fields |= {g.name for g in dataclasses.fields(nested)} if dataclasses.is_dataclass(nested) else {f.name}
    assert options == fields, (sorted(options - fields), sorted(fields - options))


def test_a_request_is_filled_from_the_command_line_nested_requests_too():
    from pathlib import Path

    from dsvb_pyro.cli.requests import request_from
    from dsvb_pyro.data.requests import DataRequest, WindowRequest
    from dsvb_pyro.fit import build_parser
    from dsvb_pyro.workflows.fit import FitRequest

    args = build_parser().parse_args(["--data", "t.csv", "--window", "8s", "--method", "gru", "--epochs", "2"])
    req = request_from(args, FitRequest, seed=7)
    assert req.data == DataRequest(data=Path("t.csv")) and req.windows == WindowRequest(window="8s")
    assert req.method == ("gru",) and req.epochs == 2 and req.seed == 7 and req.scenario.scenario == "1"


def test_fit_defines_at_most_30_options_hidden_ones_included():
    """What a user needs has a flag; a research setting is `--set NAME=VALUE`, as in the grid."""
    from dsvb_pyro.fit import build_parser

    assert len(build_parser()._actions) <= 30


def test_fit_and_experiment_scale_alike_unless_told():
    """One default scaling: a grid's rows are the runs fit would train (the paper's scaling is --scaling paper)."""
    from dsvb_pyro import experiment, fit
    from dsvb_pyro.workflows.experiment import ExperimentRequest
    from dsvb_pyro.workflows.fit import FitRequest

    assert FitRequest().scaling == ExperimentRequest().scaling == "standard"
    assert fit.build_parser().parse_args([]).scaling == experiment.build_parser().parse_args([]).scaling
