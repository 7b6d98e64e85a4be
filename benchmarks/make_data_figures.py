"""Regenerate the simulator figures of docs/data.md.

    python benchmarks/make_data_figures.py [--out docs/figures] [--seed 0] [--seconds 60]

The first ``--seconds`` of every recording do not depend on the recording length
(the random streams and the integration are causal), so the stretches shown are
the first minute of the default data set (seed 0).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

from dsvb_pyro import plots  # noqa: E402
from dsvb_pyro.data.simulator import simulate_psf  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("docs/figures"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--seconds", type=float, default=60.0)
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    n = int(round(args.seconds * 10)) + 1
    ds = simulate_psf(seed=args.seed, train_len=n, test_len=10)
    written = []
    fig = plots.plot_configurations(ds, split="Train", seconds=args.seconds)
    written.append(args.out / "psf_configurations.png")
    fig.savefig(written[-1], dpi=110)
    fig = plots.plot_finger_shapes()
    written.append(args.out / "psf_finger_shapes.png")
    fig.savefig(written[-1], dpi=110)
    fig = plots.plot_hysteresis()
    written.append(args.out / "psf_hysteresis.png")
    fig.savefig(written[-1], dpi=110)
    for p in written:
        print(f"wrote {p}")
    print(f"{time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
