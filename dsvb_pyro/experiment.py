"""`python -m dsvb_pyro.experiment`: the paper's Table I over scenarios x methods x seeds.

    python -m dsvb_pyro.experiment [--scenarios 1 2 3 4] [--methods gru lstm dsvb-gru ...]
        [--seeds 0 1 2 3 4] [--preset fast] [--workers N] [--out runs/experiment] [--csv <out>/runs.csv]
        [--figures <out>/figures] [--summary-only] [--data PATH]
        [--scaling paper|standard|minmax] [--window N|Ns] [--stride N|Ns] [--eval-stride N|Ns]

The grid scales as ``python -m dsvb_pyro.fit`` does (standardised on all source
Train data), recorded in the CSV's preset column as ``fast+scaling=standard``;
``--scaling paper`` (min-max on the first source configuration's Train split,
clipped) is the paper's convention, the one of its Table I. Window settings given in seconds
are converted with the data's sampling interval and recorded in samples.

Every (scenario, method, seed) is one run in a local worker process (one torch
thread each). A finished run appends one row per domain (source, target) to the
CSV at once, so the grid is resumable: runs whose (scenario, method, seed,
preset) already have rows are skipped. A failed run is reported (traceback in
``<out>/failures.log``) and the grid goes on. Each run leaves its training
history (``history.json``), its model (``model.pt``), its metrics and its
last-epoch checkpoint in ``<out>/<preset>/<scenario>/<method>/seed<k>/``, so a
killed run resumes from its last finished epoch and figures can be redrawn
without retraining (``--summary-only``).

The summary (``table1.md``, ``table1.tex`` next to ``table1_runs.csv``; in
general named after the CSV, see :func:`dsvb_pyro.experiments.tables.summary_stem`)
gives the scaled RMSE of all states as mean +- std (sample std, ddof=1) over seeds
per scenario, method and domain, and the ratios target/source and method/GRU.

This module is the command line; the grid, its CSV, tables and figures are in
:mod:`dsvb_pyro.experiments`.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from .cli.exits import EXPERIMENT_EPILOG, Parser, float_range, guarded, int_range, positive_int, seed_type
from .cli.options import (
    add_custom_scenario_options,
    add_threads_option,
    add_trust_option,
    add_window_options,
    device_arg,
)
from .cli.requests import request_from
from .methods import ALIASES, LABELS, TABLE1_METHODS, resolve_label
from .workflows import experiment as workflow


def _method(name: str) -> str:
    """An --methods item: a label, or a short name (dsvb+ -> dsvb+-gru)."""
    try:
        return resolve_label(name)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


EXAMPLE = (
    """examples (docs/results/README.md):
  dsvb experiment --scenarios 1 --methods gru dsvb+ --seeds 0 1 --preset smoke --out runs/grid
  dsvb experiment --summary-only --out runs/grid --preset smoke   # the tables again, from runs/grid/runs.csv
  dsvb experiment --data docs/examples/arm.csv --columns docs/examples/arm.toml --source free_12 free_23 \
      --target load_12 --methods gru dsvb+ --seeds 0 1 --preset smoke --out runs/arm-grid   # your own table

"""
    + EXPERIMENT_EPILOG
)


def build_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="python -m dsvb_pyro.experiment",
        description="Table I of the paper over scenarios x methods x seeds, in parallel local processes; "
        "resumable from the CSV.",
        epilog=EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--scenarios",
        nargs="+",
        type=int,
        choices=(1, 2, 3, 4),
        default=[1, 2, 3, 4],
        help="paper scenarios (default 1 2 3 4)",
    )
    p.add_argument(
        "--methods",
        nargs="+",
        type=_method,
        choices=LABELS,
        default=list(TABLE1_METHODS),
        help=f"methods (default: {' '.join(TABLE1_METHODS)}; dsvb+-gru: labels supervise the encoder mean too; "
        f"the short names {', '.join(ALIASES)} name their GRU labels)",
    )
    p.add_argument("--seeds", nargs="+", type=seed_type, default=[0, 1, 2, 3, 4], help="seeds (default 0 1 2 3 4)")
    p.add_argument("--preset", default="fast", help="hyperparameter preset: paper, fast, smoke (default fast)")
    p.add_argument(
        "--set",
        action="append",
        metavar="NAME=VALUE",
        default=[],
        help="override a training or model setting (repeatable), e.g. --set adv_weight=10 or --set "
        "decoder_memory=false; the preset column becomes fast+adv_weight=10.0",
    )
    p.add_argument(
        "--scaling",
        choices=("paper", "standard", "minmax"),
        default="standard",
        help="scaling convention (default standard, as in fit: standardised on all source Train data, not clipped; "
        "paper: min-max on the first source configuration, clipped, as in the paper's Table I; minmax: min-max on "
        "all source Train data); recorded in the preset column as +scaling=...",
    )
    add_window_options(p)
    p.add_argument(
        "--workers",
        type=positive_int,
        default=os.cpu_count() or 1,
        help=f"parallel worker processes, one torch thread each (default {os.cpu_count()}); with --executor ray and no "
        "--address, the CPUs of the local Ray",
    )
    add_threads_option(p, per="each worker")
    p.add_argument(
        "--device",
        type=device_arg,
        default="cpu",
        help="torch device of each run: cpu (default), cuda, cuda:N or auto; with --executor ray, give "
        "the tasks GPUs with --gpus-per-task",
    )
    p.add_argument(
        "--executor",
        choices=("local", "ray"),
        default="local",
        help="local: a pool of worker processes on this machine (default); ray: one Ray task per run (pip install -e "
        "'.[ray]')",
    )
    p.add_argument("--address", help="Ray cluster address (e.g. 10.0.0.5:6379 or auto); default: start a local Ray")
    p.add_argument(
        "--cpus-per-task",
        type=float_range(0.0, lo_open=True),
        default=1.0,
        help="Ray: CPUs per run, also its torch threads (default 1)",
    )
    p.add_argument(
        "--gpus-per-task", type=float_range(0.0), default=0.0, help="Ray: GPUs (or a fraction) per run (default 0)"
    )
    p.add_argument("--csv", type=Path, help="per-run CSV, appended to (default <out>/runs.csv)")
    p.add_argument(
        "--out",
        type=Path,
        default=Path("runs/experiment"),
        help="runs: <out>/<preset>/<scenario>/<method>/seed<k> (default runs/experiment)",
    )
    p.add_argument("--figures", type=Path, help="figure folder (default <out>/figures)")
    p.add_argument(
        "--data",
        type=Path,
        help="data set (file or folder, see python -m dsvb_pyro.fit); default: the preset's simulated data",
    )
    p.add_argument("--columns", type=Path, help="the TOML column mapping of a table given as --data (see convert)")
    add_custom_scenario_options(p)  # a grid on a table of your own, instead of --scenarios
    p.add_argument(
        "--summary-only",
        action="store_true",
        help="train nothing: regenerate the tables and figures from the CSV and saved runs",
    )
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--tsne-points", type=int_range(10), default=1500, help="t-SNE points per domain (default 1500)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (one line per finished run)")
    add_trust_option(p)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return guarded(
        lambda: workflow.run(request_from(args, workflow.ExperimentRequest)),
        extra_errors=(workflow.ExperimentError,),
        interrupted="interrupted: finished runs are in the CSV; rerun the same command to continue",
    )


if __name__ == "__main__":
    sys.exit(main())
