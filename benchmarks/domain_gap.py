"""Realism check of the simulated finger (docs/data.md, "Realism check").

For each of the paper's four scenarios, train the GRU baseline on source labels
only, and an oracle GRU that also sees the target labels; print target/source
RMSE of the source-only GRU (the domain gap: want >= 1.5 in scenarios 1-2 and
>= 1.2 in 3-4) and oracle/source-only on the target (want clearly below 1: the
gap is learnable structure, not noise).

    python benchmarks/domain_gap.py [--preset fast] [--seeds 0 1 2] [--data PATH] [--scenarios 1 2 3 4] [--scaling
    paper]

The check is defined on the paper's protocol, so it scales as the paper does by
default (first source configuration, clipped; `--scaling standard` for the default
of `python -m dsvb_pyro.fit`).

With several seeds, each seed trains both GRUs afresh (same data); the verdict
is on the mean over seeds of the per-seed ratios, and the spread is printed,
because a single seed can land either side of a threshold.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

from dsvb_pyro.config import get_preset, with_overrides
from dsvb_pyro.data.io import load_dataset
from dsvb_pyro.data.scenarios import get_scenario
from dsvb_pyro.data.simulator import default_data_dir, ensure_simulated
from dsvb_pyro.estimator import Estimator
from dsvb_pyro.files.atomic import write_json
from dsvb_pyro.training.pipeline import prepare

WANT = {1: 1.5, 2: 1.5, 3: 1.2, 4: 1.2}


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--preset", default="fast")
    p.add_argument(
        "--seeds", "--seed", nargs="+", type=int, default=[0], help="training seeds (data stay those of the preset)"
    )
    p.add_argument("--epochs", type=int)
    p.add_argument("--scaling", choices=("paper", "standard", "minmax"), default="paper")
    p.add_argument("--data", type=Path)
    p.add_argument("--scenarios", nargs="+", type=int, default=[1, 2, 3, 4])
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--json", type=Path, help="also write the numbers here")
    a = p.parse_args()
    if a.threads:
        torch.set_num_threads(a.threads)
    preset = with_overrides(
        get_preset(a.preset), train={"scaling": a.scaling, **({"epochs": a.epochs} if a.epochs else {})}
    )
    d = preset.data
    ds = (
        load_dataset(a.data)
        if a.data
        else ensure_simulated(
            default_data_dir(d.train_len, d.test_len), seed=d.sim_seed, train_len=d.train_len, test_len=d.test_len
        )
    )
    rows = []
    t0 = time.perf_counter()
    for number in a.scenarios:
        sc = get_scenario(number)
        prep = prepare(ds, sc, preset)
        for seed in a.seeds:
            gru = Estimator("gru", seed=seed).fit(prep, progress=False).evaluate()
            oracle = Estimator("oracle-gru", seed=seed).fit(prep, progress=False).evaluate()
            row = {
                "scenario": number,
                "seed": seed,
                "gru_source": gru["source"]["rmse"],
                "gru_target": gru["target"]["rmse"],
                "oracle_target": oracle["target"]["rmse"],
            }
            row["gap"] = row["gru_target"] / row["gru_source"]
            row["oracle_over_gru_target"] = row["oracle_target"] / row["gru_target"]
            rows.append(row)
            print(
                f"scenario {number}, seed {seed}: GRU source {row['gru_source']:.4f}, target {row['gru_target']:.4f}, "
                f"oracle target {row['oracle_target']:.4f} | target/source {row['gap']:.2f} (want >= {WANT[number]}), "
                f"oracle/GRU on target {row['oracle_over_gru_target']:.2f} (want < 1)",
                flush=True,
            )
    print(
        f"preset {preset.name}, scaling {a.scaling}, seeds {' '.join(map(str, a.seeds))}, "
        f"{time.perf_counter() - t0:.0f} s"
    )
    summary = []
    for number in a.scenarios:
        mine = [r for r in rows if r["scenario"] == number]
        gaps = [r["gap"] for r in mine]
        oracle = [r["oracle_over_gru_target"] for r in mine]
        s = {
            "scenario": number,
            "seeds": len(mine),
            "gap_mean": sum(gaps) / len(gaps),
            "gap_min": min(gaps),
            "gap_max": max(gaps),
            "oracle_over_gru_target_mean": sum(oracle) / len(oracle),
        }
        s["ok"] = s["gap_mean"] >= WANT[number] and s["oracle_over_gru_target_mean"] < 0.9
        summary.append(s)
        spread = f" (seeds {s['gap_min']:.2f} to {s['gap_max']:.2f})" if len(mine) > 1 else ""
        print(
            f"ratio scenario {number}: target/source {s['gap_mean']:.2f}{spread}, "
            f"oracle/source-only {s['oracle_over_gru_target_mean']:.2f} {'ok' if s['ok'] else 'SHORT'}"
        )
    if a.json:
        write_json(a.json, {"preset": preset.name, "seeds": a.seeds, "rows": rows, "summary": summary})


if __name__ == "__main__":
    main()
