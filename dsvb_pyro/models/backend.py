"""Which recursion a DSVB step runs, decided in one place: the backend.

* ``compiled`` (the default): the fused autograd Functions of fused.py, whose step loops are compiled
  from C++ (native.py, fused_loops.cpp) where a compiler is found, else run in Python;
* ``python``: the same fused Functions with their Python loops (nothing is built);
* ``plain``: the plain autograd recursion of ``VRNN.step`` and ``nn.GRU``.

All three compute one function: tests/test_model.py holds the fused Functions, on both loops, to the
plain recursion (values and every gradient). ``DSVB_BACKEND`` in the environment chooses the backend;
on a device other than the CPU the plain recursion runs (the fused loops are CPU code). The end-to-end
gain of the fused path is measured in docs/benchmarks.md ("The compiled step loops").
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch

from ..config import ConfigError

BACKEND_ENV = "DSVB_BACKEND"
BACKENDS = ("compiled", "python", "plain")


@dataclass(frozen=True)
class Backend:
    """A backend of :data:`BACKENDS`."""

    name: str

    @property
    def fused(self) -> bool:
        """Whether the fused Functions run (else the plain recursion)."""
        return self.name != "plain"

    @property
    def compiled(self) -> bool:
        """Whether their step loops are to be compiled (else they run in Python)."""
        return self.name == "compiled"


def current_backend(device: torch.device | str | None = None) -> Backend:
    """The backend ``DSVB_BACKEND`` names (``compiled`` where unset); ``plain`` on a device that is not the CPU."""
    name = os.environ.get(BACKEND_ENV, "").strip().lower() or "compiled"
    if name not in BACKENDS:
        raise ConfigError(f"{BACKEND_ENV}={name!r}: choose one of {', '.join(BACKENDS)}")
    if device is not None and torch.device(device).type != "cpu":
        return Backend("plain")
    return Backend(name)
