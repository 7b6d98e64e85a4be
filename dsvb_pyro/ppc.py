"""The posterior predictive check of a trained DSVB run: ``python -m dsvb_pyro.ppc --model DIR --out DIR``.

:func:`run_ppc` draws the posterior and prior predictive on test windows, saves
them as an ArviZ netCDF (``ppc.nc``), and writes the PPC summary, the calibration
table of the state posterior (with its baselines) and the recalibration factors,
as CSV and markdown, and the figures. The parts live in :mod:`dsvb_pyro.evaluation`
(sampling, scores, calibration, ArviZ export) and :mod:`dsvb_pyro.plots`.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from .cli.exits import EPILOG, Parser, guarded, int_range, positive_int, seed_type
from .cli.options import add_trust_option, device_arg
from .cli.requests import request_from
from .workflows import ppc as workflow
from .workflows.ppc import run_ppc  # noqa: F401  (the notebooks' entry)

EXAMPLE = (
    """examples (docs/ppc.md):
  dsvb fit --method dsvb+ gru --out runs/finger      # a run to check: DSVB+ and a GRU beside it
  dsvb ppc --model runs/finger --out runs/finger/ppc --samples 50 --windows 4

"""
    + EPILOG
)


def build_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="python -m dsvb_pyro.ppc",
        description="Posterior predictive checks and calibration of a trained DSVB model.",
        epilog=EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--model",
        "--checkpoint",
        dest="model",
        type=Path,
        required=True,
        help="a run folder of `python -m dsvb_pyro.fit` or one of its DSVB model folders (--checkpoint: the same)",
    )
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument(
        "--data",
        type=Path,
        help="data set (default: the one the model was trained on; simulated PSF data are re-simulated if absent)",
    )
    p.add_argument("--samples", type=int_range(2), default=100, help="posterior / predictive draws, >= 2 (default 100)")
    p.add_argument(
        "--windows", type=positive_int, default=8, help="test windows per configuration in the netCDF (default 8)"
    )
    p.add_argument(
        "--stride", type=positive_int, help="stride of the calibration test windows (default: the preset's eval_stride)"
    )
    p.add_argument("--whole", action="store_true", help="calibrate on whole test sequences instead of stitched windows")
    p.add_argument("--seed", type=seed_type, default=0, help="seed of the draws (default 0)")
    p.add_argument(
        "--device",
        type=device_arg,
        default="auto",
        help="torch device of the draws: auto (CUDA when torch sees it, else cpu; default), cpu, cuda or cuda:N",
    )
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--overwrite", action="store_true", help="replace the files ppc writes where --out holds them")
    add_trust_option(p)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if "OMP_NUM_THREADS" not in os.environ:
        import torch

        torch.set_num_threads(1)  # small recurrent steps: one thread is faster than two on a busy 2-core CPU
    return guarded(lambda: _main(args))


def _main(args) -> int:
    res = workflow.run(request_from(args, workflow.PPCRequest))
    cal = res["calibration"]
    pd_opts = {"float_format": lambda v: f"{v:.3f}"}
    print(f"posterior predictive checks ({args.samples} draws) of {res['paths']['netcdf'].parent}:")
    print(res["summary"].to_string(index=False, **pd_opts))
    print()
    print(
        f"calibration on the Test split (recalibration fitted on {cal.recalibration.fitted_on_}; factors "
        f"{json.dumps({k: round(v, 3) for k, v in cal.recalibration.factors_.items()})})"
    )
    print(
        "diagnostic (Test labels, not applied): std factor that would give 90% coverage: "
        + "; ".join(f"{d} {json.dumps({k: round(v, 2) for k, v in f.items()})}" for d, f in cal.factor_needed.items())
    )
    cols = ["method", "domain", "group", "unit", "cover50", "cover90", "cover95", "crps", "nll", "rmse", "uncertainty"]
    print(cal.table[cols].to_string(index=False, na_rep="n/a", **pd_opts))
    print()
    for k, v in res["paths"].items():
        print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
