"""The domain-gap probe: it tells apart domains whose measurements differ, not domains that are alike,
and `fit` reports it for every model."""

import json

import numpy as np
import pytest

from dsvb_pyro import fit, read_table
from dsvb_pyro.config import get_preset, with_overrides
from dsvb_pyro.data.scenarios import custom_scenario
from dsvb_pyro.data.toy_arm import FREE, LOADED, columns_toml, toy_arm_frame
from dsvb_pyro.evaluation.domain_gap import balanced_accuracy, domain_gap, fit_probe
from dsvb_pyro.training.pipeline import prepare

WINDOW, STRIDE = 24, 4


def arm_gap(tmp_path, frame) -> float:
    """The probe's accuracy on the measurement windows themselves (the identity as the model's states)."""
    frame.to_csv(tmp_path / "arm.csv", index=False)
    (tmp_path / "arm.toml").write_text(columns_toml())
    data = read_table(tmp_path / "arm.csv", tmp_path / "arm.toml")
    scenario = custom_scenario(FREE, LOADED)
    prep = prepare(data, scenario, with_overrides(get_preset("smoke"), train={"seq_len": WINDOW, "stride": STRIDE}))
    return domain_gap(lambda y: y, prep.dataset, scenario, prep.scalers, WINDOW, STRIDE)["accuracy"]


def test_the_probe_tells_apart_a_shifted_sensor_and_not_trials_of_one_robot(tmp_path):
    alike = toy_arm_frame(n_samples=600, seed=0, payload=0.0)  # target trials: the same arm, other commands
    assert arm_gap(tmp_path, alike) < 0.7
    shifted = alike.copy()
    # an offset of every pressure sensor on the target configurations
    shifted.loc[shifted["trial"].isin(LOADED), ["p1", "p2", "p3"]] += 15.0
    assert arm_gap(tmp_path, shifted) > 0.95


def test_balanced_accuracy_weighs_each_domain_equally():
    is_source = np.array([True] * 9 + [False])
    always_source = np.ones(10)
    assert balanced_accuracy(always_source, is_source) == 0.5
    f = np.concatenate([np.zeros((9, 1)), np.ones((1, 1))]) + np.random.default_rng(0).normal(0, 0.01, (10, 1))
    assert balanced_accuracy(fit_probe(f, is_source)(f), is_source) == 1.0


def test_the_payload_scales_the_loaded_trials_difference():
    with pytest.raises(ValueError, match="payload"):
        toy_arm_frame(n_samples=200, payload=-1.0)
    loaded = {w: toy_arm_frame(trials=("load_12",), n_samples=200, seed=3, payload=w) for w in (0.0, 0.1, 1.0)}
    # the same commands for every payload: the tip bends less the heavier the payload
    reach = {w: np.hypot(f["tip_x"], f["tip_y"]).mean() for w, f in loaded.items()}
    assert reach[0.0] > reach[0.1] > reach[1.0]
    assert loaded[0.0]["p1"].max() > loaded[1.0]["p1"].max()  # and the pressures stay lower


def test_fit_prints_and_records_each_models_domain_gap(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc = fit.main(["--preset", "smoke", "--method", "gru", "dsvb", "--out", "run", "--no-progress"])
    assert rc == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if ln.startswith("domain gap"))
    for label in ("gru", "dsvb-gru"):
        gap = json.loads((tmp_path / "run" / label / "metrics.json").read_text())["domain_gap"]
        assert 0.0 <= gap["accuracy"] <= 1.0 and gap["test_windows"] > 0
        assert f"{label} {gap['accuracy']:.2f}" in line
