"""The hostile-input table of units and time: columns declared in other units than a model's, time columns in
nanoseconds or date-times, gaps and impossible sampling intervals; each row a case, the answer it must get, and
nothing lost (tests/hostile.py has the row and its check; docs/reliability.md lists the rows by theme)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hostile import Table, adapting, api, check_row, cli, columns_with, csv_with, pred, write

from dsvb_pyro import describe, fit, predict

ROWS = Table()
row = ROWS.row


def says(*texts, where="out"):
    """An exit-0 case says each of `texts` on stdout (``where="out"``) or stderr."""

    def check(out, err):
        for text in texts:
            assert text in (out if where == "out" else err), (text, out, err)

    return check


def scaled(col, factor):
    def edit(f):
        f[col] = f[col] * factor

    return edit


def predicted_in(units: str, edit=lambda f: None):
    """Predict the toy table, its columns declared in `units` (and its values edited to match)."""

    def argv(c, t):
        data = csv_with(c, t, "new.csv", edit)
        return [
            "--model",
            c["run"] / "dsvb+-gru",
            "--data",
            data,
            "--columns",
            columns_with(t, units),
            "--out",
            t / "s.parquet",
        ]

    return cli(predict.main, argv)


def described(edit, columns_extra: str = ""):
    """Describe the toy table after `edit`, read with the toy columns file plus `columns_extra`."""

    def argv(c, t):
        data = csv_with(c, t, "new.csv", edit)
        return [data, "--columns", columns_with(t, extra=columns_extra)]

    return cli(describe.main, argv)


def time_as(make):
    def edit(f):
        f["t"] = make(f["t"])

    return edit


PA = 'measurement_units = ["Pa", "V"]\nstate_units = ["cm", "cm"]\n'

row(
    "units",
    "predict with a measurement declared in Pa, for a model trained in kPa",
    predicted_in(PA, scaled("u", 1000.0)),
    0,
    check=says("converted into the model's units: measurement u from Pa to kPa (x 0.001)"),
)
row(
    "units",
    "predict with a measurement declared in psi",
    predicted_in('measurement_units = ["psi", "V"]\nstate_units = ["cm", "cm"]\n', scaled("u", 1 / 6.894757)),
    0,
    check=says("measurement u from psi to kPa (x 6.89476)"),
)
row(
    "units",
    "predict with state labels declared in mm, for a model trained in cm",
    predicted_in('measurement_units = ["kPa", "V"]\nstate_units = ["mm", "cm"]\n', scaled("s1", 10.0)),
    0,
    check=says("state s1 from mm to cm (x 0.1)"),
)
row(
    "units",
    "predict with a measurement in a unit the package cannot convert into the model's",
    predicted_in('measurement_units = ["ADC counts", "V"]\nstate_units = ["cm", "cm"]\n'),
    3,
    "measurement 'u' is declared in 'ADC counts'",
    "trained in 'kPa'",
)
row(
    "units",
    "predict with a length declared for a measurement the model took as a pressure",
    predicted_in('measurement_units = ["mm", "V"]\nstate_units = ["cm", "cm"]\n'),
    3,
    "'mm'",
    "cannot convert",
)
row(
    "units",
    "predict with the model's own units declared (nothing converted)",
    pred(),
    0,
    check=lambda out, err: ("converted" not in out) or pytest.fail(out),
)
row(
    "units",
    "adapt with a measurement declared in Pa",
    adapting(
        "--target",
        "c",
        "--epochs",
        "1",
        data=lambda c, t: csv_with(c, t, "pa.csv", scaled("u", 1000.0)),
        columns=lambda c, t: columns_with(t, PA),
    ),
    0,
    may_write=("new",),
    check=says("measurement u from Pa to kPa"),
)


def _predict_table_in_pa(c, t):
    from dsvb_pyro import Estimator
    from dsvb_pyro.data.columns import ColumnMapping

    est = Estimator.load(c["run"] / "dsvb+-gru")
    mapping = ColumnMapping.from_toml(columns_with(t, PA))
    frame = c["table"][c["table"]["cfg"] == "c"]
    in_pa = est.predict_table(frame.assign(u=frame["u"] * 1000.0), columns=mapping)
    in_kpa = est.predict_table(frame, columns=ColumnMapping.from_toml(columns_with(t, name="kpa.toml")))
    np.testing.assert_allclose(in_pa["s1_mean"], in_kpa["s1_mean"], rtol=1e-5, atol=1e-6)


row("units", "Estimator.predict_table of a DataFrame in Pa", api(_predict_table_in_pa), "no error")

row(
    "time",
    "a time column of integer nanoseconds, its unit not declared",
    described(time_as(lambda s: (s * 1e9).round().astype("int64"))),
    3,
    "time column 't'",
    'time_unit = "ns"',
)
row(
    "time",
    "a time column of integer microseconds given to fit",
    cli(
        fit.main,
        lambda c, t: [
            "--preset",
            "smoke",
            "--no-progress",
            "--data",
            csv_with(c, t, "us.csv", time_as(lambda s: (s * 1e6).round().astype("int64"))),
            "--columns",
            columns_with(t),
            "--source",
            "a",
            "--target",
            "c",
            "--out",
            t / "r",
        ],
    ),
    3,
    'time_unit = "us"',
)
row(
    "time",
    "a time column of integer milliseconds, declared ms",
    described(time_as(lambda s: (s * 1e3).round().astype("int64")), columns_extra='time_unit = "ms"\n'),
    0,
    check=says("0.05..0.05"),
)
row(
    "time",
    "a time column of ISO date-times",
    described(time_as(lambda s: pd.Timestamp("2026-03-01T10:00:00") + pd.to_timedelta(s, unit="s"))),
    0,
    check=says("0.05..0.05"),
)
row(
    "time",
    "a time column of date-times with a time zone",
    described(time_as(lambda s: pd.Timestamp("2026-03-01T10:00:00+01:00") + pd.to_timedelta(s, unit="s"))),
    0,
    check=says("0.05..0.05"),
)
row(
    "time",
    "a gap of 1e6 s inside one configuration",
    described(lambda f: f.__setitem__("t", f["t"] + np.where((f["cfg"] == "a") & (f.index >= 40), 1e6, 0.0))),
    0,
    check=says("warning: ", "configuration 'a' (Train): a gap of 1e+06 s", where="err"),
)
row(
    "time",
    "a columns file without a time column and dt = 1e-300",
    cli(
        describe.main,
        lambda c, t: [
            c["root"] / "ok.csv",
            "--columns",
            write(
                t / "dt.toml",
                columns_with(t).read_text().replace('time = "t"', 'time = ""') + "dt = 1e-300\n",
            ),
        ],
    ),
    0,
    check=says("the median sampling interval is 1e-300 s", where="err"),
)
row(
    "time",
    "a columns file whose time_unit is not a unit of time",
    described(lambda f: None, columns_extra='time_unit = "kg"\n'),
    3,
    "time_unit 'kg' is not a unit of time",
)
row(
    "time",
    "a time column of text that is neither numbers nor date-times",
    described(time_as(lambda s: s.astype(str) + " sec")),
    3,
    "column 't'",
    "not numeric",
)


@pytest.mark.parametrize("case", ROWS, ids=[r.id for r in ROWS])
def test_a_unit_or_time_the_model_cannot_take_as_given_gets_its_answer(
    case, hostile_files, tmp_path, capsys, monkeypatch
):
    check_row(case, hostile_files, tmp_path, capsys, monkeypatch)
