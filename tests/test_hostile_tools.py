"""The hostile-input table of `simulate`, `describe`, `report`, `experiment` and `dsvb` itself: each row a case,
the answer it must get, and nothing lost
(tests/hostile.py has the row and its check; docs/reliability.md lists the rows by theme)."""

from __future__ import annotations

import shutil

import pytest
from hostile import ROOT, Table, check_row, cli, locked, write

from dsvb_pyro import describe, experiment, ppc, report, simulate
from dsvb_pyro.cli import dispatch

ROWS = Table()
row = ROWS.row

row(
    "data loss",
    "simulate into a folder that holds simulated data",
    cli(
        simulate.main,
        lambda c, t: ["--out", shutil.copytree(c["data"], t / "d"), "--train-len", "50", "--test-len", "20"],
    ),
    3,
    "holds",
    "--overwrite",
)
row(
    "data loss",
    "simulate --overwrite into a folder that holds a file simulate did not write",
    cli(
        simulate.main,
        lambda c, t: [
            "--out",
            write(t / "d" / "notes.txt", "mine").parent,
            "--overwrite",
            "--train-len",
            "50",
            "--test-len",
            "20",
        ],
    ),
    3,
    "notes.txt",
    "did not write",
)
row(
    "data loss",
    "simulate bags into a folder that is not empty",
    cli(
        simulate.main,
        lambda c, t: [
            "--out",
            write(t / "b" / "x", "mine").parent,
            "--format",
            "ros2",
            "--overwrite",
            "--train-len",
            "50",
            "--test-len",
            "20",
        ],
    ),
    3,
    "not empty",
)
row(
    "one writer",
    "an experiment on a runs CSV another experiment is writing",
    locked(
        cli(
            experiment.main,
            lambda c, t: [
                "--data",
                c["data"],
                "--preset",
                "smoke",
                "--scenarios",
                "1",
                "--methods",
                "gru",
                "--seeds",
                "0",
                "--out",
                t / "grid",
                "--no-figures",
                "--no-progress",
            ],
        ),
        lambda c, t: t / "grid" / "runs.csv",
        folder=False,
    ),
    3,
    "runs.csv",
    "is being written by process",
)
row(
    "one writer",
    "a simulate into a busy folder that holds a file of the user's",
    locked(
        cli(simulate.main, lambda c, t: ["--out", write(t / "sim" / "mine.txt", "notes").parent, "--train-len", "200"]),
        lambda c, t: t / "sim",
    ),
    3,
    "is being written by process",
)
row("flags", "--window 0s", cli(experiment.main, lambda c, t: ["--window", "0s", "--out", t / "g"]), 2, "--window")
row(
    "data loss",
    "describe --plot over an existing figure",
    cli(
        describe.main,
        lambda c, t: [c["root"] / "ok.csv", "--columns", c["root"] / "ok.toml", "--plot", write(t / "f.png", "mine")],
    ),
    3,
    "f.png exists",
    "--overwrite",
)
row(
    "data loss",
    "ppc --out a folder holding the user's calibration.md",
    cli(ppc.main, lambda c, t: ["--model", c["run"], "--out", write(t / "o" / "calibration.md", "mine").parent]),
    3,
    "holds calibration.md",
    "--overwrite",
)
row(
    "data loss",
    "ppc --out a folder holding a figure of the name ppc draws",
    cli(
        ppc.main,
        lambda c, t: ["--model", c["run"], "--out", write(t / "o" / "figures" / "reliability.png", "x").parents[1]],
    ),
    3,
    "holds figures/reliability.png",
    "--overwrite",
)
row(
    "data loss",
    "ppc --overwrite into a folder with the user's notes: only ppc's files are written",
    cli(
        ppc.main,
        lambda c, t: [
            "--model",
            c["run"],
            "--out",
            write(t / "o" / "notes.md", "mine").parent,
            "--overwrite",
            "--samples",
            "4",
            "--windows",
            "1",
            "--no-figures",
            "--no-progress",
        ],
    ),
    0,
)
row(
    "flags",
    "describe --plot with an unknown suffix",
    cli(describe.main, lambda c, t: ["--plot", t / "x.bmp"]),
    2,
    "x.bmp",
    ".png",
)
row(
    "flags",
    "a corrupt runs CSV given to experiment",
    cli(
        experiment.main,
        lambda c, t: [
            "--csv",
            write(t / "runs.csv", b"\xff\xfe\x00garbage,\n\x00\x00"),
            "--summary-only",
            "--out",
            t / "g",
            "--no-figures",
        ],
    ),
    3,
    "runs.csv",
    "not a",
)
row(
    "flags",
    "a CSV of something else given to experiment",
    cli(
        experiment.main,
        lambda c, t: ["--csv", write(t / "runs.csv", "a,b\n1,2\n"), "--summary-only", "--out", t / "g", "--no-figures"],
    ),
    3,
    "runs.csv",
    "not a runs CSV",
    "scenario",
)
row(
    "flags",
    "an unknown command",
    cli(dispatch.main, lambda c, t: ["fitt"]),
    2,
    "unknown command 'fitt'",
    "did you mean 'fit'",
)
row(
    "report",
    "--check of a report that differs",
    cli(
        report.main,
        lambda c, t: ["--spec", ROOT / "docs/results/report.toml", "--out", write(t / "r.md", "old"), "--check"],
    ),
    3,
    "r.md",
    "is not what",
)
row(
    "report",
    "a spec that does not exist",
    cli(report.main, lambda c, t: ["--spec", t / "none.toml", "--out", t / "r.md"]),
    3,
    "does not exist",
)
row(
    "experiment",
    "experiment with no --out writes under runs/, never into docs/",
    cli(experiment.main, lambda c, t: ["--summary-only", "--no-figures"]),
    3,
    "runs/experiment/runs.csv",
    "run the grid first",
)
row(
    "simulate",
    "simulate --train-len 0",
    cli(simulate.main, lambda c, t: ["--out", t / "d", "--train-len", "0"]),
    2,
    "--train-len",
)
row(
    "simulate",
    "simulate an unknown parameter",
    cli(simulate.main, lambda c, t: ["--out", t / "d", "--set", "stiffnes=3"]),
    2,
    "stiffnes",
    "did you mean",
)


@pytest.mark.parametrize("case", ROWS, ids=[r.id for r in ROWS])
def test_a_hostile_input_to_tools_gets_its_answer_and_loses_nothing(case, hostile_files, tmp_path, capsys, monkeypatch):
    check_row(case, hostile_files, tmp_path, capsys, monkeypatch)
