"""What `experiment` does: run the grid's missing runs (experiments.grid), then write its summary tables and
figures from the CSV."""

from __future__ import annotations

import sys
from pathlib import Path

from ..cli.options import thread_plan, window_overrides
from ..data.io import load_dataset
from ..data.timing import parse_length
from ..experiments import ExperimentError
from ..experiments.figures import make_figures
from ..experiments.grid import default_data_path, ensure_data, run_grid
from ..experiments.presets import parse_overrides, preset_label, resolve_preset
from ..experiments.tables import write_summary


def _window_settings(args) -> dict:
    """--window/--stride/--eval-stride in samples (seconds are converted with the data's sampling interval)."""
    data = None
    if any(parse_length(v)[1] == "s" for v in (args.window, args.stride, args.eval_stride) if v):
        data = load_dataset(
            ensure_data(args.data, args.preset, progress=not args.no_progress),
            trust_pickle=True if args.trust_pickle else None,
        )
    return window_overrides(args, data)


def run(args) -> int:
    args.csv = args.csv if args.csv is not None else args.out / "runs.csv"
    args.figures = args.figures if args.figures is not None else args.out / "figures"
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
        ray_options = {
            "address": args.address,
            "cpus_per_task": args.cpus_per_task,
            "gpus_per_task": args.gpus_per_task,
        }
        threads, warning = thread_plan(args.threads, args.workers if args.executor == "local" else 1)
        if warning:
            print(f"warning: {warning}", file=sys.stderr, flush=True)
        res = run_grid(
            args.scenarios,
            args.methods,
            args.seeds,
            preset=args.preset,
            workers=args.workers,
            csv_path=args.csv,
            out=args.out,
            data=args.data,
            progress=progress,
            trust_pickle=trust,
            executor=args.executor,
            ray_options=ray_options,
            device=args.device,
            threads=threads,
        )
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
            make_figures(
                args.csv,
                args.out,
                args.figures,
                args.preset,
                args.scenarios,
                data,
                tsne_points=args.tsne_points,
                trust_pickle=trust,
            )
    if failed:
        print(
            f"error: {len(failed)} runs failed: {', '.join(failed)} (see {args.out / 'failures.log'})", file=sys.stderr
        )
        return 4
    return 0
