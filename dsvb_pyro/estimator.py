"""One fitted model, whatever the method: fit, predict, sample the posterior, evaluate, save, load.

    est = Estimator("dsvb-gru", preset="fast", seed=0).fit(dataset, scenario)
    pred = est.predict(dataset.get("f3", "Test").y)   # physical units: pred.loc, pred.scale [T', n_x]
    draws = est.sample_posterior(y, 100)               # DSVB only: [100, T', n_x]
    est.save("runs/x/dsvb-gru");  est = Estimator.load("runs/x/dsvb-gru")

The CLIs, the experiment grid and the notebooks all train and load through this class; the
baselines sit behind the same interface (their `scale` is None: a point estimate). The method
is a label of the registry (methods.py). After :meth:`fit` or :meth:`load` the estimator holds
what it learned and what it needs to predict: `method` (the trained networks and optimisers,
train.py), `scalers`, `preset` (the method's own settings applied), `scenario`, the names,
units and groups of the measurements and states, and `meta` (seed, epochs, data, labels).
:meth:`fit` also keeps `prep` (the scaled windows) and `fit_state` (the training history).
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
from .config import ACTIVE_LABEL_SELECTIONS, Preset, from_dict, get_preset, to_dict, with_overrides
from .data.labelling import with_target_labels
from .data.scaling import Scalers, scaler_from_dict
from .data.scenarios import Scenario
from .data.schema import DataError, RobotDataset, provenance
from .device import resolve_device
from .evaluate import evaluate, predict_series, predict_windows
from .evaluation.predictive import series_posterior
from .evaluation.scores import gaussian_coverage
from .methods import DSVB_TRAINERS, REGISTRY, MethodSpec, get_spec, label_of
from .pipeline import (
    Prepared, check_checkpoint, check_shapes, fine_tune_windows, label_target, posterior_scores, prepare, read_torch_file,
    training_windows, unlabelled_target,
)
from .train import FitState, fit, make_method, save_atomic, seed_everything

MODEL_FORMAT = "dsvb_pyro.model/1"


@dataclass
class Prediction:
    """States in physical units: the posterior mean and std (DSVB), or a point estimate (scale None)."""

    loc: np.ndarray
    scale: np.ndarray | None


class NotFittedError(RuntimeError):
    pass


class Estimator:
    """A method of the registry (`label`), trained with `preset` and `seed` on `device`.

    `train`: training settings (TrainConfig fields) that take precedence over both the
    preset's and the method's own (e.g. ``{"posterior_label_weight": 3.0}`` for DSVB+).
    """

    def __init__(self, label: str | MethodSpec = "dsvb-gru", preset: Preset | str = "fast", seed: int = 0, device="cpu",
                 train: dict | None = None):
        self.spec = label if isinstance(label, MethodSpec) else get_spec(label)
        self.preset = get_preset(preset) if isinstance(preset, str) else preset
        self.seed = int(seed)
        self.device = resolve_device(device)
        self.train = dict(train or {})
        self.method = None

    # ------------------------------------------------------------------ identity
    @property
    def trainer(self) -> str:
        return self.spec.trainer

    @property
    def rnn(self) -> str:
        return self.spec.rnn

    def settings(self, preset: Preset) -> Preset:
        """`preset` with this method's own training settings, then `train`, applied."""
        return with_overrides(preset, train={**self.spec.train, **self.train})

    @property
    def label(self) -> str:
        """The method's label for the settings it trains (or was trained) with (methods.label_of)."""
        return label_of(self.trainer, self.rnn, (self.preset if self.method is not None else self.settings(self.preset)).train)

    def label_for(self, preset: Preset) -> str:
        return label_of(self.trainer, self.rnn, self.settings(preset).train)

    @property
    def has_posterior(self) -> bool:
        return self.trainer in DSVB_TRAINERS

    @property
    def net(self) -> torch.nn.Module:
        """The trained network (models.dsvb.DSVB, or models.baselines.RecurrentRegressor)."""
        self._check_fitted()
        return self.method.net

    def _check_fitted(self) -> None:
        if self.method is None:
            raise NotFittedError(f"this {self.spec.label} estimator is not fitted: call fit(dataset, scenario) or Estimator.load(dir)")

    def __repr__(self) -> str:
        state = "fitted" if self.method is not None else "not fitted"
        return f"Estimator({self.spec.label!r}, preset={self.preset.name!r}, seed={self.seed}, device={str(self.device)!r}; {state})"

    # ------------------------------------------------------------------ training
    def fit(self, dataset: RobotDataset, scenario: Scenario, out_dir: Path | None = None, resume: bool = False,
            progress: bool = True) -> "Estimator":
        """Scale and window `dataset` for `scenario` (pipeline.prepare), then train (:meth:`fit_prepared`)."""
        return self.fit_prepared(prepare(dataset, scenario, self.settings(self.preset)), out_dir, resume, progress)

    def fit_prepared(self, prep: Prepared, out_dir: Path | None = None, resume: bool = False,
                     progress: bool = True) -> "Estimator":
        """Train on windows prepared once for several methods (the CLI and the grid share them).

        With `out_dir`, every epoch is checkpointed there (``checkpoint.pt``) and `resume`
        continues from it. With ``label_select="uncertain"`` (or ``"diverse"``) DSVB trains half
        its epochs zero-shot, labels the target seconds it chooses by its posterior and trains on; `prep`
        then holds those labels, so that methods trained after it on `prep` get the same ones.
        """
        seed_everything(self.seed)  # the same seed gives every method the same initial weights where shapes allow
        preset = self.settings(prep.preset)
        prep_m = dataclasses.replace(prep, preset=preset) if preset != prep.preset else prep
        ds, t = prep.dataset, preset.train
        m = make_method(self.trainer, ds.n_y, ds.n_x, preset.model, t, rnn=self.rnn, device=self.device)
        ck = Path(out_dir) / "checkpoint.pt" if out_dir is not None else None
        if resume and ck is not None and ck.exists():
            check_checkpoint(ck, m)
        t0 = time.perf_counter()
        common = dict(seed=self.seed, resume=resume, progress=progress,
                      data_provenance=provenance(ds.meta))
        self.preset, self.scenario, self.scalers, self.method, self.prep = preset, prep.scenario, prep.scalers, m, prep_m
        self._names_from(ds)
        epochs_before = 0
        # dsvb-ft trains as DSVB into its pretraining checkpoint, then adapts on the target (_adapt).
        ck_main = ck.with_name("checkpoint_pretrain.pt") if ck is not None and self.trainer == "dsvb-ft" else ck
        active = t.target_label_s > 0 and t.label_select in ACTIVE_LABEL_SELECTIONS and prep.target_labels is None
        if self.trainer == "dsvb-ft" and t.target_label_s > 0 and not t.pretrain_labels:
            # Labels after pretraining: the first stage is zero-shot; the labelled seconds enter in the adaptation.
            zero_shot = prep_m if prep_m.target_labels is None else unlabelled_target(prep_m)  # active: not labelled yet
            state = fit(m, zero_shot.windows, dataclasses.replace(t, labelled_share=0.0), checkpoint=ck_main,
                        val_windows=zero_shot.val_windows, **common)
            if active:
                prep_m = self.label_by_posterior(prep, preset)
        elif active and self.trainer != "oracle":
            if self.trainer not in DSVB_TRAINERS:
                raise DataError(f"--label-select {t.label_select} picks the target seconds with DSVB's posterior: train dsvb "
                                f"before {self.trainer} (fit --method dsvb {self.trainer}) so that {self.trainer} gets the same labels")
            # Active labelling: half the epochs zero-shot, then label the seconds the posterior picks and train on.
            half = max(1, t.epochs // 2)
            ck0 = ck.with_name("checkpoint_zero_shot.pt") if ck is not None else None
            first = fit(m, prep_m.windows, dataclasses.replace(t, epochs=half, min_source_batches=t.min_source_batches // 2),
                        checkpoint=ck0, val_windows=prep_m.val_windows, **common)
            prep_m = self.label_by_posterior(prep, preset)
            epochs_before = first.epoch
            rest = dataclasses.replace(t, epochs=max(1, t.epochs - half), min_source_batches=t.min_source_batches - t.min_source_batches // 2)
            state = fit(m, prep_m.windows, rest, checkpoint=ck_main,
                        val_windows=prep_m.val_windows, **common)
        elif self.trainer == "gru-ft":
            state, epochs_before = self._fine_tune(m, prep_m, ck, common)
        else:
            state = fit(m, training_windows(prep_m, self.trainer), t, checkpoint=ck_main, val_windows=prep_m.val_windows, **common)
        if self.trainer == "dsvb-ft":
            epochs_before += state.epoch
            state = self._adapt(m, prep_m, ck, common)
        self.prep, self.fit_state = prep_m, state
        self.meta = {"seed": self.seed, "train_seconds": time.perf_counter() - t0, "epochs_completed": epochs_before + state.epoch,
                     "best_epoch": state.best_epoch if state.best_epoch < 0 else epochs_before + state.best_epoch}
        if prep_m.target_labels is not None:
            self.meta["target_labels"] = prep_m.target_labels
        return self

    def label_by_posterior(self, prep: Prepared, preset: Preset) -> Prepared:
        """Label the target seconds that this DSVB's posterior chooses under `preset`'s label settings: where it
        is least sure of the state (``uncertain``: largest mean posterior std; ``diverse``: among those, typical
        ones unlike each other). `prep` takes the labels too (in place), so that methods trained next on it
        get the same ones; returned with `preset`."""
        t = preset.train
        scores, features = posterior_scores(self, dataclasses.replace(prep, preset=preset))
        chosen = with_target_labels(prep.dataset, prep.scenario, t.target_label_s, t.label_select, t.label_segment_s,
                                    scores=scores, features=features)
        labelled = label_target(prep, chosen)
        prep.__dict__.update(labelled.__dict__)
        return dataclasses.replace(labelled, preset=preset)

    @staticmethod
    def _fine_tune(m, prep: Prepared, ck: Path | None, common: dict) -> tuple[FitState, int]:
        """Pretrain on the source windows, then fine-tune on the target windows that hold labels."""
        t = prep.preset.train
        source, target = fine_tune_windows(prep)
        if not len(target):
            raise DataError("gru-ft fine-tunes on labelled target seconds: give some (--target-labels SECONDS, "
                            "or --set target_label_s=SECONDS in the grid)")
        ck0 = ck.with_name("checkpoint_pretrain.pt") if ck is not None else None
        pre = fit(m, source, t, checkpoint=ck0, val_windows=prep.val_windows, **common)
        return Estimator._second_stage(m, target, t, t.finetune_epochs, t.finetune_lr, ck, common), pre.epoch

    @staticmethod
    def _adapt(m, prep: Prepared, ck: Path | None, common: dict) -> FitState:
        """Adapt a trained DSVB on every target window: the labelled seconds through their labels, the
        unlabelled windows through the ELBO alone. One domain, so no adversarial term."""
        t = prep.preset.train
        m.adversarial = False
        target = prep.windows.subset(np.flatnonzero(prep.windows.domain == 0))
        return Estimator._second_stage(m, target, t, t.adapt_epochs, t.adapt_lr, ck, common)

    @staticmethod
    def _second_stage(m, windows, t, epochs: int, lr: float, ck: Path | None, common: dict) -> FitState:
        """Train on for `epochs` on `windows` (target windows alone: no share to give the labelled ones) at
        step size `lr`, without early stopping (no labelled target data is left to validate on)."""
        for group in m.opt.param_groups:  # a fresh start of the optimiser's step size; a resumed one keeps its own
            group["lr"] = lr
        tune = dataclasses.replace(t, epochs=epochs, min_source_batches=0, patience=0, labelled_share=0.0)  # exactly `epochs`
        return fit(m, windows, tune, checkpoint=ck, **common)

    def _names_from(self, ds: RobotDataset) -> None:
        self.measurement_names, self.measurement_units = tuple(ds.measurement_names), tuple(ds.measurement_units)
        self.state_names, self.state_units = tuple(ds.state_names), tuple(ds.state_units)
        self.state_groups = {k: tuple(v) for k, v in ds.state_groups.items()}

    # ------------------------------------------------------------------ prediction
    def predict_scaled(self, y_scaled: torch.Tensor) -> torch.Tensor:
        """Scaled states [B, T, n_x] of scaled measurement windows [B, T, n_y] (the test-time rule)."""
        self._check_fitted()
        return self.method.predict(y_scaled)

    def _scaled_series(self, y: np.ndarray) -> np.ndarray:
        y = np.asarray(y, dtype=np.float64)
        if y.ndim not in (2, 3) or y.shape[-1] != len(self.measurement_names):
            raise DataError(f"measurements of shape {list(y.shape)}: expected [T, {len(self.measurement_names)}] "
                            f"or [N, T, {len(self.measurement_names)}] ({', '.join(self.measurement_names)})")
        return self.scalers.y.transform(y.reshape(-1, y.shape[-1])).reshape(y.shape).astype(np.float32)

    def predict(self, y: np.ndarray, whole: bool = False) -> Prediction:
        """States of measurements `y` in physical units.

        `y` [T, n_y], a recording: windows of the training length stitched as at test time
        (T' = seq_len + (W - 1) * eval_stride), or with `whole` one pass over all of it.
        `y` [N, T, n_y]: N windows, each filtered from a fresh memory.
        """
        self._check_fitted()
        y_s, t, xs = self._scaled_series(y), self.preset.train, self.scalers.x
        if self.has_posterior:
            def rule(part):
                out = self.method.net.posterior_mean(part.to(self.device))
                return torch.cat([out["loc"], out["scale"]], dim=-1)
        else:
            rule = self.predict_scaled
        out = predict_windows(rule, y_s) if y_s.ndim == 3 else predict_series(rule, y_s, t.seq_len, t.eval_stride, whole=whole)
        n_x = len(self.state_names)
        loc = xs.inverse_transform(out[..., :n_x].reshape(-1, n_x)).reshape(*out.shape[:-1], n_x)
        if not self.has_posterior:
            return Prediction(loc, None)
        scale = xs.inverse_scale(out[..., n_x:].reshape(-1, n_x)).reshape(*out.shape[:-1], n_x)
        return Prediction(loc, scale)

    def sample_posterior(self, y: np.ndarray, num_samples: int, seed: int = 0, whole: bool = False) -> np.ndarray:
        """`num_samples` posterior state paths [S, T', n_x] of a recording `y` [T, n_y], physical units (DSVB only)."""
        self._check_fitted()
        if not self.has_posterior:
            raise DataError(f"{self.label} gives a point estimate, no posterior to sample; use a DSVB method")
        t = self.preset.train
        y_s = self._scaled_series(y)
        if y_s.ndim != 2:
            raise DataError(f"sample_posterior takes one recording [T, n_y], got shape {list(np.shape(y))}")
        s = series_posterior(self.method.net, y_s, int(num_samples), t.seq_len, t.eval_stride, whole=whole, seed=seed)["samples"]
        n_x = s.shape[-1]
        return self.scalers.x.inverse_transform(s.reshape(-1, n_x)).reshape(s.shape)

    def _data_or(self, dataset: RobotDataset | None, method: str) -> RobotDataset:
        """`dataset`, else the one this estimator was fitted on (a loaded one has none)."""
        if dataset is not None:
            return dataset
        if self.prep is None:
            raise DataError(f"a loaded estimator needs the data set to measure on: {method}(dataset)")
        return self.prep.dataset

    def evaluate(self, dataset: RobotDataset | None = None, whole: bool = False) -> dict:
        """RMSE per domain, group and configuration on the Test split (evaluate.evaluate)."""
        self._check_fitted()
        data = self._data_or(dataset, "evaluate")
        t = self.preset.train
        return evaluate(self.predict_scaled, data, self.scenario, self.scalers, t.seq_len, t.eval_stride, whole=whole)

    def coverage(self, dataset: RobotDataset | None = None, level: float = 0.9, split: str = "Test") -> dict:
        """Share of the labelled states inside the `level` interval of the encoder Gaussian along the
        mean path (:meth:`predict`), per domain and state group: ``{"source": {"force": 0.93, ...}, ...}``.
        DSVB only; the baselines give no interval."""
        self._check_fitted()
        if not self.has_posterior:
            raise DataError(f"{self.label} gives a point estimate, no interval to cover the states; use a DSVB method")
        data = self._data_or(dataset, "coverage")
        out = {}
        for domain, cfgs in (("source", self.scenario.source), ("target", self.scenario.target)):
            parts = []
            for cfg in cfgs:
                rec = data.get(cfg, split)
                pred = self.predict(rec.y)
                n = len(pred.loc)
                parts.append((pred.loc, pred.scale, np.where(rec.mask[:n], rec.x[:n], 0.0), rec.mask[:n]))
            loc, scale, truth, mask = (np.concatenate(a) for a in zip(*parts))
            out[domain] = {g: gaussian_coverage(loc[:, list(idx)], scale[:, list(idx)], truth[:, list(idx)], level, mask[:, list(idx)])
                           for g, idx in self.state_groups.items()}
        return out

    # ------------------------------------------------------------------ persistence
    def save(self, out_dir: Path) -> Path:
        """`out_dir/model.pt`: weights, scalers, names, resolved settings; loadable with weights_only=True."""
        self._check_fitted()
        payload = {
            "format": MODEL_FORMAT,
            "version": __version__,
            "method": self.trainer,
            "rnn": self.rnn,
            "n_y": len(self.measurement_names),
            "n_x": len(self.state_names),
            "preset": json.dumps(to_dict(self.preset)),
            "scenario": json.dumps(dataclasses.asdict(self.scenario)),
            "measurement_names": list(self.measurement_names),
            "state_names": list(self.state_names),
            "measurement_units": list(self.measurement_units),
            "state_units": list(self.state_units),
            "state_groups": json.dumps({k: list(v) for k, v in self.state_groups.items()}),
            "scalers": {"y": self.scalers.y.to_dict(), "x": self.scalers.x.to_dict()},
            "modules": {k: m.state_dict() for k, m in self.method.modules.items()},
            "meta": json.dumps(self.meta),
        }
        path = Path(out_dir) / "model.pt"
        save_atomic(payload, path)
        return path

    @classmethod
    def load(cls, path: Path, device="cpu") -> "Estimator":
        """A saved model (`model.pt` or its folder) ready to predict on `device`, whatever device it was trained on."""
        path = Path(path)
        if path.is_dir():
            path = path / "model.pt"
        if not path.exists():
            raise FileNotFoundError(f"no saved model at {path}")
        d = read_torch_file(path, "dsvb_pyro model file")
        if d.get("format") != MODEL_FORMAT:
            found = f"format {d['format']!r}" if "format" in d else f"no 'format' entry; keys {sorted(map(str, d))[:6]}"
            raise DataError(f"{path}: not a dsvb_pyro model file ({found}, expected format {MODEL_FORMAT!r})")
        try:
            preset = from_dict(json.loads(d["preset"]))
            sc = json.loads(d["scenario"])
            label = label_of(d["method"], d["rnn"], preset.train)
            spec = REGISTRY.get(label) or MethodSpec(label, d["method"], d["rnn"])
            est = cls(spec, preset=preset, seed=json.loads(d["meta"]).get("seed", 0), device=device)
            est.preset = preset  # as trained: the method's settings are in it already
            m = make_method(d["method"], d["n_y"], d["n_x"], preset.model, preset.train, rnn=d["rnn"], device=est.device)
            check_shapes(path, d["modules"], m, "model file", "train it again")
            for k, mod in m.modules.items():
                mod.load_state_dict(d["modules"][k])
                mod.eval()
            est.method, est.prep, est.fit_state = m, None, None
            est.scenario = Scenario(sc["name"], tuple(sc["source"]), tuple(sc["target"]), sc.get("number"))
            est.scalers = Scalers(scaler_from_dict(d["scalers"]["y"]), scaler_from_dict(d["scalers"]["x"]))
            est.measurement_names, est.state_names = tuple(d["measurement_names"]), tuple(d["state_names"])
            est.measurement_units = tuple(d.get("measurement_units") or [""] * len(est.measurement_names))
            est.state_units = tuple(d["state_units"])
            est.state_groups = {k: tuple(v) for k, v in json.loads(d["state_groups"]).items()}
            est.meta = json.loads(d["meta"])
            return est
        except DataError:
            raise
        except KeyError as exc:
            raise DataError(f"{path}: incomplete dsvb_pyro model file: no {exc} entry") from None
        except Exception as exc:  # noqa: BLE001 - bad JSON, wrong types, an unknown method or settings in a damaged file
            raise DataError(f"{path}: damaged dsvb_pyro model file ({' '.join(f'{type(exc).__name__}: {exc}'.split())[:160]})") from None

