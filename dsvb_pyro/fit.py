"""`python -m dsvb_pyro.fit`: train DSVB and baselines on a scenario, evaluate, print the table.

With no arguments: simulate the default PSF data if absent (data/psf_sim), train
DSVB-GRU and the GRU baseline on scenario 1 with the `fast` preset, print source
and target RMSE for both, and say where the models, the resolved config and
metrics.json were written.

Any tidy table works too (no Python needed):

    python -m dsvb_pyro.fit --data my_robot.csv --columns my_robot.toml \\
        --source cfgA cfgB --target cfgC
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

from . import __version__
from .config import PRESETS, ConfigError, get_preset, to_dict, with_overrides
from .data.schema import DataError

METHOD_CHOICES = ("dsvb", "gru", "lstm", "oracle")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m dsvb_pyro.fit",
        description="Train DSVB (Pyro) and RNN baselines for cross-configuration soft-robot state inference.",
    )
    p.add_argument("--scenario", default="1", help="paper scenario: 1-4 or tip_to_surface, surface_to_tip, osc_to_rand, rand_to_osc (default 1)")
    p.add_argument("--source", nargs="+", metavar="CFG", help="source (labelled) configurations of a custom scenario")
    p.add_argument("--target", nargs="+", metavar="CFG", help="target (unlabelled) configurations of a custom scenario")
    p.add_argument("--method", nargs="+", choices=METHOD_CHOICES, default=["dsvb", "gru"], help="methods to train (default: dsvb gru)")
    p.add_argument("--rnn", choices=("gru", "lstm"), default="gru", help="DSVB's memory cell (default gru)")
    p.add_argument("--preset", choices=tuple(PRESETS), default="fast", help="hyperparameter preset (default fast)")
    p.add_argument("--data", type=Path, help="data: PSF pickle, Parquet or CSV table, or a folder (default: simulated PSF data)")
    p.add_argument("--columns", type=Path, help="TOML column mapping of a tidy table (see docs/examples/columns.toml)")
    p.add_argument("--measurements", nargs="+", metavar="COL", help="measurement columns of a tidy table")
    p.add_argument("--states", nargs="+", metavar="COL", help="state columns of a tidy table")
    p.add_argument("--config-col", default="configuration", help="column naming the configuration (default configuration)")
    p.add_argument("--split-col", default="split", help="column with Train/Test (default split; absent: chronological split)")
    p.add_argument("--time-col", default="time", help="column with time in seconds (default time)")
    p.add_argument("--epochs", type=int, help="override the preset's number of epochs")
    p.add_argument("--adv-weight", type=float, help="override the adversarial weight")
    p.add_argument("--decoder-without-memory", action="store_true",
                   help="DSVB's decoder sees the state only, p(y_n | x_n), not the paper's p(y_n | x_n, h_n) (docs/model.md)")
    p.add_argument("--val-share", type=float, help="hold out this share of *source* training windows for early stopping")
    p.add_argument("--patience", type=int, help="early-stopping patience in epochs on the source validation RMSE (needs --val-share)")
    p.add_argument("--seed", type=int, default=0, help="seed for numpy, torch and Pyro (default 0)")
    p.add_argument("--out", type=Path, help="output folder (default runs/<scenario>-<preset>-seed<seed>)")
    p.add_argument("--device", default="cpu", help="torch device (only cpu is supported by this version)")
    p.add_argument("--resume", action="store_true", help="continue from the checkpoints in --out")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--version", action="version", version=f"dsvb_pyro {__version__}")
    return p


def _load_data(args, preset):
    from .data.io import load_dataset
    from .data.simulator import default_data_dir, ensure_simulated

    if args.data is None:
        if args.columns or args.measurements or args.states:
            raise DataError("--columns/--measurements/--states describe a table given with --data")
        d = preset.data
        out = default_data_dir(d.train_len, d.test_len)
        return ensure_simulated(out, seed=d.sim_seed, train_len=d.train_len, test_len=d.test_len, progress=not args.no_progress), out
    mapping = None
    if args.columns is not None:
        from .data.tidy import ColumnMapping

        if not args.columns.exists():
            raise DataError(f"column mapping file not found: {args.columns}")
        mapping = ColumnMapping.from_toml(args.columns)
    elif args.measurements or args.states:
        from .data.tidy import ColumnMapping

        if not (args.measurements and args.states):
            raise DataError("a tidy table needs both --measurements and --states (or a --columns TOML file)")
        mapping = ColumnMapping(
            measurements=tuple(args.measurements), states=tuple(args.states), configuration=args.config_col,
            split=args.split_col, time=args.time_col,
        )
    return load_dataset(args.data, mapping), args.data


def _scenario(args):
    from .data.scenarios import custom_scenario, get_scenario

    if args.source or args.target:
        if not (args.source and args.target):
            raise DataError("a custom scenario needs both --source and --target")
        return custom_scenario(args.source, args.target)
    return get_scenario(args.scenario)


def _table(results: dict) -> str:
    import pandas as pd

    rows = []
    for label, m in results.items():
        for domain in ("source", "target"):
            r = m[domain]
            row = {"method": label, "domain": domain, "rmse (scaled)": r["rmse"]}
            for k, v in r.items():
                if k.startswith("rmse_") and not k.endswith("_phys"):
                    row[f"{k[5:]} (scaled)"] = v
            for k, v in r.items():
                if k.endswith("_phys"):
                    g = k[5:-5]
                    row[f"{g} ({r.get('unit_' + g, '')})"] = v
            rows.append(row)
    frame = pd.DataFrame(rows)
    return frame.to_string(index=False, float_format=lambda v: f"{v:.4f}")


def run(args) -> dict:
    from .pipeline import evaluate_model, prepare, save_model, train_method

    if args.device != "cpu":
        raise DataError(f"--device {args.device}: this version trains on the CPU only")
    preset = get_preset(args.preset)
    train_over = {}
    if args.epochs is not None:
        if args.epochs < 1:
            raise DataError(f"--epochs must be >= 1, got {args.epochs}")
        train_over["epochs"] = args.epochs
    if args.adv_weight is not None:
        train_over["adv_weight"] = args.adv_weight
    if args.val_share is not None:
        if not 0.0 < args.val_share < 0.5:
            raise DataError(f"--val-share must be in (0, 0.5), got {args.val_share}")
        train_over["val_share"] = args.val_share
    if args.patience is not None:
        if args.patience < 1:
            raise DataError(f"--patience must be >= 1, got {args.patience}")
        train_over["patience"] = args.patience
    model_over = {"decoder_memory": False} if args.decoder_without_memory else {}
    preset = with_overrides(preset, train=train_over, model=model_over)
    scenario = _scenario(args)
    t0 = time.perf_counter()
    dataset, data_path = _load_data(args, preset)
    mapping_dict = dataset.meta.get("column_mapping")
    prep = prepare(dataset, scenario, preset)
    out = args.out or Path("runs") / f"{scenario.name}-{preset.name}-seed{args.seed}"
    out.mkdir(parents=True, exist_ok=True)
    progress = not args.no_progress
    print(
        f"data: {data_path} ({len(dataset.configurations)} configurations); scenario {scenario.name}: "
        f"source {'+'.join(scenario.source)} -> target {'+'.join(scenario.target)}; preset {preset.name}; seed {args.seed}",
        flush=True,
    )
    print(f"training windows: {prep.windows.n_source} source, {prep.windows.n_target} target (length {preset.train.seq_len}, stride {preset.train.stride})", flush=True)
    results, summary = {}, {}
    for method in args.method:
        mdir = out / (f"dsvb-{args.rnn}" if method == "dsvb" else method)
        model = train_method(prep, method, seed=args.seed, rnn=args.rnn, out_dir=mdir, resume=args.resume, progress=progress)
        # Where the data came from, so that `python -m dsvb_pyro.ppc --checkpoint DIR` finds them again.
        model.meta.update(data=str(data_path), columns=mapping_dict)
        metrics = evaluate_model(model)
        save_model(model, mdir)
        (mdir / "metrics.json").write_text(json.dumps(metrics, indent=2))
        results[model.label] = metrics
        summary[model.label] = {"dir": str(mdir), **model.meta}
    config = {
        "version": __version__,
        "preset": to_dict(preset),
        "scenario": dataclasses.asdict(scenario),
        "seed": args.seed,
        "methods": args.method,
        "rnn": args.rnn,
        "data": str(data_path),
        "data_meta": dataset.meta,
        "command": " ".join(["python -m dsvb_pyro.fit", *sys.argv[1:]]),
    }
    (out / "config.json").write_text(json.dumps(config, indent=2, default=str))
    (out / "metrics.json").write_text(json.dumps({"results": results, "runs": summary}, indent=2))
    print()
    print(f"RMSE on the Test split (scaled states: min-max fitted on {scenario.source[0]} Train; physical units per group)")
    print(_table(results))
    print()
    print(f"wall time {time.perf_counter() - t0:.0f} s")
    print(f"models: {', '.join(s['dir'] + '/model.pt' for s in summary.values())}")
    print(f"resolved config: {out / 'config.json'}")
    print(f"metrics: {out / 'metrics.json'}")
    return results


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        run(args)
    except (DataError, ConfigError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\ninterrupted: the last finished epoch is in the checkpoint; rerun with --resume to continue", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
