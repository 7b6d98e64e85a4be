"""The shipped real recordings (docs/examples/hsa: an HSA soft robot, MIT licence) load as their README
says and train end to end through the fit command, on the day split of that README."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from dsvb_pyro.data.columns import ColumnMapping
from dsvb_pyro.data.io import load_dataset

HSA = Path(__file__).resolve().parents[1] / "docs" / "examples" / "hsa"
DAY1 = ["elongation_180", "bending_a", "bending_180"]
DAY2 = ["elongation_210", "twisting_180", "lemniscate_210"]


def test_the_table_is_what_its_readme_says():
    ds = load_dataset(HSA / "hsa.parquet", ColumnMapping.from_toml(HSA / "hsa.toml"))
    assert set(ds.configurations) == set(DAY1 + DAY2)
    assert ds.n_y == 8 and ds.state_names == ("platform_x", "platform_y", "platform_z")
    assert (HSA / "LICENSE").read_text().startswith("MIT License")
    assert "Stölzle" in (HSA / "README.md").read_text()  # the citation its licence and authors ask for
    # motor 3 reads about one turn higher on day 2 (the README's sensor shift between sessions)
    angle = ds.measurement_names.index("motor3_angle")
    day_mean = lambda names: np.mean([ds.get(c, "Train").y[:, angle].mean() for c in names])  # noqa: E731
    assert 4.0 < day_mean(DAY2) - day_mean(DAY1) < 8.0


def test_fit_trains_and_scores_the_day_split(tmp_path):
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "dsvb_pyro.fit",
            "--data",
            str(HSA / "hsa.parquet"),
            "--columns",
            str(HSA / "hsa.toml"),
            "--source",
            *DAY1,
            "--target",
            *DAY2,
            "--preset",
            "smoke",
            "--method",
            "gru",
            "dsvb+",
            "--out",
            "run",
            "--no-progress",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    results = json.loads((tmp_path / "run" / "metrics.json").read_text())["results"]
    for label in ("gru", "dsvb+-gru"):
        for domain in ("source", "target"):
            rmse = results[label][domain]["rmse_all_phys"]
            # millimetres: finite, and below the platform's travel (tens of mm) even for a two-epoch model
            assert 0 < rmse < 100, (label, domain, rmse)
    assert "all (mm)" in r.stdout


def test_describe_names_the_turn_motor_3_is_off_by_on_day_2():
    """Of the eight measurements, only motor 3's angle moved as a whole between the days: by about one turn."""
    from dsvb_pyro.data.scenarios import custom_scenario
    from dsvb_pyro.data.summary import shifted_measurements

    ds = load_dataset(HSA / "hsa.parquet", ColumnMapping.from_toml(HSA / "hsa.toml"))
    shifts = shifted_measurements(ds, custom_scenario(tuple(DAY1), tuple(DAY2)))
    assert [(s["name"], s["turns"]) for s in shifts] == [("motor3_angle", 1)]
    assert 6.0 < shifts[0]["offset"] < 7.5
