"""`python -m dsvb_pyro.fit`: train DSVB and baselines on a scenario, evaluate, print the table.

With no arguments: simulate the default PSF data if absent (data/psf_sim), train
DSVB-GRU and the GRU baseline on scenario 1 with the `fast` preset, print source
and target RMSE for both, and say where the models, the resolved config and
metrics.json were written.

Any tidy table works too (no Python needed):

    python -m dsvb_pyro.fit --data my_robot.csv --columns my_robot.toml \\
        --source cfgA cfgB --target cfgC --window 8s --stride 1s

The table leads with physical units. Scaling defaults to standardisation on all
source Train data, never clipped; `--scaling paper` is the paper's convention
(min-max on the first source configuration, clipped), and a warning names every
state or measurement of which more than 1 % of the Test values lie outside the
range the scaler was fitted on.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import __version__
from .cli.exits import EPILOG, Parser, float_range, guarded, positive_int, seed_type
from .cli.options import add_data_options, add_scenario_options, add_threads_option, add_window_options, device_arg
from .cli.requests import request_from
from .config import LABEL_SELECTIONS, LR_SCHEDULES, PRESETS, SCALINGS
from .methods import FIT_CHOICES
from .workflows import fit as workflow

EXAMPLE = (
    """examples:
  dsvb fit                      # the simulated finger, scenario 1: the paper's DSVB-GRU and a GRU
  dsvb fit --data docs/examples/hsa/hsa.parquet --columns docs/examples/hsa/hsa.toml \\
      --source elongation_180 bending_a bending_180 --target elongation_210 twisting_180 lemniscate_210 \\
      --method dsvb+ gru --out runs/hsa  # a real soft robot, day 1 to day 2 (docs/examples/hsa)

"""
    + EPILOG
)


def build_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="python -m dsvb_pyro.fit",
        description="Train DSVB (Pyro) and RNN baselines for cross-configuration soft-robot state inference.",
        epilog=EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_scenario_options(p)
    p.add_argument(
        "--method",
        nargs="+",
        choices=FIT_CHOICES,
        metavar="METHOD",
        default=["dsvb", "gru"],
        help="methods to train (default: dsvb gru), by short name or by label (dsvb+-gru, as experiment "
        "--methods and Estimator name them): dsvb = the paper's DSVB; dsvb+ = labels supervise its "
        "encoder mean too (alpha 100 unless --posterior-label-weight); gru, lstm = regressors on the "
        "source labels; oracle = a GRU given every target label too; gru-ft = a GRU pretrained on the source and "
        "fine-tuned on the labelled target seconds (needs --target-labels); dsvb+-ft = dsvb+, then adapted "
        "on every target window: the labelled seconds by their labels, the rest by the ELBO; dann-gru = the "
        "GRU with a gradient-reversal domain classifier on its hidden states (DANN); dann-gru-ft = dann-gru, "
        "then fine-tuned on the labelled target seconds",
    )
    p.add_argument("--rnn", choices=("gru", "lstm"), default="gru", help="DSVB's memory cell (default gru)")
    p.add_argument("--preset", choices=tuple(PRESETS), default="fast", help="hyperparameter preset (default fast)")
    add_data_options(p)
    p.add_argument(
        "--scaling",
        choices=tuple(SCALINGS),
        default="standard",
        help="state and measurement scaling: standard = standardised on all source Train data (default); "
        "minmax = min-max on the same data; neither clips; paper = min-max on the first source "
        "configuration's Train split, clipped to [0, 1] (the paper's convention)",
    )
    add_window_options(p)
    p.add_argument(
        "--target-labels",
        type=float_range(0.0),
        metavar="SECONDS",
        help="label this many seconds of each target configuration's Train split (default 0: zero-shot)",
    )
    p.add_argument(
        "--label-select",
        choices=LABEL_SELECTIONS,
        default="first",
        help="which target seconds are labelled: first = the first SECONDS; random = segments at random "
        "places; uncertain = after half the epochs, the segments where DSVB's posterior state std is "
        "largest (train dsvb first: the other methods then get the same labels; with --labels-after-pretraining, "
        "after dsvb+-ft's zero-shot first stage); diverse = as uncertain, weighted by how typical a "
        "segment is of the recording and how unlike the segments picked before (default first)",
    )
    p.add_argument(
        "--label-segment",
        type=float_range(0.0, lo_open=True),
        metavar="SECONDS",
        help="segment length of random, uncertain and diverse label selection (default 10)",
    )
    p.add_argument(
        "--labels-after-pretraining",
        action="store_true",
        help="dsvb+-ft: train the first stage zero-shot, then choose the labelled seconds (uncertain, diverse: "
        "by that model's posterior) and use them in the adaptation only (needs --target-labels)",
    )
    p.add_argument(
        "--calibration-seconds",
        type=float_range(0.0, lo_open=True),
        metavar="SECONDS",
        help="of each target configuration's labelled seconds, hold the last SECONDS out of training and scale "
        "the DSVB methods' predictive std on them so that their 90%% intervals cover 90%% (one factor per state "
        "group; predict, stream and export use it; needs --target-labels above SECONDS)",
    )
    p.add_argument(
        "--labelled-share",
        type=float_range(0.0, 1.0, hi_open=True),
        metavar="SHARE",
        help="draw this share, in [0, 1), of every training batch from the target windows that hold "
        "labelled seconds (default 0: as often as any other window; needs --target-labels)",
    )
    p.add_argument(
        "--epochs",
        type=positive_int,
        help="train exactly this many epochs (>= 1) instead of the preset's (fast: 25, and more on a small table: at "
        "least 600 batches of source windows)",
    )
    p.add_argument("--adv-weight", type=float_range(0.0), help="override the adversarial weight (finite, >= 0)")
    p.add_argument(
        "--posterior-label-weight",
        type=float_range(0.0),
        metavar="ALPHA",
        help="labels supervise DSVB's encoder mean too: -ALPHA * sum(mask * (q_loc - x*)^2) joins the "
        "objective (default 0: the paper's objective; docs/model.md)",
    )
    p.add_argument(
        "--label-scale",
        type=float_range(0.0),
        metavar="SIGMA",
        help="a fixed std (scaled units) for DSVB's label term instead of the prior's learned one "
        "(default 0: learned, the paper's eq. (11); docs/model.md)",
    )
    p.add_argument(
        "--domain-weight",
        type=float_range(0.0),
        metavar="LAMBDA",
        help="dann-gru: weight of the domain classifier's loss (default 1; its reversal rises from 0 to it)",
    )
    p.add_argument(
        "--lr-schedule",
        choices=LR_SCHEDULES,
        help="step size over the epochs of each training stage: constant (the preset's, the paper's) or "
        "cosine, from the full step size down towards 0 (docs/model.md)",
    )
    p.add_argument(
        "--average-last",
        type=float_range(0.0, 1.0, lo_open=True),
        metavar="SHARE",
        help="end each training stage at the average of its last SHARE of epochs' weights, in (0, 1] "
        "(default: the last weights; with --val-share, the better of the average and the best epoch)",
    )
    p.add_argument(
        "--decoder-without-memory",
        action="store_true",
        help="DSVB's decoder sees the state only, p(y_n | x_n), not the paper's p(y_n | x_n, h_n) (docs/model.md)",
    )
    p.add_argument(
        "--val-share",
        type=float_range(0.0, 0.5, lo_open=True, hi_open=True),
        help="hold out this share, in (0, 0.5), of *source* training windows for early stopping",
    )
    p.add_argument(
        "--patience",
        type=positive_int,
        help="early-stopping patience in epochs on the source validation RMSE (needs --val-share)",
    )
    p.add_argument("--seed", type=seed_type, default=0, help="seed for numpy, torch and Pyro, 0 to 2**32-1 (default 0)")
    p.add_argument("--out", type=Path, help="output folder (default runs/<scenario>-<preset>-seed<seed>)")
    p.add_argument(
        "--device",
        type=device_arg,
        default="auto",
        help="torch device: auto (CUDA when torch sees it, else cpu; default), cpu, cuda or cuda:N",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue from the checkpoints in --out; refused when --out was trained on other data or settings",
    )
    p.add_argument(
        "--overwrite", action="store_true", help="replace a finished or partial run in --out (refused without it)"
    )
    add_threads_option(p)
    p.add_argument(
        "--log-dir",
        type=Path,
        metavar="DIR",
        help="also write every epoch's numbers as TensorBoard scalars under DIR/<method> (tensorboard --logdir DIR)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--version", action="version", version=f"dsvb_pyro {__version__}")
    return p


def show(result) -> None:
    """The result table and where everything went, on stdout."""
    print()
    print(f"RMSE on the Test split, in physical units per state group; scaled columns: {result.scaling}")
    print(workflow.table(result.results, result.groups))
    for note in result.notes:
        print(f"note: {note}")
    gaps = {label: g["accuracy"] for label, g in result.gaps.items() if g}
    if gaps:
        print(
            "domain gap as each model sees it (balanced accuracy of a small classifier telling target from source "
            "Test windows by the model's states; 0.5: alike, 1: every window told apart): "
            + ", ".join(f"{label} {a:.2f}" for label, a in gaps.items())
        )
    print()
    print(f"wall time {result.wall_s:.0f} s")
    print(f"models: {', '.join(result.models)}")
    print(f"resolved config: {result.out / 'config.json'}")
    print(f"metrics: {result.out / 'metrics.json'}")


def run(args):
    """Train, evaluate, save and print (the command without its exit codes)."""
    result = workflow.run(request_from(args, workflow.FitRequest), say=lambda line: print(line, flush=True))
    show(result)
    return result.results


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return guarded(
        lambda: run(args) and None,
        interrupted="interrupted: the last finished epoch is in the checkpoint; rerun with --resume to continue",
    )


if __name__ == "__main__":
    sys.exit(main())
