"""The hostile-input table of `adapt`: each row a case, the answer it must get, and nothing lost
(tests/hostile.py has the row and its check; docs/reliability.md lists the rows by theme)."""

from __future__ import annotations

import pytest
from hostile import (
    Table,
    adapt_twice,
    adapting,
    cell,
    check_row,
    cli,
    copy_run,
    csv_with,
    flip_bytes,
    locked,
    model_copy,
    source_moved,
)

from dsvb_pyro import adapt

ROWS = Table()
row = ROWS.row

row(
    "data loss",
    "adapt into a folder that holds a run",
    cli(
        adapt.main,
        lambda c, t: [
            "--model",
            c["run"] / "dsvb+-gru",
            "--data",
            c["root"] / "ok.csv",
            "--columns",
            c["root"] / "ok.toml",
            "--target",
            "c",
            "--out",
            copy_run(c, t),
        ],
    ),
    3,
    "holds a run",
)
row(
    "one writer",
    "an adapt into a busy folder",
    locked(
        cli(
            adapt.main,
            lambda c, t: [
                "--model",
                c["run"] / "dsvb+-gru",
                "--data",
                t / "none.csv",
                "--out",
                t / "new",
                "--no-progress",
            ],
        ),
        lambda c, t: t / "new",
    ),
    3,
    "is being written by process",
)
row(
    "model files",
    "adapt from a model.pt whose bytes were changed",
    cli(
        adapt.main,
        lambda c, t: [
            "--model",
            model_copy(c, t, flip_bytes),
            "--data",
            c["root"] / "ok.csv",
            "--columns",
            c["root"] / "ok.toml",
            "--out",
            t / "new",
            "--no-progress",
        ],
    ),
    3,
    "differ from the checksum saved with it",
)
row("adapt", "adapt a model that was itself adapted", adapt_twice, 0, may_write=("once", "twice", "d.csv", "e.csv"))
row(
    "adapt",
    "adapt after the source table moved",
    source_moved(),
    3,
    "src.csv",
    "pass --source-data PATH where they are now",
    may_write=("src.csv", "r", "d.csv"),
)
row(
    "adapt",
    "adapt with --source-data where the source table moved to",
    source_moved("--source-data", lambda c, t: t / "moved.csv"),
    0,
    may_write=("src.csv", "r", "d.csv", "new"),
)
row(
    "adapt",
    "adapt with --source-data of other data",
    source_moved("--source-data", lambda c, t: csv_with(c, t, "other.csv", cell("u", 3, 0.5))),
    3,
    "their hash differs",
    may_write=("src.csv", "r", "d.csv"),
)
row("adapt", "a target that the data lack", adapting("--target", "zz"), 3, "'zz'", "not a configuration")
row(
    "adapt",
    "a target that is a source configuration of the run",
    adapting("--target", "a"),
    3,
    "'a' is a source configuration",
)
row(
    "adapt",
    "new data with other measurements",
    adapting(
        "--target",
        "c",
        data=lambda c, t: csv_with(c, t, "o.csv", lambda f: f.rename(columns={"m": "mm"})),
    ),
    3,
    "'m' missing",
)
row("adapt", "--target-labels 0", adapting("--target", "c", "--target-labels", "0"), 2, "--target-labels")
row(
    "adapt",
    "--model that does not exist",
    cli(adapt.main, lambda c, t: ["--model", t / "none", "--data", c["root"] / "ok.csv", "--out", t / "new"]),
    3,
    "no such file or folder",
)
row(
    "adapt",
    "a point-estimate model without labels",
    cli(
        adapt.main,
        lambda c, t: [
            "--model",
            c["run"] / "gru",
            "--data",
            c["root"] / "ok.csv",
            "--columns",
            c["root"] / "ok.toml",
            "--target",
            "c",
            "--out",
            t / "new",
            "--no-progress",
        ],
    ),
    3,
    "adapts on labelled target seconds",
    may_write=("new",),
)


@pytest.mark.parametrize("case", ROWS, ids=[r.id for r in ROWS])
def test_a_hostile_input_to_adapt_gets_its_answer_and_loses_nothing(case, hostile_files, tmp_path, capsys, monkeypatch):
    check_row(case, hostile_files, tmp_path, capsys, monkeypatch)
