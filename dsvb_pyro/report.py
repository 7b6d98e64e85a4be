"""`python -m dsvb_pyro.report` (`dsvb report`): docs/results.md, generated from the committed CSVs.

    dsvb report                 # writes docs/results.md from docs/results/report.toml and its CSVs
    dsvb report --check         # exit 3 if docs/results.md is not what the CSVs give

Every table is computed from the CSV rows the spec names: means over seeds, ratios paired by seed with
a 95 % interval (a paired t-test on the log ratios), and the verdict.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import __version__
from .cli.exits import DATA, EPILOG, Parser, guarded
from .cli.requests import request_from
from .workflows import report as workflow

EXAMPLE = (
    """examples:
  dsvb report --check     # docs/results.md is what docs/results/report.toml and its CSVs give (else exit 3)
  (without --check, it writes docs/results.md again: after a grid added rows)

"""
    + EPILOG
)


def build_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="python -m dsvb_pyro.report",
        description=__doc__.split("\n\n")[0].split(": ", 1)[1],
        epilog=EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--spec",
        type=Path,
        default=Path("docs/results/report.toml"),
        help="the report spec (default docs/results/report.toml)",
    )
    p.add_argument("--out", type=Path, default=Path("docs/results.md"), help="the report (default docs/results.md)")
    p.add_argument(
        "--check", action="store_true", help="write nothing; exit 3 if --out differs from what the CSVs give"
    )
    p.add_argument("--version", action="version", version=f"dsvb_pyro {__version__}")
    return p


def run(args) -> int:
    r = workflow.run(request_from(args, workflow.ReportRequest))
    if args.check:
        if r.changed:
            print(
                f"error: {r.out} is not what {args.spec} and its CSVs give: run python -m dsvb_pyro.report",
                file=sys.stderr,
            )
            return DATA
        print(f"{r.out}: up to date ({r.lines} lines)")
        return 0
    print(f"wrote {r.out} ({r.lines} lines)")
    return 0


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return guarded(lambda: run(args), extra_errors=(workflow.ExperimentError,))


if __name__ == "__main__":
    sys.exit(main())
