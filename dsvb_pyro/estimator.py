"""One fitted model, whatever the method: fit, predict, sample the posterior, evaluate, save, load.

    est = Estimator("dsvb-gru", preset="fast", seed=0).fit(dataset, scenario)
    pred = est.predict(dataset.get("f3", "Test").y)   # physical units: pred.loc, pred.scale [T', n_x]
    draws = est.sample_posterior(y, 100)               # DSVB only: [100, T', n_x]
    est.save("runs/x/dsvb-gru");  est = Estimator.load("runs/x/dsvb-gru")
    est.fit(dataset, scenario, run="runs/y")          # trained into a run folder (runs.run_folder.RunFolder)

The CLIs, the experiment grid and the notebooks all train and load through this class (:meth:`fit` is
the one way to train); the
baselines sit behind the same interface (their `scale` is None: a point estimate). The method
is a label of the registry (methods.py). After :meth:`fit` or :meth:`load` the estimator holds
what it learned and what it needs to predict: `plan` (the trained networks and optimisers,
training/trainers.py), `scalers`, `preset` (the method's own settings applied), `scenario`, the names,
units and groups of the measurements and states, and `meta` (seed, epochs, data, labels).
:meth:`fit` also keeps `prep` (the scaled windows) and `fit_state` (the training history).

This module is long because the class is the one object users hold: each of its methods is short,
and together they are the whole life of a model (its saved file format included), which a reader
should find in one place.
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
from .data.checks import finite_measurements, plausible_for_model
from .data.labelling import with_target_labels
from .data.scaling import Scalers, scaler_from_dict
from .data.scenarios import Scenario, custom_scenario
from .data.schema import DataError, RobotDataset, provenance
from .evaluation.domain_gap import domain_gap as measure_domain_gap
from .evaluation.point import evaluate, predict_series, predict_windows
from .evaluation.predictive import series_posterior
from .evaluation.scores import normal_quantile
from .evaluation.states import domain_coverage
from .evaluation.target_intervals import held_out_conformal
from .files.checksums import verify_checksum, write_checksum
from .methods import REGISTRY, MethodSpec, get_spec
from .runs.run_folder import RunFolder
from .training.checkpoints import check_checkpoint, check_shapes, read_torch_file, save_atomic
from .training.device import resolve_device
from .training.logs import EpochLog
from .training.loop import planned_epochs, seed_everything
from .training.pipeline import Prepared, label_by_posterior, label_target, merge_for_adaptation, prepare
from .training.stages import continue_training, expected_first_stage
from .training.trainers import Trainer, get_trainer, label_of, make_plan

MODEL_FORMAT = "dsvb_pyro.model/1"
#: Share of the model's main-stage epochs that the joint stage of an adaptation trains by default.
JOINT_SHARE = 0.2


@dataclass
class Prediction:
    """States in physical units: the posterior mean and std (DSVB), or a point estimate (scale None)."""

    loc: np.ndarray
    scale: np.ndarray | None


class NotFittedError(RuntimeError):
    """An estimator asked to predict, evaluate or save before it was fitted or loaded."""


class Estimator:
    """A method of the registry (`label`), trained with `preset` and `seed` on `device`.

    `train`: training settings (TrainConfig fields) that take precedence over both the
    preset's and the method's own (e.g. ``{"posterior_label_weight": 3.0}`` for DSVB+).
    """

    def __init__(
        self,
        label: str | MethodSpec = "dsvb-gru",
        preset: Preset | str = "fast",
        seed: int = 0,
        device="cpu",
        train: dict | None = None,
    ):
        self.spec = label if isinstance(label, MethodSpec) else get_spec(label)
        self.preset = get_preset(preset) if isinstance(preset, str) else preset
        self.seed = int(seed)
        self.device = resolve_device(device)
        self.train = dict(train or {})
        self.plan = None

    # ------------------------------------------------------------------ identity
    @property
    def trainer(self) -> Trainer:
        """What trains the method (training/trainers.py): its plan, windows and stages."""
        return get_trainer(self.spec.trainer)

    @property
    def rnn(self) -> str:
        """DSVB's memory cell, or the baseline's own cell."""
        return self.spec.rnn

    def settings(self, preset: Preset) -> Preset:
        """`preset` with this method's own training settings, then `train`, applied."""
        return with_overrides(preset, train={**self.spec.train, **self.train})

    @property
    def label(self) -> str:
        """The method's label for the settings it trains (or was trained) with (trainers.label_of)."""
        return label_of(
            self.trainer, self.rnn, (self.preset if self.plan is not None else self.settings(self.preset)).train
        )

    def label_for(self, preset: Preset) -> str:
        """Return the label the method trains under `preset` (its own settings and `train` applied)."""
        return label_of(self.trainer, self.rnn, self.settings(preset).train)

    @property
    def has_posterior(self) -> bool:
        """Whether the model is DSVB's: a state posterior, intervals, the ELBO on new data."""
        return self.trainer.has_posterior

    @property
    def std_scale(self) -> np.ndarray:
        """The factor of each state's predictive std that calibrates the model's intervals.

        Set by ``calibrate``; ones where the model was not calibrated.
        """
        self._check_fitted()
        factors = (getattr(self, "meta", None) or {}).get("std_scale")
        return np.asarray(factors, dtype=np.float64) if factors else np.ones(len(self.state_names))

    @property
    def net(self) -> torch.nn.Module:
        """The trained network (models.dsvb.DSVB, or models.baselines.RecurrentRegressor)."""
        self._check_fitted()
        return self.plan.net

    def _check_fitted(self) -> None:
        if self.plan is None:
            raise NotFittedError(
                f"this {self.spec.label} estimator is not fitted: call fit(dataset, scenario) or Estimator.load(dir)"
            )

    def __repr__(self) -> str:
        """Say the method, preset, seed, device and whether it is fitted."""
        state = "fitted" if self.plan is not None else "not fitted"
        where = f"seed={self.seed}, device={str(self.device)!r}"
        return f"Estimator({self.spec.label!r}, preset={self.preset.name!r}, {where}; {state})"

    # ------------------------------------------------------------------ training
    def fit(
        self,
        data: RobotDataset | Prepared,
        scenario: Scenario | None = None,
        run: RunFolder | Path | str | None = None,
        resume: bool = False,
        overwrite: bool = False,
        progress: bool = True,
        log_dir: Path | None = None,
        on_epoch=None,
    ) -> Estimator:
        """Train on `data` for `scenario`; with `run`, record the run in a run folder.

        Every fit of the package comes here: `fit`, `adapt` and the experiment grid hand in their run folder.

        Parameters
        ----------
        data : RobotDataset or Prepared
            The recordings (``read_table``, ``simulate``), scaled and windowed here; or windows prepared once
            for several methods (``training.pipeline.prepare``), which then carry the scenario.
        scenario : Scenario, optional
            Which configurations are the labelled source and which the target (``get_scenario``,
            ``custom_scenario``); needed with a RobotDataset.
        run : RunFolder or path, optional
            Where the run is recorded (``runs.run_folder.RunFolder``): the checkpoint of every epoch,
            ``history.json``, then ``model.pt`` and ``metrics.json`` (the evaluation), the fingerprint of the
            data and the manifest of every file written. A path is a folder for this model alone (refused
            where it holds a run, unless `resume` or `overwrite`). None: nothing is written.
        resume : bool
            Continue from the checkpoint in the `run` path (a RunFolder says it itself).
        overwrite : bool
            Replace the run the `run` path holds (its files are deleted once the new run has its first
            checkpoint).
        progress : bool
            Progress bars and one line per epoch on stderr.
        log_dir : path, optional
            Also write every epoch's numbers as TensorBoard scalars under ``log_dir/<label>``.
        on_epoch : callable, optional
            Called with each epoch's record (its losses, steps, seconds) at the epoch's end.

        Returns
        -------
        Estimator
            self, fitted.

        Notes
        -----
        With ``label_select="uncertain"`` (or ``"diverse"``) DSVB trains half its epochs zero-shot, labels
        the target seconds it chooses by its posterior and trains on; prepared `data` then hold those labels,
        so that methods trained after it on them get the same ones.
        """
        if isinstance(data, Prepared):
            if scenario is not None and scenario != data.scenario:
                raise DataError("fit: prepared windows carry their scenario; give no other")
            prep = data
        else:
            if scenario is None:
                raise DataError("fit: give the scenario (get_scenario(n) or custom_scenario(source, target))")
            prep = prepare(data, scenario, self.settings(self.preset))
        if run is None:
            return self._train(prep, None, False, progress, log_dir, on_epoch)
        label = self.label_for(prep.preset)
        if isinstance(run, RunFolder):
            recorded = run.on_epoch(label)

            def each_epoch(record) -> None:
                recorded(record)
                if on_epoch is not None:
                    on_epoch(record)

            self._train(prep, run.model_dir(label), run.resume, progress, log_dir, each_epoch)
            run.save_model(self)
            return self
        with RunFolder(run, resume=resume, overwrite=overwrite, one_model=True) as folder:
            folder.check([label])
            folder.start(prep, [label], self.rnn, self.seed, estimators=[self])
            return self.fit(prep, run=folder, progress=progress, log_dir=log_dir, on_epoch=on_epoch)

    def _train(
        self,
        prep: Prepared,
        out_dir: Path | None,
        resume: bool,
        progress: bool,
        log_dir: Path | None,
        on_epoch=None,
    ) -> Estimator:
        """Train on `prep`.

        With `out_dir`, every epoch is checkpointed there (``checkpoint.pt``), logged in
        its ``history.json`` (and as TensorBoard scalars under `log_dir`), and `resume` continues from it;
        `on_epoch` is called with each epoch's record once it is checkpointed.
        """
        seed_everything(self.seed)  # the same seed gives every method the same initial weights where shapes allow
        prep_m = self._with_own_settings(prep)
        preset = prep_m.preset
        ds, t = prep.dataset, preset.train
        m = make_plan(self.trainer, ds.n_y, ds.n_x, preset.model, t, rnn=self.rnn, device=self.device)
        ck = Path(out_dir) / "checkpoint.pt" if out_dir is not None else None
        if resume and ck is not None and ck.exists():
            check_checkpoint(ck, m)
        t0 = time.perf_counter()
        log = EpochLog(out_dir, self.label_for(prep.preset), log_dir, on_epoch=on_epoch)
        common = dict(seed=self.seed, resume=resume, progress=progress, data_provenance=provenance(ds.meta), log=log)
        self.preset, self.scenario, self.scalers, self.plan, self.prep = preset, prep.scenario, prep.scalers, m, prep_m
        self._names_from(ds)
        state, epochs_before, prep_m = self.trainer.stages(self.trainer, self.label, m, prep_m, ck, common)
        log.close()
        if prep.target_labels is None and prep_m.target_labels is not None:
            # the seconds its posterior chose go back into the shared windows: methods trained next get them
            prep.__dict__.update(dataclasses.replace(prep_m, preset=prep.preset).__dict__)
        self.prep, self.fit_state, self.history = prep_m, state, log.records
        train_s = time.perf_counter() - t0
        steps = sum(int(r.get("steps", 0)) for r in log.records)
        self.meta = {
            "seed": self.seed,
            "train_seconds": train_s,
            "epochs_completed": epochs_before + state.epoch,
            "best_epoch": state.best_epoch if state.best_epoch < 0 else epochs_before + state.best_epoch,
            # what the training cost: this process's wall time (a resumed run: since it resumed), the
            # optimiser steps of every stage, the torch threads and the device
            "cost": {
                "train_s": round(train_s, 3),
                "steps": steps,
                "steps_per_s": round(steps / train_s, 3) if train_s > 0 else None,
                "threads": torch.get_num_threads(),
                "device": str(self.device),
            },
        }
        if prep_m.target_labels is not None:
            self.meta["target_labels"] = prep_m.target_labels
            if self.has_posterior and prep_m.target_labels.get("calibration"):
                self.calibrate(prep_m.dataset, prep_m.target_labels["calibration"])
        return self

    def _with_own_settings(self, prep: Prepared) -> Prepared:
        """`prep` under this model's settings (:meth:`settings`: the method's and the user's on its preset)."""
        preset = self.settings(prep.preset)
        return dataclasses.replace(prep, preset=preset) if preset != prep.preset else prep

    def expected_time(self, prep: Prepared) -> dict:
        """Estimate the training time of :meth:`fit` on `prep` before it trains.

        Parameters
        ----------
        prep : Prepared
            The windows it would train on.

        Returns
        -------
        dict
            ``{"steps", "s_per_step", "seconds", "more_stages"}``: the first stage's planned optimiser steps
            (with a warm start, its supervised steps and the joint stage's), the mean time of one (3 of each
            kind timed on a throwaway plan), their product, and whether stages follow it.
        """
        prep_m = self._with_own_settings(prep)
        preset, ds = prep_m.preset, prep.dataset
        plan = make_plan(self.trainer, ds.n_y, ds.n_x, preset.model, preset.train, rnn=self.rnn, device=self.device)
        out = expected_first_stage(self.trainer, plan, prep_m)
        return {**out, "more_stages": self.trainer.first_stage(self.label_for(prep.preset)) is not None}

    def read_recordings(self, data, columns=None, nan: str = "error", trust_pickle: bool | None = None) -> RobotDataset:
        """Read recordings of the model's measurements (states optional) from a table, a file or a folder.

        Parameters
        ----------
        data : pandas.DataFrame, str or Path
            A tidy table as a DataFrame, or a ``.csv``/``.parquet`` table, a pickle or a data folder.
        columns : ColumnMapping, str or Path, optional
            The table's column mapping (a TOML file); default: the mapping the model was trained with, else
            the table's own (a Parquet file of the package) or the simulated finger's layout.
        nan : {"error", "ffill"}
            What a NaN measurement gets: refused, or the last finite value before it.
        trust_pickle : bool, optional
            Open a pickle (it runs the code it holds).

        Returns
        -------
        RobotDataset
            The recordings, refused where their measurements are not the model's, converted into the model's
            units where they declare others (``meta["converted_units"]`` says which; ``data.units``).
        """
        import pandas as pd

        from .data.columns import ColumnMapping
        from .data.io import data_file, load_dataset
        from .data.tidy import CSV_SUFFIXES, PARQUET_SUFFIXES, tidy_dataset

        frame = isinstance(data, pd.DataFrame)
        if not frame:
            data_file(data, trust_pickle)  # a missing file or an untrusted pickle first
        if columns is not None:
            mapping = columns if isinstance(columns, ColumnMapping) else ColumnMapping.from_toml(columns)
        elif (getattr(self, "meta", None) or {}).get("columns"):
            mapping = ColumnMapping.from_dict(self.meta["columns"])
        else:
            mapping = None
        if mapping is not None and (frame or Path(data).suffix.lower() in (*PARQUET_SUFFIXES, *CSV_SUFFIXES)):
            if tuple(mapping.measurements) != tuple(self.measurement_names):
                raise DataError(
                    f"{columns or 'the run'}: measurements {list(mapping.measurements)}, but the model reads "
                    f"{list(self.measurement_names)}"
                )
            if mapping.split is None:
                mapping = dataclasses.replace(mapping, test_share=0.0)  # a recording to predict is not split
        if frame:
            ds, name = tidy_dataset(data, mapping, require_states=False, nan=nan), "the DataFrame"
        else:
            ds = load_dataset(data, mapping, trust_pickle=trust_pickle, require_states=False, nan=nan)
            name = str(data)
        if tuple(ds.measurement_names) != tuple(self.measurement_names):
            raise DataError(
                f"{name}: measurements {list(ds.measurement_names)}, but the model reads {list(self.measurement_names)}"
            )
        return self._in_model_units(ds, name)

    def _in_model_units(self, ds: RobotDataset, name: str = "the data") -> RobotDataset:
        """`ds` converted into the units this model was trained in (``meta["converted_units"]`` says what)."""
        from .data.units import in_units

        if (tuple(ds.measurement_names), tuple(ds.state_names)) != (self.measurement_names, self.state_names):
            return ds  # other columns: the callers' name checks say which
        return in_units(ds, self.measurement_units, self.state_units, name)[0]

    def predict_table(self, data, levels=(90.0,), nan: str = "error", columns=None):
        """Predict the states of every recording of `data`, one row per sample (a pandas DataFrame).

        Parameters
        ----------
        data : RobotDataset, pandas.DataFrame, str or Path
            Recordings with the model's measurements (states optional): a data set, or a table or file that
            :meth:`read_recordings` reads.
        levels : sequence of float
            Interval levels in percent.
        nan : {"error", "ffill"}
            What a NaN measurement gets: refused, or the last finite value before it.
        columns : ColumnMapping, str or Path, optional
            The column mapping of a table `data` (default: the one the model was trained with).

        Returns
        -------
        pandas.DataFrame
            ``time``, ``trial``, ``configuration`` and, per state, ``<name>_mean``, ``<name>_std``,
            ``<name>_lo_<L>``, ``<name>_hi_<L>`` in physical units (the mean only for a point estimate).

        Examples
        --------
        >>> est.predict_table("robot.csv")  # doctest: +SKIP
        """
        from .evaluation.states import states_frame

        self._check_fitted()
        if not isinstance(data, RobotDataset):
            data = self.read_recordings(data, columns=columns, nan=nan)
        else:
            data = self._in_model_units(data)
        return states_frame(self, data, levels=levels, nan=nan)

    def calibrate(
        self, dataset: RobotDataset, held_out: dict, level: float = 0.9, block_s: float | None = None
    ) -> dict:
        """Set the intervals by blocked split conformal on labelled seconds that training did not see.

        Parameters
        ----------
        dataset : RobotDataset
            Holds the Train recordings that `held_out` names, with their labels.
        held_out : dict
            {target configuration: [(first, last) seconds of its Train recording]}.
        level : float
            The level whose conformal quantile sets the std factor (``std_scale``).
        block_s : float, optional
            Length in seconds of the blocks the held-out stretches are cut into: the conformal rank counts
            blocks, not samples, since neighbouring samples share their errors. Default: 1 s, shorter where
            fewer than 10 s are held out (``evaluation.target_intervals.auto_block_s``).

        Returns
        -------
        dict
            ``evaluation.target_intervals.held_out_conformal``'s result, also kept in ``meta["calibration"]``:
            per group the quantile of |x - mean| / std at each kept level and the std factor q / z. `predict`'s
            table, `coverage`, `StateEstimator` and the exported step use it from then on.
        """
        self._check_fitted()
        if not self.has_posterior:
            raise DataError(f"{self.label} gives a point estimate, no std to calibrate; use a DSVB method")
        for what, have, want in (
            ("measurements", dataset.measurement_names, self.measurement_names),
            ("states", dataset.state_names, self.state_names),
        ):
            if tuple(have) != tuple(want):
                raise DataError(
                    f"calibrate: the data's {what} ({', '.join(have)}) are not the model's ({', '.join(want)})"
                )
        calibration = held_out_conformal(self, dataset, held_out, level, block_s)
        k = np.ones(len(self.state_names))
        for g, idx in self.state_groups.items():
            k[list(idx)] = calibration["factors"][g]
        self.meta["std_scale"] = k.tolist()
        self.meta["calibration"] = calibration
        return calibration

    def interval_scale(self, level: float) -> np.ndarray:
        """[n_x] the half-width of each state's central `level` interval, in units of the model's own std.

        The conformal quantile where the model was calibrated at that level (``calibrate`` keeps 0.5, 0.8,
        0.9 and 0.95), else the Gaussian's z times ``std_scale``.
        """
        k = self.std_scale * normal_quantile(0.5 + level / 2)
        quantiles = ((getattr(self, "meta", None) or {}).get("calibration") or {}).get("quantiles") or {}
        for g, idx in self.state_groups.items():
            q = quantiles.get(g, {}).get(f"{level:g}")
            if q is not None:
                k[list(idx)] = q
        return k

    def adaptation_windows(
        self,
        data: RobotDataset,
        source: RobotDataset | None = None,
        target=None,
        target_labels: float | None = None,
        label_select: str = "first",
        calibration_s: float = 0.0,
    ) -> Prepared:
        """Return the windows an adaptation of this model to the new recordings `data` trains on.

        Parameters
        ----------
        data : RobotDataset
            The new configurations' recordings, with the model's measurements and states (labels optional).
        source : RobotDataset, optional
            The data the model was trained on (their source configurations are used); default: those this
            estimator was fitted on (a loaded one has none: give them).
        target : sequence of str, optional
            The configurations of `data` to adapt to (default: all).
        target_labels : float, optional
            Labelled seconds of each target configuration's Train split (default: none, unlabelled).
        label_select : {"first", "spread", "uncertain", "diverse"}
            Which seconds are labelled (``uncertain`` and ``diverse``: where this model's posterior is least
            sure).
        calibration_s : float
            The last seconds of the labelled ones, held out from training to set the intervals.

        Returns
        -------
        Prepared
            The model's source and the new target, scaled with this model's scalers (its units stay).
        """
        self._check_fitted()
        if source is None:
            if self.prep is None:
                raise DataError("adapt: a loaded model keeps no data; give source=, the data it was trained on")
            source = self.prep.dataset
        targets = tuple(target or data.configurations)
        unknown = [c for c in targets if c not in data.configurations]
        if unknown:
            raise DataError(
                f"adapt: target {unknown[0]!r} is not a configuration of the data ({', '.join(data.configurations)})"
            )
        missing = [c for c in self.scenario.source if c not in source.configurations]
        if missing:
            raise DataError(f"adapt: the source data lack the model's source configuration {missing[0]!r}")
        if calibration_s and not (target_labels and calibration_s < target_labels):
            raise DataError(
                f"adapt: calibration_s={calibration_s:g} needs target_labels above it (the held-out seconds are a "
                "part of the labelled ones)"
            )
        data = self._in_model_units(data, "the new recordings")
        dataset = merge_for_adaptation(source, self.scenario.source, data, targets)
        scenario = custom_scenario(self.scenario.source, targets, name=f"{self.scenario.name}-adapted")
        base = prepare(
            dataset, scenario, with_overrides(self.preset, train={"target_label_s": 0.0}), scalers=self.scalers
        )
        if not target_labels:
            return base
        preset = with_overrides(
            self.preset,
            train={"target_label_s": target_labels, "label_select": label_select, "calibration_s": calibration_s},
        )
        if label_select in ACTIVE_LABEL_SELECTIONS:
            return self.label_by_posterior(base, preset)  # this model's posterior chooses the seconds
        t = preset.train
        labelled = with_target_labels(
            dataset, scenario, target_labels, label_select, t.label_segment_s, held_out_s=calibration_s
        )
        return dataclasses.replace(label_target(base, labelled), preset=preset)

    def default_joint_epochs(self, prep: Prepared) -> int:
        """Return the joint stage's epochs of an adaptation on `prep`: ``JOINT_SHARE`` of the model's main stage."""
        return max(1, round(JOINT_SHARE * planned_epochs(self.preset.train, prep.windows.n_source)))

    def adapt(
        self,
        data: RobotDataset | Prepared,
        joint_epochs: int | None = None,
        run: RunFolder | None = None,
        progress: bool = True,
        log_dir: Path | None = None,
        **windows,
    ) -> Estimator:
        """Continue this fitted model on new recordings (its source and a new target, scaled with its scalers).

        DSVB: `joint_epochs` epochs of its own objective on the source and the new target windows (the
        adversarial term sees the new configuration), then, where the target holds labelled seconds,
        the adaptation stage of ``dsvb+-ft`` on the target windows alone. A regressor: fine-tuned on the
        labelled target windows (which it needs). The model then holds the new scenario. Where the target
        holds seconds held out from training (``calibration_s``), a DSVB model's intervals are set on them
        (:meth:`calibrate`).

            est.adapt(new_recordings, source=training_data, target_labels=30)

        Parameters
        ----------
        data : RobotDataset or Prepared
            The new configurations' recordings (windowed by :meth:`adaptation_windows` with the keywords
            `windows`), or the windows :meth:`adaptation_windows` made.
        joint_epochs : int, optional
            Epochs of the joint stage (DSVB; default: :meth:`default_joint_epochs`).
        run : RunFolder, optional
            The started run folder to record the adaptation in (``runs.run_folder.RunFolder``): checkpoints,
            history, ``model.pt`` and ``metrics.json``, in its folder for this model's label; with its
            `resume`, the adaptation continues from its checkpoint.
        progress, log_dir
            As in :meth:`fit`.
        **windows
            ``source``, ``target``, ``target_labels``, ``label_select``, ``calibration_s`` of
            :meth:`adaptation_windows`, where `data` are recordings.

        Returns
        -------
        Estimator
            self, adapted (``meta["adapted"]``: its epochs, seconds and labels).
        """
        if isinstance(data, Prepared):
            if windows:
                raise DataError(f"adapt: prepared windows carry their labels; give no {', '.join(windows)}")
            prep = data
        else:
            prep = self.adaptation_windows(data, **windows)
        if joint_epochs is None:
            joint_epochs = self.default_joint_epochs(prep)
        self._check_fitted()
        t = prep.preset.train.replace(epochs=max(1, int(joint_epochs)), min_source_batches=0)
        prep = dataclasses.replace(prep, preset=dataclasses.replace(prep.preset, train=t))
        out_dir = run.model_dir(self.label) if run is not None else None
        ck = out_dir / "checkpoint.pt" if out_dir is not None else None
        log = EpochLog(out_dir, self.label, log_dir, on_epoch=run and run.on_epoch(self.label))
        common = dict(
            seed=self.seed,
            resume=bool(run and run.resume),
            progress=progress,
            data_provenance=provenance(prep.dataset.meta),
            log=log,
        )
        t0 = time.perf_counter()
        state, before = continue_training(self.plan, prep, self.has_posterior, self.label, ck, common)
        log.close()
        train_s = time.perf_counter() - t0
        steps = sum(int(r.get("steps", 0)) for r in log.records)
        self.scenario, self.prep, self.fit_state, self.history = prep.scenario, prep, state, log.records
        # a calibration of the network before the adaptation says nothing of the network after it
        self.meta = {
            **{k: v for k, v in self.meta.items() if k not in ("std_scale", "calibration")},
            "adapted": {"epochs": before + state.epoch, "train_seconds": train_s, "target_labels": prep.target_labels},
            "cost": {
                "train_s": round(train_s, 3),
                "steps": steps,
                "steps_per_s": round(steps / train_s, 3) if train_s > 0 else None,
                "threads": torch.get_num_threads(),
                "device": str(self.device),
            },
        }
        calibration = (prep.target_labels or {}).get("calibration")
        if calibration and self.has_posterior:
            self.calibrate(prep.dataset, calibration)
        if run is not None:
            run.save_model(self)
        return self

    def label_by_posterior(self, prep: Prepared, preset: Preset) -> Prepared:
        """Label the target seconds that this DSVB's posterior chooses under `preset`'s label settings.

        The seconds are where it is least sure of the state (``training.pipeline.label_by_posterior``). `prep`
        takes the labels too (in place), so that methods trained next on it get the same ones; returned with
        `preset`.
        """
        self._check_fitted()
        labelled = label_by_posterior(self.plan, dataclasses.replace(prep, preset=preset))
        prep.__dict__.update(dataclasses.replace(labelled, preset=prep.preset).__dict__)
        return labelled

    def _names_from(self, ds: RobotDataset) -> None:
        self.measurement_names, self.measurement_units = tuple(ds.measurement_names), tuple(ds.measurement_units)
        self.state_names, self.state_units = tuple(ds.state_names), tuple(ds.state_units)
        self.state_groups = {k: tuple(v) for k, v in ds.state_groups.items()}

    # ------------------------------------------------------------------ prediction
    def predict_scaled(self, y_scaled: torch.Tensor) -> torch.Tensor:
        """Scaled states [B, T, n_x] of scaled measurement windows [B, T, n_y] (the test-time rule)."""
        self._check_fitted()
        return self.plan.predict(y_scaled)

    def _scaled_series(self, y: np.ndarray) -> np.ndarray:
        y = np.asarray(y, dtype=np.float64)
        if y.ndim not in (2, 3) or y.shape[-1] != len(self.measurement_names):
            raise DataError(
                f"measurements of shape {list(y.shape)}: expected [T, {len(self.measurement_names)}] "
                f"or [N, T, {len(self.measurement_names)}] ({', '.join(self.measurement_names)})"
            )
        scaled = self.scalers.y.transform(y.reshape(-1, y.shape[-1])).reshape(y.shape)
        plausible_for_model(y, scaled, self.measurement_names)
        return scaled.astype(np.float32)

    def predict(self, y: np.ndarray, whole: bool = False, full: bool = False, nan: str = "error") -> Prediction:
        """States of measurements in physical units.

        Parameters
        ----------
        y : array, [T, n_y] or [N, T, n_y]
            Raw measurements in the training data's units and order (``measurement_names``). [T, n_y] is
            a recording: windows of the training length stitched as at test time (T' = seq_len + (W - 1)
            * eval_stride); [N, T, n_y] are N windows, each filtered from a fresh memory.
        whole : bool
            One pass over the whole recording instead of stitched windows.
        full : bool
            A prediction for every sample of the recording (T' = T), see ``predict_series``.
        nan : {"error", "ffill"}
            A NaN measurement is refused (DataError naming the sample) or takes the last finite value
            before it ("ffill"); a NaN never turns silently into a NaN state.

        Returns
        -------
        Prediction
            ``loc`` [T', n_x] and, for DSVB, ``scale`` [T', n_x] (None for the point-estimate baselines).
        """
        self._check_fitted()
        y = finite_measurements(np.asarray(y, dtype=np.float64), nan, self.measurement_names)
        y_s, t, xs = self._scaled_series(y), self.preset.train, self.scalers.x
        if self.has_posterior:

            def rule(part):
                out = self.net.posterior_mean(part.to(self.device))
                return torch.cat([out["loc"], out["scale"]], dim=-1)
        else:
            rule = self.predict_scaled
        out = (
            predict_windows(rule, y_s)
            if y_s.ndim == 3
            else predict_series(rule, y_s, t.seq_len, t.eval_stride, whole=whole, full=full)
        )
        n_x = len(self.state_names)
        loc = xs.inverse_transform(out[..., :n_x].reshape(-1, n_x)).reshape(*out.shape[:-1], n_x)
        if not self.has_posterior:
            return Prediction(loc, None)
        scale = xs.inverse_scale(out[..., n_x:].reshape(-1, n_x)).reshape(*out.shape[:-1], n_x)
        return Prediction(loc, scale)

    def sample_posterior(self, y: np.ndarray, num_samples: int, seed: int = 0, whole: bool = False) -> np.ndarray:
        """Sample posterior state paths of one recording, in physical units (DSVB only).

        Parameters
        ----------
        y : array [T, n_y]
            Measurements of one recording, physical units.
        num_samples : int
            Paths to draw.
        seed : int
            Seed of the draws.
        whole : bool
            One window over the whole recording instead of stitched windows.

        Returns
        -------
        numpy.ndarray
            ``[num_samples, T', n_x]``: T' = seq_len + (W - 1) * eval_stride, the span of the W stitched
            windows (T with `whole`), as :meth:`predict` gives.
        """
        self._check_fitted()
        if not self.has_posterior:
            raise DataError(f"{self.label} gives a point estimate, no posterior to sample; use a DSVB method")
        t = self.preset.train
        y_s = self._scaled_series(y)
        if y_s.ndim != 2:
            raise DataError(f"sample_posterior takes one recording [T, n_y], got shape {list(np.shape(y))}")
        s = series_posterior(self.net, y_s, int(num_samples), t.seq_len, t.eval_stride, whole=whole, seed=seed)[
            "samples"
        ]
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
        """Measure the RMSE per domain, state group and configuration on the Test split.

        Parameters
        ----------
        dataset : RobotDataset, optional
            The data to measure on (default: the data the estimator was fitted on; a loaded one needs it).
        whole : bool
            Predict each recording in one window instead of stitched windows.

        Returns
        -------
        dict
            ``{"source": {...}, "target": {...}, "configurations": {...}}``: ``rmse`` (scaled), and per state
            group ``rmse_<group>`` and, where its states share a unit, ``rmse_<group>_phys`` in that unit
            (``evaluation.point.evaluate``).
        """
        self._check_fitted()
        data = self._data_or(dataset, "evaluate")
        t = self.preset.train
        return evaluate(self.predict_scaled, data, self.scenario, self.scalers, t.seq_len, t.eval_stride, whole=whole)

    def coverage(self, dataset: RobotDataset | None = None, level: float = 0.9, split: str = "Test") -> dict:
        """Measure the share of the labelled states inside the `level` interval, per domain and state group.

        The interval is the encoder Gaussian's along the mean path (:meth:`predict`), scaled by
        :attr:`std_scale`. DSVB only; the baselines give no interval.

        Parameters
        ----------
        dataset : RobotDataset, optional
            The data to measure on (default: the data the estimator was fitted on).
        level : float
            Interval level in (0, 1).
        split : {"Test", "Train"}
            The split whose labelled states are counted.

        Returns
        -------
        dict
            ``{"source": {"force": 0.93, ...}, "target": {...}}``.
        """
        self._check_fitted()
        if not self.has_posterior:
            raise DataError(f"{self.label} gives a point estimate, no interval to cover the states; use a DSVB method")
        return domain_coverage(self, self._data_or(dataset, "coverage"), level, split)

    def domain_gap(self, dataset: RobotDataset | None = None, seed: int = 0) -> dict:
        """Measure how far apart the source and target look to this model.

        The balanced accuracy on the Test split of a small classifier that tells target windows from source ones by the
        model's recurrent states (``evaluation.domain_gap``; 0.5: alike, 1: every window told apart). Returns
        ``{"accuracy", "train_windows", "test_windows"}``.
        """
        self._check_fitted()
        data = self._data_or(dataset, "domain_gap")
        t = self.preset.train
        return measure_domain_gap(self.plan.hidden, data, self.scenario, self.scalers, t.seq_len, t.stride, seed)

    # ------------------------------------------------------------------ persistence
    def save(self, out_dir: Path) -> Path:
        """Save the model: weights, scalers, names and resolved settings, in one file loadable with weights_only=True.

        Parameters
        ----------
        out_dir : path
            The model folder (created if absent); the file is written atomically.

        Returns
        -------
        pathlib.Path
            ``out_dir/model.pt``.
        """
        self._check_fitted()
        payload = {
            "format": MODEL_FORMAT,
            "version": __version__,
            "method": self.trainer.name,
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
            "modules": {k: m.state_dict() for k, m in self.plan.modules.items()},
            "meta": json.dumps(self.meta),
        }
        path = Path(out_dir) / "model.pt"
        save_atomic(payload, path)
        write_checksum(path)
        return path

    @classmethod
    def load(cls, path: Path, device="cpu") -> Estimator:
        """Load a saved model to predict on `device`, whatever device it was trained on.

        Parameters
        ----------
        path : path
            A ``model.pt`` or the folder holding it.
        device : str or torch.device
            ``cpu``, ``cuda``, ``cuda:N`` or ``auto``.

        Returns
        -------
        Estimator
            Fitted: it predicts, samples, evaluates (given the data) and saves; a file that is not a model
            of this version is a one-line DataError.
        """
        path = Path(path)
        if path.is_dir():
            path = path / "model.pt"
        if not path.exists():
            raise FileNotFoundError(f"no saved model at {path}")
        d = read_torch_file(path, "dsvb_pyro model file")
        fmt = d.get("format")
        if isinstance(fmt, str) and fmt.startswith("dsvb_pyro.model/") and fmt != MODEL_FORMAT:
            raise DataError(
                f"{path}: a model file of format {fmt!r}, written by dsvb_pyro {d.get('version', '?')}; this "
                f"version ({__version__}) reads {MODEL_FORMAT!r}: load it with the version that wrote it"
            )
        if fmt != MODEL_FORMAT:
            found = f"format {d['format']!r}" if "format" in d else f"no 'format' entry; keys {sorted(map(str, d))[:6]}"
            raise DataError(f"{path}: not a dsvb_pyro model file ({found}, expected format {MODEL_FORMAT!r})")
        verify_checksum(path)  # a model of this format whose bytes were changed after it was saved
        try:
            preset = from_dict(json.loads(d["preset"]))
            sc = json.loads(d["scenario"])
            label = label_of(d["method"], d["rnn"], preset.train)
            spec = REGISTRY.get(label) or MethodSpec(label, d["method"], d["rnn"])
            est = cls(spec, preset=preset, seed=json.loads(d["meta"]).get("seed", 0), device=device)
            est.preset = preset  # as trained: the method's settings are in it already
            m = make_plan(d["method"], d["n_y"], d["n_x"], preset.model, preset.train, rnn=d["rnn"], device=est.device)
            check_shapes(path, d["modules"], m, "model file", "train it again")
            for k, mod in m.modules.items():
                mod.load_state_dict(d["modules"][k])
                mod.eval()
            est.plan, est.prep, est.fit_state = m, None, None
            est.scenario = Scenario(sc["name"], tuple(sc["source"]), tuple(sc["target"]), sc.get("number"))
            est.scalers = Scalers(scaler_from_dict(d["scalers"]["y"]), scaler_from_dict(d["scalers"]["x"]))
            est.measurement_names, est.state_names = tuple(d["measurement_names"]), tuple(d["state_names"])
            est.measurement_units = tuple(d.get("measurement_units") or [""] * len(est.measurement_names))
            est.state_units = tuple(d["state_units"])
            est.state_groups = {k: tuple(v) for k, v in json.loads(d["state_groups"]).items()}
            est.meta = json.loads(d["meta"])
        except DataError:
            raise
        except KeyError as exc:
            raise DataError(f"{path}: incomplete dsvb_pyro model file: no {exc} entry") from None
        except Exception as exc:  # noqa: BLE001 - bad JSON, wrong types, an unknown method or settings in a damaged file
            raise DataError(
                f"{path}: damaged dsvb_pyro model file ({' '.join(f'{type(exc).__name__}: {exc}'.split())[:160]})"
            ) from None
        _check_against_run(path, est)
        return est


def _check_against_run(path: Path, est: Estimator) -> None:
    """Refuse a model.pt that is not the one its run folder trained.

    The run's fingerprint (in the model's folder, or the run folder above it) records the data, seed and
    methods it trained with.
    """
    from .runs import fingerprint

    for folder in (path.parent, path.parent.parent):
        try:
            fp = fingerprint.read(folder)
        except DataError:
            fp = None  # an unreadable fingerprint: --resume names it; the model itself is verified
        if fp is None:
            continue
        problem = fingerprint.model_mismatch(fp, est.meta, est.label, path.parent.name)
        if problem:
            raise DataError(
                f"{path}: not the model the run in {folder} trained ({problem}): a model file copied in from another "
                "run; put the run's own model back, or load this one from a folder of its own"
            )
        return


def expected_time_line(estimators, labels, prep) -> str:
    """Say, before training, how long each model should take (from 3 of its steps timed): `fit`'s line.

    Parameters
    ----------
    estimators : list of Estimator
        The unfitted estimators `fit` will train, in order.
    labels : list of str
        Their labels.
    prep : Prepared
        The windows they train on.

    Returns
    -------
    str
        ``expected training time: about N s (label N s (S steps of T s); ...)``.
    """
    parts, total, more = [], 0.0, False
    for est, label in zip(estimators, labels):
        e = est.expected_time(prep)
        total += e["seconds"]
        more |= e["more_stages"]
        parts.append(f"{label} {e['seconds']:.0f} s ({e['steps']} steps of {e['s_per_step']:.3f} s)")
    return (
        f"expected training time: about {total:.0f} s ({'; '.join(parts)}; 3 steps of each timed here"
        + ("; first stages only, the second stages come on top" if more else "")
        + ")"
    )
