"""From a data set and a scenario to trained, saved and evaluated models.

The steps the CLI (`python -m dsvb_pyro.fit`), the experiment grid and the
notebooks share: scale and window the data (:func:`prepare`), train one method
(:func:`train_method`), save and load it with everything needed to use it
(:func:`save_model`, :func:`load_model`), and evaluate it (`evaluate.evaluate`).
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from . import __version__
from .config import Preset, from_dict, to_dict
from .data.preprocessing import Scalers, WindowSet, build_windows, fit_scalers, scaler_from_dict, validation_split
from .data.scenarios import Scenario
from .data.schema import DataError, RobotDataset, provenance
from .evaluate import evaluate
from .train import FitState, fit, make_method, save_atomic, seed_everything


@dataclass
class Prepared:
    dataset: RobotDataset
    scenario: Scenario
    preset: Preset
    scalers: Scalers
    windows: WindowSet  # source (labelled) + target (labels withheld) training windows
    val_windows: WindowSet | None  # held-out *source* windows, for early stopping


def prepare(dataset: RobotDataset, scenario: Scenario, preset: Preset) -> Prepared:
    scenario.validate(dataset)
    t = preset.train
    check_window_fits(dataset, scenario, t.seq_len)
    scalers = fit_scalers(dataset, scenario, scaling=t.scaling)
    windows = build_windows(dataset, scenario, scalers, split="Train", length=t.seq_len, stride=t.stride)
    val = None
    if t.val_share > 0:
        windows, val = validation_split(windows, share=t.val_share)
    return Prepared(dataset, scenario, preset, scalers, windows, val)


def check_window_fits(dataset: RobotDataset, scenario: Scenario, seq_len: int) -> None:
    """Refuse, before anything trains, a window longer than a split of a configuration of the scenario."""
    for cfg in scenario.configurations:
        for split in ("Train", "Test"):
            rec = dataset.get(cfg, split)
            if rec.length < seq_len:
                seconds = f" ({rec.time[-1] - rec.time[0]:.3g} s)" if rec.length > 1 else ""
                raise DataError(
                    f"configuration {cfg!r} ({split}): {rec.length} samples{seconds} is shorter than the window "
                    f"length {seq_len}; choose a shorter --window"
                )


def training_windows(prep: Prepared, method: str) -> WindowSet:
    """DSVB sees every window (target ones unlabelled); baselines the source windows;
    the oracle the source windows and the target windows *with* their labels."""
    w = prep.windows
    if method == "dsvb":
        return w
    source = w.subset(np.flatnonzero(w.domain == 1))
    if method == "oracle":
        return source.concat(_labelled_target(prep))
    return source


def _labelled_target(prep: Prepared) -> WindowSet:
    t = prep.preset.train
    return build_windows(
        prep.dataset, prep.scenario, prep.scalers, split="Train", length=t.seq_len, stride=t.stride,
        domains=("target",), label_target=True,
    )


@dataclass
class TrainedModel:
    method_name: str  # dsvb, gru, lstm, oracle
    rnn: str
    method: object  # a train.DSVBMethod or train.BaselineMethod
    prep: Prepared | None
    fit_state: FitState | None
    meta: dict

    @property
    def label(self) -> str:
        return f"dsvb-{self.rnn}" if self.method_name == "dsvb" else ("oracle-gru" if self.method_name == "oracle" else self.method_name)

    def predict(self, y_scaled: torch.Tensor) -> torch.Tensor:
        return self.method.predict(y_scaled)


def train_method(
    prep: Prepared,
    method: str,
    seed: int = 0,
    rnn: str = "gru",
    out_dir: Path | None = None,
    resume: bool = False,
    progress: bool = True,
    stop_after_steps: int | None = None,
) -> TrainedModel:
    seed_everything(seed)  # the same seed gives every method the same initial weights where shapes allow
    ds = prep.dataset
    m = make_method(method, ds.n_y, ds.n_x, prep.preset.model, prep.preset.train, rnn=rnn)
    ck = Path(out_dir) / "checkpoint.pt" if out_dir is not None else None
    t0 = time.perf_counter()
    state = fit(
        m, training_windows(prep, method), prep.preset.train, seed=seed, checkpoint=ck, resume=resume,
        val_windows=prep.val_windows, progress=progress, stop_after_steps=stop_after_steps,
        data_provenance=provenance(ds.meta),
    )
    meta = {"seed": seed, "train_seconds": time.perf_counter() - t0, "epochs_completed": state.epoch, "best_epoch": state.best_epoch}
    return TrainedModel(method, rnn, m, prep, state, meta)


def evaluate_model(model: TrainedModel, dataset: RobotDataset | None = None, whole: bool = False) -> dict:
    prep = model.prep
    t = prep.preset.train
    return evaluate(model.predict, dataset or prep.dataset, prep.scenario, prep.scalers, t.seq_len, t.eval_stride, whole=whole)


# ---------------------------------------------------------------------------- persistence
def save_model(model: TrainedModel, out_dir: Path) -> Path:
    """`out_dir/model.pt`: weights, scalers, names, resolved config; loadable with weights_only=True."""
    prep, ds = model.prep, model.prep.dataset
    payload = {
        "format": "dsvb_pyro.model/1",
        "version": __version__,
        "method": model.method_name,
        "rnn": model.rnn,
        "n_y": ds.n_y,
        "n_x": ds.n_x,
        "preset": json.dumps(to_dict(prep.preset)),
        "scenario": json.dumps(dataclasses.asdict(prep.scenario)),
        "measurement_names": list(ds.measurement_names),
        "state_names": list(ds.state_names),
        "measurement_units": list(ds.measurement_units),
        "state_units": list(ds.state_units),
        "state_groups": json.dumps({k: list(v) for k, v in ds.state_groups.items()}),
        "scalers": {"y": prep.scalers[0].to_dict(), "x": prep.scalers[1].to_dict()},
        "modules": {k: m.state_dict() for k, m in model.method.modules.items()},
        "meta": json.dumps(model.meta),
    }
    path = Path(out_dir) / "model.pt"
    save_atomic(payload, path)
    return path


@dataclass
class LoadedModel:
    """A saved model ready to predict: the method, its scalers and the names of its dims."""

    method_name: str
    rnn: str
    method: object
    preset: Preset
    scenario: Scenario
    scalers: Scalers
    measurement_names: tuple[str, ...]
    state_names: tuple[str, ...]
    state_units: tuple[str, ...]
    state_groups: dict
    meta: dict

    def predict(self, y_scaled: torch.Tensor) -> torch.Tensor:
        return self.method.predict(y_scaled)


def load_model(path: Path) -> LoadedModel:
    path = Path(path)
    if path.is_dir():
        path = path / "model.pt"
    if not path.exists():
        raise FileNotFoundError(f"no saved model at {path}")
    d = torch.load(path, map_location="cpu", weights_only=True)
    preset = from_dict(json.loads(d["preset"]))
    sc = json.loads(d["scenario"])
    scenario = Scenario(sc["name"], tuple(sc["source"]), tuple(sc["target"]), sc.get("number"))
    m = make_method(d["method"], d["n_y"], d["n_x"], preset.model, preset.train, rnn=d["rnn"])
    for k, mod in m.modules.items():
        mod.load_state_dict(d["modules"][k])
        mod.eval()
    return LoadedModel(
        d["method"], d["rnn"], m, preset, scenario, Scalers(scaler_from_dict(d["scalers"]["y"]), scaler_from_dict(d["scalers"]["x"])),
        tuple(d["measurement_names"]), tuple(d["state_names"]), tuple(d["state_units"]),
        {k: tuple(v) for k, v in json.loads(d["state_groups"]).items()}, json.loads(d["meta"]),
    )
