"""The hostile-input table of `fit`: each row a case, the answer it must get, and nothing lost
(tests/hostile.py has the row and its check; docs/reliability.md lists the rows by theme)."""

from __future__ import annotations

import errno
import os
import shutil

import numpy as np
import pytest
from hostile import (
    FIT_GRU,
    SMOKE,
    Table,
    after_killed_replacement,
    busy_fit,
    cell,
    check_row,
    cli,
    copy_run,
    disk_full_in_torch_save,
    locked,
    oserror_during,
    relative_out_twice,
    sigterm_during_fit,
    table_fit,
    write,
)

from dsvb_pyro import fit

ROWS = Table()
row = ROWS.row

row(
    "data loss",
    "fit --overwrite with a bad CSV leaves the finished run as it was",
    cli(
        fit.main,
        lambda c, t: [
            *SMOKE,
            "--data",
            write(t / "bad.csv", "cfg,t,u\na,0,1\n"),
            "--columns",
            c["root"] / "ok.toml",
            "--source",
            "a",
            "--target",
            "c",
            "--out",
            copy_run(c, t),
            "--overwrite",
        ],
    ),
    3,
    "bad.csv",
    "'m' missing",
)
row(
    "data loss",
    "fit --overwrite with an unknown method configuration leaves the run",
    cli(
        fit.main,
        lambda c, t: [*SMOKE, *c["base"], "--out", copy_run(c, t), "--overwrite", "--source", "a", "--target", "z"],
    ),
    3,
    "'z'",
)
row(
    "data loss",
    "fit into a folder where the user keeps a config.json of their own",
    cli(
        fit.main,
        lambda c, t: [
            *SMOKE,
            *c["base"],
            "--method",
            "gru",
            "--epochs",
            "1",
            "--out",
            write(t / "mine" / "config.json", '{"my": "settings"}').parent,
        ],
    ),
    3,
    "config.json",
    "did not write",
)
row(
    "one writer",
    "a second fit into a folder another fit is writing",
    locked(
        cli(fit.main, lambda c, t: [*SMOKE, *c["base"], "--method", "gru", "--epochs", "1", "--out", t / "busy"]),
        lambda c, t: t / "busy",
    ),
    3,
    "busy",
    "is being written by process",
    "wait for it",
)
row(
    "one writer",
    "a fit into a busy folder, with data that would not load",
    busy_fit("--data", "/no/such/table.csv"),
    3,
    "busy",
    "is being written by process",
)
row(
    "one writer",
    "fit --resume into a busy folder that holds no checkpoint yet",
    busy_fit("--resume"),
    3,
    "is being written by process",
)
row(
    "one writer",
    "a fit into a busy folder that already holds a run",
    busy_fit(prepare=lambda c, t: shutil.copytree(c["run"], t / "busy", dirs_exist_ok=True)),
    3,
    "is being written by process",
    may_write=("busy",),
)
row(
    "one writer",
    "fit --overwrite of a run written with a relative --out",
    relative_out_twice("--method", "gru", "--epochs", "1", "--out", "runs/robot", "--overwrite"),
    0,
    may_write=("runs",),
)
row(
    "absurd values",
    "a state label of 1e39",
    cli(fit.main, table_fit("big.csv", cell("s1", 7, 1e39))),
    3,
    "state 's1'",
    "1e+39",
    "configuration 'a'",
    "sample 7",
    "not a value a robot produces",
)
row(
    "absurd values",
    "a measurement of 1e12",
    cli(fit.main, table_fit("big.csv", cell("u", 170, 1e12))),
    3,
    "measurement 'u'",
    "configuration 'b'",
    "sample 10",
)
row(
    "absurd values",
    "a value beyond --max-abs",
    cli(fit.main, table_fit("ok.csv", lambda f: None, "--max-abs", "0.5")),
    3,
    "beyond --max-abs 0.5",
)
row(
    "absurd values",
    "inf in a state column",
    cli(fit.main, table_fit("inf.csv", cell("s2", 3, np.inf))),
    3,
    "state column 's2'",
    "inf",
    "configuration 'a'",
    "row 3",
)
row(
    "absurd values",
    "-inf in a measurement column",
    cli(fit.main, table_fit("inf.csv", cell("m", 200, -np.inf))),
    3,
    "'m'",
    "-inf",
    "configuration 'b'",
)
row(
    "absurd values",
    "a source measurement constant to 1e-9",
    cli(fit.main, table_fit("flat.csv", lambda f: f.__setitem__("m", 5.0 + 1e-9 * np.arange(len(f)) % 3))),
    3,
    "measurement 'm'",
    "constant but for a jitter",
    "--drop-constant",
)
row(
    "absurd values",
    "a source state constant to 1e-9",
    cli(fit.main, table_fit("flat.csv", lambda f: f.__setitem__("s2", 5.0 + 1e-9 * (np.arange(len(f)) % 3)))),
    3,
    "state 's2'",
    "constant but for a jitter",
)
row(
    "absurd values",
    "--drop-constant drops it and trains",
    cli(
        fit.main,
        table_fit("flat.csv", lambda f: f.__setitem__("m", 5.0 + 1e-9 * (np.arange(len(f)) % 3)), "--drop-constant"),
    ),
    0,
    may_write=("r",),
)
row(
    "file system",
    "a full disk while torch writes a checkpoint",
    disk_full_in_torch_save(cli(fit.main, FIT_GRU)),
    3,
    "no space left on the device holding",
    "checkpoint.pt",
    may_write=("r",),
)
row(
    "file system",
    "a read-only file system",
    oserror_during("dsvb_pyro.files.atomic.os.replace", errno.EROFS, cli(fit.main, FIT_GRU)),
    3,
    "read-only file system at",
    may_write=("r",),
)
row(
    "file system",
    "too many open files",
    oserror_during("dsvb_pyro.files.atomic.os.replace", errno.EMFILE, cli(fit.main, FIT_GRU)),
    3,
    "too many open files",
    may_write=("r",),
)
row(
    "file system",
    "permission denied on the run folder",
    oserror_during("dsvb_pyro.files.atomic.os.replace", errno.EACCES, cli(fit.main, FIT_GRU)),
    3,
    "permission denied for",
    may_write=("r",),
)
row(
    "file system",
    "--out under a regular file",
    cli(fit.main, lambda c, t: [*SMOKE, *c["base"], "--out", write(t / "afile", "x") / "run"]),
    3,
    "a part of this path is a file",
    "afile",
)
row(
    "file system",
    "data given as a symlink loop",
    cli(fit.main, lambda c, t: [*SMOKE, "--data", (os.symlink(t / "loop", t / "loop"), t / "loop")[1]]),
    3,
    "symbolic link that leads nowhere",
    may_write=("loop",),
)
row("flags", "--window 0", cli(fit.main, lambda c, t: [*SMOKE, "--window", "0"]), 2, "--window", "positive")
row("flags", "--stride -3", cli(fit.main, lambda c, t: [*SMOKE, "--stride", "-3"]), 2, "--stride")
row(
    "flags",
    "--eval-stride abc",
    cli(fit.main, lambda c, t: [*SMOKE, "--eval-stride", "abc"]),
    2,
    "--eval-stride",
    "abc",
)
row("flags", "--window 2.5 samples", cli(fit.main, lambda c, t: [*SMOKE, "--window", "2.5"]), 2, "whole number")
row(
    "flags",
    "a TOML value of the wrong type",
    cli(
        fit.main,
        lambda c, t: [
            *SMOKE,
            "--data",
            c["root"] / "ok.csv",
            "--columns",
            write(
                t / "bad.toml",
                'measurements = ["u", "m"]\nstates = ["s1"]\nconfiguration = "cfg"\ntest_share = "abc"\n',
            ),
            "--source",
            "a",
            "--target",
            "c",
        ],
    ),
    3,
    "bad.toml",
    "'test_share'",
    "expected a number",
)
row(
    "flags",
    "a TOML list given as a number",
    cli(
        fit.main,
        lambda c, t: [
            *SMOKE,
            "--data",
            c["root"] / "ok.csv",
            "--columns",
            write(t / "bad.toml", 'measurements = 5\nstates = ["s1"]\nconfiguration = "cfg"\n'),
            "--source",
            "a",
            "--target",
            "c",
        ],
    ),
    3,
    "'measurements'",
    "list of column names",
)
row(
    "flags",
    "two methods that are one model",
    cli(
        fit.main,
        lambda c, t: [*SMOKE, "--method", "dsvb+", "dsvb", "--set", "posterior_label_weight=0", "--out", t / "r"],
    ),
    3,
    "names one model twice",
)
row(
    "flags",
    "patience without val_share",
    cli(fit.main, lambda c, t: [*SMOKE, "--set", "patience=2", "--out", t / "r"]),
    3,
    "patience needs val_share > 0 (--set val_share=SHARE)",
)
row(
    "flags",
    "average_last above 1",
    cli(fit.main, lambda c, t: [*SMOKE, "--set", "average_last=1.5", "--out", t / "r"]),
    3,
    "average_last must be a share of the epochs in [0, 1], got 1.5",
)
row(
    "flags",
    "calibration_s without --target-labels",
    cli(fit.main, lambda c, t: [*SMOKE, "--set", "calibration_s=10", "--out", t / "r"]),
    3,
    "--set calibration_s needs --target-labels",
)
row(
    "flags",
    "calibration_s as long as the labelled seconds",
    cli(fit.main, lambda c, t: [*SMOKE, "--target-labels", "10", "--set", "calibration_s=10", "--out", t / "r"]),
    3,
    "calibration_s (10 s) must be below target_label_s (10 s)",
)
row(
    "flags",
    "a setting fit has an option for",
    cli(fit.main, lambda c, t: [*SMOKE, "--set", "scaling=paper", "--out", t / "r"]),
    3,
    "--set scaling: fit has an option of its own for it: give --scaling",
)
row(
    "flags",
    "wrap on a measurement that is not an angle",
    cli(fit.main, lambda c, t: [*SMOKE, "--set", "wrap=pressure", "--out", t / "r"]),
    3,
    "wrap 'pressure': its unit 'kPa' is not an angle",
)
row(
    "flags",
    "wrap on a name that is no column",
    cli(fit.main, lambda c, t: [*SMOKE, "--set", "wrap=angle", "--out", t / "r"]),
    3,
    "wrap 'angle': not a column; the measurements are flex, pressure",
)
row(
    "flags",
    "an unknown setting",
    cli(fit.main, lambda c, t: [*SMOKE, "--set", "advweight=1", "--out", t / "r"]),
    2,
    "argument --set: advweight: not a training or model setting (did you mean 'adv_weight'?)",
)
row(
    "signals",
    "fit into a run whose replacement was killed before its first checkpoint",
    after_killed_replacement(fit.main),
    3,
    "holds a run",
    "--overwrite",
    may_write=("run",),
)
row(
    "signals",
    "SIGTERM while fit trains: a line, no temporary file, --resume continues",
    sigterm_during_fit,
    143,
    "terminated (SIGTERM)",
    "--resume",
    may_write=("r",),
)


@pytest.mark.parametrize("case", ROWS, ids=[r.id for r in ROWS])
def test_a_hostile_input_to_fit_gets_its_answer_and_loses_nothing(case, hostile_files, tmp_path, capsys, monkeypatch):
    check_row(case, hostile_files, tmp_path, capsys, monkeypatch)
