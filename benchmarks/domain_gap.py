"""Realism check of the simulated finger (docs/psf-simulator.md, last section).

For each of the paper's four scenarios, train the GRU baseline on source labels
only, and an oracle GRU that also sees the target labels; print target/source
RMSE of the source-only GRU (the domain gap: want >= 1.5 in scenarios 1-2 and
>= 1.2 in 3-4) and oracle/source-only on the target (want clearly below 1: the
gap is learnable structure, not noise).

    python benchmarks/domain_gap.py [--preset fast] [--seed 0] [--data PATH] [--scenarios 1 2 3 4]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from dsvb_pyro.config import get_preset, with_overrides
from dsvb_pyro.data.io import load_dataset
from dsvb_pyro.data.scenarios import get_scenario
from dsvb_pyro.data.simulator import default_data_dir, ensure_simulated
from dsvb_pyro.pipeline import evaluate_model, prepare, train_method

WANT = {1: 1.5, 2: 1.5, 3: 1.2, 4: 1.2}


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--preset", default="fast")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--epochs", type=int)
    p.add_argument("--data", type=Path)
    p.add_argument("--scenarios", nargs="+", type=int, default=[1, 2, 3, 4])
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--json", type=Path, help="also write the numbers here")
    a = p.parse_args()
    if a.threads:
        torch.set_num_threads(a.threads)
    preset = get_preset(a.preset)
    if a.epochs:
        preset = with_overrides(preset, train={"epochs": a.epochs})
    d = preset.data
    ds = load_dataset(a.data) if a.data else ensure_simulated(default_data_dir(), seed=d.sim_seed, train_len=d.train_len, test_len=d.test_len)
    rows = []
    t0 = time.perf_counter()
    for number in a.scenarios:
        sc = get_scenario(number)
        prep = prepare(ds, sc, preset)
        gru = evaluate_model(train_method(prep, "gru", seed=a.seed, progress=False))
        oracle = evaluate_model(train_method(prep, "oracle", seed=a.seed, progress=False))
        row = {
            "scenario": number,
            "gru_source": gru["source"]["rmse"],
            "gru_target": gru["target"]["rmse"],
            "oracle_target": oracle["target"]["rmse"],
        }
        row["gap"] = row["gru_target"] / row["gru_source"]
        row["oracle_over_gru_target"] = row["oracle_target"] / row["gru_target"]
        rows.append(row)
        print(
            f"scenario {number}: GRU source {row['gru_source']:.4f}, target {row['gru_target']:.4f}, "
            f"oracle target {row['oracle_target']:.4f} | target/source {row['gap']:.2f} (want >= {WANT[number]}), "
            f"oracle/GRU on target {row['oracle_over_gru_target']:.2f} (want < 1)",
            flush=True,
        )
    print(f"preset {preset.name}, seed {a.seed}, {time.perf_counter() - t0:.0f} s")
    for r in rows:
        ok = r["gap"] >= WANT[r["scenario"]] and r["oracle_over_gru_target"] < 0.9
        print(f"ratio scenario {r['scenario']}: target/source {r['gap']:.2f}, oracle/source-only {r['oracle_over_gru_target']:.2f} {'ok' if ok else 'SHORT'}")
    if a.json:
        a.json.write_text(json.dumps({"preset": preset.name, "seed": a.seed, "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
