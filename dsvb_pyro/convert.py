"""`python -m dsvb_pyro.convert` (`dsvb convert`): robot logs to the tidy table that `fit` reads.

    dsvb convert trial_a/ trial_b.bag --out robot.parquet \\
        --measure '/valve/pressure:data[0:3]=p1,p2,p3@kPa' \\
        --state '/mocap/tip:pose.position.x,pose.position.y=tip_x,tip_y@m' --rate 20

ROS 1 bags, ROS 2 bag folders (sqlite3 or MCAP), MCAP files, HDF5 and MATLAB files, and folders of
per-sensor CSV files (each file a topic with its own time column); one log is one trial.
Writes the table and, beside it, its columns TOML (with a [sources] table that records the mapping), ready
for `describe` and `fit`. `--list` shows each log's topics, types and message counts.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import __version__
from .cli.exits import EPILOG, Parser, float_range, guarded
from .cli.requests import request_from
from .workflows import convert as workflow

EXAMPLE = (
    """example (the walkthrough's bags, docs/walkthrough.md):
  dsvb simulate --out bags --format ros2 --train-len 600 --test-len 200
  dsvb convert bags/osc_tip_30_train bags/rand_free_30_train --out finger.parquet --columns bags/sources.toml
  -> finger.parquet (the tidy table) and finger.toml (its columns), then:
  dsvb fit --data finger.parquet --columns finger.toml --source osc_tip_30_train --target rand_free_30_train

"""
    + EPILOG
)


def _lag_item(text: str) -> str:
    """A `--lag` item, checked as argparse checks a type (a usage error, exit 2)."""
    try:
        workflow.parse_lags([text])
    except workflow.DataError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix(f"--lag {text!r}: ")) from None
    return text


def build_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="python -m dsvb_pyro.convert",
        description=__doc__.split("\n\n")[0].split(": ", 1)[1],
        epilog=EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "logs", nargs="+", type=Path, help="log files, ROS 2 bag folders or folders of CSV files, one per trial"
    )
    p.add_argument("--out", type=Path, help="the table to write (.parquet, or .csv); its columns TOML goes beside it")
    p.add_argument("--list", action="store_true", help="list each log's topics, types and message counts, and stop")
    p.add_argument(
        "--measure",
        action="append",
        metavar="TOPIC:FIELD[,..][=NAME,..][@UNIT]",
        help="measurement columns from a topic's fields (repeatable), e.g. '/valve/pressure:data[0:3]=p1,p2,p3@kPa'",
    )
    p.add_argument(
        "--state",
        action="append",
        metavar="TOPIC:FIELD[,..][=NAME,..][@UNIT]",
        help="state columns (labels where recorded), e.g. '/mocap/tip:pose.position.x,pose.position.y=tip_x,tip_y@m'",
    )
    p.add_argument(
        "--columns", type=Path, metavar="TOML", help="a columns TOML whose [sources] table gives the topics instead"
    )
    p.add_argument(
        "--rate",
        type=float_range(0.0, lo_open=True),
        metavar="HZ",
        help="output clock: this many samples per second (default: the fastest measurement topic's own stamps)",
    )
    p.add_argument("--clock", metavar="TOPIC", help="output clock: the stamps of this topic")
    p.add_argument(
        "--interpolation", choices=("linear", "nearest"), help="how a topic is put on the clock (default linear)"
    )
    p.add_argument(
        "--max-gap",
        type=float_range(0.0, lo_open=True),
        metavar="SECONDS",
        help="a longer stretch without a message is a gap (default: 5 times the topic's median interval)",
    )
    p.add_argument(
        "--gaps",
        choices=("refuse", "flag"),
        help="a measurement gap: refuse the log (default), or keep it and flag its rows in a measurement_gap "
        "column; a state inside a gap is always missing (unlabelled)",
    )
    p.add_argument(
        "--time",
        choices=("auto", "header", "log"),
        help="ROS time stamps: the message header's where it has one (auto, default), always the header's, "
        "or the log's",
    )
    p.add_argument(
        "--time-unit",
        choices=("s", "ms", "us", "ns"),
        help="HDF5, MATLAB and CSV files: the unit their time fields count (default s; a median step above 0.5 is "
        "then refused as unlikely seconds)",
    )
    p.add_argument(
        "--time-column",
        metavar="FIELD",
        help="HDF5, MATLAB and CSV files: the field that holds each topic's time (a name, or a table's column, e.g. "
        "data[0]; default: a field named time, t, timestamp, stamp or times)",
    )
    p.add_argument(
        "--transpose",
        action="store_true",
        default=None,
        help="HDF5 and MATLAB files: the fields hold one row per signal (k x N), not one row per sample",
    )
    p.add_argument(
        "--sample-time",
        type=float,
        metavar="S",
        help="HDF5 and MATLAB topics without a time field: a sample every S seconds, from 0",
    )
    p.add_argument("--configuration", help="the configuration of every log (default: each log's name)")
    p.add_argument(
        "--configuration-pattern",
        metavar="REGEX",
        help="the configuration: the first group of REGEX on the log's file name",
    )
    p.add_argument(
        "--configuration-topic",
        metavar="TOPIC:FIELD",
        help="the configuration: the value of this topic's first message",
    )
    p.add_argument(
        "--split-pattern",
        metavar="REGEX",
        help="each log's split: the first group of REGEX on its name reads train or test, e.g. '_(train|test)$'; "
        "the rest of the name is its configuration (default: the last test_share of each configuration is Test)",
    )
    p.add_argument(
        "--each",
        metavar="NAME",
        help="MATLAB and HDF5 files: every element of the struct array NAME is a trial of its own (its topics "
        "NAME[0], NAME[1], ...); the specs and --clock name the topic NAME, e.g. --each trials --measure "
        "'trials:u[0:3]=p1,p2,p3'",
    )
    p.add_argument(
        "--msg-dir",
        type=Path,
        metavar="FOLDER",
        help="ROS bags: a folder of .msg files (PACKAGE/msg/NAME.msg) defining the lab's own message types, where "
        "a bag carries no definition of them (ROS 2 bags before Iron)",
    )
    p.add_argument(
        "--lag",
        action="append",
        type=_lag_item,
        metavar="TOPIC=SECONDS",
        help="a sensor whose time stamps run SECONDS late (a fixed delay between the clocks): its stamps are moved "
        "back by SECONDS before the topics meet on one clock (repeatable), e.g. mocap=0.04",
    )
    p.add_argument("--overwrite", action="store_true", help="replace --out (and its .toml) if it exists")
    p.add_argument("--version", action="version", version=f"dsvb_pyro {__version__}")
    return p


def _shown(names) -> str:
    return ", ".join(names[:6]) + (f", ... ({len(names)} in all)" if len(names) > 6 else "")


def run(args) -> None:
    if args.list:
        print(workflow.list_topics(args.logs, args.msg_dir))
        return
    r = workflow.run(request_from(args, workflow.ConvertRequest))
    for note in r.notes:
        print(f"note: {note}", file=sys.stderr)
    trials = ", ".join(f"{t} ({c})" if t != c else t for t, c in r.trials.items())
    print(
        f"converted {len(r.trials)} trial{'s' if len(r.trials) != 1 else ''} ({trials}): {r.rows} rows, "
        f"measurements {_shown(r.measurements)}; states {_shown(r.states)}"
    )
    print(f"table: {r.table}")
    print(f"columns: {r.columns}")


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.list and args.out is None:
        parser.error("--out is needed (the table to write), or --list to see the topics")
    return guarded(lambda: run(args))


if __name__ == "__main__":
    sys.exit(main())
