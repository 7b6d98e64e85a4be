"""Intervals calibrated on labelled target seconds held out from training (``fit --set calibration_s``,
``adapt --calibration-seconds``)."""

import json

import numpy as np
import pandas as pd
import pytest

from dsvb_pyro import fit, predict
from dsvb_pyro.data.io import load_dataset
from dsvb_pyro.data.labelling import in_stretches, with_target_labels
from dsvb_pyro.data.scenarios import custom_scenario
from dsvb_pyro.data.schema import DataError
from dsvb_pyro.data.toy_arm import FREE, LOADED
from dsvb_pyro.estimator import Estimator, Prediction
from dsvb_pyro.evaluation.target_intervals import CONFORMAL, held_out_conformal


@pytest.fixture(scope="module")
def arm(toy_arm_table):
    return toy_arm_table


def test_the_held_out_seconds_are_the_last_of_the_labelled_ones_and_lose_their_labels(arm):
    sc = custom_scenario(FREE, LOADED)
    out = with_target_labels(arm, sc, 30.0, "first", held_out_s=10.0)
    meta = out.meta["target_labels"]
    for cfg in LOADED:
        rec, full = out.get(cfg, "Train"), arm.get(cfg, "Train")
        t = full.time - full.time[0]
        train_until = t[rec.mask.any(axis=1)].max()
        calibrate, choose = meta["calibration"][cfg], meta["choice"][cfg]
        first, last = min(a for a, _ in calibrate + choose), max(b for _, b in calibrate + choose)
        assert 19.0 < train_until < first <= 20.5 and 29.0 < last < 30.0
        assert not rec.mask[(t >= first) & (t <= last)].any()  # no held-out label reaches training
        assert np.isnan(rec.x[(t >= first) & (t <= last)]).all()
        # the two halves: alternate 1-s blocks, disjoint, together the whole held-out stretch
        assert len(calibrate) == len(choose) == 5 and choose[0][0] == first
        a, b = in_stretches(t, calibrate), in_stretches(t, choose)
        assert not (a & b).any() and ((a | b) == in_stretches(t, [(first, last)])).all()
    assert meta["calibration_s"] == 10.0
    with pytest.raises(DataError, match="held-out"):
        with_target_labels(arm, sc, 10.0, "first", held_out_s=10.0)


class _Noisy:
    """A stand-in model whose mean misses the truth by N(0, 2^2) and says std 1: the factor must be 2."""

    state_groups = {"tip": (0, 1)}

    def __init__(self, data):
        self.data, self.rng = data, np.random.default_rng(0)

    def predict(self, y, full=True):
        rec = next(r for r in self.data.recordings.values() if r.y is y)
        return Prediction(rec.x + 2.0 * self.rng.standard_normal(rec.x.shape), np.ones_like(rec.x))


def test_the_factor_is_what_makes_the_held_out_intervals_cover_90_percent(arm):
    held = {cfg: [(0.0, 40.0)] for cfg in LOADED}
    cal = held_out_conformal(_Noisy(arm), arm, held, level=0.9, block_s=2.0)
    recs = [arm.get(c, "Train") for c in LOADED]
    assert cal["method"] == CONFORMAL
    assert cal["labelled"]["tip"] == sum(2 * int((r.time - r.time[0] <= 40.0).sum()) for r in recs)
    assert cal["blocks"]["tip"] == 20 * len(LOADED)  # 40 s in 2-s blocks, per configuration
    assert cal["factors"]["tip"] == pytest.approx(2.0, rel=0.08)
    # the quantile at each kept level is the normal one of the errors' std (2), the level's own
    for level, z in (("0.5", 0.674), ("0.8", 1.282), ("0.9", 1.645)):
        assert cal["quantiles"]["tip"][level] == pytest.approx(2 * z, rel=0.1)
    with pytest.raises(DataError, match="too few"):
        held_out_conformal(_Noisy(arm), arm, {LOADED[0]: [(0.0, 3.0)]}, level=0.9, block_s=1.0)


def test_fit_calibrates_dsvb_and_predict_uses_it(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    argv = ["--preset", "smoke", "--method", "dsvb+-ft", "--target-labels", "30", "--no-progress"]
    assert fit.main([*argv, "--set", "calibration_s=10", "--out", "cal"]) == 0
    printed = capsys.readouterr().out
    assert "intervals set by blocked split conformal on the held-out labelled seconds" in printed
    assert "90 % intervals set by blocked split conformal" in printed and "target force" in printed
    model = tmp_path / "cal" / "dsvb+-gru-ft"
    est = Estimator.load(model)
    cal = est.meta["calibration"]
    assert set(cal["factors"]) == {"force", "markers"} and min(cal["labelled"].values()) > 0
    k = est.std_scale
    assert np.allclose(k[list(est.state_groups["force"])], cal["factors"]["force"])
    # predict's table: the model's std times the factor
    data = json.loads((tmp_path / "cal" / "config.json").read_text())["data"]
    assert predict.main(["--model", str(model), "--data", data, "--out", "states.csv"]) == 0
    table = pd.read_csv("states.csv")
    cfg = table["configuration"][0]
    raw = est.predict(load_dataset(data).get(cfg, "Train").y, full=True)
    first = table[(table["configuration"] == cfg) & (table["split"] == "Train")]
    name = est.state_names[0]
    assert np.allclose(first[f"{name}_std"].to_numpy()[:50], raw.scale[:50, 0] * k[0], rtol=1e-5)


def test_recorded_stretches_give_back_exactly_the_samples_they_were_made_of():
    from dsvb_pyro.data.labelling import in_stretches, stretches

    rng = np.random.default_rng(0)
    t = np.round(np.cumsum(np.r_[0.0, (1 / 12) * (1 + 0.02 * rng.uniform(-1, 1, 599))]), 4)  # 12 Hz, jittered
    for keep in ((t >= 20) & (t < 30), (t < 5) | ((t > 31.3) & (t < 40.7))):
        assert (in_stretches(t, stretches(keep, t)) == keep).all()
