"""Bad inputs and interruptions of every command: each gives its documented exit code and one line naming what is wrong.

One row per case (see docs/reliability.md). Runs are made in-process (``main([...])`` with capsys) on the
``smoke`` preset and tiny data; a subprocess is used where the real process exit code matters (argparse,
``kill -9``).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from hostile import write_toy_table

from dsvb_pyro import describe, experiment, fit, ppc
from dsvb_pyro.data.psf_pickle import write_psf_pickle
from dsvb_pyro.data.simulator import ensure_simulated
from dsvb_pyro.data.tidy_writer import write_tidy
from dsvb_pyro.files.atomic import write_json

SMOKE = ["--preset", "smoke", "--no-progress"]


@pytest.fixture(scope="module")
def ctx(tmp_path_factory):
    """Tiny simulated data, a finished smoke run on them (DSVB-GRU and GRU), a tidy CSV, a pickle."""
    root = tmp_path_factory.mktemp("bad_inputs")
    data = root / "psf"
    ds = ensure_simulated(data, seed=0, train_len=600, test_len=200, progress=False)
    run = root / "run"
    assert fit.main([*SMOKE, "--data", str(data), "--method", "dsvb", "gru", "--out", str(run)]) == 0
    other = root / "other"  # the same data with one measurement changed
    recs = dict(ds.recordings)
    r = recs[("osc_tip_30", "Train")]
    y = r.y.copy()
    y[0, 0] += 1.0
    recs[("osc_tip_30", "Train")] = type(r)(y, r.x, r.mask, r.time)
    import dataclasses

    write_tidy(dataclasses.replace(ds, recordings=recs), other / "psf.parquet")
    pkl = write_psf_pickle(ds, root / "pickle" / "data.pkl")
    only_pkl = root / "only_pickle"
    only_pkl.mkdir()
    shutil.copy(pkl, only_pkl / "new_soro_all.pkl")
    table = write_toy_table(root, samples=120, random_phase=False, test_share=0.25)  # another robot's table
    return {"root": root, "data": data, "run": run, "other": other, "pkl": pkl, "only_pkl": only_pkl, "table": table}


def _errors(err: str) -> list[str]:
    return [line for line in err.strip().splitlines() if line.strip() and not line.startswith(("warning:", "note:"))]


def call(main, argv, capsys) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of an in-process `main(argv)`; argparse's SystemExit gives its code."""
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as e:
        rc = e.code
    out, err = capsys.readouterr()
    return rc, out, err


def assert_one_line(err: str, *needles: str) -> None:
    lines = _errors(err)
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], (n, lines[0])


# ---------------------------------------------------------------------------- helpers that make bad files
def _copy_run(ctx, tmp_path) -> Path:
    dst = tmp_path / "run"
    shutil.copytree(ctx["run"], dst)
    return dst


def _csv(ctx, tmp_path, name: str, edit) -> Path:
    frame = ctx["table"].copy()
    p = tmp_path / name
    edit(frame, p)
    return p


def _set_cell(value):
    def edit(frame, p):
        frame = frame.astype({"u": object}) if isinstance(value, str) else frame
        frame.loc[5, "u"] = value
        frame.to_csv(p, index=False)

    return edit


def _truncate(frame, p):
    text = frame.to_csv(index=False)
    p.write_text(text[: len(text) // 2 + 7])


def _shorten_file(path: Path) -> None:
    blob = path.read_bytes()
    path.write_bytes(blob[: len(blob) // 3])


# ---------------------------------------------------------------------------- fit
def _table_args(p, *extra):
    return ["--data", p, "--columns", p.parent / "ok.toml", "--method", "gru", "--epochs", "1", *extra]


def _fit_rows():
    """(id, setup(ctx, tmp_path) -> argv after SMOKE, exit code, key words)."""
    R = []

    def row(id, setup, code, *needles):
        R.append(pytest.param(setup, code, needles, id=id))

    row(
        "missing data file",
        lambda c, t: ["--data", t / "does_not_exist.csv"],
        3,
        "does_not_exist.csv",
        "does not exist",
    )
    row(
        "NaN measurement",
        lambda c, t: _table_args(
            shutil.copy(c["root"] / "ok.toml", t) and _csv(c, t, "nan.csv", _set_cell(np.nan)),
            "--source",
            "a",
            "--target",
            "c",
        ),
        3,
        "nan.csv",
        "'u'",
        "finite",
    )
    row(
        "inf measurement",
        lambda c, t: _table_args(
            shutil.copy(c["root"] / "ok.toml", t) and _csv(c, t, "inf.csv", _set_cell(np.inf)),
            "--source",
            "a",
            "--target",
            "c",
        ),
        3,
        "inf.csv",
        "'u'",
        "inf",
    )
    row(
        "non-numeric measurement",
        lambda c, t: _table_args(
            shutil.copy(c["root"] / "ok.toml", t) and _csv(c, t, "text.csv", _set_cell("abc")),
            "--source",
            "a",
            "--target",
            "c",
        ),
        3,
        "text.csv",
        "'u'",
        "not numeric",
    )
    row(
        "empty CSV",
        lambda c, t: _table_args(
            shutil.copy(c["root"] / "ok.toml", t) and _csv(c, t, "empty.csv", lambda f, p: p.write_text("")),
            "--source",
            "a",
            "--target",
            "c",
        ),
        3,
        "empty.csv",
        "empty",
    )
    row(
        "truncated CSV",
        lambda c, t: _table_args(
            shutil.copy(c["root"] / "ok.toml", t) and _csv(c, t, "cut.csv", _truncate), "--source", "a", "--target", "c"
        ),
        3,
        "cut.csv",
        "truncated",
    )
    row(
        "bad TOML",
        lambda c, t: [
            "--data",
            c["root"] / "ok.csv",
            "--columns",
            (t / "bad.toml", (t / "bad.toml").write_text('measurements = ["u"\n'))[0],
            "--source",
            "a",
            "--target",
            "c",
        ],
        3,
        "bad.toml",
        "not valid TOML",
    )
    row(
        "short configuration",
        lambda c, t: _table_args(c["root"] / "ok.csv", "--source", "a", "--target", "c", "--window", "100"),
        3,
        "'a'",
        "shorter than the window length 100",
    )
    row("unknown scenario", lambda c, t: ["--data", c["data"], "--scenario", "9"], 3, "unknown scenario '9'")
    row(
        "unknown configuration",
        lambda c, t: ["--data", c["data"], "--source", "osc_tip_30", "--target", "no_such_config"],
        3,
        "no_such_config",
    )
    row(
        "overlapping source and target",
        lambda c, t: _table_args(c["root"] / "ok.csv", "--source", "a", "b", "--target", "b"),
        3,
        "['b']",
        "both source and target",
    )
    row("untrusted pickle", lambda c, t: ["--data", c["pkl"]], 3, "data.pkl", "--trust-pickle", "DSVB_TRUST_PICKLE")
    row(
        "folder with only a pickle, untrusted",
        lambda c, t: ["--data", c["only_pkl"]],
        3,
        "new_soro_all.pkl",
        "no psf.parquet",
        "--trust-pickle",
    )
    row(
        "corrupt pickle, trusted",
        lambda c, t: ["--data", (t / "x.pkl", (t / "x.pkl").write_bytes(b"not a pickle"))[0], "--trust-pickle"],
        3,
        "x.pkl",
        "truncated or corrupted",
    )
    row(
        "--out names a file",
        lambda c, t: ["--data", c["data"], "--out", (t / "f", (t / "f").write_text("x"))[0]],
        3,
        "--out",
        "is a file",
    )
    row(
        "fresh start into a finished run",
        lambda c, t: ["--data", c["data"], "--out", _copy_run(c, t)],
        3,
        "holds a run",
        "--overwrite",
        "--resume",
    )
    row(
        "fresh start into a partial run",
        lambda c, t: ["--data", c["data"], "--out", _partial(c, t)],
        3,
        "holds a run",
        "dsvb-gru/checkpoint.pt",
    )
    row(
        "--resume without a checkpoint",
        lambda c, t: ["--data", c["data"], "--out", t / "empty", "--resume"],
        3,
        "--resume",
        "holds no checkpoint",
    )
    row(
        "--resume on other data",
        lambda c, t: ["--data", c["other"], "--out", _copy_run(c, t), "--resume"],
        3,
        "--resume",
        "other data",
        "data hash differs",
    )
    row(
        "--resume with other scaling",
        lambda c, t: ["--data", c["data"], "--out", _copy_run(c, t), "--resume", "--scaling", "paper"],
        3,
        "scaling paper, trained with standard",
    )
    row(
        "--resume with another window",
        lambda c, t: ["--data", c["data"], "--out", _copy_run(c, t), "--resume", "--window", "10"],
        3,
        "seq_len 10, trained with 20",
    )
    row(
        "--resume of a simulated run on a user CSV",
        lambda c, t: [
            "--data",
            c["root"] / "ok.csv",
            "--columns",
            c["root"] / "ok.toml",
            "--source",
            "a",
            "--target",
            "c",
            "--out",
            _copy_run(c, t),
            "--resume",
        ],
        3,
        "data hash differs",
    )
    row(
        "--resume with a truncated checkpoint",
        lambda c, t: [
            "--data",
            c["data"],
            "--out",
            _damaged(c, t, "dsvb-gru/checkpoint.pt", _shorten_file),
            "--resume",
        ],
        3,
        "dsvb-gru/checkpoint.pt",
        "truncated",
    )
    row(
        "--resume with an empty checkpoint",
        lambda c, t: [
            "--data",
            c["data"],
            "--out",
            _damaged(c, t, "gru/checkpoint.pt", lambda p: p.write_bytes(b"")),
            "--resume",
        ],
        3,
        "gru/checkpoint.pt",
        "empty",
    )
    row(
        "--resume with a foreign checkpoint",
        lambda c, t: [
            "--data",
            c["data"],
            "--out",
            _damaged(c, t, "gru/checkpoint.pt", lambda p: torch.save({"weights": torch.zeros(3)}, p)),
            "--resume",
        ],
        3,
        "gru/checkpoint.pt",
        "not a training checkpoint",
    )
    row(
        "--resume with another model's checkpoint",
        lambda c, t: [
            "--data",
            c["data"],
            "--out",
            _damaged(
                c, t, "gru/checkpoint.pt", lambda p: shutil.copy(p.parent.parent / "dsvb-gru" / "checkpoint.pt", p)
            ),
            "--resume",
        ],
        3,
        "gru/checkpoint.pt",
        "another model",
    )
    row(
        "--resume and --overwrite",
        lambda c, t: ["--data", c["data"], "--out", _copy_run(c, t), "--resume", "--overwrite"],
        3,
        "--resume and --overwrite",
    )
    row("patience without val_share", lambda c, t: ["--data", c["data"], "--set", "patience=2"], 3, "val_share")
    for setting, words in [
        ("adv_weight=-1", "adv_weight must be >= 0"),
        ("val_share=0.7", "val_share must be in [0, 0.5)"),
        ("patience=-1", "patience must be >= 0"),
    ]:
        row(
            f"--set {setting}",
            lambda c, t, s=setting: ["--data", c["data"], "--set", s, "--out", t / "o"],
            3,
            words,
        )
    for flag, value, words in [
        ("--epochs", "0", "must be in [1, inf]"),
        ("--epochs", "abc", "expected an integer"),
        ("--set", "adv_weight=nan", "finite"),
        ("--set", "adv_weight=inf", "finite"),
        ("--seed", "-1", "must be in [0, 4294967295]"),
        ("--preset", "nope", "invalid choice"),
    ]:
        row(
            f"{flag} {value}",
            lambda c, t, f=flag, v=value: ["--data", c["data"], f, v, "--out", t / "o"],
            2,
            f"argument {flag}",
            words,
        )
    return R


def _partial(ctx, tmp_path) -> Path:
    """A run folder killed in its first method: only dsvb-gru/checkpoint.pt."""
    d = tmp_path / "partial"
    (d / "dsvb-gru").mkdir(parents=True)
    shutil.copy(ctx["run"] / "dsvb-gru" / "checkpoint.pt", d / "dsvb-gru")
    return d


def _damaged(ctx, tmp_path, name: str, damage) -> Path:
    d = _copy_run(ctx, tmp_path)
    damage(d / name)
    return d


@pytest.mark.parametrize("setup, code, needles", _fit_rows())
def test_fit_bad_input(ctx, tmp_path, capsys, setup, code, needles):
    argv = [*SMOKE, "--method", "dsvb", "gru", *setup(ctx, tmp_path)]  # the run ctx trained (a row may name others)
    before = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*.pt")}
    rc, _, err = call(fit.main, argv, capsys)
    assert rc == code, err
    assert_one_line(err, *needles)
    assert {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*.pt")} == before  # nothing was trained or overwritten


def test_argparse_exit_code_in_a_real_process(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "dsvb_pyro.fit", "--set", "adv_weight=nan"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
        timeout=120,
    )
    assert r.returncode == 2
    assert_one_line(r.stderr, "--set", "adv_weight=nan", "finite")


def test_overwrite_replaces_a_finished_run(ctx, tmp_path, capsys):
    """--overwrite removes the old run's files (those its manifest lists) and nothing the user put there."""
    out = _copy_run(ctx, tmp_path)
    assert (out / "manifest.json").is_file() and (out / "dsvb-gru" / "checkpoint.pt").is_file()
    (out / "lstm").mkdir()
    (out / "lstm" / "model.pt").write_bytes(b"mine")  # the user's file, not in the manifest
    (out / "notes").mkdir()
    (out / "notes" / "metrics.json").write_text("{}")  # not a method folder: left alone
    rc, _, err = call(
        fit.main,
        [*SMOKE, "--data", ctx["data"], "--method", "gru", "--epochs", "1", "--out", out, "--overwrite"],
        capsys,
    )
    assert rc == 0, err
    assert not (out / "dsvb-gru" / "checkpoint.pt").exists() and not (out / "dsvb-gru" / "model.pt").exists()
    assert (out / "lstm" / "model.pt").read_bytes() == b"mine"
    assert (out / "notes" / "metrics.json").read_text() == "{}"
    assert json.loads((out / "fingerprint.json").read_text())["methods"] == ["gru"]
    assert not (out / ".previous-run").exists()


def test_resume_refuses_nothing_when_only_epochs_grow(ctx, tmp_path, capsys):
    out = _copy_run(ctx, tmp_path)
    argv = [*SMOKE, "--method", "dsvb", "gru", "--data", ctx["data"], "--out", out, "--resume", "--epochs", "3"]
    rc, _, err = call(fit.main, argv, capsys)
    assert rc == 0, err
    m = json.loads((out / "metrics.json").read_text())
    assert all(r["epochs_completed"] == 3 for r in m["runs"].values())


# ---------------------------------------------------------------------------- ppc
def _ppc_rows():
    R = []

    def row(id, damage, *needles):
        R.append(pytest.param(damage, needles, id=id))

    row("truncated model.pt", _shorten_file, "model.pt", "truncated")
    row("empty model.pt", lambda p: p.write_bytes(b""), "model.pt", "empty")
    row(
        "foreign model.pt",
        lambda p: p.write_bytes(b"hello, not a model\n"),
        "model.pt",
        "not a readable dsvb_pyro model file",
    )
    row("model.pt holding a tensor", lambda p: torch.save(torch.zeros(2), p), "model.pt", "holds a Tensor")
    row(
        "model.pt of another format",
        lambda p: torch.save({"a": 1}, p),
        "model.pt",
        "not a dsvb_pyro model file",
        "no 'format'",
    )
    row(
        "model.pt missing its preset",
        lambda p: torch.save({"format": "dsvb_pyro.model/1", "method": "dsvb"}, p),
        "model.pt",
        "no 'preset' entry",
    )
    row("model.pt with weights of other shapes", _other_shapes, "model.pt", "has shape")
    return R


def _other_shapes(p: Path) -> None:
    d = torch.load(p, weights_only=True)
    name = next(iter(d["modules"]["net"]))
    d["modules"]["net"][name] = torch.zeros(3, 1)
    torch.save(d, p)


@pytest.mark.parametrize("damage, needles", _ppc_rows())
def test_ppc_bad_model_file(ctx, tmp_path, capsys, damage, needles):
    run = _copy_run(ctx, tmp_path)
    damage(run / "dsvb-gru" / "model.pt")
    # the checks of what the file holds, as a file without a checksum meets them (with one: the checksum's
    # refusal, tests/test_hostile_predict.py "model files")
    (run / "dsvb-gru" / "model.pt.sha256").unlink(missing_ok=True)
    rc, _, err = call(
        ppc.main,
        ["--checkpoint", run, "--out", tmp_path / "o", "--data", ctx["data"], "--samples", "2", "--no-figures"],
        capsys,
    )
    assert rc == 3, err
    assert_one_line(err, "dsvb-gru", *needles)


def test_ppc_skips_a_broken_baseline_with_one_warning(ctx, tmp_path, capsys):
    run = _copy_run(ctx, tmp_path)
    _shorten_file(run / "gru" / "model.pt")
    rc, out, err = call(
        ppc.main,
        [
            "--checkpoint",
            run,
            "--out",
            tmp_path / "o",
            "--data",
            ctx["data"],
            "--samples",
            "2",
            "--windows",
            "1",
            "--no-figures",
            "--no-progress",
        ],
        capsys,
    )
    assert rc == 0, err
    warnings = [line for line in err.splitlines() if line.startswith("warning: skipping baseline")]
    assert len(warnings) == 1 and "gru/model.pt" in warnings[0] and "truncated" in warnings[0], err
    assert "Traceback" not in err and "dsvb-gru" in out


@pytest.mark.parametrize(
    "argv, code, needles",
    [
        (["--samples", "1"], 2, ("argument --samples", "must be in [2, inf]")),
        (["--seed", "-3"], 2, ("argument --seed",)),
        (["--windows", "0"], 2, ("argument --windows",)),
    ],
    ids=["--samples 1", "--seed -3", "--windows 0"],
)
def test_ppc_bad_flags(ctx, tmp_path, capsys, argv, code, needles):
    rc, _, err = call(ppc.main, ["--checkpoint", ctx["run"], "--out", tmp_path / "o", *argv], capsys)
    assert rc == code
    assert_one_line(err, *needles)


def test_ppc_out_is_a_file_and_missing_checkpoint(ctx, tmp_path, capsys):
    (tmp_path / "f").write_text("x")
    rc, _, err = call(ppc.main, ["--checkpoint", ctx["run"], "--out", tmp_path / "f"], capsys)
    assert rc == 3 and "is a file" in err
    rc, _, err = call(ppc.main, ["--checkpoint", tmp_path / "nope", "--out", tmp_path / "o"], capsys)
    assert rc == 3
    assert_one_line(err, "nope", "does not exist")


# ---------------------------------------------------------------------------- describe, experiment
@pytest.mark.parametrize(
    "argv, code, needles",
    [
        (lambda c, t: [t / "nothing.csv"], 3, ("nothing.csv", "does not exist")),
        (lambda c, t: [c["pkl"]], 3, ("data.pkl", "--trust-pickle")),
        (lambda c, t: [c["only_pkl"]], 3, ("new_soro_all.pkl", "--trust-pickle")),
        (
            lambda c, t: [c["root"] / "ok.csv", "--columns", c["root"] / "ok.toml", "--scenario", "7"],
            3,
            ("unknown scenario",),
        ),
    ],
    ids=["missing file", "untrusted pickle", "folder with only a pickle", "unknown scenario"],
)
def test_describe_bad_input(ctx, tmp_path, capsys, argv, code, needles):
    rc, _, err = call(describe.main, argv(ctx, tmp_path), capsys)
    assert rc == code, err
    assert_one_line(err, *needles)


def test_describe_reads_a_trusted_pickle_and_says_which_file(ctx, capsys, monkeypatch):
    monkeypatch.setenv("DSVB_TRUST_PICKLE", "1")
    rc, out, err = call(describe.main, [ctx["only_pkl"], "--source", "osc_tip_30", "--target", "osc_rand_30"], capsys)
    assert rc == 0, err
    assert f"holds no psf.parquet: reading its pickle {ctx['only_pkl'] / 'new_soro_all.pkl'}" in err
    assert "psf_pickle" in out


def _grid_args(c, t, *extra):
    return [
        "--preset",
        "smoke",
        "--scenarios",
        "1",
        "--methods",
        "gru",
        "--seeds",
        "0",
        "--workers",
        "1",
        "--csv",
        t / "runs.csv",
        "--out",
        t / "grid",
        "--no-figures",
        "--no-progress",
        *extra,
    ]


@pytest.mark.parametrize(
    "argv, code, needles",
    [
        (lambda c, t: _grid_args(c, t, "--data", c["pkl"]), 3, ("data.pkl", "--trust-pickle")),
        (lambda c, t: _grid_args(c, t, "--set", "adv_weight=nan"), 3, ("adv_weight=nan", "finite")),
        (lambda c, t: _grid_args(c, t, "--seeds", "-1"), 2, ("argument --seeds", "must be in [0, 4294967295]")),
        (lambda c, t: _grid_args(c, t, "--workers", "0"), 2, ("argument --workers",)),
        (lambda c, t: _grid_args(c, t, "--data", t / "missing"), 3, ("missing", "does not exist")),
        (lambda c, t: _grid_args(c, t, "--out", (t / "f", (t / "f").write_text("x"))[0]), 3, ("--out", "is a file")),
    ],
    ids=["untrusted pickle", "--set adv_weight=nan", "--seeds -1", "--workers 0", "missing data", "--out names a file"],
)
def test_experiment_bad_input(ctx, tmp_path, capsys, argv, code, needles):
    rc, _, err = call(experiment.main, argv(ctx, tmp_path), capsys)
    assert rc == code, err
    assert_one_line(err, *needles)


def test_experiment_failed_runs_exit_4(ctx, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(
        experiment.workflow, "run_grid", lambda *a, **k: {"failed": ["S1 gru seed 0"], "done": 0, "skipped": 0}
    )
    monkeypatch.setattr(experiment.workflow, "write_summary", lambda csv: {"md": "m", "tex": "t"})
    (tmp_path / "runs.csv").write_text("")
    rc, _, err = call(experiment.main, _grid_args(ctx, tmp_path), capsys)
    assert rc == 4
    assert_one_line(err, "1 runs failed", "S1 gru seed 0", "failures.log")


# ---------------------------------------------------------------------------- internal errors, interruptions
@pytest.mark.parametrize(
    "main, target",
    [
        (fit.main, "dsvb_pyro.fit.run"),
        (describe.main, "dsvb_pyro.describe.run"),
        (ppc.main, "dsvb_pyro.ppc._main"),
        (experiment.main, "dsvb_pyro.workflows.experiment.run"),
    ],
    ids=["fit", "describe", "ppc", "experiment"],
)
@pytest.mark.parametrize(
    "exc, code, words",
    [(RuntimeError("boom"), 1, "internal error: RuntimeError: boom"), (KeyboardInterrupt(), 130, "interrupted")],
    ids=["internal", "interrupted"],
)
def test_internal_error_and_interruption_codes(ctx, tmp_path, capsys, monkeypatch, main, target, exc, code, words):
    def raise_(*a, **k):
        raise exc

    monkeypatch.setattr(target, raise_)
    argv = ["--checkpoint", ctx["run"], "--out", tmp_path / "o"] if main is ppc.main else []
    rc, _, err = call(main, argv, capsys)
    assert rc == code
    assert err.strip().splitlines()[-1].startswith(words)
    assert ("Traceback" in err) == (code == 1)


# ---------------------------------------------------------------------------- strict JSON
def test_json_is_strict_and_undefined_metrics_are_null(tmp_path):
    p = write_json(
        tmp_path / "m.json",
        {
            "a": math.nan,
            "b": [math.inf, -math.inf, 1.5],
            "c": np.float32(2.0),
            "d": np.array([np.nan, 1.0]),
            "e": Path("x"),
        },
    )

    def refuse(name):
        raise ValueError(f"non-strict JSON constant {name}")

    assert json.loads(p.read_text(), parse_constant=refuse) == {
        "a": None,
        "b": [None, None, 1.5],
        "c": 2.0,
        "d": [None, 1.0],
        "e": "x",
    }
    assert not list(tmp_path.glob("*.tmp"))


def test_every_json_of_a_run_is_strict(ctx):
    def refuse(name):
        raise ValueError(name)

    files = list(ctx["run"].rglob("*.json"))
    assert {f.name for f in files} >= {"config.json", "metrics.json", "fingerprint.json"}
    for f in files:
        json.loads(f.read_text(), parse_constant=refuse)


# ---------------------------------------------------------------------------- kill -9 and resume
def test_killed_with_sigkill_mid_epoch_then_resumed_equals_uninterrupted(ctx, tmp_path, capsys):
    argv = [*SMOKE, "--data", str(ctx["data"]), "--method", "dsvb", "--epochs", "12"]
    cut = tmp_path / "cut"
    ck = cut / "dsvb-gru" / "checkpoint.pt"
    proc = subprocess.Popen(
        [sys.executable, "-m", "dsvb_pyro.fit", *argv, "--out", str(cut)],
        cwd=tmp_path,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    epoch, deadline = 0, time.monotonic() + 120
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if ck.exists():
                try:
                    epoch = torch.load(ck, weights_only=True)["state"]["epoch"]
                except Exception:  # noqa: BLE001 - read while it was being replaced
                    epoch = 0
                if epoch >= 2:
                    os.kill(proc.pid, signal.SIGKILL)  # in the epoch after the second checkpoint
                    break
            time.sleep(0.02)
    finally:
        if proc.poll() is None and epoch < 2:
            proc.kill()
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL, "the run ended before it could be killed"
    killed_at = torch.load(ck, weights_only=True)["state"]["epoch"]
    assert 2 <= killed_at < 12 and not (cut / "metrics.json").exists()
    rc, _, err = call(fit.main, [*argv, "--out", cut, "--resume"], capsys)
    assert rc == 0, err
    full = tmp_path / "full"
    rc, _, err = call(fit.main, [*argv, "--out", full], capsys)
    assert rc == 0, err
    a = json.loads((cut / "metrics.json").read_text())["results"]
    b = json.loads((full / "metrics.json").read_text())["results"]
    assert a == b


def test_a_run_made_before_a_setting_was_added_or_removed_resumes_where_it_trains_the_same():
    """A fingerprint of an older version: a setting it lacks (added since) at today's default, or one it
    has that this version removed at the value this version trains as, is no difference; other values are."""
    from dsvb_pyro.config import get_preset, to_dict
    from dsvb_pyro.runs import fingerprint

    now = {"data_hash": "h", "scenario": {}, "preset": to_dict(get_preset("smoke")), "methods": ["gru"], "seed": 0}
    older = json.loads(json.dumps(now))
    del older["preset"]["train"]["warm_start"]  # added since, at its default
    older["preset"]["train"]["max_steps_per_epoch"] = 0  # removed since, at the value that trains the same
    assert fingerprint.differences(older, now) == []
    older["preset"]["train"]["max_steps_per_epoch"] = 5
    older["preset"]["train"]["warm_start"] = True
    assert fingerprint.differences(older, now) == [
        "max_steps_per_epoch None, trained with 5",
        "warm_start False, trained with True",
    ]
