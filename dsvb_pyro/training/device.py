"""Which torch device a command trains and predicts on: ``--device auto|cpu|cuda|cuda:N``.

``auto`` takes the first CUDA device when torch sees one, else the CPU. The fused
training loops are CPU kernels, so on a GPU the plain autograd recursions run
(the same math, tested equal). Results always come back to the CPU before numpy.
"""

from __future__ import annotations

import re

from ..data.schema import DataError

_SPEC = re.compile(r"^(auto|cpu|cuda(:\d+)?)$")


def device_arg(text: str) -> str:
    """argparse type: the spelling of a device, checked for form (availability is checked when it is used)."""
    import argparse

    if not _SPEC.match(str(text).strip()):
        raise argparse.ArgumentTypeError(f"{text!r}: expected auto, cpu, cuda or cuda:N")
    return str(text).strip()


def resolve_device(text="auto"):
    """The torch.device `text` (a spelling or a torch.device) names; a CUDA device that is not there is a
    one-line DataError."""
    import torch  # here, not at the top: the commands' option parsing (device_arg) needs no torch

    if isinstance(text, torch.device):
        text = str(text)
    text = str(text).strip()
    if not _SPEC.match(text):
        raise DataError(f"--device {text!r}: expected auto, cpu, cuda or cuda:N")
    if text == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(text)
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise DataError(
                f"--device {text}: torch sees no CUDA device here (torch {torch.__version__}); use --device cpu or auto"
            )
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise DataError(f"--device {text}: only {torch.cuda.device_count()} CUDA device(s) here")
    return device


def thread_plan(threads: int | None, workers: int = 1) -> tuple[int, str | None]:
    """(torch threads per worker, a warning or None): `threads`, else the cores divided among `workers`; the
    warning where OMP_NUM_THREADS (or `threads`) times the workers asks for more threads than there are cores."""
    import os

    cores = os.cpu_count() or 1
    n = threads or max(1, cores // max(workers, 1))
    env = os.environ.get("OMP_NUM_THREADS", "").strip()
    asked = int(env) if env.isdigit() and not threads else n
    if asked * workers > cores:
        source = f"OMP_NUM_THREADS={env}" if env.isdigit() and not threads else f"--threads {n}"
        return n, (
            f"{source} with {workers} worker{'s' if workers > 1 else ''} asks for {asked * workers} threads on "
            f"{cores} cores: the runs will slow each other down many times over; give --threads "
            f"{max(1, cores // max(workers, 1))}"
        )
    return (asked if env.isdigit() and not threads else n), None
