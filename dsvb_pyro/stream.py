"""`python -m dsvb_pyro.stream` (`dsvb stream`): measurements in, state estimates out, one line per row.

    robot_sensors | dsvb stream --model runs/arm/dsvb+-gru > states.csv

Reads rows of comma- or whitespace-separated numbers (the model's measurements, in its order; a first
line of names is a header) from stdin or --input, and writes per row the state means and stds, as CSV
(<state>_mean,<state>_std,... per row) or JSON lines, flushed as it goes. A bad row gets one line on
stderr naming its row number, and the stream goes on. With --labels, the header's columns named after
the model's states carry labels where a row has them (empty or nan elsewhere): the filter takes them into
its memory and its interval scale learns from them (the grammar: dsvb_pyro/workflows/stream.py).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import __version__
from .cli.exits import EPILOG, Parser, guarded, int_range
from .cli.options import add_carry_option
from .cli.requests import request_from
from .workflows import stream as workflow

EXAMPLE = (
    """example (docs/walkthrough.md):
  tail -n +2 docs/examples/arm.csv | head -40 | cut -d, -f3-5 | dsvb stream --model runs/arm
  -> 40 lines of tip_x_mean,tip_x_std,tip_y_mean,tip_y_std
  printf 'p1,p2,p3,tip_x,tip_y\n25.3,53.2,-0.1,,\n25.5,53.9,0.3,-0.22,8.80\n' | dsvb stream --model runs/arm --labels
  -> the second row's label corrects the estimates after it

"""
    + EPILOG
)


def build_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="python -m dsvb_pyro.stream",
        description=__doc__.split("\n\n")[0].split(": ", 1)[1],
        epilog=EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--model",
        type=Path,
        required=True,
        metavar="RUN",
        help="a DSVB model folder, or a run folder holding one model",
    )
    p.add_argument("--input", type=Path, help="read the rows from this file (default: stdin)")
    p.add_argument(
        "--format", choices=("csv", "jsonl"), default="csv", help="csv (default) or jsonl (one JSON object per line)"
    )
    p.add_argument("--header", action="store_true", help="write a first output line of column names (csv output)")
    p.add_argument(
        "--particles",
        type=int_range(1, workflow.MAX_PARTICLES),
        help=f"propagate N sampled paths instead of the mean path (1 to {workflow.MAX_PARTICLES})",
    )
    p.add_argument(
        "--labels",
        action="store_true",
        help="the header's columns named after the model's states are labels where a row has them "
        "(empty or nan elsewhere): they correct the estimates after them and set the interval scale online",
    )
    add_carry_option(p, workflow.CARRY_HALF_LIFE)
    p.add_argument("--version", action="version", version=f"dsvb_pyro {__version__}")
    return p


def run(args) -> None:
    try:
        stats = workflow.run(request_from(args, workflow.StreamRequest))
    except BrokenPipeError:  # the reader stopped (| head): stop as quietly as any Unix filter
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return
    if stats.bad or stats.labelled:
        print(
            f"stream: {stats.rows} rows estimated ({stats.labelled} with a label), {stats.bad} skipped", file=sys.stderr
        )


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return guarded(lambda: run(args), interrupted="interrupted: the rows before were written")


if __name__ == "__main__":
    sys.exit(main())
