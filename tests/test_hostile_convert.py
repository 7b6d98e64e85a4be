"""The hostile-input table of `convert`: each row a case, the answer it must get, and nothing lost
(tests/hostile.py has the row and its check; docs/reliability.md lists the rows by theme)."""

from __future__ import annotations

import os
import shutil

import numpy as np
import pytest
from hostile import (
    Table,
    bag_convert,
    bag_promising_messages,
    check_row,
    cli,
    corrupted_ros1_bag,
    custom_message_bag,
    h5_convert,
    h5_log,
    locked,
    mat_with_text_and_scalar,
    service_event_mcap,
    tf_bag,
    write,
)

from dsvb_pyro import convert

ROWS = Table()
row = ROWS.row

row(
    "data loss",
    "convert over a table that exists",
    cli(
        convert.main,
        lambda c, t: [c["bag"], "--out", write(t / "x.parquet", "mine"), "--measure", "/sensors/flex:data"],
    ),
    3,
    "exists",
    "--overwrite",
)
row(
    "one writer",
    "convert onto a table another convert is writing",
    locked(
        cli(convert.main, lambda c, t: [c["bag"], "--out", t / "x.parquet", "--measure", "/sensors/flex:data"]),
        lambda c, t: t / "x.parquet",
        folder=False,
    ),
    3,
    "x.parquet",
    "is being written by process",
)
row(
    "file system",
    "a log given as a symlink loop",
    cli(
        convert.main,
        lambda c, t: [
            (os.symlink(t / "l.bag", t / "l.bag"), t / "l.bag")[1],
            "--out",
            t / "x.parquet",
            "--measure",
            "/a:b",
        ],
    ),
    3,
    "symbolic link",
    may_write=("l.bag",),
)
row(
    "convert",
    "a MATLAB text field asked for as a column",
    cli(convert.main, lambda c, t: [mat_with_text_and_scalar(t), "--out", t / "x.parquet", "--measure", "run:note"]),
    3,
    "lab.mat",
    "field 'note' holds text, not numbers",
)
row(
    "convert",
    "an HDF5 compound dataset asked for as a column",
    cli(
        convert.main,
        lambda c, t: [
            h5_log(t, "c.h5", np.arange(10) * 0.1, s=np.array([(1, 2.0)] * 10, dtype=[("a", "i4"), ("b", "f8")])),
            "--out",
            t / "x.parquet",
            "--measure",
            "/valve:s",
        ],
    ),
    3,
    "c.h5",
    "holds records (a compound type), not numbers",
)
row(
    "convert",
    "an HDF5 clock in milliseconds read as seconds",
    cli(
        convert.main,
        lambda c, t: [
            h5_log(t, "ms.h5", np.arange(50) * 10.0, p=np.zeros(50)),
            "--out",
            t / "x.parquet",
            "--measure",
            "/valve:p",
        ],
    ),
    3,
    "ms.h5",
    "steps by 10 in the median",
    "--time-unit ms",
)
row(
    "convert",
    "--out beside another table's columns file",
    cli(
        convert.main,
        lambda c, t: [
            c["bag"],
            "--out",
            write(t / "o" / "x.toml", "# mine").with_suffix(".csv"),
            "--measure",
            "/sensors/flex:data",
        ],
    ),
    3,
    "x.toml exists",
    "--overwrite",
    may_write=("o",),
)
row(
    "convert",
    "--out whose TOML is the --columns file it reads",
    cli(
        convert.main,
        lambda c, t: [
            c["bag"],
            "--columns",
            write(t / "robot.toml", '[sources]\nmeasure = ["/sensors/flex:data"]\n'),
            "--out",
            t / "robot.parquet",
            "--overwrite",
        ],
    ),
    3,
    "robot.toml is the --columns file this conversion reads",
    may_write=("robot.toml",),
)
row(
    "convert",
    "--out that is the log being converted",
    cli(
        convert.main,
        lambda c, t: [mat_with_text_and_scalar(t), "--out", t / "lab.mat", "--measure", "run:u", "--overwrite"],
    ),
    3,
    "is one of the logs being converted",
    may_write=("lab.mat",),
)
row("convert", "no log given", cli(convert.main, lambda c, t: ["--out", t / "x.parquet"]), 2, "logs")
row("convert", "no --out", cli(convert.main, lambda c, t: [c["bag"], "--measure", "/sensors/flex:data"]), 2, "--out")
row("convert", "no --measure", bag_convert(), 3, "at least one --measure")
row(
    "convert",
    "a log that does not exist",
    cli(convert.main, lambda c, t: [t / "no.bag", "--out", t / "x.parquet", "--measure", "/a:b"]),
    3,
    "no.bag",
    "does not exist",
)
row(
    "convert",
    "an empty file",
    cli(convert.main, lambda c, t: [write(t / "e.mcap", b""), "--out", t / "x.parquet", "--measure", "/a:b"]),
    3,
    "e.mcap",
    "empty",
)
row(
    "convert",
    "a log of an unknown format",
    cli(convert.main, lambda c, t: [write(t / "log.txt", "x"), "--out", t / "x.parquet", "--measure", "/a:b"]),
    3,
    "unknown log format",
)
row(
    "convert",
    "a folder that is not a bag",
    cli(
        convert.main, lambda c, t: [write(t / "f" / "a.txt", "x").parent, "--out", t / "x.parquet", "--measure", "/a:b"]
    ),
    3,
    "neither a ROS 2 bag",
    "nor a folder of per-sensor CSV files",
)
row(
    "convert",
    "an unknown topic",
    bag_convert("--measure", "/valve:data"),
    3,
    "no topic '/valve'",
    "/sensors/flex (std_msgs/msg/Float64, 300 messages)",
)
row(
    "convert",
    "an unknown field",
    bag_convert("--measure", "/sensors/pressure:presure"),
    3,
    "no 'presure'",
    "fluid_pressure",
)
row(
    "convert",
    "an array field without an index",
    bag_convert("--measure", "/sensors/flex:data", "--state", "/mocap/state:data"),
    3,
    "holds 22 values",
    "data[0:22]",
)
row(
    "convert",
    "an index past the array's end",
    bag_convert("--measure", "/sensors/flex:data", "--state", "/mocap/state:data[30]"),
    3,
    "index [30]",
    "22 elements",
)
row("convert", "a text field", bag_convert("--measure", "/sensors/pressure:header.frame_id"), 3, "holds text")
row(
    "convert",
    "a message field that is not a number",
    bag_convert("--measure", "/sensors/pressure:header"),
    3,
    "is a message",
    "stamp",
)
row("convert", "a spec without a field", bag_convert("--measure", "/sensors/flex"), 3, "expected TOPIC:FIELD")
row("convert", "a spec with a bad field", bag_convert("--measure", "/sensors/flex:data[x]"), 3, "not a name")
row(
    "convert",
    "names that do not match the columns",
    bag_convert("--measure", "/sensors/flex:data=a,b"),
    3,
    "2 names for 1 columns",
)
row(
    "convert",
    "one column name twice",
    bag_convert("--measure", "/sensors/flex:data=p", "--measure", "/sensors/pressure:fluid_pressure=p"),
    3,
    "'p' is named twice",
)
row(
    "convert",
    "a bag with no messages on a topic",
    cli(convert.main, lambda c, t: [c["h5_empty"](t), "--out", t / "x.parquet", "--measure", "/e:v"]),
    3,
    "no samples",
)
row(
    "convert",
    "a garbage ROS 1 bag",
    cli(
        convert.main,
        lambda c, t: [
            write(t / "g.bag", b"#ROSBAG V2.0\n" + b"\x01" * 64),
            "--out",
            t / "x.parquet",
            "--measure",
            "/a:b",
        ],
    ),
    3,
    "g.bag",
    "not a readable ROS bag",
)
row(
    "convert",
    "a garbage MCAP file",
    cli(
        convert.main,
        lambda c, t: [
            write(t / "g.mcap", b"\x89MCAP0\r\n" + b"\x00" * 64),
            "--out",
            t / "x.parquet",
            "--measure",
            "/a:b",
        ],
    ),
    3,
    "g.mcap",
)
row(
    "convert",
    "a garbage HDF5 file",
    cli(
        convert.main, lambda c, t: [write(t / "g.h5", b"not hdf5" * 20), "--out", t / "x.parquet", "--measure", "/a:b"]
    ),
    3,
    "g.h5",
    "not a readable HDF5",
)
row(
    "convert",
    "a garbage MATLAB file",
    cli(
        convert.main,
        lambda c, t: [write(t / "g.mat", b"not matlab" * 20), "--out", t / "x.parquet", "--measure", "a:b"],
    ),
    3,
    "g.mat",
    "not a readable MATLAB",
)
row(
    "convert",
    "a clock that runs backwards",
    cli(convert.main, lambda c, t: [c["h5_back"](t), "--out", t / "x.parquet", "--measure", "/a:v"]),
    3,
    "runs backwards",
    "message 3",
)
row(
    "convert",
    "a repeated time stamp",
    cli(convert.main, lambda c, t: [c["h5_repeat"](t), "--out", t / "x.parquet", "--measure", "/a:v"]),
    3,
    "repeats a time stamp",
)
row(
    "convert",
    "a group without a time field",
    cli(convert.main, lambda c, t: [c["h5_notime"](t), "--out", t / "x.parquet", "--measure", "/a:v"]),
    3,
    "no time field",
    "its fields are: v",
)
row(
    "convert",
    "a measurement gap",
    bag_convert("--measure", "/sensors/flex:data", "--rate", "20", "--max-gap", "0.05"),
    3,
    "measurement gap longer than 0.05 s",
    "--gaps flag",
)
row("convert", "--rate 0", bag_convert("--measure", "/sensors/flex:data", "--rate", "0"), 2, "--rate")
row(
    "convert",
    "--rate and --clock",
    bag_convert("--measure", "/sensors/flex:data", "--rate", "5", "--clock", "/sensors/flex"),
    3,
    "--rate HZ or --clock TOPIC, not both",
)
row(
    "convert",
    "a --clock topic the log lacks",
    bag_convert("--measure", "/sensors/flex:data", "--clock", "/nope"),
    3,
    "'/nope'",
)
row(
    "convert",
    "two ways of naming the configuration",
    bag_convert("--measure", "/sensors/flex:data", "--configuration", "a", "--configuration-pattern", "(b)"),
    3,
    "name the configuration one way",
)
row(
    "convert",
    "a configuration pattern that is not a regular expression",
    bag_convert("--measure", "/sensors/flex:data", "--configuration-pattern", "(["),
    3,
    "not a regular expression",
)
row(
    "convert",
    "a configuration pattern that does not match",
    bag_convert("--measure", "/sensors/flex:data", "--configuration-pattern", "gripper_(\\w)"),
    3,
    "does not match",
)
row(
    "convert",
    "two logs of the same trial name",
    cli(
        convert.main,
        lambda c, t: [
            c["bag"],
            shutil.copytree(c["bag"], t / "x" / c["bag"].name),
            "--out",
            t / "x.parquet",
            "--measure",
            "/sensors/flex:data",
        ],
    ),
    3,
    "same trial name",
)
row(
    "convert",
    "a columns TOML without [sources]",
    cli(convert.main, lambda c, t: [c["bag"], "--out", t / "x.parquet", "--columns", c["root"] / "ok.toml"]),
    3,
    "no [sources]",
)
row(
    "convert",
    "a [sources] rate of the wrong type",
    cli(
        convert.main,
        lambda c, t: [
            c["bag"],
            "--out",
            t / "x.parquet",
            "--columns",
            write(t / "s.toml", '[sources]\nmeasure = ["/sensors/flex:data"]\nrate = "fast"\n'),
        ],
    ),
    3,
    "rate must be a number",
)
row(
    "convert",
    "--out is a folder",
    cli(
        convert.main,
        lambda c, t: [
            c["bag"],
            "--out",
            (t / "dir").mkdir() or t / "dir",
            "--measure",
            "/sensors/flex:data",
            "--overwrite",
        ],
    ),
    3,
    "is a folder",
)
row(
    "convert",
    "--out without a table suffix",
    cli(convert.main, lambda c, t: [c["bag"], "--out", t / "x.txt", "--measure", "/sensors/flex:data"]),
    3,
    ".parquet",
)

row(
    "convert",
    "an element of an array of messages (/tf transforms[1])",
    cli(
        convert.main,
        lambda c, t: [
            tf_bag(t / "tf"),
            "--out",
            t / "x.parquet",
            "--measure",
            "/tf:transforms[1].transform.translation.x=x",
        ],
    ),
    0,
    may_write=("tf", "x.parquet", "x.toml"),
)
row(
    "convert",
    "a field that holds an array of messages asked for as a number",
    cli(convert.main, lambda c, t: [tf_bag(t / "tf"), "--out", t / "x.parquet", "--measure", "/tf:transforms=x"]),
    3,
    "holds 2 messages",
    "transforms[0].header",
    may_write=("tf",),
)
row(
    "convert",
    "a slice of messages inside a field's path",
    cli(
        convert.main,
        lambda c, t: [
            tf_bag(t / "tf"),
            "--out",
            t / "x.parquet",
            "--measure",
            "/tf:transforms[0:2].transform.translation.x",
        ],
    ),
    3,
    "only possible in the last part",
    may_write=("tf",),
)

row(
    "convert",
    "a split pattern that does not match a log's name",
    bag_convert("--measure", "/sensors/flex:data", "--split-pattern", "_(train|test)$"),
    3,
    "does not match the trial name 'bag'",
)
row(
    "convert",
    "a split pattern whose group reads neither train nor test",
    bag_convert("--measure", "/sensors/flex:data", "--split-pattern", "(ba)g"),
    3,
    "gives 'ba'",
    "train or test",
)
row(
    "convert",
    "a split pattern that is not a regular expression",
    bag_convert("--measure", "/sensors/flex:data", "--split-pattern", "_(train"),
    3,
    "not a regular expression",
)

row(
    "convert",
    "a ROS 2 bag whose metadata lists messages its storage does not hold",
    cli(convert.main, lambda c, t: [bag_promising_messages(t), "--out", t / "x.parquet", "--measure", "/a:data"]),
    3,
    "lists 7 messages, but its storage yields none",
    may_write=("promise",),
)
row(
    "convert",
    "a ROS 1 bag with a corrupted chunk",
    cli(
        convert.main,
        lambda c, t: [
            corrupted_ros1_bag(c, t),
            "--out",
            t / "x.parquet",
            "--measure",
            "/sensors/flex:data",
            "--measure",
            "/sensors/pressure:fluid_pressure",
            "--state",
            "/mocap/state:data[0:2]=a,b",
        ],
    ),
    3,
    "cut.bag",
    "cannot be read past message",
    may_write=("cut.bag",),
)

row(
    "convert",
    "a sample time of 0",
    h5_convert("--sample-time", "0"),
    3,
    "--sample-time must be a positive number",
)
row(
    "convert",
    "a time column that names no field",
    h5_convert("--time-column", "clock"),
    3,
    "--time-column 'clock': no such numeric field",
    "p, time",
)
row(
    "convert",
    "a time column given for a bag",
    bag_convert("--measure", "/sensors/flex:data", "--time-column", "data"),
    3,
    "lay out HDF5 and MATLAB files",
)


def rotation_convert(measure: str):
    """convert of an HDF5 log whose group /valve holds a 3 x 3 array R per time stamp, measuring `measure`."""
    return cli(
        convert.main,
        lambda c, t: [
            h5_log(t, "r.h5", np.arange(10) * 0.1, R=np.zeros((10, 3, 3))),
            "--out",
            t / "x.parquet",
            "--measure",
            measure,
        ],
    )


row(
    "convert",
    "an HDF5 field of a 3 x 3 array per time stamp, not indexed",
    rotation_convert("/valve:R"),
    3,
    "holds 9 values per row (a 3 x 3 array per row, indexed in row-major order)",
    "R[0:9]",
)
row(
    "convert",
    "an HDF5 field of a 3 x 3 array per time stamp, indexed past its 9 elements",
    rotation_convert("/valve:R[7:12]"),
    3,
    "array per row, indexed in row-major order",
    "of an array of 9 elements",
)


def sensor_folder(t, with_time: bool = True):
    """A folder of two per-sensor CSV files (motors at 50 Hz, motion capture at 100 Hz); `with_time=False`: the
    capture's file has no time column."""
    import pandas as pd

    folder = t / "trial"
    folder.mkdir(exist_ok=True)
    tm, tc = np.arange(50) * 0.02, np.arange(100) * 0.01
    pd.DataFrame({"time": tm, "angle": np.sin(tm)}).to_csv(folder / "motors.csv", index=False)
    capture = {"t": tc, "x": np.cos(tc)} if with_time else {"frame": np.arange(100), "x": np.cos(tc)}
    pd.DataFrame(capture).to_csv(folder / "mocap.csv", index=False)
    return folder


def sensor_convert(*extra, with_time: bool = True):
    return cli(
        convert.main,
        lambda c, t: [
            sensor_folder(t, with_time),
            "--out",
            t / "x.parquet",
            "--measure",
            "motors:angle",
            "--state",
            "mocap:x",
            *extra,
        ],
    )


row(
    "convert",
    "a per-sensor CSV file without a time column",
    sensor_convert(with_time=False),
    3,
    "topic 'mocap'",
    "no time field",
    "--time-column",
    may_write=("trial",),
)
row(
    "convert",
    "a lag of a topic nothing reads",
    sensor_convert("--lag", "imu=0.01"),
    3,
    "--lag names 'imu', which no --measure, --state or --clock reads",
    "mocap, motors",
    may_write=("trial",),
)
row(
    "convert",
    "a lag without its seconds",
    sensor_convert("--lag", "mocap"),
    2,
    "argument --lag: expected TOPIC=SECONDS",
    may_write=("trial",),
)

row(
    "convert",
    "a bag of a lab's own message type without its definition",
    cli(convert.main, lambda c, t: [custom_message_bag(t)[0], "--out", t / "x.parquet", "--measure", "/tip:x"]),
    3,
    "no definition of message type 'lab_msgs/msg/Tip'",
    "--msg-dir FOLDER holding lab_msgs/msg/Tip.msg",
    may_write=("lab_bag", "msgs"),
)
row(
    "convert",
    "--msg-dir that is not a folder",
    cli(
        convert.main,
        lambda c, t: [c["bag"], "--out", t / "x.parquet", "--measure", "/sensors/flex:data", "--msg-dir", t / "none"],
    ),
    3,
    "--msg-dir",
    "is not a folder of .msg files",
)
row(
    "convert",
    "a .msg file outside a package folder",
    cli(
        convert.main,
        lambda c, t: [
            c["bag"],
            "--out",
            t / "x.parquet",
            "--measure",
            "/sensors/flex:data",
            "--msg-dir",
            write(t / "m" / "Tip.msg", "float64 x\n").parent,
        ],
    ),
    3,
    "Tip.msg: a message definition names its package by its folder",
    "PACKAGE/msg/Tip.msg",
    may_write=("m",),
)

row(
    "convert",
    "a service's events asked for as a topic",
    cli(
        convert.main,
        lambda c, t: [service_event_mcap(t), "--out", t / "x.parquet", "--measure", "/add_two_ints/_service_event:a"],
    ),
    3,
    "topic '/add_two_ints/_service_event' (example_interfaces/srv/AddTwoInts_Event): a service's events",
    may_write=("svc_bag",),
)

row(
    "convert",
    "--each naming no struct array of the file",
    cli(
        convert.main,
        lambda c, t: [mat_with_text_and_scalar(t), "--out", t / "x.parquet", "--each", "runs", "--measure", "runs:u"],
    ),
    3,
    "--each 'runs': no struct array of that name",
    "the topics are:",
)


@pytest.mark.parametrize("case", ROWS, ids=[r.id for r in ROWS])
def test_a_hostile_input_to_convert_gets_its_answer_and_loses_nothing(
    case, hostile_files, tmp_path, capsys, monkeypatch
):
    check_row(case, hostile_files, tmp_path, capsys, monkeypatch)
