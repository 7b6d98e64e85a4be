"""Where there is little to transfer: DSVB+ against the GRU on an arm-like table with a small domain gap.

    python benchmarks/small_gap.py --csv docs/results/small_gap_runs.csv
        [--payload 0.1] [--seeds 0 1 2 3 4] [--threads 2] [--preset fast] [--methods gru oracle-gru dsvb+]

The table is the synthetic arm of `dsvb_pyro.data.toy_arm` with its six trials of 1200 samples (data
seed 0, the trials of docs/examples/arm.csv), the loaded trials' payload scaled by `--payload` (1: the
table of docs/examples/arm.csv; 0.1: 2.5 % less bending, a slightly slower response). Source: the free
trials; target: the loaded ones; windows of 8 s at a stride of 1 s. For each seed it trains the GRU,
the oracle GRU (trained on the target's labels too) and DSVB+ (alpha 100), one after the other on the
same windows, and appends each run as a row to `--csv`; a run whose row is there already is not run
again, so an interrupted grid continues where it stopped. From all the rows of the payload it prints

    oracle gap: gru target / oracle target X.XX (X.XX-X.XX over N seeds): the share of the GRU's target
        error that target labels remove; under 1.10, a small gap
    dsvb+/gru source R [lo, hi], target R [lo, hi]: paired by seed, 95 % interval of a paired t on the
        log ratios
    domain gap probe (balanced accuracy, Estimator.domain_gap): each method's mean over the seeds
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from paired_seeds import read_rows, train_missing  # noqa: E402
from time_to_model import ARM, DSVB_PLUS, _cpu, prepare_run  # noqa: E402

METHODS = {"gru": ("gru", {}), "oracle-gru": ("oracle-gru", {}), "dsvb+": DSVB_PLUS}
FIELDS = ["payload", "method", "seed", "source", "target", "unit", "domain_gap", "wall", "threads", "preset", "date"]


def summary(rows: list[dict], payload: float) -> list[str]:
    """The oracle gap, DSVB+'s paired ratios to the GRU and each method's probe accuracy, from the rows."""
    from dsvb_pyro.experiments.intervals import paired_ratio

    by = {}
    for r in rows:
        if float(r["payload"]) == payload:
            by.setdefault(r["method"], {})[int(r["seed"])] = r
    lines = []
    gru, oracle, plus = by.get("gru", {}), by.get("oracle-gru", {}), by.get("dsvb+", {})
    both = sorted(set(gru) & set(oracle))
    if both:
        gaps = [float(gru[s]["target"]) / float(oracle[s]["target"]) for s in both]
        lines.append(
            f"oracle gap: gru target / oracle target {sum(gaps) / len(gaps):.2f} ({min(gaps):.2f}-{max(gaps):.2f} "
            f"over {len(both)} seeds)"
        )
    if gru and plus:
        parts = []
        for domain in ("source", "target"):
            r = paired_ratio(
                {s: float(v[domain]) for s, v in plus.items()}, {s: float(v[domain]) for s, v in gru.items()}
            )
            parts.append(f"{domain} {r.text()} ({r.verdict}, {r.n} seeds)")
        lines.append("dsvb+/gru " + ", ".join(parts))
    probes = {
        m: [float(v["domain_gap"]) for v in runs.values() if v.get("domain_gap") not in (None, "")]
        for m, runs in by.items()
    }
    if any(probes.values()):
        lines.append(
            "domain gap probe (balanced accuracy): "
            + ", ".join(f"{m} {sum(p) / len(p):.2f}" for m, p in probes.items() if p)
        )
    return lines


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--payload", type=float, default=0.1)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    p.add_argument("--methods", nargs="+", choices=list(METHODS), default=list(METHODS))
    p.add_argument("--preset", default="fast")
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--csv", type=Path, help="append every run as a row here; runs with a row are skipped")
    a = p.parse_args(argv)
    if a.threads:
        torch.set_num_threads(a.threads)
    from dsvb_pyro.data.toy_arm import toy_arm_frame
    from dsvb_pyro.models.native import native_loops

    native_loops()  # built (announced) or loaded before any timing
    rows = read_rows(a.csv)
    with tempfile.TemporaryDirectory() as tmp:
        table = Path(tmp) / "arm.csv"
        toy_arm_frame(n_samples=1200, seed=0, payload=a.payload).to_csv(table, index=False)
        run = argparse.Namespace(
            **{**ARM, "data": table}, scenario=None, preset=a.preset, set=[], device=a.device, seed=0
        )
        prep, where = prepare_run(run)
        print(
            f"machine: {_cpu()}, {os.cpu_count()} cores, torch {torch.__version__}, threads {torch.get_num_threads()}; "
            f"data: the toy arm at payload {a.payload:g}, {prep.windows.n_source} source and {prep.windows.n_target} "
            f"target windows; preset {a.preset}",
            flush=True,
        )
        tag = {"payload": a.payload, "preset": a.preset}
        train_missing(prep, METHODS, a.methods, a.seeds, tag, rows, a.csv, FIELDS, a.device)
    for line in summary(rows, a.payload):
        print(line)


if __name__ == "__main__":
    sys.exit(main())
