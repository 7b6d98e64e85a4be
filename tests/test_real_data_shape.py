"""Defaults that are right on data shaped like a real recording, not only on the simulated finger.

The table is the synthetic arm of `dsvb_pyro.data.toy_arm` (about 12 Hz, three pressures ->
tip position in cm, six trials; the first source trial drives one pair of chambers and spans a
part of the workspace only), written as a tidy CSV and run through the fit CLI as a new user would.
"""

import json
import subprocess
import sys

import pandas as pd
import pytest
from _plain_gru import plain_gru_rmse
from fresh_env import new_user_env

from dsvb_pyro.data.columns import ColumnMapping
from dsvb_pyro.data.toy_arm import COLUMNS, FREE, LOADED, columns_toml, toy_arm_frame

EPOCHS, WINDOW, STRIDE = 40, 24, 2  # the same for the package's GRU and the plain one


@pytest.fixture(scope="module")
def arm(tmp_path_factory):
    d = tmp_path_factory.mktemp("arm")
    toy_arm_frame(n_samples=600, seed=0).to_csv(d / "arm.csv", index=False)
    (d / "arm.toml").write_text(columns_toml())
    return d


def fit(d, out, *extra):
    args = [
        "--data",
        "arm.csv",
        "--columns",
        "arm.toml",
        "--source",
        *FREE,
        "--target",
        *LOADED,
        "--preset",
        "fast",
        "--epochs",
        str(EPOCHS),
        "--window",
        str(WINDOW),
        "--stride",
        str(STRIDE),
        "--seed",
        "0",
        "--out",
        out,
        "--no-progress",
        *extra,
    ]
    r = subprocess.run(
        [sys.executable, "-m", "dsvb_pyro.fit", *args],
        cwd=d,
        capture_output=True,
        text=True,
        timeout=600,
        env=new_user_env(d),
    )
    assert r.returncode == 0, r.stderr
    return r, json.loads((d / out / "metrics.json").read_text())["results"]


@pytest.fixture(scope="module")
def default_run(arm):
    return fit(arm, "default", "--method", "gru", "oracle")


def test_the_toml_says_what_the_module_says():
    import tomllib

    assert ColumnMapping.from_dict(tomllib.loads(columns_toml())) == COLUMNS


def test_default_gru_matches_a_plain_torch_gru_and_the_oracle_is_no_worse(arm, default_run):
    r, results = default_run
    plain = plain_gru_rmse(
        pd.read_csv(arm / "arm.csv"),
        "trial",
        COLUMNS.measurements,
        COLUMNS.states,
        FREE,
        LOADED,
        epochs=EPOCHS,
        window=WINDOW,
        stride=STRIDE,
        seed=0,
    )
    for domain in ("source", "target"):
        ours = results["gru"][domain]["rmse_tip_phys"]
        assert ours <= 1.15 * plain[domain], (domain, ours, plain[domain])
    assert results["oracle-gru"]["target"]["rmse_tip_phys"] <= results["gru"]["target"]["rmse_tip_phys"]
    assert "clipped" not in r.stderr
    assert "standardised (mean 0, std 1) on all source Train data" in r.stdout
    # units first: the physical column precedes the scaled ones
    header = next(line for line in r.stdout.splitlines() if line.strip().startswith("method"))
    assert header.index("tip (cm)") < header.index("(scaled)")


def test_paper_scaling_warns_about_clipping_and_costs_accuracy(arm, default_run):
    r, results = fit(arm, "paper", "--method", "gru", "--scaling", "paper")
    assert "clipped to it" in r.stderr
    line = next(ln for ln in r.stderr.splitlines() if ln.startswith("warning: target Test: states"))
    assert "tip_x" in line and "tip_y" in line and "%" in line
    assert "min-max on free_12 Train, clipped to [0, 1] (--scaling paper)" in r.stdout
    # the first trial spans part of the workspace: clipped labels cost far more than seed noise
    assert results["gru"]["source"]["rmse_tip_phys"] > 3 * default_run[1]["gru"]["source"]["rmse_tip_phys"]


def test_the_worked_example_table_is_the_generator_output():
    """docs/data.md's worked example reads docs/examples/arm.csv: it must be what the generator makes."""
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "docs" / "examples" / "arm.csv"
    pd.testing.assert_frame_equal(pd.read_csv(path), toy_arm_frame(n_samples=1200, seed=0), check_dtype=False)
