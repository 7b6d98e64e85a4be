"""What `adapt` does: a saved run, continued on a new configuration's recordings, into a new run folder.

The source data are the run's own: the path it recorded, checked against the data hash of its
fingerprint (a moved or edited file is refused, naming it). The new recordings join them as the target;
everything is scaled with the saved model's scalers (its units stay the same). Training continues from
the saved weights (``Estimator.adapt``).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

from ..data.requests import load_data_file
from ..data.schema import DataError, RobotDataset
from ..estimator import JOINT_SHARE, Estimator  # noqa: F401  (the command names the default)
from ..evaluation.model_folders import find_model, resolve_dataset
from ..evaluation.target_intervals import calibration_line
from ..runs import fingerprint
from ..runs.run_folder import RunFolder


@dataclass
class AdaptResult:
    out: Path
    label: str
    metrics: dict
    source: str
    target: tuple
    train_s: float
    epochs: int
    groups: dict


def _source_data(est: Estimator, model_dir: Path, trust_pickle, path: Path | None) -> tuple[RobotDataset, str]:
    """The data of the model's source configurations, found where it recorded them (or at `path`, the user's
    --source-data) and checked against the hash it recorded of them.

    A model that was itself adapted holds two files' configurations: its source ones are in the data its
    own model was trained on (``meta["source_data"]``), hashed at its adaptation (``meta["source_hash"]``).
    """
    adapted = est.meta.get("adapted_from")
    if path is None and adapted:
        path = est.meta.get("source_data")
        path = Path(path) if path else None
    ds, where = resolve_dataset(
        est, model_dir, data=path, progress=False, trust_pickle=trust_pickle, flag="--source-data"
    )
    if adapted:
        recorded, configurations = est.meta.get("source_hash"), est.scenario.source
    else:
        fp = fingerprint.read(model_dir.parent) or fingerprint.read(model_dir)
        recorded = est.meta.get("data_hash") or (fp or {}).get("data_hash")
        configurations = est.scenario.configurations
    missing = [c for c in est.scenario.source if c not in ds.configurations]
    if missing:
        raise DataError(
            f"the source data at {where} lack the model's source configuration {missing[0]!r}; give the data it was "
            "trained on with --source-data"
        )
    if recorded:
        now = fingerprint.data_hash(ds, configurations)
        if now != recorded:
            raise DataError(
                f"the source data at {where} are not those {model_dir} was trained on (their hash differs: "
                "the file was edited or replaced); put the training data back, give them with --source-data, or "
                "train a new model with fit"
            )
    return ds, where


@dataclass
class AdaptRequest:
    """Which model to adapt to which new recordings: the options of `python -m dsvb_pyro.adapt`, one field each."""

    model: Path  # a model folder (or its model.pt)
    data: Path  # the new configurations' recordings
    out: Path  # the new run folder
    columns: Path | None = None
    source_data: Path | None = None  # where the model's training data are now (default: where it recorded them)
    target: tuple | None = None  # default: every configuration of `data`
    target_labels: float | None = None
    label_select: str = "first"
    calibration_seconds: float | None = None
    epochs: int | None = None
    resume: bool = False
    overwrite: bool = False
    log_dir: Path | None = None
    no_progress: bool = False
    trust_pickle: bool = False


def run(req: AdaptRequest, say=print) -> AdaptResult:
    model_dir = find_model(req.model)
    est = Estimator.load(model_dir)
    out = Path(req.out)
    label = est.label
    with RunFolder(out, resume=req.resume, overwrite=req.overwrite) as run:
        run.check([label])  # before any data is read
        trust = True if req.trust_pickle else None
        source, source_path = _source_data(est, model_dir, trust, req.source_data)
        new = load_data_file(req.data, req.columns, trust)
        targets = tuple(req.target or new.configurations)
        unknown = [c for c in targets if c not in new.configurations]
        if unknown:
            raise DataError(
                f"--target {unknown[0]!r}: not a configuration of {req.data} ({', '.join(new.configurations)})"
            )
        held_out = req.calibration_seconds or 0.0
        if held_out and not (req.target_labels and held_out < req.target_labels):
            raise DataError(
                f"--calibration-seconds {held_out:g} needs --target-labels above it: the held-out seconds are a "
                "part of the labelled ones"
            )
        prep = est.adaptation_windows(
            new,
            source=source,
            target=targets,
            target_labels=req.target_labels,
            label_select=req.label_select,
            calibration_s=held_out,
        )
        scenario, dataset = prep.scenario, prep.dataset
        joint = req.epochs or est.default_joint_epochs(prep)
        say(f"model: {model_dir} ({label}); source {'+'.join(scenario.source)} from {source_path}")
        say(
            f"target: {'+'.join(targets)} from {req.data}; {prep.windows.n_target} windows"
            + (
                f", {req.target_labels:g} s labelled per configuration ({req.label_select})"
                if req.target_labels
                else ", unlabelled"
            )
        )
        if dataset.meta.get("converted_units"):
            say(f"converted into the model's units: {'; '.join(dataset.meta['converted_units'])}")
        say(
            f"adapting: {joint} joint epochs on source and target"
            + (", then the target stage" if req.target_labels and est.has_posterior else "")
        )
        t0 = time.perf_counter()
        provenance = {
            "data": str(req.data),
            "source_data": source_path,
            "source_hash": fingerprint.data_hash(source, scenario.source),
            "adapted_from": str(model_dir),
            "columns": new.meta.get("column_mapping"),
        }
        run.start(prep, [label], est.rnn, est.seed, provenance=provenance)
        est.adapt(prep, joint, run=run, progress=not req.no_progress, log_dir=req.log_dir)
        if est.meta.get("calibration"):
            say(calibration_line(est.meta["calibration"]))
        run.finish(
            config={
                "adapted_from": str(model_dir),
                "source_data": source_path,
                "command": " ".join(["python -m dsvb_pyro.adapt", *sys.argv[1:]]),
            }
        )
        metrics = run.results[label]
        return AdaptResult(
            out,
            label,
            metrics,
            source_path,
            targets,
            time.perf_counter() - t0,
            est.meta["adapted"]["epochs"],
            dataset.state_groups,
        )
