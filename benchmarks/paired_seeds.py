"""Methods against the GRU over seeds on any table or scenario, paired by seed, resumable from a CSV.

    python benchmarks/paired_seeds.py --name hsa-day --csv docs/results/hsa_runs.csv \
        --data docs/examples/hsa/hsa.parquet --columns docs/examples/hsa/hsa.toml \
        --source elongation_180 bending_a bending_180 --target elongation_210 twisting_180 lemniscate_210
        [--methods gru dsvb+] [--seeds 0 1 2 3 4] [--threads 2] [--preset fast] [--set NAME=VALUE ...]
    python benchmarks/paired_seeds.py --name arm --csv rows.csv            # docs/examples/arm.csv
    python benchmarks/paired_seeds.py --name s1 --csv rows.csv --scenario 1

For each seed it trains each method of `--methods` (gru, oracle-gru, dsvb, dsvb+: the recommended DSVB+
at alpha 100; with labelled target seconds also gru-ft, dann-gru-ft and dsvb+-ft) one after the other on the same
prepared windows, and appends each run as a row to `--csv` under `--name` (the split) and the preset with
its `--set` settings; a run whose row is there already is not run again, so a grid stopped anywhere
continues where it stopped. From all the rows of that name and preset it prints, for every method beside
the GRU,

    METHOD/gru source R [lo, hi] (verdict, N seeds), target R [lo, hi] (verdict, N seeds)

the geometric mean of the RMSE ratios paired by seed with the 95 % interval of a paired t on their
logarithms (experiments.intervals.paired_ratio; physical units of the first state group), and each
method's target spread over the seeds, (max - min) / mean.
"""

from __future__ import annotations

import csv
import os
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from stability import preset_label, spread  # noqa: E402
from time_to_model import DSVB_PLUS, _cpu, method_settings, parser, prepare_run, train, with_defaults  # noqa: E402

METHODS = {
    "gru": ("gru", {}),
    "oracle-gru": ("oracle-gru", {}),
    "dsvb": ("dsvb-gru", {}),
    "dsvb+": DSVB_PLUS,
    # with --set target_label_s=S: fine-tuned on the labelled target seconds after the source stage
    "gru-ft": ("gru-ft", {}),
    "dann-gru-ft": ("dann-gru-ft", {}),
    "dsvb+-ft": ("dsvb+-gru-ft", {}),
}
FIELDS = ["name", "preset", "method", "seed", "source", "target", "unit", "wall", "steps", "threads", "date"]


def read_rows(path: Path | None) -> list[dict]:
    if path is None or not path.exists():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def append_row(path: Path, row: dict, fields=FIELDS) -> None:
    new = not path.exists()
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        if new:
            w.writeheader()
        w.writerow(row)


def train_missing(prep, methods: dict, names, seeds, tag: dict, rows: list, csv_path, fields=FIELDS, device="cpu"):
    """Train every (seed, method of `names`) that `rows` holds no row of under `tag` (the columns that tell
    this grid's rows from others': split, preset, ...); print each run and append it to `rows` and `csv_path`."""
    done = {(*(r[k] for k in tag), r["method"], int(r["seed"])) for r in rows}
    for seed in seeds:
        for name in names:
            if (*(str(v) for v in tag.values()), name, seed) in done:
                continue
            label, over = methods[name]
            r = train(label, over, prep, seed, device)
            row = {
                **r,
                **tag,
                "method": name,
                "seed": seed,
                "threads": torch.get_num_threads(),
                "date": time.strftime("%Y-%m-%d"),
            }
            print(
                f"{name:>10} seed {seed}: {r['wall']:6.1f} s; source rmse {r['source']:.4f} {r['unit']}, "
                f"target {r['target']:.4f} {r['unit']}; domain gap probe {r['domain_gap']:.2f}",
                flush=True,
            )
            rows.append({k: str(v) for k, v in row.items()})
            if csv_path:
                append_row(csv_path, row, fields)


def summary(rows: list[dict], name: str, preset: str) -> list[str]:
    """Each method's paired ratios to the GRU and every method's target spread, from the rows."""
    from dsvb_pyro.experiments.intervals import paired_ratio

    by: dict[str, dict[int, dict]] = {}
    for r in rows:
        if r["name"] == name and r["preset"] == preset:
            by.setdefault(r["method"], {})[int(r["seed"])] = r
    lines = []
    gru = by.get("gru", {})
    for method, runs in by.items():
        if method == "gru" or not gru:
            continue
        parts = []
        for domain in ("source", "target"):
            r = paired_ratio(
                {s: float(v[domain]) for s, v in runs.items()}, {s: float(v[domain]) for s, v in gru.items()}
            )
            parts.append(f"{domain} {r.text()} ({r.verdict}, {r.n} seeds)")
        lines.append(f"{method}/gru " + ", ".join(parts))
    for method, runs in by.items():
        target = [float(v["target"]) for v in runs.values()]
        if len(target) > 1:
            lines.append(f"{method} target spread over {len(target)} seeds: {spread(target):.3f}")
    return lines


def main(argv=None) -> None:
    p = parser(__doc__.split("\n")[0])
    p.add_argument("--name", required=True, help="the split's name in the CSV (e.g. hsa-day)")
    p.add_argument(
        "--csv", type=Path, required=True, help="append every run as a row here; runs with a row are skipped"
    )
    p.add_argument("--methods", nargs="+", choices=list(METHODS), default=["gru", "dsvb+"])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    a = with_defaults(p.parse_args(argv))
    if a.threads:
        torch.set_num_threads(a.threads)
    from dsvb_pyro.models.native import native_loops

    native_loops()  # built (announced) or loaded before any timing
    preset = preset_label(a)
    rows = read_rows(a.csv)
    prep, where = prepare_run(a)
    print(
        f"machine: {_cpu()}, {os.cpu_count()} cores, torch {torch.__version__}, threads {torch.get_num_threads()}; "
        f"data: {where} ({a.name}); preset {preset}",
        flush=True,
    )
    methods = {name: (label, method_settings(over, a)) for name, (label, over) in METHODS.items() if name in a.methods}
    train_missing(prep, methods, a.methods, a.seeds, {"name": a.name, "preset": preset}, rows, a.csv, device=a.device)
    for line in summary(rows, a.name, preset):
        print(line)


if __name__ == "__main__":
    sys.exit(main())
