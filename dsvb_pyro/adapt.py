"""`python -m dsvb_pyro.adapt` (`dsvb adapt`): a saved run, continued on a new configuration, into a new run folder.

    dsvb adapt --model runs/arm/dsvb+-gru --data gripper_b.parquet --columns gripper_b.toml \\
        --target-labels 30 --out runs/arm_gripper_b

"I changed the gripper: here are ten minutes of unlabelled data and 30 s of motion capture." Training
continues from the saved weights: DSVB's objective on the run's source data (found where the run
recorded them, checked against its fingerprint) and the new target, then, with --target-labels, the
adaptation stage on the target alone. The new folder holds the adapted model, its metrics on the
source and the new target, and what it was adapted from.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import __version__
from .cli.exits import EPILOG, Parser, float_range, guarded, positive_int
from .cli.options import add_trust_option
from .cli.requests import request_from
from .config import LABEL_SELECTIONS
from .workflows import adapt as workflow

EXAMPLE = (
    """example (docs/walkthrough.md):
  dsvb fit --data finger.parquet --columns finger.toml --source osc_tip_30 --target rand_free_30 --method dsvb+ --out
  runs/finger
  dsvb adapt --model runs/finger --data new_gripper.parquet --columns new_gripper.toml --target-labels 30 --out
  runs/finger_new

"""
    + EPILOG
)


def build_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="python -m dsvb_pyro.adapt",
        description=__doc__.split("\n\n")[0].split(": ", 1)[1],
        epilog=EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--model", type=Path, required=True, metavar="RUN", help="a model folder, or a run folder holding one model"
    )
    p.add_argument("--data", type=Path, required=True, help="the new configuration's recordings (any format fit reads)")
    p.add_argument("--columns", type=Path, metavar="TOML", help="their column mapping")
    p.add_argument(
        "--source-data",
        type=Path,
        metavar="PATH",
        help="the data the model was trained on, where they are now (default: where the run recorded them)",
    )
    p.add_argument("--target", nargs="+", metavar="CFG", help="the new configurations (default: every one in --data)")
    p.add_argument(
        "--target-labels",
        type=float_range(0.0, lo_open=True),
        metavar="SECONDS",
        help="label this many seconds of each new configuration's Train split (default: none, unlabelled)",
    )
    p.add_argument(
        "--label-select",
        choices=LABEL_SELECTIONS,
        default="first",
        help="which seconds are labelled (default first; uncertain, diverse: chosen by the saved model's posterior)",
    )
    p.add_argument(
        "--calibration-seconds",
        type=float_range(0.0, lo_open=True),
        metavar="SECONDS",
        help="of each new configuration's labelled seconds, hold the last SECONDS out of the adaptation and scale a "
        "DSVB model's std on them so that its 90%% intervals cover 90%% (needs --target-labels above SECONDS)",
    )
    p.add_argument(
        "--epochs",
        type=positive_int,
        help=f"epochs of the joint stage on source and target (default: {round(100 * workflow.JOINT_SHARE)} %% of the "
        "preset's)",
    )
    p.add_argument("--out", type=Path, required=True, help="the new run folder")
    p.add_argument("--resume", action="store_true", help="continue an interrupted adaptation in --out")
    p.add_argument("--overwrite", action="store_true", help="replace a run in --out")
    p.add_argument("--log-dir", type=Path, metavar="DIR", help="also write TensorBoard scalars under DIR")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    add_trust_option(p)
    p.add_argument("--version", action="version", version=f"dsvb_pyro {__version__}")
    return p


def run(args) -> None:
    r = workflow.run(request_from(args, workflow.AdaptRequest), say=lambda line: print(line, flush=True))
    print()
    for domain in ("source", "target"):
        m = r.metrics[domain]
        parts = [f"{g} {m[f'rmse_{g}_phys']:.4g} {m[f'unit_{g}']}" for g in r.groups if f"rmse_{g}_phys" in m]
        print(f"{domain} RMSE: {', '.join(parts) or 'n/a'} (scaled, all states: {m['rmse']:.4g})")
    print(f"adapted in {r.train_s:.0f} s ({r.epochs} epochs): {r.out / r.label / 'model.pt'}")


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return guarded(
        lambda: run(args), interrupted="interrupted: the last finished epoch is in the checkpoint; rerun with --resume"
    )


if __name__ == "__main__":
    sys.exit(main())
