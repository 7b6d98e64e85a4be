"""`python -m dsvb_pyro.experiment`: the paper's Table I over scenarios x methods x seeds.

    python -m dsvb_pyro.experiment [--scenarios 1 2 3 4] [--methods gru lstm dsvb-gru ...]
        [--seeds 0 1 2 3 4] [--preset fast] [--workers N] [--csv docs/results/table1_runs.csv]
        [--out runs/experiment] [--figures docs/figures] [--summary-only] [--data PATH]
        [--scaling paper|standard|minmax] [--window N|Ns] [--stride N|Ns] [--eval-stride N|Ns]

The grid reproduces the paper, so its scaling defaults to the paper's convention
(min-max on the first source configuration's Train split, clipped), recorded in
the CSV's preset column as ``fast+scaling=paper``; ``--scaling standard`` runs it
with the default of ``python -m dsvb_pyro.fit``. Window settings given in seconds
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

from .data.io import load_dataset
from .data.timing import parse_length
from .data_options import add_trust_option, add_window_options, window_overrides
from .device import device_arg
from .exits import Parser, EXPERIMENT_EPILOG, RUNS_FAILED, float_range, guarded, int_range, positive_int, seed_type
from .experiments import ExperimentError
from .experiments.figures import make_figures
from .experiments.grid import default_data_path, ensure_data, run_grid
from .experiments.presets import parse_overrides, preset_label, resolve_preset
from .experiments.tables import write_summary
from .methods import LABELS, TABLE1_METHODS


def build_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="python -m dsvb_pyro.experiment",
        description="Table I of the paper over scenarios x methods x seeds, in parallel local processes; resumable from the CSV.",
        epilog=EXPERIMENT_EPILOG,
    )
    p.add_argument("--scenarios", nargs="+", type=int, choices=(1, 2, 3, 4), default=[1, 2, 3, 4], help="paper scenarios (default 1 2 3 4)")
    p.add_argument("--methods", nargs="+", choices=LABELS, default=list(TABLE1_METHODS),
                   help=f"methods (default: {' '.join(TABLE1_METHODS)}; dsvb+-gru: labels supervise the encoder mean too)")
    p.add_argument("--seeds", nargs="+", type=seed_type, default=[0, 1, 2, 3, 4], help="seeds (default 0 1 2 3 4)")
    p.add_argument("--preset", default="fast", help="hyperparameter preset: paper, fast, smoke (default fast)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE", default=[],
                   help="override a training or model setting (repeatable), e.g. --set adv_weight=10 or --set decoder_memory=false; the preset column becomes fast+adv_weight=10.0")
    p.add_argument("--scaling", choices=("paper", "standard", "minmax"), default="paper",
                   help="scaling convention (default paper: the first source configuration, clipped, as in the paper's "
                   "Table I; standard or minmax: fitted on all source Train data, not clipped); recorded in the preset column as +scaling=...")
    add_window_options(p)
    p.add_argument("--workers", type=positive_int, default=os.cpu_count() or 1, help=f"parallel worker processes, one torch thread each (default {os.cpu_count()}); with --executor ray and no --address, the CPUs of the local Ray")
    p.add_argument("--device", type=device_arg, default="cpu",
                   help="torch device of each run: cpu (default), cuda, cuda:N or auto; with --executor ray, give "
                   "the tasks GPUs with --gpus-per-task")
    p.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="local: a pool of worker processes on this machine (default); ray: one Ray task per run (pip install -e '.[ray]')")
    p.add_argument("--address", help="Ray cluster address (e.g. 10.0.0.5:6379 or auto); default: start a local Ray")
    p.add_argument("--cpus-per-task", type=float_range(0.0, lo_open=True), default=1.0, help="Ray: CPUs per run, also its torch threads (default 1)")
    p.add_argument("--gpus-per-task", type=float_range(0.0), default=0.0, help="Ray: GPUs (or a fraction) per run (default 0)")
    p.add_argument("--csv", type=Path, default=Path("docs/results/table1_runs.csv"), help="per-run CSV, appended to (default docs/results/table1_runs.csv)")
    p.add_argument("--out", type=Path, default=Path("runs/experiment"), help="runs: <out>/<preset>/<scenario>/<method>/seed<k> (default runs/experiment)")
    p.add_argument("--figures", type=Path, default=Path("docs/figures"), help="figure folder (default docs/figures)")
    p.add_argument("--data", type=Path, help="data set (file or folder, see python -m dsvb_pyro.fit); default: the preset's simulated data")
    p.add_argument("--summary-only", action="store_true", help="train nothing: regenerate the tables and figures from the CSV and saved runs")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--tsne-points", type=int_range(10), default=1500, help="t-SNE points per domain (default 1500)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (one line per finished run)")
    add_trust_option(p)
    return p


def _window_settings(args) -> dict:
    """--window/--stride/--eval-stride in samples (seconds are converted with the data's sampling interval)."""
    data = None
    if any(parse_length(v)[1] == "s" for v in (args.window, args.stride, args.eval_stride) if v):
        data = load_dataset(ensure_data(args.data, args.preset, progress=not args.no_progress),
                            trust_pickle=True if args.trust_pickle else None)
    return window_overrides(args, data)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return guarded(lambda: _main(args), extra_errors=(ExperimentError,),
                   interrupted="interrupted: finished runs are in the CSV; rerun the same command to continue")


def _main(args) -> int:
    progress = not args.no_progress
    trust = True if args.trust_pickle else None
    overrides = parse_overrides(args.set)
    overrides.setdefault("scaling", args.scaling)
    if args.window or args.stride or args.eval_stride:
        overrides.update(_window_settings(args))
    args.preset = preset_label(args.preset, overrides)
    resolve_preset(args.preset)
    if args.csv.exists() and not args.csv.is_file():
        raise ExperimentError(f"--csv {args.csv}: is a folder, not a CSV file")
    if args.out.exists() and not args.out.is_dir():
        raise ExperimentError(f"--out {args.out}: is a file, not a folder")
    failed = []
    if not args.summary_only:
        if args.executor != "ray" and (args.address or args.gpus_per_task or args.cpus_per_task != 1.0):
            raise ExperimentError("--address, --cpus-per-task and --gpus-per-task need --executor ray")
        ray_options = {"address": args.address, "cpus_per_task": args.cpus_per_task, "gpus_per_task": args.gpus_per_task}
        res = run_grid(args.scenarios, args.methods, args.seeds, preset=args.preset, workers=args.workers,
                       csv_path=args.csv, out=args.out, data=args.data, progress=progress, trust_pickle=trust,
                       executor=args.executor, ray_options=ray_options, device=args.device)
        failed = res["failed"]
    if not args.csv.is_file():
        raise ExperimentError(f"no runs CSV at {args.csv}: run the grid first")
    s = write_summary(args.csv)
    print(f"summary: {s['md']}, {s['tex']}")
    if not args.no_figures:
        data = args.data if args.data is not None else default_data_path(args.preset)
        if not Path(data).exists():
            print(f"figures skipped: no data at {data}", file=sys.stderr)
        else:
            make_figures(args.csv, args.out, args.figures, args.preset, args.scenarios, data, tsne_points=args.tsne_points, trust_pickle=trust)
    if failed:
        print(f"error: {len(failed)} runs failed: {', '.join(failed)} (see {args.out / 'failures.log'})", file=sys.stderr)
        return RUNS_FAILED
    return 0


if __name__ == "__main__":
    sys.exit(main())
