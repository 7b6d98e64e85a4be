"""Per-configuration RMSE of the grid's saved runs: mean ± std over seeds.

The CSV of ``python -m dsvb_pyro.experiment`` holds one row per domain; each
run's ``metrics.json`` also scores every configuration on its own. This reads
those files (nothing is trained) and prints, per scenario and method, the scaled
RMSE of each configuration over the seeds found, so that a domain's error can be
traced to the configurations that make it.

    python benchmarks/per_configuration.py [--out runs/experiment] [--preset fast+scaling=paper] \
        [--scenarios 3 4] [--methods gru oracle-gru]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def collect(out: Path, preset: str, scenario: int, method: str) -> dict[str, list[float]]:
    """{configuration: [rmse per seed]} over the seed folders of one scenario and method."""
    values: dict[str, list[float]] = {}
    for path in sorted((out / preset / str(scenario) / method).glob("seed*/metrics.json")):
        for cfg, m in json.loads(path.read_text())["configurations"].items():
            values.setdefault(cfg, []).append(m["rmse"])
    return values


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--out", type=Path, default=Path("runs/experiment"), help="the grid's run folder (default runs/experiment)"
    )
    p.add_argument(
        "--preset", default="fast+scaling=paper", help="the preset column of the grid (default fast+scaling=paper)"
    )
    p.add_argument("--scenarios", nargs="+", type=int, default=[1, 2, 3, 4])
    p.add_argument("--methods", nargs="+", default=["gru", "oracle-gru", "dsvb-gru"])
    args = p.parse_args(argv)
    found = False
    for s in args.scenarios:
        for method in args.methods:
            values = collect(args.out, args.preset, s, method)
            if not values:
                continue
            found = True
            n = max(len(v) for v in values.values())
            cells = ", ".join(
                f"{cfg} {np.mean(v):.4f} ± {np.std(v, ddof=1) if len(v) > 1 else 0.0:.4f}" for cfg, v in values.items()
            )
            print(f"S{s} {method:14s} ({n} seeds): {cells}")
    if not found:
        print(f"error: no metrics.json under {args.out}/{args.preset}/<scenario>/<method>/seed*/")
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
