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


def test_fit_wraps_motor_3_and_every_reader_of_the_model_wraps_it_too(tmp_path, capsys):
    """`fit --set wrap=motor3_angle`: the model reads day 2's angle, a turn further, as the angle a turn back,
    in `predict` and in the exported step alike; the wrap is stored in the model file and said by `fit`."""
    import pandas as pd
    import torch

    from dsvb_pyro import StateEstimator, export, fit
    from dsvb_pyro.estimator import Estimator

    out = tmp_path / "run"
    args = ["--data", HSA / "hsa.parquet", "--columns", HSA / "hsa.toml", "--source", *DAY1, "--target", *DAY2]
    argv = [*map(str, args), "--preset", "smoke", "--method", "dsvb+", "--set", "wrap=motor3_angle", "--out", str(out)]
    assert fit.main([*argv, "--no-progress"]) == 0
    said = capsys.readouterr().out
    assert "wrap: motor3_angle to within 3.142 rad of" in said
    assert "moves 0% of the source's values and 100% of the target's by whole turns" in said
    table = pd.read_parquet(HSA / "hsa.parquet")
    day2 = table[table["configuration"] == "lemniscate_210"].head(300).reset_index(drop=True)
    back = day2.assign(motor3_angle=day2["motor3_angle"] - 2 * np.pi)
    est = Estimator.load(out / "dsvb+-gru")
    columns = ["platform_x_mean", "platform_x_std", "platform_z_mean"]
    np.testing.assert_allclose(
        est.predict_table(day2)[columns].to_numpy(), est.predict_table(back)[columns].to_numpy(), atol=1e-5
    )
    step_file = tmp_path / "step.pt"
    assert export.main(["--model", str(out), "--format", "torchscript", "--out", str(step_file)]) == 0
    files = {"dsvb_pyro.json": ""}
    step = torch.jit.load(str(step_file), _extra_files=files)
    meta = json.loads(files["dsvb_pyro.json"])
    assert list(meta["wrap"]) == ["motor3_angle"] and meta["wrap"]["motor3_angle"]["period"] > 6.28
    stream = StateEstimator(out / "dsvb+-gru")
    state, worst = torch.zeros(1, meta["state_size"]), 0.0
    ones, unseen = torch.ones(1, 3), torch.full((1, 3), float("nan"))
    for y in day2[meta["measurements"]].to_numpy():
        mean, _, state, _ = step(torch.as_tensor(y[None], dtype=torch.float32), state, ones, unseen)
        worst = max(worst, float(np.abs(mean.detach().numpy()[0] - stream.step(y)[0]).max()))
    assert worst < 1e-4, worst
