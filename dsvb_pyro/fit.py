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
from .cli.options import (
    add_data_options,
    add_scenario_options,
    add_threads_option,
    add_window_options,
    device_arg,
    setting_arg,
)
from .cli.requests import request_from
from .config import PRESETS, SCALINGS
from .methods import FIT_CHOICES
from .workflows import fit as workflow

EXAMPLE = (
    """examples:
  dsvb fit                      # the simulated finger, scenario 1: DSVB+ and a GRU
  dsvb fit --method dsvb gru --out runs/paper   # the same with the paper's DSVB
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
        default=["dsvb+", "gru"],
        help="methods to train (default: dsvb+ gru; the paper's DSVB: --method dsvb gru), by short name or by "
        "label (dsvb+-gru, as experiment "
        "--methods and Estimator name them): dsvb = the paper's DSVB; dsvb+ = labels supervise its "
        "encoder mean too (alpha 100 unless --set posterior_label_weight=ALPHA); gru, lstm = regressors on the "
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
        "--epochs",
        type=positive_int,
        help="train exactly this many epochs (>= 1) instead of the preset's (fast: 25, and more on a small table: at "
        "least 600 batches of source windows)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        type=setting_arg,
        metavar="NAME=VALUE",
        help="a training or model setting over the preset's and the method's own (repeatable; every field of "
        "TrainConfig and ModelConfig, docs/model.md), e.g. posterior_label_weight=3 (DSVB+'s alpha), adv_weight=0, "
        "val_share=0.2 and patience=5 (early stopping on held-out source windows), average_last=0.5, "
        "wrap=motor3_angle (angles moved by whole turns to within half a turn of their centre on the source, in "
        "the model and wherever it reads data: an encoder counted a turn further in another session reads the "
        "same), "
        "lr_schedule=cosine, decoder_memory=false, domain_weight=1 (DANN); with --target-labels: "
        "label_select=first|random|uncertain|diverse, label_segment_s=10, pretrain_labels=false (dsvb+-ft "
        "chooses its seconds after a zero-shot first stage), labelled_share=0.25, calibration_s=10",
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
    line = conclusion(result.results)
    if line:
        print(line)
    print()
    print(f"wall time {result.wall_s:.0f} s")
    print(f"models: {', '.join(result.models)}")
    print(f"resolved config: {result.out / 'config.json'}")
    print(f"metrics: {result.out / 'metrics.json'}")


def conclusion(results: dict) -> str:
    """One line on what a DSVB+ beside a GRU of one seed lets a user conclude (nothing, alone), with the ratios."""
    plus = next((label for label in results if label.startswith("dsvb+")), None)
    if plus is None or "gru" not in results:
        return ""
    ratio = {d: results[plus][d]["rmse"] / results["gru"][d]["rmse"] for d in ("source", "target")}
    return (
        f"{plus} / gru error (all states, scaled): source {ratio['source']:.2f}x, target {ratio['target']:.2f}x, "
        "one seed: it says nothing yet of which is better; python -m dsvb_pyro.experiment --methods "
        f"{plus} gru --seeds 0 1 2 3 4 gives the ratios over 5 seeds with 95 % intervals (docs/results.md)"
    )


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
