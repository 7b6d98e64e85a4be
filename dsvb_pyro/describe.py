"""`python -m dsvb_pyro.describe`: a report on a data set before anything is trained.

    python -m dsvb_pyro.describe robot.csv --columns robot.toml [--source a b --target c d] [--plot ranges.png]

Per configuration and split: samples, duration, sample rate and whether it is
regular; per state and configuration, the share of samples labelled; per
measurement and state, its range in each configuration. With a scenario (paper
scenario or --source/--target), the share of the target's measurements and
labelled states outside the source range, against what each scaling is fitted
on: this is what a scaler clips (``--scaling paper``) or extrapolates (the
default). ``--plot`` draws the per-configuration distributions, source vs target.
Without a file, the simulated PSF data of the ``fast`` preset are described.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import __version__
from .cli.exits import EPILOG, Parser, guarded, plot_path
from .cli.options import add_data_options, add_scenario_options
from .cli.requests import request_from
from .workflows import describe as workflow

EXAMPLE = (
    """example (a real soft robot's two days, docs/examples/hsa):
  dsvb describe docs/examples/hsa/hsa.parquet --columns docs/examples/hsa/hsa.toml \\
      --source elongation_180 bending_a bending_180 --target elongation_210 twisting_180 lemniscate_210 --plot hsa.png

"""
    + EPILOG
)


def build_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="python -m dsvb_pyro.describe",
        description=__doc__.split("\n\n")[0].split(": ", 1)[1],
        epilog=EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("file", nargs="?", type=Path, help="data file or folder (default: the simulated PSF data)")
    add_data_options(p)
    add_scenario_options(p, default=None)
    p.add_argument(
        "--plot",
        type=plot_path,
        metavar="OUT.png",
        help="draw the per-configuration distributions here (.png, .pdf, .svg)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace the --plot figure if it exists")
    p.add_argument("--no-progress", action="store_true", help="no progress bar while simulating the default data")
    p.add_argument("--version", action="version", version=f"dsvb_pyro {__version__}")
    return p


def run(args) -> None:
    r = workflow.run(request_from(args, workflow.DescribeRequest))
    print(r.text)
    for line in r.warnings:
        print(f"warning: {line}", file=sys.stderr)
    if r.figure is not None:
        workflow.write_figure(r.figure, args.plot)
        print(f"figure: {args.plot}")


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    args.data = args.file if args.file is not None else args.data
    return guarded(lambda: run(args))


if __name__ == "__main__":
    sys.exit(main())
