"""Simulate the PSF benchmark data set and write it to disk.

    python -m dsvb_pyro.simulate --out DIR [--seed N] [--train-len N] [--test-len N] [--set NAME=VALUE ...]

writes ``DIR/new_soro_all.pkl`` (the original pickle layout), ``DIR/psf.parquet``
(tidy table) and ``DIR/simulation.json`` (parameters, seed, lengths, simulator
version, wall time). ``--set`` changes a physical parameter of ``PSFParams``
(e.g. ``--set channel_orifice_kpa=10``), for simulator variants; the parameters
used are recorded in ``simulation.json``. See ``docs/data.md`` for the model.
"""

from __future__ import annotations

import argparse
import sys

from . import __version__
from .cli.exits import EPILOG, Parser, guarded, positive_int, seed_type
from .cli.requests import request_from
from .workflows import simulate as workflow

EXAMPLE = (
    """examples:
  dsvb simulate --out data/psf_small --train-len 600 --test-len 200
  dsvb simulate --out bags --format ros2 --train-len 600 --test-len 200   # one ROS 2 bag per configuration and split

"""
    + EPILOG
)


def build_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="python -m dsvb_pyro.simulate",
        description="Simulate the six PSF configurations (Train and Test recordings each) and write them to DIR.",
        epilog=EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created if missing)")
    p.add_argument("--seed", type=seed_type, default=0, help="random seed (default 0)")
    p.add_argument(
        "--train-len",
        type=positive_int,
        default=15000,
        metavar="N",
        help="training samples per configuration (default 15000)",
    )
    p.add_argument(
        "--test-len", type=positive_int, default=3000, metavar="N", help="test samples per configuration (default 3000)"
    )
    p.add_argument(
        "--format",
        choices=workflow.FORMATS,
        default="tables",
        help="tables: psf.parquet, new_soro_all.pkl and simulation.json (default); ros2, ros2-mcap, ros1: one bag "
        "per configuration and split as a lab records it (sensor topics, motion capture at half the rate with "
        "dropouts) and the sources.toml that converts them",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        dest="overrides",
        help="change a PSFParams field (repeatable), e.g. --set channel_orifice_kpa=10; docs/data.md lists them",
    )
    p.add_argument(
        "--overwrite", action="store_true", help="replace simulated data already in --out (refused without it)"
    )
    p.add_argument("--version", action="version", version=f"dsvb_pyro {__version__}")
    return p


def run(args) -> None:
    r = workflow.run(request_from(args, workflow.SimulateRequest))
    print(
        f"simulated {len(r.configurations)} configurations ({r.recordings} recordings, "
        f"{args.train_len} train + {args.test_len} test samples each; seed {args.seed}; simulator "
        f"{workflow.SIMULATOR_VERSION})" + (f"; changed: {', '.join(args.overrides)}" if args.overrides else "")
    )
    for path in r.paths:
        print(f"wrote {path}")
    print(f"wall time: {r.sim_s:.1f} s simulation, {r.total_s:.1f} s in all")


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        workflow.parse_params(args.overrides)  # a bad --set is a usage error (exit 2), before anything runs
    except ValueError as exc:
        parser.error(str(exc))
    return guarded(lambda: run(args))


if __name__ == "__main__":
    sys.exit(main())
