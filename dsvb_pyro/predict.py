"""`python -m dsvb_pyro.predict` (`dsvb predict`): a saved model's predicted states of a recording, to a file.

    dsvb predict --model runs/arm/dsvb+-gru --data robot.csv --columns robot.toml --out states.parquet

One row per sample: time, trial, configuration, and per state <name>_mean, <name>_std, <name>_lo_90 and
<name>_hi_90 (each --level), in the state's physical unit. Where the recording holds state labels, the
RMSE and the share of labels inside each interval are printed too.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import __version__
from .cli.exits import EPILOG, Parser, float_range, guarded
from .cli.options import add_trust_option
from .cli.requests import request_from
from .workflows import predict as workflow

EXAMPLE = (
    """example (docs/walkthrough.md):
  dsvb fit --data docs/examples/arm.csv --columns docs/examples/arm.toml --source free_12 free_23 free_13 \\
      --target load_12 load_23 load_13 --method dsvb+ --preset smoke --out runs/arm
  dsvb predict --model runs/arm --data docs/examples/arm.csv --columns docs/examples/arm.toml --out states.parquet

"""
    + EPILOG
)


def build_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="python -m dsvb_pyro.predict",
        description=__doc__.split("\n\n")[0].split(": ", 1)[1],
        epilog=EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--model",
        type=Path,
        required=True,
        metavar="RUN",
        help="a model folder (holding model.pt), or a run folder holding one model",
    )
    p.add_argument(
        "--data", type=Path, required=True, help="the recording: any table or file fit reads; state columns optional"
    )
    p.add_argument(
        "--columns", type=Path, metavar="TOML", help="its column mapping (default: the one the model was trained with)"
    )
    p.add_argument("--out", type=Path, required=True, help="the states file: .parquet (default form) or .csv")
    p.add_argument(
        "--level",
        type=float_range(0.0, 100.0, lo_open=True, hi_open=True),
        action="append",
        metavar="PERCENT",
        help="interval level in percent (repeatable; default 90)",
    )
    p.add_argument(
        "--nan",
        choices=("error", "ffill"),
        default="error",
        help="a NaN measurement: refuse the file (default), or carry the last finite value forward",
    )
    p.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    add_trust_option(p)
    p.add_argument("--version", action="version", version=f"dsvb_pyro {__version__}")
    return p


def run(args) -> None:
    r = workflow.run(request_from(args, workflow.PredictRequest, level=tuple(args.level or [90.0])))
    print(f"model: {r.model} ({r.label})")
    print(f"states: {r.out} ({r.rows} rows; columns {', '.join(r.columns[:4])}, ...)")
    units = ", ".join(f"{k} [{u}]" for k, u in list(r.units.items())[:6]) + (" ..." if len(r.units) > 6 else "")
    print(f"units: {units}")
    if r.converted:
        print(f"converted into the model's units: {'; '.join(r.converted)}")
    if r.intervals:
        print(f"intervals: {r.intervals}")
    for group, s in r.scores.items():
        cover = "; ".join(
            f"{k.split('_')[1]} % interval covers {100 * v:.1f} % (mean width {s['width_' + k.split('_')[1]]:.4g})"
            for k, v in s.items()
            if k.startswith("coverage")
        )
        print(
            f"labelled {group}: RMSE {s['rmse']:.4g} {s['unit']} over {s['labelled']} labels"
            + (f"; {cover}" if cover else "")
        )
        for k, v in s.items():
            level = float(k.split("_")[1]) if k.startswith("coverage") else None
            if level is not None and v < level / 100 - 0.05:
                print(
                    f"warning: labelled {group}: the {level:g} % intervals cover {100 * v:.1f} % of the labels, "
                    f"fewer than they claim; calibrate on labelled seconds of this robot (adapt --calibration-seconds)",
                    file=sys.stderr,
                )


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return guarded(lambda: run(args))


if __name__ == "__main__":
    sys.exit(main())
