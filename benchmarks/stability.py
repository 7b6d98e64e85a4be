"""How much a result moves with the seed and with float rounding alone: the GRU and DSVB+ side by side.

    python benchmarks/stability.py                         # docs/examples/arm.csv (the arm-like table)
    python benchmarks/stability.py --scenario 1            # the simulated finger, scenario 1
        [--seeds 0 1 2 3 4] [--seeds-only] [--threads 2] [--preset fast] [--set NAME=VALUE ...] [--csv rows.csv]
        [--data T.csv --columns T.toml --source a b --target c --window 8s --stride 1s]

For each method (the GRU, and the recommended DSVB+ at alpha 100) it trains

* every seed of `--seeds` at `--threads` threads on the fused float path (how runs train), and
* seed 0 twice more, changed only in its rounding: at 1 thread, and at `--threads` on the plain
  recursion (``DSVB_BACKEND=plain``),

all in one process on the same prepared windows (`--seeds-only`: the seeds of `--seeds` alone, e.g. more
seeds beside the rows a CSV holds). The spread of a set of RMSEs is (max - min) / mean.
It prints each run's source and target RMSE (physical units of the first state group), then for each
domain the spread over seeds and over rounding of each method, and ends with

    spread dsvb+/gru: seeds source X.XX target Y.YY; rounding source Z.ZZ target W.WW

where each number is DSVB+'s spread (over seeds, or over the roundings of seed 0) divided by the GRU's
spread over seeds (the goal: at most 1.5). With `--csv` every run
is appended as a row as it ends. `--methods dsvb+` trains DSVB+ alone (a lever through `--set`, to be
compared with the GRU rows the CSV already holds); the ratio line needs both methods.
"""

from __future__ import annotations

import csv
import os
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from time_to_model import DSVB_PLUS, _cpu, method_settings, parser, prepare_run, train, with_defaults  # noqa: E402

METHODS = (("gru", "gru", {}), ("dsvb+", *DSVB_PLUS))


def spread(values: list[float]) -> float:
    """(max - min) / mean: 0 where every run agrees."""
    return (max(values) - min(values)) / (sum(values) / len(values))


def preset_label(a) -> str:
    """The preset and the --set settings the runs trained with, as the grid writes them (fast+name=value)."""
    return "+".join([a.preset, *sorted(a.set)])


def run_one(label, method, over, prep, seed, threads, fused, a) -> dict:
    torch.set_num_threads(threads)
    r = train(method, over, prep, seed, a.device, fused=fused)
    r.update(method=label, seed=seed, threads=threads, path="fused" if fused else "plain")
    print(
        f"{label:>6} seed {seed} threads {threads} {r['path']:>5}: {r['wall']:6.1f} s; source rmse "
        f"{r['source']:.4f} {r['unit']}, target {r['target']:.4f} {r['unit']}",
        flush=True,
    )
    if a.csv:
        fields = ["method", "seed", "threads", "path", "source", "target", "unit", "wall", "steps", "epochs"]
        new = not Path(a.csv).exists()
        with open(a.csv, "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=fields + ["preset", "date"], extrasaction="ignore")
            if new:
                w.writeheader()
            w.writerow({**r, "preset": preset_label(a), "date": time.strftime("%Y-%m-%d")})
    return r


def main(argv=None) -> None:
    p = parser(__doc__.split("\n")[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    p.add_argument("--csv", type=Path, help="append every run as a row here")
    p.add_argument("--seeds-only", action="store_true", help="train these seeds alone: no seed 0, no rounding runs")
    p.add_argument(
        "--methods",
        nargs="+",
        choices=[m[0] for m in METHODS],
        default=[m[0] for m in METHODS],
        help="train these only (default both; the ratio line needs both)",
    )
    a = with_defaults(p.parse_args(argv))
    seeds = a.seeds if 0 in a.seeds or a.seeds_only else [0, *a.seeds]
    threads = a.threads or torch.get_num_threads()
    from dsvb_pyro.models.native import native_loops

    native_loops()  # built (announced) or loaded before any timing
    prep, where = prepare_run(a)
    print(
        f"machine: {_cpu()}, {os.cpu_count()} cores, torch {torch.__version__}; data: {where}; preset "
        f"{preset_label(a)}; seeds {' '.join(map(str, seeds))} at {threads} threads"
        + ("" if a.seeds_only else ", seed 0 also at 1 thread and on the plain path"),
        flush=True,
    )
    spreads = {}
    for label, method, over in (m for m in METHODS if m[0] in a.methods):
        over = method_settings(over, a)
        by_seed = [run_one(label, method, over, prep, s, threads, True, a) for s in seeds]
        if a.seeds_only:
            print(f"{label} target: spread over {len(by_seed)} seeds {spread([r['target'] for r in by_seed]):.3f}")
            continue
        base = next(r for r in by_seed if r["seed"] == 0)
        rounding = [base]
        if threads != 1:
            rounding.append(run_one(label, method, over, prep, 0, 1, True, a))
        rounding.append(run_one(label, method, over, prep, 0, threads, False, a))
        for domain in ("source", "target"):
            spreads[label, "seeds", domain] = spread([r[domain] for r in by_seed])
            spreads[label, "rounding", domain] = spread([r[domain] for r in rounding])
            print(
                f"{label} {domain}: spread over {len(by_seed)} seeds {spreads[label, 'seeds', domain]:.3f}, over "
                f"{len(rounding)} roundings of seed 0 {spreads[label, 'rounding', domain]:.3f}",
                flush=True,
            )
    if len(a.methods) < len(METHODS) or a.seeds_only:
        return
    ratio = {
        (kind, d): spreads["dsvb+", kind, d] / max(spreads["gru", "seeds", d], 1e-12)
        for kind in ("seeds", "rounding")
        for d in ("source", "target")
    }
    print(
        f"spread dsvb+/gru: seeds source {ratio['seeds', 'source']:.2f} target {ratio['seeds', 'target']:.2f}; "
        f"rounding source {ratio['rounding', 'source']:.2f} target {ratio['rounding', 'target']:.2f}"
    )


if __name__ == "__main__":
    sys.exit(main())
