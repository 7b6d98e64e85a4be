"""A smoke-preset run (DSVB-GRU and GRU) trained once per test session, shared by test_ppc, test_streaming,
test_notebooks."""

from __future__ import annotations

import os
from pathlib import Path

_CACHE: dict = {}


def smoke_run(tmp_path_factory) -> Path:
    """Run folder of `python -m dsvb_pyro.fit --preset smoke` on small simulated data (600 + 200 samples)."""
    if "run" not in _CACHE:
        from dsvb_pyro import fit

        base = tmp_path_factory.mktemp("smoke_run")
        cwd = os.getcwd()
        os.chdir(base)  # the fit CLI writes the simulated data under ./data/psf_sim_600_200
        try:
            rc = fit.main(["--preset", "smoke", "--out", str(base / "run"), "--no-progress"])
        finally:
            os.chdir(cwd)
        assert rc == 0
        _CACHE["run"] = base / "run"
        _CACHE["data"] = base / "data" / "psf_sim_600_200"
    return _CACHE["run"]


def smoke_data(tmp_path_factory) -> Path:
    smoke_run(tmp_path_factory)
    return _CACHE["data"]
