"""From a robot's logs to an estimator on the robot: convert, predict, adapt, export, stream, the public API."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from hostile import tf_bag

from dsvb_pyro import adapt, convert, export, fit, predict
from dsvb_pyro.data.logs.demo import demo_specs, write_bag
from dsvb_pyro.data.simulator import simulate_psf

ROOT = Path(__file__).resolve().parents[1]
ARM = ["--data", str(ROOT / "docs/examples/arm.csv"), "--columns", str(ROOT / "docs/examples/arm.toml")]
ARM_SCENARIO = ["--source", "free_12", "free_23", "free_13", "--target", "load_12", "load_23", "load_13"]


def call(main, argv, capsys):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def one_line(err: str, *needles):
    lines = [ln for ln in err.strip().splitlines() if ln.startswith("error:")]
    assert len(lines) == 1, err
    for n in needles:
        assert n in lines[0], (n, err)


@pytest.fixture(scope="module")
def sim():
    return simulate_psf(seed=0, train_len=300, test_len=100)


@pytest.fixture(scope="module")
def arm_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("arm") / "run"
    assert (
        fit.main([*ARM, *ARM_SCENARIO, "--method", "dsvb+", "--preset", "smoke", "--out", str(out), "--no-progress"])
        == 0
    )
    return out


def _specs(ds):
    return [
        f"--{role}={text}"
        for role, text in demo_specs(
            ds.measurement_names, ds.measurement_units, ds.state_names, ds.state_units, ds.state_groups
        )
    ]


# ---------------------------------------------------------------------------- convert
@pytest.mark.parametrize("storage", ["sqlite3", "mcap", "ros1", "mcap-file"])
def test_a_bag_converts_back_to_its_values(sim, storage, tmp_path, capsys):
    """A recording written as a bag (sensor topics out of phase, motion capture at half the rate with dropouts)
    comes back on the clock of the flex topic: the flex values exactly, the pressure as its linear
    interpolation, the states where they were recorded and missing where the capture dropped them."""
    rec = sim.get("osc_tip_30", "Train")
    bag = write_bag(
        rec,
        sim.measurement_names,
        tmp_path / ("trial.bag" if storage == "ros1" else "trial"),
        storage="ros1" if storage == "ros1" else storage.removesuffix("-file"),
    )
    if storage == "mcap-file":
        bag = next(bag.glob("*.mcap"))
    out = tmp_path / "t.parquet"
    rc, stdout, err = call(convert.main, [bag, "--out", out, "--clock", "/sensors/flex", *_specs(sim)], capsys)
    assert rc == 0, err
    frame = pd.read_parquet(out)
    assert list(frame.columns[:5]) == ["trial", "configuration", "time", "flex", "pressure"]
    # the shared span starts at the pressure's first stamp, 0.015 s after the flex's: flex's second sample
    flex = frame["flex"].to_numpy()
    np.testing.assert_allclose(flex, rec.y[1 : 1 + len(flex), 0], rtol=0, atol=1e-9)
    t_rec = rec.time - rec.time[0]
    t_out = frame["time"].to_numpy() + 0.1  # the output's time 0 is the recording's second sample
    p_stamps = t_rec + 0.3 * 0.1 * 1 / 2
    # stamps are integer nanoseconds after 1.7e9 s: their rounding is the resampling error here
    np.testing.assert_allclose(frame["pressure"], np.interp(t_out, p_stamps, rec.y[:, 1]), rtol=1e-6, atol=0)
    labelled = frame["force_x"].notna().to_numpy()
    assert 0.5 < labelled.mean() < 1.0  # dropouts: some states missing, most interpolated
    toml = out.with_suffix(".toml").read_text()
    assert "[sources]" in toml and 'state_units = ["N"' in toml or "state_units" in toml


def test_convert_then_fit_reads_the_table_and_its_columns(sim, tmp_path, capsys):
    bags = [
        write_bag(sim.get(c, "Train"), sim.measurement_names, tmp_path / c, seed=i)
        for i, c in enumerate(("osc_tip_30", "rand_free_30"))
    ]
    out = tmp_path / "finger.parquet"
    assert call(convert.main, [*bags, "--out", out, "--rate", "10", *_specs(sim)], capsys)[0] == 0
    rc, stdout, err = call(
        fit.main,
        [
            "--data",
            out,
            "--columns",
            out.with_suffix(".toml"),
            "--source",
            "osc_tip_30",
            "--target",
            "rand_free_30",
            "--method",
            "dsvb+",
            "gru",
            "--preset",
            "smoke",
            "--out",
            tmp_path / "run",
            "--no-progress",
        ],
        capsys,
    )
    assert rc == 0, err
    assert "dsvb+-gru target" in stdout and "force (N)" in stdout


def test_hdf5_and_matlab_files_convert(tmp_path, capsys):
    import h5py
    import scipy.io

    t = np.arange(50) * 0.1
    data = np.stack([np.sin(t), np.cos(t), t], axis=1)
    with h5py.File(tmp_path / "trial.h5", "w") as f:
        g = f.create_group("valve")
        g["time"], g["pressure"] = t, data
        m = f.create_group("mocap")
        m["t"], m["tip"] = t[::2] + 0.05, data[::2, :2] * 2
    scipy.io.savemat(
        tmp_path / "trial5.mat",
        {"valve": {"time": t, "pressure": data}, "mocap": {"t": t[::2] + 0.05, "tip": data[::2, :2] * 2}},
    )
    with h5py.File(
        tmp_path / "trial73.mat", "w", userblock_size=512
    ) as f:  # MATLAB v7.3: HDF5 behind a header, column-major
        g = f.create_group("valve")
        g["time"], g["pressure"] = t[None, :], data.T
        m = f.create_group("mocap")
        m["t"], m["tip"] = (t[::2] + 0.05)[None, :], (data[::2, :2] * 2).T
    with open(tmp_path / "trial73.mat", "r+b") as fh:
        fh.write(b"MATLAB 7.3 MAT-file, Platform: GLNXA64".ljust(116) + b"\x00" * 8 + b"\x00\x02IM")
    for name in ("trial.h5", "trial5.mat", "trial73.mat"):
        out = tmp_path / f"{name}.parquet"
        rc, _, err = call(
            convert.main,
            [
                tmp_path / name,
                "--out",
                out,
                "--clock",
                "valve" if "mat" in name else "/valve",
                "--measure",
                ("valve" if "mat" in name else "/valve") + ":pressure[0:3]=a,b,c@kPa",
                "--state",
                ("mocap" if "mat" in name else "/mocap") + ":tip[0:2]=x,y@cm",
            ],
            capsys,
        )
        assert rc == 0, (name, err)
        frame = pd.read_parquet(out)
        np.testing.assert_allclose(frame[["a", "b", "c"]], data[: len(frame)], atol=1e-12)
        inside = frame["x"].notna()
        np.testing.assert_allclose(
            frame.loc[inside, "x"], np.interp(frame.time[inside], t[::2] + 0.05, 2 * data[::2, 0]), atol=1e-12
        )


def test_a_matlab_struct_array_of_trials_with_text_scalars_and_cells_lists_and_converts(tmp_path, capsys):
    """A lab's MATLAB file: a 1xN struct array of trials (t, u N x 3, y N x 2, a text note), a scalar
    sample time and a cell array beside it. Each trial is a topic `trials[i]`; what is not numbers is
    listed as such, and asking a column of it is one line naming the field and what it holds."""
    import scipy.io

    t = np.arange(40) * 0.05
    trials = np.empty((1, 2), dtype=object)
    for i in range(2):
        u = np.stack([np.sin(t + i), np.cos(t), t * i], axis=1)
        trials[0, i] = {"t": t, "u": u, "y": u[:, :2] * 3, "note": f"trial {i}"}
    scipy.io.savemat(
        tmp_path / "lab.mat",
        {"trials": trials, "Ts": 0.05, "operator": "ab", "notes": np.array([["a"], [1.0]], dtype=object)},
    )
    rc, listing, err = call(convert.main, [tmp_path / "lab.mat", "--list"], capsys)
    assert rc == 0, err
    assert "trials[0]  group; not numbers: note (text)  40 messages" in listing
    assert "trials[1]  group; not numbers: note (text)  40 messages" in listing
    assert "/  group without a time field; not numbers: notes (cells), operator (text)  0 messages" in listing
    out = tmp_path / "lab.parquet"
    argv = [tmp_path / "lab.mat", "--out", out, "--clock", "trials[1]", "--measure", "trials[1]:u[0:3]=a,b,c"]
    rc, _, err = call(convert.main, [*argv, "--state", "trials[1]:y[0:2]=x,y@cm"], capsys)
    assert rc == 0, err
    frame = pd.read_parquet(out)
    u1 = np.stack([np.sin(t + 1), np.cos(t), t], axis=1)
    np.testing.assert_allclose(frame[["a", "b", "c"]], u1[: len(frame)], atol=1e-12)
    np.testing.assert_allclose(frame[["x", "y"]], 3 * u1[: len(frame), :2], atol=1e-12)
    rc, _, err = call(convert.main, [*argv, "--state", "trials[1]:note=x", "--overwrite"], capsys)
    assert rc == 3
    one_line(err, "lab.mat", "trials[1]", "field 'note' holds text, not numbers")


def test_each_element_of_a_matlab_struct_array_is_a_trial_of_its_own(tmp_path, capsys):
    """`--each trials`: one .mat file of three trials becomes three trials, each with its own values, named
    after the file and the element; the columns TOML records it, and converts the file again to the same."""
    import scipy.io

    t = np.arange(40) * 0.05
    trials = np.empty((1, 3), dtype=object)
    for i in range(3):
        trials[0, i] = {"t": t, "u": np.stack([np.sin(t + i), t * i], axis=1), "y": np.cos(t + i)}
    scipy.io.savemat(tmp_path / "lab.mat", {"trials": trials, "Ts": 0.05})
    out = tmp_path / "lab.parquet"
    argv = [tmp_path / "lab.mat", "--out", out, "--each", "trials", "--measure", "trials:u[0:2]=a,b"]
    rc, stdout, err = call(convert.main, [*argv, "--state", "trials:y=tip@cm"], capsys)
    assert rc == 0, err
    assert "converted 3 trials (lab_trials0, lab_trials1, lab_trials2)" in stdout
    frame = pd.read_parquet(out)
    for i in range(3):
        one = frame[frame["trial"] == f"lab_trials{i}"]
        np.testing.assert_allclose(one["a"], np.sin(t + i), atol=1e-12)
        np.testing.assert_allclose(one["tip"], np.cos(t + i), atol=1e-12)
    assert 'each = "trials"' in out.with_suffix(".toml").read_text()
    again = tmp_path / "again.parquet"
    rc, _, err = call(
        convert.main, [tmp_path / "lab.mat", "--out", again, "--columns", out.with_suffix(".toml")], capsys
    )
    assert rc == 0, err
    pd.testing.assert_frame_equal(pd.read_parquet(again), frame)
    rc, _, err = call(convert.main, [*argv[:3], "--each", "runs", "--measure", "runs:u[0]", "--overwrite"], capsys)
    assert rc == 3
    one_line(err, "--each 'runs': no struct array of that name", "trials[0], trials[1], trials[2]")


def test_hdf5_text_and_compound_datasets_are_listed_and_refused_by_name(tmp_path, capsys):
    import h5py

    t = np.arange(30) * 0.1
    with h5py.File(tmp_path / "log.h5", "w") as f:
        g = f.create_group("valve")
        g["time"], g["p"] = t, np.sin(t)
        g["label"] = np.array([b"run"] * 30)
        g["status"] = np.array([(1, 2.0)] * 30, dtype=[("code", "i4"), ("value", "f8")])
    rc, listing, err = call(convert.main, [tmp_path / "log.h5", "--list"], capsys)
    assert rc == 0, err
    assert "/valve  group; not numbers: label (text), status (records (a compound type))  30 messages" in listing
    out = tmp_path / "log.parquet"
    rc, _, err = call(
        convert.main, [tmp_path / "log.h5", "--out", out, "--measure", "/valve:p", "--state", "/valve:status"], capsys
    )
    assert rc == 3
    one_line(err, "log.h5", "/valve", "field 'status' holds records (a compound type), not numbers")


def test_a_folder_of_per_sensor_csv_files_with_a_lag_converts_onto_one_clock(tmp_path, capsys):
    """A lab's export: one CSV per sensor, each with its own clock (motors at 50 Hz from 0 s, motion capture at
    100 Hz whose stamps run 0.04 s late, a text column beside them). Every file is a topic; `--lag` moves the
    late sensor's stamps back, so its values meet the motors' at the right times; the TOML redoes it."""
    trial = tmp_path / "trial_1"
    trial.mkdir()
    tm = np.arange(250) * 0.02
    pd.DataFrame({"time": tm, "angle": np.sin(tm), "status": "ok"}).to_csv(trial / "motors.csv", index=False)
    tc = np.arange(500) * 0.01
    # the capture sees the tip at time t and stamps it t + 0.04
    pd.DataFrame({"t": tc + 0.04, "x": 2 * np.sin(tc), "y": np.cos(tc)}).to_csv(trial / "mocap.csv", index=False)
    rc, listing, err = call(convert.main, [trial, "--list"], capsys)
    assert rc == 0, err
    assert "mocap  group  500 messages" in listing and "motors  group; not numbers: status (text)  250" in listing
    out = tmp_path / "lab.parquet"
    argv = [trial, "--out", out, "--clock", "motors", "--measure", "motors:angle=angle@rad"]
    argv += ["--state", "mocap:x,y=x,y@cm"]
    rc, _, err = call(convert.main, [*argv, "--lag", "mocap=0.04"], capsys)
    assert rc == 0, err
    frame = pd.read_parquet(out)
    np.testing.assert_allclose(frame["angle"], np.sin(tm), atol=1e-12)
    inside = frame["x"].notna()
    assert inside.mean() > 0.95  # the capture covers the motors' clock but for its last stamp
    np.testing.assert_allclose(frame.loc[inside, "x"], 2 * np.sin(frame.time[inside]), atol=2e-4)  # interpolation
    assert 'lag = { "mocap" = 0.04 }' in out.with_suffix(".toml").read_text()  # the recorded conversion redoes it
    rc, _, err = call(
        convert.main, [trial, "--out", tmp_path / "again.parquet", "--columns", out.with_suffix(".toml")], capsys
    )
    assert rc == 0, err
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "again.parquet"), frame)
    # without the lag the capture is 0.04 s late: an error far above the interpolation's
    rc, _, err = call(convert.main, [*argv, "--overwrite"], capsys)
    assert rc == 0, err
    late = pd.read_parquet(out)
    ok = late["x"].notna()
    assert np.abs(late.loc[ok, "x"] - 2 * np.sin(late.time[ok])).max() > 0.05


def test_a_bag_of_the_labs_own_messages_converts_with_their_definitions(tmp_path, capsys):
    """A ROS 2 bag without the definitions of its messages (ROS 2 before Iron) and a custom type: refused in one
    line that names the type and --msg-dir; with the folder of its .msg files, its values come out."""
    from hostile import custom_message_bag

    bag, msgs = custom_message_bag(tmp_path)
    out = tmp_path / "lab.parquet"
    argv = [bag, "--out", out, "--measure", "/tip:x", "--state", "/tip:y"]
    rc, _, err = call(convert.main, argv, capsys)
    assert rc == 3
    one_line(err, "'lab_msgs/msg/Tip'", "--msg-dir FOLDER holding lab_msgs/msg/Tip.msg")
    rc, _, err = call(convert.main, [*argv, "--msg-dir", msgs], capsys)
    assert rc == 0, err
    frame = pd.read_parquet(out)
    np.testing.assert_allclose(frame["tip_x"], np.arange(20.0))
    np.testing.assert_allclose(frame["tip_y"], 2 * np.arange(20.0))
    np.testing.assert_allclose(frame["time"], 0.1 * np.arange(20), atol=1e-9)
    assert f'msg_dir = "{msgs}"' in out.with_suffix(".toml").read_text()  # the recorded conversion redoes it


@pytest.mark.parametrize("kind", ["h5", "mat"])
def test_a_files_unrelated_image_stack_stays_on_disk_while_listing_and_converting(kind, tmp_path, capsys):
    """A 64 MB camera array beside the signals (an HDF5 dataset, a MATLAB variable): `--list` and the
    conversion of the signals read neither it nor any field they are not asked for (the peak of Python's
    allocations stays far below its size)."""
    import tracemalloc

    t = np.arange(200) * 0.01
    frames = np.ones((200, 200, 200), dtype=np.float64)  # 64 MB
    if kind == "h5":
        import h5py

        log, topic = tmp_path / "log.h5", "/valve"
        with h5py.File(log, "w") as f:
            g = f.create_group("valve")
            g["time"], g["p"], g["tip"] = t, np.sin(t), np.cos(t)
            f.create_dataset("camera/frames", data=frames)
            f["camera/time"] = t
    else:
        import scipy.io

        log, topic = tmp_path / "log.mat", "valve"
        scipy.io.savemat(log, {"valve": {"t": t, "p": np.sin(t), "tip": np.cos(t)}, "frames": frames})
    del frames
    tracemalloc.start()
    try:
        rc, listing, err = call(convert.main, [log, "--list"], capsys)
        assert rc == 0, err
        out = tmp_path / "log.parquet"
        rc, _, err = call(convert.main, [log, "--out", out, "--measure", f"{topic}:p=p"], capsys)
        assert rc == 0, err
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert ("/camera  group  200 messages" if kind == "h5" else "/  group without a time field") in listing
    np.testing.assert_allclose(pd.read_parquet(out)["p"], np.sin(t))
    assert peak < 16e6, peak  # the frames are 64e6 bytes


def test_a_clock_in_milliseconds_is_refused_as_seconds_and_read_with_its_unit(tmp_path, capsys):
    import h5py

    ms = np.arange(200) * 10.0  # 100 Hz, counted in milliseconds
    with h5py.File(tmp_path / "log.h5", "w") as f:
        g = f.create_group("valve")
        g["time"], g["p"], g["tip"] = ms, np.sin(ms / 100), np.cos(ms / 100)
    out = tmp_path / "log.parquet"
    argv = [tmp_path / "log.h5", "--out", out, "--measure", "/valve:p", "--state", "/valve:tip"]
    rc, _, err = call(convert.main, argv, capsys)
    assert rc == 3
    one_line(err, "log.h5", "/valve", "steps by 10 in the median", "--time-unit ms")
    rc, _, err = call(convert.main, [*argv, "--time-unit", "ms"], capsys)
    assert rc == 0, err
    frame = pd.read_parquet(out)
    np.testing.assert_allclose(np.diff(frame["time"]), 0.01)
    assert 'time_unit = "ms"' in out.with_suffix(".toml").read_text()  # the recorded conversion redoes it
    rc, _, err = call(
        convert.main,
        [tmp_path / "log.h5", "--out", tmp_path / "again.parquet", "--columns", out.with_suffix(".toml")],
        capsys,
    )
    assert rc == 0, err
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "again.parquet"), frame)


def test_convert_bad_inputs_name_the_file_and_the_topic(sim, tmp_path, capsys):
    rec = sim.get("osc_tip_30", "Train")
    bag = write_bag(rec, sim.measurement_names, tmp_path / "b")
    out = tmp_path / "x.parquet"
    rc, _, err = call(convert.main, [bag, "--out", out, "--measure", "/nope:data"], capsys)
    assert rc == 3
    one_line(err, "no topic '/nope'", "/sensors/flex (std_msgs/msg/Float64, 300 messages)", "/mocap/state")
    rc, _, err = call(convert.main, [bag, "--out", out, "--measure", "/sensors/flex:value"], capsys)
    assert rc == 3
    one_line(err, str(bag), "/sensors/flex", "no 'value'", "its fields are: data")
    rc, _, err = call(convert.main, [bag, "--out", out, "--measure", "/mocap/state:data"], capsys)
    assert rc == 3
    one_line(err, "holds 22 values", "data[0:22]")
    garbage = tmp_path / "broken.bag"
    garbage.write_bytes(b"#ROSBAG V2.0\n" + b"\x00garbage" * 10)
    rc, _, err = call(convert.main, [garbage, "--out", out, "--measure", "/x:data"], capsys)
    assert rc == 3
    one_line(err, "broken.bag", "not a readable ROS bag")
    rc, _, err = call(
        convert.main,
        [bag, "--out", out, "--measure", "/sensors/flex:data", "--rate", "20", "--max-gap", "0.05"],
        capsys,
    )
    assert rc == 3
    one_line(err, "measurement gap longer than 0.05 s", "/sensors/flex")
    assert not out.exists()  # nothing written on a refusal


def test_a_clock_that_runs_backwards_and_an_empty_topic_are_refused(tmp_path, capsys):
    import h5py

    t = np.array([0.0, 0.1, 0.2, 0.15, 0.3])
    with h5py.File(tmp_path / "back.h5", "w") as f:
        f["/a/time"], f["/a/v"] = t, np.arange(5.0)
        f["/e/time"], f["/e/v"] = np.zeros(0), np.zeros(0)
    rc, _, err = call(
        convert.main, [tmp_path / "back.h5", "--out", tmp_path / "o.parquet", "--measure", "/a:v"], capsys
    )
    assert rc == 3
    one_line(err, "back.h5", "topic '/a'", "runs backwards", "message 3 at t=0.150000 s after message 2")
    rc, _, err = call(
        convert.main, [tmp_path / "back.h5", "--out", tmp_path / "o.parquet", "--measure", "/e:v"], capsys
    )
    assert rc == 3
    one_line(err, "back.h5", "topic '/e'", "no samples")


# ---------------------------------------------------------------------------- predict
def test_predict_writes_a_mean_std_and_interval_per_state_and_scores_the_labels(arm_run, tmp_path, capsys):
    out = tmp_path / "states.parquet"
    rc, stdout, err = call(
        predict.main, ["--model", arm_run, *ARM, "--out", out, "--level", "90", "--level", "50"], capsys
    )
    assert rc == 0, err
    frame = pd.read_parquet(out)
    assert list(frame.columns[:3]) == ["time", "trial", "configuration"]
    for name in ("tip_x", "tip_y"):
        for suffix in ("mean", "std", "lo_90", "hi_90", "lo_50", "hi_50"):
            assert f"{name}_{suffix}" in frame.columns
        assert (frame[f"{name}_lo_90"] < frame[f"{name}_lo_50"]).all() and (frame[f"{name}_std"] > 0).all()
    assert len(frame) == 7200  # every sample of every trial
    import pyarrow.parquet as pq

    meta = json.loads(pq.read_schema(out).metadata[b"dsvb_pyro"])
    assert meta["units"] == {"tip_x": "cm", "tip_y": "cm"} and meta["levels"] == [50.0, 90.0]
    assert "labelled tip: RMSE" in stdout and "90 % interval covers" in stdout
    # the RMSE printed is the RMSE of the written means against the table's labels
    table = pd.read_csv(ROOT / "docs/examples/arm.csv")
    rmse = np.sqrt(
        ((frame[["tip_x_mean", "tip_y_mean"]].to_numpy() - table[["tip_x", "tip_y"]].to_numpy()) ** 2).mean()
    )
    assert f"RMSE {rmse:.4g} cm" in stdout


def test_predict_reads_a_recording_without_states_and_writes_csv(arm_run, tmp_path, capsys):
    table = pd.read_csv(ROOT / "docs/examples/arm.csv").drop(columns=["tip_x", "tip_y"]).head(300)
    table.to_csv(tmp_path / "sensors.csv", index=False)
    out = tmp_path / "states.csv"
    rc, stdout, err = call(
        predict.main,
        [
            "--model",
            arm_run,
            "--data",
            tmp_path / "sensors.csv",
            "--columns",
            ROOT / "docs/examples/arm.toml",
            "--out",
            out,
        ],
        capsys,
    )
    assert rc == 0, err
    frame = pd.read_csv(out)
    assert len(frame) == 300 and "tip_x_hi_90" in frame.columns and "labelled" not in stdout


def test_predict_refuses_a_nan_measurement_or_carries_the_last_value(arm_run, tmp_path, capsys):
    table = pd.read_csv(ROOT / "docs/examples/arm.csv").head(200)
    table.loc[50, "p2"] = np.nan
    table.to_csv(tmp_path / "gap.csv", index=False)
    args = ["--model", arm_run, "--data", tmp_path / "gap.csv", "--columns", ROOT / "docs/examples/arm.toml"]
    rc, _, err = call(predict.main, [*args, "--out", tmp_path / "a.parquet"], capsys)
    assert rc == 3
    one_line(err, "'p2'", "NaN", "row 50")
    assert not (tmp_path / "a.parquet").exists()
    rc, _, err = call(predict.main, [*args, "--out", tmp_path / "b.parquet", "--nan", "ffill"], capsys)
    assert rc == 0, err
    assert np.isfinite(pd.read_parquet(tmp_path / "b.parquet")["tip_x_mean"]).all()


# ---------------------------------------------------------------------------- export and stream
def _raw_rows(n: int) -> np.ndarray:
    return pd.read_csv(ROOT / "docs/examples/arm.csv")[["p1", "p2", "p3"]].to_numpy()[:n]


def test_the_exported_torchscript_file_runs_1000_steps_as_the_state_estimator_does(arm_run, tmp_path, capsys):
    from dsvb_pyro import StateEstimator

    out = tmp_path / "step.pt"
    assert call(export.main, ["--model", arm_run, "--format", "torchscript", "--out", out], capsys)[0] == 0
    files = {"dsvb_pyro.json": ""}
    step = torch.jit.load(str(out), _extra_files=files)
    meta = json.loads(files["dsvb_pyro.json"])
    assert meta["measurements"] == ["p1", "p2", "p3"] and meta["state_units"] == ["cm", "cm"]
    assert meta["sampling_interval_s"] == pytest.approx(0.0833, abs=1e-3)
    est = StateEstimator(arm_run)
    state = torch.zeros(1, meta["state_size"])
    ones, worst = torch.ones(1, 2), 0.0
    truth = pd.read_csv(ROOT / "docs/examples/arm.csv")[["tip_x", "tip_y"]].to_numpy()
    for i, y in enumerate(_raw_rows(1000)):
        # a label on every 25th row, on the file and on the estimator alike
        obs = truth[i] if i % 25 == 24 else np.full(2, np.nan)
        scale = torch.tensor(est.online.factor(2)[None], dtype=torch.float32)  # the scale the estimator keeps online
        mean, std, state, valid = step(
            torch.as_tensor(y[None], dtype=torch.float32), state, scale, torch.tensor(obs[None])
        )
        m_ref, s_ref = est.step(y, obs if i % 25 == 24 else None)
        assert float(valid[0]) == 1.0
        worst = max(  # float32 against float64, relative to the values' size (cm)
            worst,
            float((np.abs(mean.detach().numpy()[0] - m_ref) / (1 + np.abs(m_ref))).max()),
            float((np.abs(std.detach().numpy()[0] - s_ref) / (1 + np.abs(s_ref))).max()),
        )
    assert worst < 1e-5, worst
    assert est.online.carry(2)[0] > 0.5 ** (1 / 50)  # the labels showed the error to last: a carry learned alike
    # an implausible measurement: not valid, no estimate, the state carried over unchanged
    mean, _, after, valid = step(torch.tensor([[1e30, 0.0, 0.0]]), state, ones, torch.full((1, 2), float("nan")))
    assert float(valid[0]) == 0.0 and torch.isnan(mean).all() and torch.equal(after, state)


def test_the_exported_onnx_file_runs_in_onnxruntime_as_the_state_estimator_does(arm_run, tmp_path, capsys):
    ort = pytest.importorskip("onnxruntime", reason="the deploy extra (pip install 'dsvb_pyro[deploy]')")
    from dsvb_pyro import StateEstimator

    out = tmp_path / "step.onnx"
    argv = ["--model", arm_run, "--format", "onnx", "--out", out, "--carry-half-life", "10"]
    rc, _, err = call(export.main, argv, capsys)
    assert rc == 0, err
    session = ort.InferenceSession(str(out))
    meta = json.loads(session.get_modelmeta().custom_metadata_map["dsvb_pyro.json"])
    assert meta["carry_half_life_rows"] == 10.0 and meta["state_groups"] == {"tip": [0, 1]}
    est = StateEstimator(arm_run, offset_half_life=10)
    state = np.zeros((1, meta["state_size"]), dtype=np.float32)
    truth = pd.read_csv(ROOT / "docs/examples/arm.csv")[["tip_x", "tip_y"]].to_numpy()
    worst = 0.0
    for i, y in enumerate(_raw_rows(1000)):
        label = i % 25 == 24  # labels, and the carry they teach, on the file and on the estimator alike
        obs = (truth[i] if label else np.full(2, np.nan)).astype(np.float32)
        scale = est.online.factor(2)[None].astype(np.float32)
        feed = {"y": y[None].astype(np.float32), "state": state, "scale": scale, "observed": obs[None]}
        mean, std, state, _ = session.run(None, feed)
        m_ref, s_ref = est.step(y, truth[i] if label else None)
        worst = max(  # float32 against float64, relative to the values' size (cm)
            worst,
            float((np.abs(mean[0] - m_ref) / (1 + np.abs(m_ref))).max()),
            float((np.abs(std[0] - s_ref) / (1 + np.abs(s_ref))).max()),
        )
    assert worst < 1e-5, worst
    assert est.online.carry(2)[0] > 0.5 ** (1 / 10)  # the labels showed the error to last longer than 10 rows


def test_export_refuses_a_point_estimate_and_an_existing_file(arm_run, tmp_path, capsys):
    gru = tmp_path / "g"
    assert (
        fit.main(
            [
                *ARM,
                *ARM_SCENARIO,
                "--method",
                "gru",
                "--preset",
                "smoke",
                "--epochs",
                "1",
                "--out",
                str(gru),
                "--no-progress",
            ]
        )
        == 0
    )
    capsys.readouterr()
    rc, _, err = call(export.main, ["--model", gru, "--out", tmp_path / "s.pt"], capsys)
    assert rc == 3
    one_line(err, "export needs a DSVB model", "gru")
    (tmp_path / "s.pt").write_text("mine")
    rc, _, err = call(export.main, ["--model", arm_run, "--out", tmp_path / "s.pt"], capsys)
    assert rc == 3 and (tmp_path / "s.pt").read_text() == "mine"


def _stream(arm_run, text: str, *flags) -> tuple[int, str, str]:
    r = subprocess.run(
        [sys.executable, "-m", "dsvb_pyro.stream", "--model", str(arm_run), *flags],
        input=text,
        capture_output=True,
        text=True,
        timeout=120,
        env={"OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"},
    )
    return r.returncode, r.stdout, r.stderr


def test_stream_prints_one_line_per_row_flushed(arm_run):
    rows = "\n".join(",".join(f"{v:g}" for v in y) for y in _raw_rows(40)) + "\n"
    rc, out, err = _stream(arm_run, rows)
    assert rc == 0, err
    lines = out.strip().splitlines()
    assert len(lines) == 40 and all(len(ln.split(",")) == 4 for ln in lines)
    from dsvb_pyro import StateEstimator

    est = StateEstimator(arm_run)
    first = [float(v) for v in lines[0].split(",")]
    m, s = est.step(_raw_rows(1)[0])
    np.testing.assert_allclose(first, [m[0], s[0], m[1], s[1]], rtol=1e-5)


def test_stream_takes_a_header_skips_bad_rows_and_goes_on(arm_run):
    good = _raw_rows(3)
    text = (
        "p3 p2 p1\n"
        + " ".join(f"{v:g}" for v in good[0][::-1])
        + "\nhello world\n1,2\n1,nan,3\n"
        + " ".join(f"{v:g}" for v in good[1][::-1])
        + "\n"
    )
    rc, out, err = _stream(arm_run, text, "--format", "jsonl")
    assert rc == 0, err
    records = [json.loads(ln) for ln in out.strip().splitlines()]
    assert [r["row"] for r in records] == [2, 6] and "tip_x_mean" in records[0]
    assert "row 3: not a number: 'hello'" in err and "row 4: 2 fields, expected 3" in err and "row 5: NaN or inf" in err
    rc, out, err = _stream(arm_run, "a,b,c\n1,2,3\n")
    assert rc == 3 and "no column p1, p2, p3" in err


# ---------------------------------------------------------------------------- adapt
def test_adapt_continues_a_run_on_a_new_configuration_into_a_new_folder(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    run = tmp_path / "run"
    assert fit.main(["--preset", "smoke", "--method", "dsvb+", "--out", str(run), "--no-progress"]) == 0
    capsys.readouterr()
    data = tmp_path / "data" / "psf_sim_600_200"
    rc, out, err = call(
        adapt.main,
        [
            "--model",
            run,
            "--data",
            data,
            "--target",
            "osc_free_30",
            "--target-labels",
            "5",
            "--calibration-seconds",
            "2",
            "--out",
            tmp_path / "adapted",
            "--no-progress",
        ],
        capsys,
    )
    assert rc == 0, err
    assert "target: osc_free_30" in out and "5 s labelled" in out and "then the target stage" in out
    new = tmp_path / "adapted" / "dsvb+-gru"
    history = json.loads((new / "history.json").read_text())
    assert {r["stage"] for r in history} == {"joint", "adapt"}
    config = json.loads((tmp_path / "adapted" / "config.json").read_text())
    assert config["adapted_from"].endswith("run/dsvb+-gru") and config["scenario"]["target"] == ["osc_free_30"]
    from dsvb_pyro import Estimator

    est = Estimator.load(new)
    assert est.scenario.target == ("osc_free_30",)
    # the last 2 of the 5 labelled seconds calibrate the std, and the adaptation never saw their labels
    assert (
        "intervals set by blocked split conformal" in out
        and est.meta["calibration"]["held_out"]["osc_free_30"][0][0] >= 2.9
    )
    assert est.meta["adapted"]["target_labels"]["segments"]["osc_free_30"][0][1] < 3.0
    assert (run / "dsvb+-gru" / "model.pt").is_file()  # the saved run is left as it was


def test_adapt_refuses_source_data_that_changed(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    table = pd.read_csv(ROOT / "docs/examples/arm.csv")
    table.to_csv(tmp_path / "arm.csv", index=False)
    run = tmp_path / "run"
    assert (
        fit.main(
            [
                "--data",
                "arm.csv",
                "--columns",
                str(ROOT / "docs/examples/arm.toml"),
                *ARM_SCENARIO[:4],
                "--target",
                "load_12",
                "--method",
                "dsvb+",
                "--preset",
                "smoke",
                "--epochs",
                "1",
                "--out",
                str(run),
                "--no-progress",
            ]
        )
        == 0
    )
    table.loc[3, "p1"] += 1.0
    table.to_csv(tmp_path / "arm.csv", index=False)
    capsys.readouterr()
    rc, _, err = call(
        adapt.main,
        [
            "--model",
            run,
            "--data",
            tmp_path / "arm.csv",
            "--columns",
            ROOT / "docs/examples/arm.toml",
            "--target",
            "load_23",
            "--out",
            tmp_path / "a",
        ],
        capsys,
    )
    assert rc == 3
    one_line(err, "arm.csv", "not those", "hash differs")
    (tmp_path / "arm.csv").unlink()
    rc, _, err = call(
        adapt.main, ["--model", run, "--data", tmp_path / "run" / "x.csv", "--out", tmp_path / "a"], capsys
    )
    assert rc == 3
    one_line(err, "arm.csv", "not found")


# ---------------------------------------------------------------------------- tracking and the public API
def test_every_run_writes_its_history_and_tensorboard_scalars_where_asked(tmp_path, capsys, monkeypatch):
    pytest.importorskip("tensorboard")
    monkeypatch.chdir(tmp_path)
    assert (
        fit.main(
            [
                "--preset",
                "smoke",
                "--method",
                "dsvb",
                "--set",
                "val_share=0.2",
                "--out",
                "run",
                "--log-dir",
                "tb",
                "--no-progress",
            ]
        )
        == 0
    )
    history = json.loads((tmp_path / "run" / "dsvb-gru" / "history.json").read_text())
    assert len(history) == 2 and {"elbo", "kl", "bce", "val_rmse", "wall_s", "steps"} <= set(history[0])
    assert history[1]["wall_s"] > history[0]["wall_s"] > 0
    events = list((tmp_path / "tb" / "dsvb-gru").glob("events.out.tfevents.*"))
    assert events and events[0].stat().st_size > 0
    metrics = json.loads((tmp_path / "run" / "dsvb-gru" / "metrics.json").read_text())
    assert (
        set(metrics["cost"]) == {"train_s", "steps", "steps_per_s", "threads", "device"}
        and metrics["cost"]["steps"] == 2 * history[0]["steps"]
    )


def test_the_public_api_imports_from_the_package_root_with_numpydoc_docstrings():
    import dsvb_pyro

    for name in dsvb_pyro.__all__:
        obj = getattr(dsvb_pyro, name)
        if name == "__version__":
            continue
        doc = obj.__doc__ or ""
        assert doc.strip(), f"{name} has no docstring"
        if callable(obj) and not isinstance(obj, type):  # functions: numpydoc sections
            assert "Parameters\n    ----------" in doc and "Returns\n    -------" in doc, name
    from dsvb_pyro import Estimator, StateEstimator  # noqa: F401

    assert "Parameters" in Estimator.fit.__doc__ and "Parameters" in Estimator.predict.__doc__


def test_dsvb_dispatches_to_every_command(capsys):
    from dsvb_pyro.cli.dispatch import COMMANDS, main

    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    assert all(f"  {c}" in out for c in COMMANDS)
    assert main(["fitt"]) == 2 and "did you mean 'fit'" in capsys.readouterr().err
    for c in COMMANDS:
        with pytest.raises(SystemExit) as e:
            main([c, "--help"])
        assert e.value.code == 0
        text = capsys.readouterr().out
        assert "exit codes" in text, c


def test_an_indexed_array_of_messages_reads_one_element_and_text_is_named(tmp_path):
    """`/tf:transforms[1].transform.translation.x` reads the second transform of every message; a text field,
    an array of messages asked as numbers and a slice inside the path each give one line naming them."""
    from dsvb_pyro.data.logs.readers import open_log
    from dsvb_pyro.data.logs.sources import parse_field
    from dsvb_pyro.data.schema import DataError

    reader = open_log(tf_bag(tmp_path / "tf"))
    try:
        t, values, labels = reader.read(
            "/tf",
            (
                parse_field("transforms[1].transform.translation.x", "test"),
                parse_field("transforms[0].transform.translation.y", "test"),
            ),
        )
        assert len(t) == 40 and labels == [
            "transforms[1].transform.translation.x",
            "transforms[0].transform.translation.y",
        ]
        np.testing.assert_allclose(values[:, 0], 2.0 * np.arange(40))
        np.testing.assert_allclose(values[:, 1], 0.0)
        for field, needle in (
            ("data", "holds text"),
            ("transforms", "holds 2 messages"),
        ):
            topic = "/note" if field == "data" else "/tf"
            with pytest.raises(DataError, match=needle):
                reader.read(topic, (parse_field(field, "test"),))
        with pytest.raises(DataError, match=r"only possible in the last part"):
            reader.read("/tf", (parse_field("transforms[0:2].transform.translation.x", "test"),))
        with pytest.raises(DataError, match=r"index \[5\] of an array of 2"):
            reader.read("/tf", (parse_field("transforms[5].transform.translation.x", "test"),))
    finally:
        reader.close()


def test_a_split_pattern_keeps_the_train_and_test_logs_of_one_configuration_together(sim, tmp_path, capsys):
    """Logs named `<configuration>_train` and `<configuration>_test` (`--split-pattern '_(train|test)$'`) become
    one configuration each, with its Train and Test recordings, as fit reads them; a log the pattern does not
    match, or matches with neither word, is refused naming it."""
    from dsvb_pyro import read_table

    bags = []
    for cfg in ("osc_tip_30", "rand_tip_30"):
        for split in ("Train", "Test"):
            bags.append(write_bag(sim.get(cfg, split), sim.measurement_names, tmp_path / f"{cfg}_{split.lower()}"))
    out = tmp_path / "t.parquet"
    argv = [*bags, "--out", out, "--clock", "/sensors/flex", *_specs(sim), "--split-pattern", "_(train|test)$"]
    rc, stdout, err = call(convert.main, argv, capsys)
    assert rc == 0, err
    assert "trial column" not in err  # one trial per configuration and split: no note about shared configurations
    ds = read_table(out, out.with_suffix(".toml"))
    assert set(ds.configurations) == {"osc_tip_30", "rand_tip_30"}
    for cfg in ds.configurations:
        for split in ("Train", "Test"):
            got, rec = ds.get(cfg, split), sim.get(cfg, split)
            assert abs(got.length - rec.length) <= 2  # the shared span of the out-of-phase topics
            np.testing.assert_allclose(got.y[:, 0], rec.y[1 : 1 + got.length, 0], atol=1e-9)
    rc, _, err = call(convert.main, [*argv[:-1], "_(train|valid)$", "--overwrite"], capsys)
    assert rc == 3 and "does not match the trial name 'osc_tip_30_test'" in err
    rc, _, err = call(convert.main, [*argv[:-1], "_(tip)_", "--overwrite"], capsys)
    assert rc == 3 and "its first group must read train or test" in err


@pytest.mark.parametrize("interpolation", ["linear", "nearest"])
def test_downsampling_filters_what_the_output_rate_cannot_carry(tmp_path, capsys, interpolation):
    """A 100 Hz topic holding a slow 1 Hz motion and a 47 Hz vibration, converted at 10 Hz: the vibration would
    fold into a 3 Hz motion of full amplitude; low-passed first, the table holds the slow motion (and at the
    topic's own rate, every sample as it was)."""
    from hostile import h5_log

    t = np.arange(2000) * 0.01
    slow = np.sin(2 * np.pi * 1.0 * t)
    log = h5_log(tmp_path, "fast.h5", t, p=slow + np.sin(2 * np.pi * 47.0 * t + 0.3))
    for rate, out in (("10", tmp_path / "10.csv"), ("100", tmp_path / "100.csv")):
        argv = [log, "--out", out, "--measure", "/valve:p=p", "--rate", rate, "--interpolation", interpolation]
        rc, _, err = call(convert.main, argv, capsys)
        assert rc == 0, err
    ten = pd.read_csv(tmp_path / "10.csv")
    want = np.sin(2 * np.pi * 1.0 * ten["time"].to_numpy())
    inner = slice(10, -10)  # the filter's edges aside
    assert np.sqrt(np.mean((ten["p"].to_numpy()[inner] - want[inner]) ** 2)) < 0.05
    naive = slow[::10] + np.sin(2 * np.pi * 47.0 * t[::10] + 0.3)  # point-wise sampling: the alias
    assert np.sqrt(np.mean((naive - slow[::10]) ** 2)) > 0.5
    hundred = pd.read_csv(tmp_path / "100.csv")
    np.testing.assert_allclose(hundred["p"], (slow + np.sin(2 * np.pi * 47.0 * t + 0.3))[: len(hundred)], atol=1e-9)


def test_tables_and_signals_as_rows_convert_as_labs_write_them(tmp_path, capsys):
    """Three layouts: an HDF5 table whose columns an attribute names (its time column named otherwise), a MATLAB
    matrix whose first column is the time, and MATLAB signals stored as rows with a sample time instead of a
    time vector. Each converts back to the values written (at the recordings' own rate, no resampling)."""
    import h5py
    import scipy.io

    n = 200
    t = np.arange(n) * 0.01
    u = np.stack([np.sin(t), np.cos(t), t**2], axis=1)
    x = np.stack([np.sin(2 * t), 0.5 * t], axis=1)
    with h5py.File(tmp_path / "table.h5", "w") as f:
        d = f.create_dataset("log/table", data=np.column_stack([t, u, x]))
        d.attrs["columns"] = ["clock", "u1", "u2", "u3", "x1", "x2"]
    scipy.io.savemat(tmp_path / "matrix.mat", {"data": np.column_stack([t, u, x])})
    scipy.io.savemat(tmp_path / "rows.mat", {"u": u.T, "x": x.T})  # 3 x N and 2 x N, no time vector
    cases = {
        "table.h5": [
            "--time-column",
            "clock",
            "--measure",
            "/log/table:u1,u2,u3=a,b,c",
            "--state",
            "/log/table:x1,x2=p,q",
        ],
        "matrix.mat": ["--time-column", "data[0]", "--measure", "/:data[1:4]=a,b,c", "--state", "/:data[4:6]=p,q"],
        "rows.mat": ["--transpose", "--sample-time", "0.01", "--measure", "/:u[0:3]=a,b,c", "--state", "/:x[0:2]=p,q"],
    }
    for name, specs in cases.items():
        out = tmp_path / f"{name}.csv"
        rc, _, err = call(convert.main, [tmp_path / name, "--out", out, *specs], capsys)
        assert rc == 0, (name, err)
        frame = pd.read_csv(out)
        np.testing.assert_allclose(frame[["a", "b", "c"]].to_numpy(), u[: len(frame)], atol=1e-9, err_msg=name)
        np.testing.assert_allclose(frame[["p", "q"]].to_numpy(), x[: len(frame)], atol=1e-9, err_msg=name)
        np.testing.assert_allclose(frame["time"], t[: len(frame)], atol=1e-9, err_msg=name)
        assert len(frame) >= n - 1
    # without the layout's options, each says what to give
    rc, _, err = call(
        convert.main, [tmp_path / "rows.mat", "--out", tmp_path / "r.csv", "--measure", "/:u[0:3]"], capsys
    )
    assert rc == 3 and "--time-column FIELD" in err and "--sample-time S" in err
