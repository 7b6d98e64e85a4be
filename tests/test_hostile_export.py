"""The hostile-input table of `export`: each row a case, the answer it must get, and nothing lost
(tests/hostile.py has the row and its check; docs/reliability.md lists the rows by theme)."""

from __future__ import annotations

import errno

import pytest
from hostile import Table, check_row, cli, copy_path, flip_bytes, model_copy, oserror_during, swapped_run, write

from dsvb_pyro import export

ROWS = Table()
row = ROWS.row

row(
    "data loss",
    "export --out onto the model.pt it exports, with --overwrite",
    cli(
        export.main,
        lambda c, t: [
            "--model",
            copy_path(c["run"] / "gru", t / "m"),
            "--out",
            t / "m" / "model.pt",
            "--overwrite",
        ],
    ),
    3,
    "model.pt is the model being exported",
    may_write=("m",),
)
row(
    "data loss",
    "export over a file that exists",
    cli(export.main, lambda c, t: ["--model", c["run"] / "dsvb+-gru", "--out", write(t / "step.pt", "mine")]),
    3,
    "exists",
    "--overwrite",
)
row(
    "file system",
    "export into a folder under a regular file",
    cli(export.main, lambda c, t: ["--model", c["run"] / "dsvb+-gru", "--out", write(t / "afile", "x") / "step.pt"]),
    3,
    "a part of this path is a file",
)
row(
    "file system",
    "export without write permission",
    oserror_during(
        "dsvb_pyro.files.atomic.os.replace",
        errno.EACCES,
        cli(export.main, lambda c, t: ["--model", c["run"] / "dsvb+-gru", "--out", t / "step.pt"]),
    ),
    3,
    "permission denied",
)
row(
    "model files",
    "export a model.pt whose bytes were changed",
    cli(export.main, lambda c, t: ["--model", model_copy(c, t, flip_bytes), "--out", t / "step.pt"]),
    3,
    "differ from the checksum saved with it",
)
row(
    "export",
    "an unknown format",
    cli(export.main, lambda c, t: ["--model", c["run"] / "dsvb+-gru", "--format", "tflite", "--out", t / "x"]),
    2,
    "--format",
)
row(
    "export",
    "a point-estimate model",
    cli(export.main, lambda c, t: ["--model", c["run"] / "gru", "--out", t / "s.pt"]),
    3,
    "export needs a DSVB model",
)
row(
    "export",
    "--out is a folder",
    cli(
        export.main,
        lambda c, t: ["--model", c["run"] / "dsvb+-gru", "--out", (t / "d").mkdir() or t / "d", "--overwrite"],
    ),
    3,
    "is a folder",
)
row(
    "export",
    "a truncated model.pt",
    cli(
        export.main,
        lambda c, t: ["--model", model_copy(c, t, lambda p: p.write_bytes(p.read_bytes()[:500])), "--out", t / "s.pt"],
    ),
    3,
    "truncated",
)
row(
    "model files",
    "export a model whose run folder records another seed",
    cli(export.main, lambda c, t: ["--model", swapped_run(c, t, lambda fp: fp.update(seed=7)), "--out", t / "m.onnx"]),
    3,
    "not the model the run",
)


@pytest.mark.parametrize("case", ROWS, ids=[r.id for r in ROWS])
def test_a_hostile_input_to_export_gets_its_answer_and_loses_nothing(
    case, hostile_files, tmp_path, capsys, monkeypatch
):
    check_row(case, hostile_files, tmp_path, capsys, monkeypatch)
