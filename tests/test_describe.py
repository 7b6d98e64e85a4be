"""The data report (`python -m dsvb_pyro.describe`), time in seconds, and the time axis of a tidy table."""

import json

import numpy as np
import pandas as pd
import pytest

from dsvb_pyro import describe, fit
from dsvb_pyro.data.scenarios import custom_scenario
from dsvb_pyro.data.schema import DataError, Recording
from dsvb_pyro.data.summary import coverage_table, outside_table, sampling_table
from dsvb_pyro.data.tidy import read_tidy
from dsvb_pyro.data.timing import dataset_interval, parse_length, sampling, to_samples
from dsvb_pyro.data.toy_arm import COLUMNS, FREE, LOADED, columns_toml, toy_arm_frame


@pytest.fixture(scope="module")
def arm(tmp_path_factory):
    d = tmp_path_factory.mktemp("arm_describe")
    frame = toy_arm_frame(n_samples=240, seed=1)
    frame.loc[frame.trial == "load_23", "tip_x"] = np.nan  # one trial without labels of one state
    frame.to_csv(d / "arm.csv", index=False)
    (d / "arm.toml").write_text(columns_toml())
    return d, frame


def test_report_per_configuration_and_scenario(arm, capsys):
    d, frame = arm
    rc = describe.main(
        [
            str(d / "arm.csv"),
            "--columns",
            str(d / "arm.toml"),
            "--source",
            *FREE,
            "--target",
            *LOADED,
            "--plot",
            str(d / "ranges.png"),
        ]
    )
    out = capsys.readouterr().out
    assert rc == 0
    assert (d / "ranges.png").stat().st_size > 10_000 and "figure:" in out
    for needle in (
        "rate (Hz)",
        "label coverage per state",
        "range per configuration",
        "tip_x [cm]",
        "outside free_12+free_23+free_13 Train (--scaling standard, minmax)",
        "outside free_12 Train (--scaling paper)",
    ):
        assert needle in out
    ds = read_tidy(d / "arm.csv", COLUMNS)
    samp = sampling_table(ds)
    assert np.allclose(samp["rate (Hz)"], 12.0, rtol=0.01) and (samp["regular"] == "yes").all()
    assert samp["samples"].sum() == len(frame)
    cov = coverage_table(ds)
    assert cov.loc["tip_x", "load_23"] == 0.0 and cov.loc["tip_y", "load_23"] == 1.0
    # an existing figure is kept unless --overwrite
    again = [str(d / "arm.csv"), "--columns", str(d / "arm.toml"), "--plot", str(d / "ranges.png")]
    before = (d / "ranges.png").read_bytes()
    assert describe.main(again) == 3
    assert "ranges.png exists: pass --overwrite" in capsys.readouterr().err
    assert (d / "ranges.png").read_bytes() == before
    assert describe.main([*again, "--overwrite"]) == 0 and (d / "ranges.png").read_bytes() != before
    # outside shares equal a direct count on the table
    sc = custom_scenario(FREE, LOADED)
    table = outside_table(ds, sc)
    n_train = {c: len(frame[frame.trial == c]) - round(0.2 * len(frame[frame.trial == c])) for c in FREE}
    first = frame[frame.trial == "free_12"].iloc[: n_train["free_12"]]
    tgt = frame[frame.trial.isin(LOADED)]
    want = ((tgt.tip_y < first.tip_y.min()) | (tgt.tip_y > first.tip_y.max())).mean()
    assert table.loc[("state", "tip_y [cm]"), "outside free_12 Train (--scaling paper)"] == pytest.approx(want)
    assert want > 0.2  # the first trial spans part of the workspace only
    src = pd.concat([frame[frame.trial == c].iloc[: n_train[c]] for c in FREE])
    lab = tgt.tip_x.dropna()
    want_x = ((lab < src.tip_x.min()) | (lab > src.tip_x.max())).mean()
    assert table.loc[
        ("state", "tip_x [cm]"), "outside free_12+free_23+free_13 Train (--scaling standard, minmax)"
    ] == pytest.approx(want_x)


def test_report_errors_are_one_line(tmp_path, capsys):
    assert describe.main([str(tmp_path / "nothing.csv")]) == 3
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "nothing.csv" in err and "\n" not in err


@pytest.mark.parametrize(
    "text, want",
    [("100", (100.0, "samples")), ("8s", (8.0, "s")), ("2.5 s", (2.5, "s")), ("30 samples", (30.0, "samples"))],
)
def test_parse_length(text, want):
    assert parse_length(text) == want


@pytest.mark.parametrize("text", ["", "-3", "0", "1.5", "ten", "3m"])
def test_parse_length_refuses(text):
    with pytest.raises(DataError, match="--window"):
        parse_length(text, "--window")


def test_to_samples_rounds_seconds_with_the_data_interval():
    assert to_samples("8s", 1 / 12) == 96 and to_samples("10s", 0.1) == 100 and to_samples("100", None) == 100
    with pytest.raises(DataError, match="time column"):
        to_samples("8s", None)
    with pytest.raises(DataError, match="shorter than one sample"):
        to_samples("0.01s", 0.1)


def test_irregular_sampling_is_reported_and_warned(tmp_path, capsys):
    rng = np.random.default_rng(0)
    frame = toy_arm_frame(n_samples=240, seed=2)
    t = frame.t.to_numpy().copy()
    for trial in ("free_23", "load_23"):  # dropped samples: every fifth interval doubled
        sel = np.flatnonzero(frame.trial.to_numpy() == trial)
        dt = np.full(len(sel) - 1, 1 / 12) * np.where(np.arange(len(sel) - 1) % 5 == 0, 2.0, 1.0)
        t[sel] = np.concatenate([[0.0], np.cumsum(dt * (1 + 0.01 * rng.uniform(-1, 1, len(dt))))])
    frame["t"] = t
    frame.to_csv(tmp_path / "arm.csv", index=False)
    (tmp_path / "arm.toml").write_text(columns_toml())
    ds = read_tidy(tmp_path / "arm.csv", COLUMNS)
    s = sampling(ds.get("free_23", "Train"))
    assert not s.regular and s.irregular_share == pytest.approx(0.2, abs=0.02)
    assert sampling(ds.get("free_12", "Train")).regular
    assert describe.main([str(tmp_path / "arm.csv"), "--columns", str(tmp_path / "arm.toml")]) == 0
    cap = capsys.readouterr()
    assert "no (" in cap.out and "free_23 (Train): irregular sampling" in cap.err
    rc = fit.main(
        [
            "--data",
            str(tmp_path / "arm.csv"),
            "--columns",
            str(tmp_path / "arm.toml"),
            "--source",
            *FREE,
            "--target",
            *LOADED,
            "--method",
            "gru",
            "--preset",
            "smoke",
            "--epochs",
            "1",
            "--out",
            str(tmp_path / "run"),
            "--no-progress",
        ]
    )
    assert rc == 0
    err = capsys.readouterr().err
    assert (
        "warning: free_23 (Train): irregular sampling" in err and "warning: load_23 (Test): irregular sampling" in err
    )


def test_windows_in_seconds_reach_the_config(arm, capsys):
    d, _ = arm
    out = d / "sec"
    rc = fit.main(
        [
            "--data",
            str(d / "arm.csv"),
            "--columns",
            str(d / "arm.toml"),
            "--source",
            *FREE,
            "--target",
            *LOADED,
            "--method",
            "gru",
            "--preset",
            "smoke",
            "--epochs",
            "1",
            "--window",
            "2s",
            "--stride",
            "0.5s",
            "--eval-stride",
            "3",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert rc == 0
    train = json.loads((out / "config.json").read_text())["preset"]["train"]
    assert (train["seq_len"], train["stride"], train["eval_stride"]) == (24, 6, 3)  # 12 Hz
    assert "length 24 samples = 2 s" in capsys.readouterr().out
    # a window longer than the shortest configuration's split is refused, naming it
    rc = fit.main(
        [
            "--data",
            str(d / "arm.csv"),
            "--columns",
            str(d / "arm.toml"),
            "--source",
            *FREE,
            "--target",
            *LOADED,
            "--method",
            "gru",
            "--preset",
            "smoke",
            "--window",
            "5s",
            "--out",
            str(d / "long"),
            "--no-progress",
        ]
    )
    err = capsys.readouterr().err
    assert rc == 3 and "'free_12' (Test): 48 samples" in err and "shorter than the window length 60" in err


def test_dataset_interval_is_the_median_over_train():
    rec = Recording.fully_labelled(np.zeros((50, 1)), np.zeros((50, 1)), dt=0.05)
    from dsvb_pyro.data.schema import RobotDataset

    ds = RobotDataset({("a", "Train"): rec, ("a", "Test"): rec}, ("y",), ("x",))
    assert dataset_interval(ds) == pytest.approx(0.05)


@pytest.mark.parametrize("offset, turns", [(2 * np.pi, 1), (-8.0, None), (0.0, "none")])
def test_a_measurement_moved_by_a_constant_on_the_target_is_named(offset, turns, capsys, tmp_path):
    """A target measurement that is the source's plus a constant (a turn of an encoder, a re-zeroed sensor) is
    said in one line, with its size and, where it is whole turns of 2 pi, how many; an unmoved one is not."""
    import dataclasses

    from dsvb_pyro.data.simulator import ensure_simulated
    from dsvb_pyro.data.summary import shifted_measurements
    from dsvb_pyro.workflows.describe import report

    ds = ensure_simulated(tmp_path / "psf", seed=0, train_len=600, test_len=200, progress=False)
    recs = dict(ds.recordings)
    for split in ("Train", "Test"):  # the same session again, its flex sensor `offset` off
        r = recs[("osc_tip_30", split)]
        y = r.y.copy()
        y[:, 0] += offset
        recs[("osc_tip_30_again", split)] = dataclasses.replace(r, y=y)
    moved = dataclasses.replace(ds, recordings=recs)
    scenario = custom_scenario(("osc_tip_30",), ("osc_tip_30_again",))
    shifts = shifted_measurements(moved, scenario)
    name = ds.measurement_names[0]
    lines = [ln for ln in report(moved, "psf", scenario).splitlines() if ln.startswith("offset:")]
    if turns == "none":
        assert shifts == [] and lines == []
        return
    assert [s["name"] for s in shifts] == [name] and shifts[0]["turns"] == turns
    assert shifts[0]["offset"] == pytest.approx(offset, abs=1e-9)
    assert len(lines) == 1 and name in lines[0] and ("a turn further" in lines[0]) == (turns == 1)
