"""The model to deploy: chosen on held-out labelled target seconds, and used by the commands given the run."""

import json

import numpy as np
import pytest

from dsvb_pyro import fit, predict
from dsvb_pyro.data.toy_arm import LOADED
from dsvb_pyro.estimator import Prediction
from dsvb_pyro.evaluation.deploy import FILE, choose_deploy, deploy_lines
from dsvb_pyro.evaluation.model_folders import find_model


@pytest.fixture(scope="module")
def arm(toy_arm_table):
    return toy_arm_table


class _Off:
    """A stand-in model whose estimates miss the truth by N(0, sd^2)."""

    state_groups = {"tip": (0, 1)}
    state_units = ("cm", "cm")

    def __init__(self, data, sd, seed):
        self.data, self.sd, self.rng = data, sd, np.random.default_rng(seed)

    def predict(self, y, full=True):
        rec = next(r for r in self.data.recordings.values() if r.y is y)
        return Prediction(np.nan_to_num(rec.x) + self.sd * self.rng.standard_normal(rec.x.shape), None)


def test_the_choice_is_the_model_with_the_lower_error_and_its_interval_says_so(arm):
    spans = {cfg: [(0.0, 30.0)] for cfg in LOADED}
    models = {"good": _Off(arm, 1.0, 0), "bad": _Off(arm, 1.5, 1)}
    choice = choose_deploy(models, arm, spans)
    assert choice["method"] == "good" and choice["runner_up"] == "bad"
    r, lo, hi = choice["rmse"]["good"]["tip"]
    assert lo < 1.0 < hi and r == pytest.approx(1.0, rel=0.1)
    ratio, lo, hi = choice["ratio_to_runner_up"]
    assert ratio == pytest.approx(1 / 1.5, rel=0.1) and hi < 1
    assert choice["blocks"] == 30 * len(LOADED)
    assert "better than it" in deploy_lines(choice)[0]
    # two models alike: level, whichever is first
    alike = choose_deploy({"a": _Off(arm, 1.0, 2), "b": _Off(arm, 1.0, 3)}, arm, spans)
    assert alike["ratio_to_runner_up"][1] < 1 < alike["ratio_to_runner_up"][2]
    assert "level with" in deploy_lines(alike)[0]


def test_fit_chooses_on_held_out_seconds_and_predict_uses_the_choice(smoke_data_dir, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    argv = ["--preset", "smoke", "--data", str(smoke_data_dir), "--method", "gru", "gru-ft", "--epochs", "2"]
    assert fit.main([*argv, "--target-labels", "30", "--set", "calibration_s=10", "--out", "run", "--no-progress"]) == 0
    out = capsys.readouterr().out
    choice = json.loads((tmp_path / "run" / FILE).read_text())
    assert f"deploy: {choice['method']}, the lowest error on" in out
    assert set(choice["rmse"]) == {"gru", "gru-ft"} and choice["method"] in choice["rmse"]
    assert find_model(tmp_path / "run", note=lambda line: None) == tmp_path / "run" / choice["method"]
    assert predict.main(["--model", "run", "--data", str(smoke_data_dir), "--out", "states.csv"]) == 0
    captured = capsys.readouterr()
    assert f"using {choice['method']}, the run's choice to deploy" in captured.err
    assert f"({choice['method']})" in captured.out
    # without target labels there is nothing to choose on, and fit says what its lines cannot tell
    zero_shot = ["--preset", "smoke", "--data", str(smoke_data_dir), "--method", "gru", "dann", "--epochs", "1"]
    assert fit.main([*zero_shot, "--out", "zero", "--no-progress"]) == 0
    assert "nothing here measures which model is better on the target" in capsys.readouterr().out
    assert not (tmp_path / "zero" / FILE).exists()
