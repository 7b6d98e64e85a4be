"""The hostile-input table of `predict`: each row a case, the answer it must get, and nothing lost
(tests/hostile.py has the row and its check; docs/reliability.md lists the rows by theme)."""

from __future__ import annotations

import errno

import numpy as np
import pytest
import torch
from hostile import (
    Table,
    cell,
    check_row,
    cli,
    copy_path,
    csv_with,
    flip_bytes,
    killed_replacement,
    locked,
    model_copy,
    oserror_during,
    pred,
    predicted_on,
    predicted_with,
    swapped_run,
    write,
)

from dsvb_pyro import predict

ROWS = Table()
row = ROWS.row

row(
    "data loss",
    "predict --out equal to its --data, with --overwrite",
    cli(
        predict.main,
        lambda c, t: [
            "--model",
            c["run"] / "gru",
            "--data",
            copy_path(c["root"] / "ok.csv", t / "ok.csv"),
            "--columns",
            c["root"] / "ok.toml",
            "--out",
            t / "ok.csv",
            "--overwrite",
        ],
    ),
    3,
    "ok.csv is the --data file",
    "would destroy its input",
    may_write=("ok.csv",),
)
row(
    "data loss",
    "predict over a file that exists",
    cli(
        predict.main,
        lambda c, t: [
            "--model",
            c["run"] / "gru",
            "--data",
            c["root"] / "ok.csv",
            "--columns",
            c["root"] / "ok.toml",
            "--out",
            write(t / "s.parquet", "mine"),
        ],
    ),
    3,
    "exists",
    "--overwrite",
)
row(
    "absurd values",
    "predict on a recording with a NaN measurement",
    cli(
        predict.main,
        lambda c, t: [
            "--model",
            c["run"] / "gru",
            "--data",
            csv_with(c, t, "nan.csv", cell("u", 11, np.nan)),
            "--columns",
            t / "ok.toml",
            "--out",
            t / "s.parquet",
        ],
    ),
    3,
    "'u'",
    "NaN",
    "row 11",
)
row(
    "file system",
    "predict onto a full disk",
    oserror_during(
        "dsvb_pyro.files.atomic.os.replace",
        errno.ENOSPC,
        cli(
            predict.main,
            lambda c, t: [
                "--model",
                c["run"] / "gru",
                "--data",
                c["root"] / "ok.csv",
                "--columns",
                c["root"] / "ok.toml",
                "--out",
                t / "s.parquet",
            ],
        ),
    ),
    3,
    "no space left",
)
row("predict", "--model that does not exist", pred(model=lambda c: c["root"] / "nowhere"), 3, "no such file or folder")
row(
    "predict",
    "--model a run folder of several models",
    pred(model=lambda c: c["run"]),
    3,
    "holds 2 models",
    "dsvb+-gru",
)
row("predict", "--model a folder with no model", pred(model=lambda c: c["root"]), 3, "holds no model.pt")
row(
    "model files",
    "predict with flipped weight bytes in model.pt",
    predicted_with(lambda c, t: model_copy(c, t, flip_bytes)),
    3,
    "model.pt",
    "differ from the checksum saved with it",
)
row(
    "model files",
    "--model naming a checkpoint.pt beside the model",
    predicted_with(lambda c, t: copy_path(c["run"] / "dsvb+-gru", t / "m") / "checkpoint.pt"),
    3,
    "checkpoint.pt: not a saved model",
)
row(
    "model files",
    "predict with the GRU's model copied into DSVB+'s folder of its run",
    predicted_with(lambda c, t: swapped_run(c, t)),
    3,
    "not the model the run",
    "a gru model in the run's dsvb+-gru folder",
)
row(
    "model files",
    "predict with a model whose run folder records another seed",
    predicted_with(lambda c, t: swapped_run(c, t, lambda fp: fp.update(seed=7))),
    3,
    "not the model the run",
    "seed 0, the run's 7",
)
row(
    "model files",
    "predict with a model whose run folder records other data",
    predicted_with(lambda c, t: swapped_run(c, t, lambda fp: fp.update(data_hash="0" * 64))),
    3,
    "not the model the run",
    "the run's 000000000000",
)
row(
    "model files",
    "predict with a model whose run's fingerprint is unreadable",
    predicted_with(lambda c, t: (swapped_run(c, t, lambda fp: None), write(t / "run" / "fingerprint.json", "{"))[0]),
    0,
    may_write=("s.parquet",),
)
row(
    "model files",
    "predict from a run whose replacement was killed before its first checkpoint",
    predicted_with(lambda c, t: killed_replacement(c, t) / "dsvb+-gru"),
    3,
    "stopped before its first checkpoint",
    ".previous-run",
    "the next fit or adapt",
)
row(
    "model files",
    "predict from a run folder another process is writing, no model.pt yet",
    locked(predicted_with(lambda c, t: t / "w"), lambda c, t: t / "w"),
    3,
    "no model.pt yet",
    "is being written by process",
)
row(
    "model files",
    "a damaged checksum file",
    predicted_with(lambda c, t: model_copy(c, t, lambda p: (p.parent / "model.pt.sha256").write_text(""))),
    3,
    "not a checksum file",
)
row(
    "predict",
    "a truncated model.pt",
    cli(
        predict.main,
        lambda c, t: [
            "--model",
            model_copy(c, t, lambda p: p.write_bytes(p.read_bytes()[:999])),
            "--data",
            c["root"] / "ok.csv",
            "--out",
            t / "s.parquet",
        ],
    ),
    3,
    "model.pt",
    "truncated",
)
row(
    "predict",
    "a model.pt of a newer version",
    cli(
        predict.main,
        lambda c, t: [
            "--model",
            model_copy(
                c,
                t,
                lambda p: torch.save(
                    {**torch.load(p, weights_only=True), "format": "dsvb_pyro.model/2", "version": "9.0.0"}, p
                ),
            ),
            "--data",
            c["root"] / "ok.csv",
            "--out",
            t / "s.parquet",
        ],
    ),
    3,
    "dsvb_pyro.model/2",
    "9.0.0",
    "the version that wrote it",
)
row(
    "predict",
    "a file that is not a model",
    cli(
        predict.main,
        lambda c, t: [
            "--model",
            write(t / "x" / "model.pt", "hello").parent,
            "--data",
            c["root"] / "ok.csv",
            "--out",
            t / "s.parquet",
        ],
    ),
    3,
    "not a readable dsvb_pyro model file",
)
row(
    "predict",
    "a recording without the model's measurements",
    cli(
        predict.main,
        lambda c, t: [
            "--model",
            c["run"] / "gru",
            "--data",
            csv_with(c, t, "x.csv", lambda f: f.pop("m")),
            "--columns",
            t / "ok.toml",
            "--out",
            t / "s.parquet",
        ],
    ),
    3,
    "'m' missing",
)
row(
    "predict",
    "a columns TOML with other measurements",
    cli(
        predict.main,
        lambda c, t: [
            "--model",
            c["run"] / "gru",
            "--data",
            c["root"] / "ok.csv",
            "--columns",
            write(t / "o.toml", 'measurements = ["m", "u"]\nstates = ["s1", "s2"]\nconfiguration = "cfg"\n'),
            "--out",
            t / "s.parquet",
        ],
    ),
    3,
    "the model reads ['u', 'm']",
)
row(
    "predict",
    "--out without a table suffix",
    cli(
        predict.main, lambda c, t: ["--model", c["run"] / "gru", "--data", c["root"] / "ok.csv", "--out", t / "s.json"]
    ),
    3,
    ".parquet or .csv",
)
row("predict", "--level 0", pred("--level", "0"), 2, "--level")
row("predict", "--level 100", pred("--level", "100"), 2, "--level")
row(
    "predict",
    "--data that does not exist",
    cli(predict.main, lambda c, t: ["--model", c["run"] / "gru", "--data", t / "no.csv", "--out", t / "s.parquet"]),
    3,
    "does not exist",
)
row("predict", "a --columns file that does not exist", pred("--columns", "/no/such.toml"), 3, "does not exist")
row("absurd values", "predict on a measurement of 1e12", predicted_on(cell("u", 5, 1e12)), 3, "times the model's scale")
row(
    "absurd values",
    "predict on a measurement of -1e39",
    predicted_on(cell("m", 9, -1e39)),
    3,
    "times the model's scale",
)


@pytest.mark.parametrize("case", ROWS, ids=[r.id for r in ROWS])
def test_a_hostile_input_to_predict_gets_its_answer_and_loses_nothing(
    case, hostile_files, tmp_path, capsys, monkeypatch
):
    check_row(case, hostile_files, tmp_path, capsys, monkeypatch)
