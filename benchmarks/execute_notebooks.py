"""Run the notebooks in order and store their outputs in place, so that a reader on the web sees the figures.

    python benchmarks/execute_notebooks.py [--preset fast] [--work runs/notebooks] [NOTEBOOK ...]

Each notebook runs in its own kernel from the notebooks/ folder, with the preset in
DSVB_NOTEBOOK_PRESET (notebook 03 reuses the models notebook 02 saved under --work; 04 makes its own small data).
The test suite runs the same notebooks on the smoke preset and checks that the
stored outputs hold figures and no error.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import nbclient
import nbformat

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
ORDER = (
    "01_simulated_finger.ipynb",
    "02_fit_dsvb.ipynb",
    "03_posterior_predictive_checks.ipynb",
    "04_walkthrough.ipynb",
)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="fast", help="DSVB_NOTEBOOK_PRESET (default fast)")
    p.add_argument(
        "--work", type=Path, default=Path("runs/notebooks"), help="data and models folder (default runs/notebooks)"
    )
    p.add_argument("--timeout", type=int, default=3600, help="per-cell timeout in seconds (default 3600)")
    p.add_argument("notebooks", nargs="*", metavar="NOTEBOOK", help=f"these only (default: all of {', '.join(ORDER)})")
    args = p.parse_args(argv)
    unknown = sorted(set(args.notebooks) - set(ORDER))
    if unknown:
        p.error(f"unknown notebook {unknown[0]!r}; choose from {', '.join(ORDER)}")
    os.environ.update(DSVB_NOTEBOOK_PRESET=args.preset, DSVB_NOTEBOOK_DIR=str(args.work.resolve()))
    os.environ.pop("MPLBACKEND", None)  # the kernel's inline backend is what stores the figures in the notebook
    for name in [n for n in ORDER if n in (args.notebooks or ORDER)]:
        path = NOTEBOOKS / name
        nb = nbformat.read(path, as_version=4)
        t0 = time.perf_counter()
        nbclient.NotebookClient(
            nb, timeout=args.timeout, kernel_name="python3", resources={"metadata": {"path": str(NOTEBOOKS)}}
        ).execute()
        nbformat.write(nb, path)
        print(f"{name}: {time.perf_counter() - t0:.0f} s, preset {args.preset}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
