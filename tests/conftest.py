import os
from pathlib import Path

import pytest
import torch

# Only the tests of the compiled step loops build them (they set DSVB_BACKEND=compiled): every other test, and
# every command a test starts in a process of its own, runs the same loops in Python.
os.environ.setdefault("DSVB_BACKEND", "python")
# Tiny test networks: one thread is many times faster than two on a 2-core box (the commands read it too).
os.environ.setdefault("OMP_NUM_THREADS", "1")


@pytest.fixture(autouse=True, scope="session")
def _one_thread():
    # Tiny test networks: one intra-op thread is many times faster than two on a 2-core box.
    torch.set_num_threads(1)
    yield


@pytest.fixture(scope="session")
def smoke_run(tmp_path_factory) -> Path:
    """The run folder of `python -m dsvb_pyro.fit --preset smoke --method dsvb gru` (DSVB-GRU and the GRU) on
    small simulated data (600 + 200 samples), trained once per test session for the tests that read a finished run."""
    from dsvb_pyro import fit

    base = tmp_path_factory.mktemp("smoke_run")
    cwd = os.getcwd()
    os.chdir(base)  # the fit command writes the simulated data under ./data/psf_sim_600_200
    try:
        rc = fit.main(["--preset", "smoke", "--method", "dsvb", "gru", "--out", str(base / "run"), "--no-progress"])
    finally:
        os.chdir(cwd)
    assert rc == 0
    return base / "run"


@pytest.fixture(scope="session")
def smoke_data_dir(smoke_run) -> Path:
    """The simulated data folder `smoke_run` trained on."""
    return smoke_run.parent / "data" / "psf_sim_600_200"


@pytest.fixture(scope="session")
def smoke_grid(tmp_path_factory) -> dict:
    """`python -m dsvb_pyro.experiment` on the smoke preset (scenario 1, gru and dsvb-gru, seed 0), run once per
    test session: its paths, its argv and its exit code (the grid's tests and the benchmarks' read it)."""
    from dsvb_pyro import experiment
    from dsvb_pyro.data.simulator import ensure_simulated

    root = tmp_path_factory.mktemp("experiment")
    data = root / "data"
    ensure_simulated(data, train_len=600, test_len=200, progress=False)
    paths = {
        "root": root,
        "data": data,
        "csv": root / "results" / "runs.csv",
        "out": root / "runs",
        "fig": root / "figures",
    }
    argv = [
        "--scenarios",
        "1",
        "--methods",
        "gru",
        "dsvb-gru",
        "--seeds",
        "0",
        "--preset",
        "smoke",
        "--scaling",
        "paper",  # the paper's Table I setting, whose figures the grid draws
        "--workers",
        "1",
        "--csv",
        str(paths["csv"]),
        "--out",
        str(paths["out"]),
        "--figures",
        str(paths["fig"]),
        "--data",
        str(data),
        "--no-progress",
        "--tsne-points",
        "60",
    ]
    paths["argv"] = argv
    paths["rc"] = experiment.main(argv)
    return paths


@pytest.fixture(scope="session")
def toy_arm_table(tmp_path_factory):
    """The arm-like toy table (``data.toy_arm``, 600 samples per trial, seed 0) read with its column mapping."""
    from dsvb_pyro import read_table
    from dsvb_pyro.data.toy_arm import columns_toml, toy_arm_frame

    d = tmp_path_factory.mktemp("arm")
    toy_arm_frame(n_samples=600, seed=0).to_csv(d / "arm.csv", index=False)
    (d / "arm.toml").write_text(columns_toml())
    return read_table(d / "arm.csv", d / "arm.toml")


@pytest.fixture(scope="session")
def hostile_files(tmp_path_factory) -> dict:
    """What the hostile-input tables act on (tests/hostile.py): tiny simulated data, a finished DSVB+ and GRU run
    on a tidy table, a bag, and HDF5 logs made on demand; built once per test session for every table."""
    from hostile import add_log_files, build_context

    return add_log_files(build_context(tmp_path_factory.mktemp("hostile")))
