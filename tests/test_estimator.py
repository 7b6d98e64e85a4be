"""The public estimator and the method objects behind it: a method added to the registries (its label,
plan and stages) trains, saves, loads and predicts through `Estimator` with no other file edited, and no
code outside the registries tells trainers apart by name."""

import ast
from pathlib import Path

import numpy as np
import pytest
import torch

from dsvb_pyro.data.scenarios import get_scenario
from dsvb_pyro.data.simulator import ensure_simulated
from dsvb_pyro.estimator import Estimator
from dsvb_pyro.methods import REGISTRY, MethodSpec
from dsvb_pyro.training import trainers
from dsvb_pyro.training.pipeline import labelled_windows
from dsvb_pyro.training.regressor_plan import masked_mse
from dsvb_pyro.training.stages import one_stage

PACKAGE = Path(__file__).resolve().parents[1] / "dsvb_pyro"


class _LinearPlan:
    """A training plan of its own: the states as a linear map of the measurements at the same step."""

    name = "linear"

    def __init__(self, n_y, n_x, model_cfg, train_cfg, rnn, device):
        self.device = torch.device(device)
        self.net = torch.nn.Linear(n_y, n_x).to(self.device)
        self.opt = torch.optim.Adam(self.net.parameters(), lr=0.05)
        self.modules, self.optimizers = {"net": self.net}, {"opt": self.opt}

    def train_step(self, b: dict) -> dict[str, float]:
        loss = masked_mse(self.net(b["y"]), b["x"], b["mask"])
        self.opt.zero_grad()
        loss.backward()
        self.opt.step()
        return {"loss": float(loss.detach())}

    @torch.no_grad()
    def predict(self, y: torch.Tensor) -> torch.Tensor:
        return self.net(y)


@pytest.fixture
def linear_method(monkeypatch):
    """The method `linear` in both registries for one test."""
    monkeypatch.setattr(trainers, "TRAINERS", dict(trainers.TRAINERS))
    trainer = trainers.Trainer("linear", _LinearPlan, labelled_windows, one_stage, lambda rnn, t: "linear")
    trainers.register(MethodSpec("linear", "linear", "gru", summary="a linear map, y_t -> x_t"), trainer)
    yield trainer
    REGISTRY.pop("linear")


def test_a_method_added_to_the_registries_trains_saves_loads_and_predicts(linear_method, tmp_path):
    ds = ensure_simulated(tmp_path / "psf", seed=0, train_len=600, test_len=200, progress=False)
    est = Estimator("linear", preset="smoke", train={"epochs": 3}).fit(ds, get_scenario(1), progress=False)
    assert est.label == "linear" and est.trainer is linear_method and not est.has_posterior
    losses = [r["loss"] for r in est.history]
    assert len(losses) == 3 and losses[-1] < losses[0]
    rmse = est.evaluate(ds)
    assert np.isfinite([v for v in _numbers(rmse)]).all()
    y = ds.get(get_scenario(1).target[0], "Test").y
    est.save(tmp_path / "linear")
    loaded = Estimator.load(tmp_path / "linear")
    assert loaded.label == "linear" and loaded.trainer is linear_method
    np.testing.assert_allclose(loaded.predict(y).loc, est.predict(y).loc, rtol=1e-6)
    assert est.predict(y).scale is None  # a point estimate


def test_registering_a_method_whose_trainer_is_unknown_is_refused(monkeypatch):
    from dsvb_pyro.config import ConfigError

    monkeypatch.setattr(trainers, "TRAINERS", dict(trainers.TRAINERS))
    with pytest.raises(ConfigError, match="unknown trainer 'nowhere'; choose from dsvb, dsvb-ft"):
        trainers.register(MethodSpec("lost", "nowhere", "gru"))
    assert "lost" not in REGISTRY


def _numbers(tree):
    if isinstance(tree, dict):
        for v in tree.values():
            yield from _numbers(v)
    elif isinstance(tree, (int, float)) and not isinstance(tree, bool):
        yield float(tree)


#: Trainer names that are no memory cell's too (``gru`` and ``lstm`` also name cells, compared as cells).
_TRAINER_ONLY_NAMES = set(trainers.TRAINERS) - {"gru", "lstm"}


def _trainer_name_comparisons(package: Path) -> list[str]:
    """`x == "oracle"`, `x in ("dsvb", "dsvb-ft")` and the like, outside the registries."""
    found = []
    for path in package.rglob("*.py"):
        if path.relative_to(package).as_posix() in ("methods.py", "training/trainers.py"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Compare):
                names = {
                    c.value
                    for side in (node.left, *node.comparators)
                    for c in ast.walk(side)
                    if isinstance(c, ast.Constant) and isinstance(c.value, str)
                }
                if names & _TRAINER_ONLY_NAMES:
                    found.append(f"{path.relative_to(package)}:{node.lineno}: {ast.unparse(node)}")
    return found


def test_no_code_outside_the_registries_tells_trainers_apart_by_name(tmp_path):
    assert _trainer_name_comparisons(PACKAGE) == []
    # ... and the check finds one where there is one
    (tmp_path / "stages.py").write_text('def f(trainer):\n    return trainer in ("dsvb", "dsvb-ft")\n')
    assert _trainer_name_comparisons(tmp_path) == ["stages.py:2: trainer in ('dsvb', 'dsvb-ft')"]


# ---------------------------------------------------------------------------- one fit path
def test_a_fit_into_a_run_folder_records_what_the_commands_record(tmp_path):
    """``Estimator.fit(run=path)`` writes the records a `fit` run folder holds for each model: the model
    with its checksum, its evaluation and cost, its checkpoint and history, the fingerprint and a manifest
    of every file; the folder is refused to a second fit that neither resumes nor overwrites it."""
    import json

    from dsvb_pyro.evaluation.model_folders import find_model
    from dsvb_pyro.runs.folder import RefusedError

    ds = ensure_simulated(tmp_path / "psf", seed=0, train_len=600, test_len=200, progress=False)
    run = tmp_path / "gru"
    est = Estimator("gru", preset="smoke", train={"epochs": 2}).fit(ds, get_scenario(1), run=run, progress=False)
    files = set(json.loads((run / "manifest.json").read_text())["files"])
    expected = {"checkpoint.pt", "history.json", "model.pt", "model.pt.sha256", "metrics.json", "fingerprint.json"}
    assert files == expected and all((run / f).is_file() for f in files)
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["target"] == est.evaluate()["target"] and metrics["cost"]["steps"] > 0
    assert json.loads((run / "fingerprint.json").read_text())["methods"] == ["gru"]
    assert est.meta["data_hash"] == json.loads((run / "fingerprint.json").read_text())["data_hash"]
    assert find_model(run) == run and Estimator.load(run).label == "gru"
    with pytest.raises(RefusedError, match="holds a run"):
        Estimator("gru", preset="smoke").fit(ds, get_scenario(1), run=run, progress=False)
    resumed = Estimator("gru", preset="smoke", train={"epochs": 2}).fit(
        ds, get_scenario(1), run=run, resume=True, progress=False
    )
    np.testing.assert_allclose(
        resumed.predict(ds.get("osc_rand_30", "Test").y).loc, est.predict(ds.get("osc_rand_30", "Test").y).loc
    )


#: The calls that train: only `Estimator.fit` and `Estimator.adapt` make them (estimator.py), and only the
#: run folder writes a run's records (runs/).
_TRAINING_CALLS = {"stages", "continue_training", "_train"}
_RUN_RECORD_CALLS = {("fingerprint", "write"), ("fingerprint", "make")}


def _fit_paths(package: Path) -> list[str]:
    found = []
    for path in package.rglob("*.py"):
        rel = path.relative_to(package).as_posix()
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.Call):
                continue
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", None)
            owner = getattr(f.value, "id", None) if isinstance(f, ast.Attribute) else None
            if name in _TRAINING_CALLS and rel != "estimator.py" and not rel.startswith("training/"):
                found.append(f"{rel}:{node.lineno}: {ast.unparse(node.func)}")
            if (owner, name) in _RUN_RECORD_CALLS and not rel.startswith("runs/"):
                found.append(f"{rel}:{node.lineno}: {ast.unparse(node.func)}")
    return found


def test_every_fit_trains_through_the_estimator_and_records_through_the_run_folder(tmp_path):
    assert _fit_paths(PACKAGE) == []
    # ... and the check finds a fit of its own, and records written beside the run folder
    (tmp_path / "grid.py").write_text(
        "def f(est, prep, out):\n"
        "    est._train(prep, out, True, False, None)\n"
        "    fingerprint.write(out, {})\n"
        "    continue_training(est.plan, prep)\n"
    )
    assert _fit_paths(tmp_path) == [
        "grid.py:2: est._train",
        "grid.py:3: fingerprint.write",
        "grid.py:4: continue_training",
    ]


# ---------------------------------------------------------------------------- adapting through the API
def test_adapt_takes_new_recordings_and_labels_their_first_seconds(tmp_path):
    """``Estimator.adapt(recordings, target_labels=...)``: a fitted model continues on a configuration it was
    not trained on, with the given seconds labelled; a loaded model is asked for its source data."""
    import dataclasses

    from dsvb_pyro.data.scenarios import custom_scenario
    from dsvb_pyro.data.schema import DataError
    from dsvb_pyro.data.windows import TARGET

    ds = ensure_simulated(tmp_path / "psf", seed=0, train_len=600, test_len=200, progress=False)
    est = Estimator("gru", preset="smoke", train={"epochs": 1}).fit(
        ds, custom_scenario(("osc_tip_30",), ("rand_tip_30",)), progress=False
    )
    new = dataclasses.replace(ds, recordings={k: v for k, v in ds.recordings.items() if k[0] == "osc_rand_30"})
    est.save(tmp_path / "gru")
    with pytest.raises(DataError, match="give source="):
        Estimator.load(tmp_path / "gru").adapt(new, target_labels=3.0)
    before = est.evaluate(ds)
    est.adapt(new, target_labels=3.0, joint_epochs=1, progress=False)
    assert est.scenario.source == ("osc_tip_30",) and est.scenario.target == ("osc_rand_30",)
    assert est.meta["adapted"]["target_labels"]["seconds"] == 3.0
    w = est.prep.windows
    labelled_target = w.mask[w.domain == TARGET].any(axis=(1, 2))
    assert 0 < labelled_target.sum() < len(labelled_target)  # the first 3 s, not every window
    after = est.evaluate(ds)
    assert set(after["configurations"]) == {"osc_tip_30", "osc_rand_30"} != set(before["configurations"])


def test_predict_table_reads_a_dataframe_or_a_file_as_it_reads_the_data_set(tmp_path):
    import pandas as pd

    from dsvb_pyro.data.schema import DataError
    from dsvb_pyro.data.tidy_writer import write_tidy

    ds = ensure_simulated(tmp_path / "psf", seed=0, train_len=600, test_len=200, progress=False)
    est = Estimator("gru", preset="smoke", train={"epochs": 1}).fit(ds, get_scenario(1), progress=False)
    write_tidy(ds, tmp_path / "d.csv")
    want = est.predict_table(ds)
    for data in (tmp_path / "d.csv", str(tmp_path / "d.csv"), pd.read_csv(tmp_path / "d.csv")):
        got = est.predict_table(data)
        assert list(got.columns) == list(want.columns) and len(got) == len(want)
        np.testing.assert_allclose(got.filter(like="_mean").to_numpy(), want.filter(like="_mean").to_numpy(), rtol=1e-5)
    other = pd.read_csv(tmp_path / "d.csv").drop(columns=[ds.measurement_names[0]])
    with pytest.raises(DataError, match=f"measurement column {ds.measurement_names[0]!r} missing"):
        est.predict_table(other)
