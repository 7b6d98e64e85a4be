"""`python -m dsvb_pyro.export` (`dsvb export`): a saved DSVB model as a one-step estimator for the robot.

    dsvb export --model runs/arm/dsvb+-gru --format onnx --out step.onnx

The file computes (raw measurements [B, n_y], filter state [B, S]) -> (state mean [B, n_x], state std
[B, n_x], new filter state), in physical units with the scalers inside; a new sequence starts from a
state of zeros. Names, units and the sampling interval travel in the file (TorchScript: the extra file
dsvb_pyro.json; ONNX: the metadata entry dsvb_pyro.json). ONNX needs pip install 'dsvb_pyro[deploy]'.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import __version__
from .cli.exits import EPILOG, Parser, guarded
from .cli.options import add_carry_option
from .cli.requests import request_from
from .workflows import export as workflow

EXAMPLE = (
    """example (docs/walkthrough.md):
  dsvb export --model runs/arm --format torchscript --out step.pt
  python -c "import json, torch; f = {'dsvb_pyro.json': ''}; m = torch.jit.load('step.pt', _extra_files=f); \\
      S = json.loads(f['dsvb_pyro.json'])['state_size']; \
      print(m(torch.zeros(1, 3), torch.zeros(1, S), torch.ones(1, 2), torch.full((1, 2), float('nan'))))"

"""
    + EPILOG
)


def build_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="python -m dsvb_pyro.export",
        description=__doc__.split("\n\n")[0].split(": ", 1)[1],
        epilog=EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--model", type=Path, required=True, metavar="RUN", help="a model folder, or a run folder holding one model"
    )
    p.add_argument("--format", choices=workflow.FORMATS, default="torchscript", help="torchscript (default) or onnx")
    p.add_argument("--out", type=Path, required=True, help="the file to write (step.pt, step.onnx)")
    p.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    add_carry_option(p, workflow.CARRY_HALF_LIFE)
    p.add_argument("--version", action="version", version=f"dsvb_pyro {__version__}")
    return p


def run(args) -> None:
    r = workflow.run(request_from(args, workflow.ExportRequest))
    m = r.metadata
    print(f"model: {r.model} ({r.label})")
    print(
        f"exported: {r.out} ({r.format}): (y [B, {len(m['measurements'])}], state [B, {m['state_size']}], "
        f"scale [B, {len(m['states'])}], observed [B, {len(m['states'])}]) -> (mean [B, {len(m['states'])}], "
        f"std [B, {len(m['states'])}], new_state [B, {m['state_size']}], valid [B])"
    )
    print(f"inputs: {', '.join(f'{n} [{u}]' if u else n for n, u in zip(m['measurements'], m['measurement_units']))}")


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return guarded(lambda: run(args))


if __name__ == "__main__":
    sys.exit(main())
