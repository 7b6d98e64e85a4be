"""The hostile-input table of `stream`: each row a case, the answer it must get, and nothing lost
(tests/hostile.py has the row and its check; docs/reliability.md lists the rows by theme)."""

from __future__ import annotations

import pytest
from hostile import Table, check_row, out_lines, proc, stream_closed_stdout, streamed, swapped_run

ROWS = Table()
row = ROWS.row

row("stream", "text in the rows", streamed("0.1,0.2\nhello\n0.3,0.1\n"), 0, may_write=())
row("stream", "a row of the wrong width", streamed("0.1,0.2\n1,2,3\n0.3,0.1\n"), 0)
row("stream", "a row with NaN", streamed("0.1,0.2\nnan,1\n"), 0)
row("stream", "a line of 2 MiB (a 2 GB line takes the same path)", streamed("1," * (1 << 20) + "\n0.1,0.2\n"), 0)
row("stream", "a header naming no measurement of the model", streamed("x,y\n1,2\n"), 3, "header x, y", "no column u, m")
row(
    "stream",
    "a point-estimate model",
    streamed("1,2\n", model=lambda c: c["run"] / "gru"),
    3,
    "needs a DSVB checkpoint",
)
row("stream", "--input that does not exist", streamed("", "--input", "/no/rows.csv"), 3, "no such file or folder")
row("stream", "empty input", streamed(""), 0)
row(
    "stream",
    "a comment and a blank line before a reordered header",
    streamed("# log of run 3\n\nm,u\n0.2,0.1\n"),
    0,
    check=out_lines(1),
)
row(
    "stream",
    "a row with one value more than the reordered header",
    streamed("m,u\n0.2,0.1,9\n0.2,0.1\n"),
    0,
    check=out_lines(1, "row 2: 3 fields, expected 2"),
)
row(
    "stream",
    "a header with more names than a row has values",
    streamed("t,u,m\n0.2,0.1\n"),
    0,
    check=out_lines(0, "row 2: 2 fields, expected 3"),
)
row("stream", "a value written 2_5", streamed("0.2,0.1\n2_5,0.1\n"), 0, check=out_lines(1, "not a number: '2_5'"))
row("stream", "--particles 1000000000", streamed("0.1,0.2\n", "--particles", "1000000000"), 2, "must be in [1, 10000]")
row("stream", "--carry-half-life 0", streamed("0.1,0.2\n", "--carry-half-life", "0"), 2, "must be in (0, inf]")
row("stream", "a closed standard output", stream_closed_stdout, 3, "standard output is closed")
row("stream", "--labels without a header", streamed("0.1,0.2\n", "--labels"), 3, "--labels needs a header")
row("stream", "a header naming a column twice", streamed("u,m,u\n0.1,0.2,0.3\n"), 3, "column 'u' is named twice")
row(
    "stream",
    "--labels with a header naming no state",
    streamed("u,m\n0.1,0.2\n", "--labels"),
    3,
    "names none of the model's states",
)
row(
    "absurd values",
    "stream a measurement of 1e39",
    streamed("0.1,0.2\n1e39,0.2\n0.3,0.1\n"),
    0,
    check=out_lines(2, "row 2: measurement u = 1e+39", "times the model's scale"),
)
row(
    "model files",
    "stream a model whose run folder records other data",
    proc(
        lambda c, t: ["-m", "dsvb_pyro.stream", "--model", swapped_run(c, t, lambda fp: fp.update(data_hash="0" * 64))],
        stdin="0.1,0.2\n",
    ),
    3,
    "not the model the run",
)


@pytest.mark.parametrize("case", ROWS, ids=[r.id for r in ROWS])
def test_a_hostile_input_to_stream_gets_its_answer_and_loses_nothing(
    case, hostile_files, tmp_path, capsys, monkeypatch
):
    check_row(case, hostile_files, tmp_path, capsys, monkeypatch)
