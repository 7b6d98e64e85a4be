"""The notebooks run end to end on the smoke preset (small simulated data in a temp dir), so they cannot rot."""

import os
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
ORDER = (
    "01_simulated_finger.ipynb",
    "02_fit_dsvb.ipynb",
    "03_posterior_predictive_checks.ipynb",
    "04_walkthrough.ipynb",
)


@pytest.fixture(scope="module")
def notebook_env(tmp_path_factory):
    work = tmp_path_factory.mktemp("notebooks")
    old = {k: os.environ.get(k) for k in ("DSVB_NOTEBOOK_PRESET", "DSVB_NOTEBOOK_DIR", "OMP_NUM_THREADS", "MPLBACKEND")}
    os.environ.update(DSVB_NOTEBOOK_PRESET="smoke", DSVB_NOTEBOOK_DIR=str(work), OMP_NUM_THREADS="1", MPLBACKEND="Agg")
    yield work
    for k, v in old.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


def test_notebooks_are_committed_with_the_outputs_of_a_run():
    """A reader on the web sees what a run gives: every notebook holds figures, no error, and every
    code cell ran, in order (python benchmarks/execute_notebooks.py stores them)."""
    for name in ORDER:
        nb = nbformat.read(NOTEBOOKS / name, as_version=4)
        code = [c for c in nb.cells if c.cell_type == "code"]
        outputs = [o for c in code for o in c.get("outputs", [])]
        assert [c.get("execution_count") for c in code] == list(range(1, len(code) + 1)), (
            f"{name}: not run top to bottom"
        )
        assert not [o for o in outputs if o.get("output_type") == "error"], f"{name}: stored with an error"
        assert any("image/png" in o.get("data", {}) for o in outputs), f"{name}: no figure in the stored outputs"


@pytest.mark.parametrize("name", ORDER)  # in order: 03 reuses the models 02 saved
def test_notebook_runs_on_smoke_preset(name, notebook_env):
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    # nbclient's per-cell timeout guards against a hang; a wall-clock limit would be flaky on a shared machine.
    nbclient.NotebookClient(
        nb, timeout=120, kernel_name="python3", resources={"metadata": {"path": str(NOTEBOOKS)}}
    ).execute()
    errors = [
        o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if o.get("output_type") == "error"
    ]
    assert not errors
