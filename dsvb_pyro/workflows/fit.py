"""What `fit` does: check the run folder and the settings, read the data, train every method, evaluate, save.

:func:`run` takes a :class:`FitRequest` (what `python -m dsvb_pyro.fit` asks, field by option) and returns
a :class:`FitResult`; the lines it says on the way
(what was read, how it is scaled, what trains) go to `say`. The run is written through its run folder
(``runs.run_folder.RunFolder``): everything the command line asks of the folder is checked before anything
is read or written, under the folder's lock, held to the last file; an old run that ``--overwrite``
replaces stays until the new one has its first checkpoint. Where several methods train, the model to
deploy is chosen on the held-out labelled target seconds (``evaluation.deploy``).
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..config import (
    ACTIVE_LABEL_SELECTIONS,
    get_preset,
    parse_settings,
    setting_fields,
    split_settings,
    with_overrides,
)
from ..data.requests import (
    DataRequest,
    ScenarioRequest,
    WindowRequest,
    load_data,
    sampling_warnings,
    scenario_of,
    window_overrides,
)
from ..data.schema import DataError
from ..estimator import Estimator, expected_time_line
from ..evaluation.deploy import FILE as DEPLOY_FILE
from ..evaluation.deploy import choose_for_run
from ..evaluation.point import metric_key, outside_ranges, range_warnings
from ..evaluation.target_intervals import calibration_line, coverage_line
from ..methods import fit_label
from ..runs.folder import RefusedError
from ..runs.run_folder import RunFolder
from ..training.device import resolve_device, thread_plan
from ..training.loop import planned_epochs, source_batches
from ..training.pipeline import prepare
from ..training.trainers import pretrained_label


@dataclass
class FitRequest:
    """What to train and where: the options of `python -m dsvb_pyro.fit`, one field each (``fit --help``)."""

    data: DataRequest = field(default_factory=DataRequest)
    scenario: ScenarioRequest = field(default_factory=ScenarioRequest)
    windows: WindowRequest = field(default_factory=WindowRequest)
    method: tuple = ("dsvb+", "gru")  # short names or labels
    rnn: str = "gru"
    preset: str = "fast"
    scaling: str = "standard"
    seed: int = 0
    device: str = "auto"
    threads: int | None = None
    out: Path | None = None  # default runs/<scenario>-<preset>-seed<seed>
    resume: bool = False
    overwrite: bool = False
    no_progress: bool = False
    log_dir: Path | None = None
    epochs: int | None = None
    target_labels: float | None = None  # labelled seconds of each target configuration
    set: tuple = ()  # NAME=VALUE training or model settings (config.setting_fields)


@dataclass
class FitResult:
    results: dict  # label -> evaluate() metrics
    summary: dict  # label -> {"dir", seed, epochs, ...}
    groups: dict  # state group -> indices
    scaling: str
    notes: list
    out: Path
    wall_s: float
    models: list = field(default_factory=list)
    gaps: dict = field(default_factory=dict)  # label -> Estimator.domain_gap() (None where not measured)


def warn(message: str) -> None:
    print(f"warning: {message}", file=sys.stderr, flush=True)


#: Settings `fit` has an option of its own for: `--set` refuses them and names the option.
OWN_OPTIONS = {
    "scaling": "--scaling",
    "epochs": "--epochs",
    "target_label_s": "--target-labels",
    "seq_len": "--window",
    "stride": "--stride",
    "eval_stride": "--eval-stride",
}
#: Settings that act on labelled target seconds only, and what they do.
_NEED_LABELS = {
    "calibration_s": "the calibration holds out a part of the labelled seconds",
    "labelled_share": "without labelled target seconds there is nothing to share",
    "pretrain_labels": "without labelled target seconds there is nothing to adapt on",
}


def settings_overrides(req: FitRequest) -> tuple[dict, dict]:
    """(training, model) settings a request gives over the preset's, checked against each other (their
    ranges: config.TrainConfig and ModelConfig, when they are applied)."""
    given = parse_settings(req.set)
    for name, option in OWN_OPTIONS.items():
        if name in given:
            raise DataError(f"--set {name}: fit has an option of its own for it: give {option}")
    sets = split_settings(given)
    over = {"scaling": req.scaling, **sets["train"]}
    if req.epochs is not None:  # exactly that many epochs, however few steps they are
        over.update(epochs=req.epochs, min_source_batches=0)
    if req.target_labels:
        over["target_label_s"] = req.target_labels
    else:
        defaults = setting_fields()
        for name, why in _NEED_LABELS.items():
            if name in given and given[name] != defaults[name][1]:
                raise DataError(f"--set {name} needs --target-labels: {why}")
    if over.get("pretrain_labels") is False and all(
        pretrained_label(fit_label(m, req.rnn)) is None for m in req.method
    ):
        raise DataError("--set pretrain_labels=false changes dsvb+-ft only (its first stage): add --method dsvb+-ft")
    return over, sets["model"]


def metric_notes(results: dict, dataset, scenario, split: str = "Test") -> list[str]:
    """Why a metric of the table is not defined: one line per domain (and state group) without labels."""
    import numpy as np

    def undefined(v) -> bool:
        return v is None or (isinstance(v, float) and not math.isfinite(v))

    notes = []
    for domain, cfgs in (("source", scenario.source), ("target", scenario.target)):
        missing = {k for m in results.values() for k, v in m[domain].items() if k.startswith("rmse") and undefined(v)}
        if not missing:
            continue
        mask = np.concatenate([dataset.get(c, split).mask for c in cfgs])
        if not mask.any():
            notes.append(f"{domain}: no labelled state in the {split} split ({'+'.join(cfgs)}), RMSE not defined")
            continue
        for group, idx in dataset.state_groups.items():
            if not mask[:, list(idx)].any():
                notes.append(
                    f"{domain}: no labelled {group} state in the {split} split ({'+'.join(cfgs)}), its RMSE not defined"
                )
    return notes


def _samples_and_seconds(n: int, interval: float | None) -> str:
    return f"{n} sample{'s' if n != 1 else ''}" + (f" = {n * interval:.3g} s" if interval else "")


def run(req: FitRequest, say=print) -> FitResult:
    """Train, evaluate and save every method of the request `req`."""
    from ..data.scaling import describe_scaling, wrap_lines
    from ..data.timing import dataset_interval

    device = resolve_device(req.device)
    threads, warning = thread_plan(req.threads)
    if warning:
        warn(warning)
    import torch

    torch.set_num_threads(threads)
    preset = get_preset(req.preset)
    train_over, model_over = settings_overrides(req)
    scenario = scenario_of(req.scenario)
    # The user's settings beat a method's own (dsvb+ --set posterior_label_weight=3 trains alpha 3).
    estimators = [
        Estimator(fit_label(choice, req.rnn), preset=preset, seed=req.seed, device=device, train=dict(train_over))
        for choice in dict.fromkeys(req.method)
    ]
    labels = [e.label_for(with_overrides(preset, train=train_over)) for e in estimators]
    if len(set(labels)) < len(labels):
        raise RefusedError(
            f"--method {' '.join(req.method)} names one model twice ({', '.join(labels)}): give each once"
        )
    out = req.out or Path("runs") / f"{scenario.name}-{preset.name}-seed{req.seed}"
    with RunFolder(out, resume=req.resume, overwrite=req.overwrite, measure_gap=True, warn=warn) as run:
        run.check(labels, also=(DEPLOY_FILE,))  # before any data is read
        if device.type == "cpu" and any(e.has_posterior for e in estimators):
            from ..models.native import build_in_background

            build_in_background()  # a first build of DSVB's compiled loops runs while the data are read
        t0 = time.perf_counter()
        progress = not req.no_progress
        dataset, data_path = load_data(req.data, preset.data, progress=progress)
        scenario.validate(dataset)
        train_over.update(window_overrides(req.windows, dataset, scenario.configurations))
        preset = with_overrides(preset, train=train_over, model=model_over)
        for line in sampling_warnings(dataset, scenario.configurations):
            warn(line)
        prep = prepare(
            dataset, scenario, preset, warn=warn, drop_constant=req.data.drop_constant, max_abs=req.data.max_abs
        )
        dataset = prep.dataset  # without the columns --drop-constant dropped
        try:
            interval = dataset_interval(dataset, scenario.configurations)
        except DataError:
            interval = None
        # Where the data came from, so that `ppc`, `predict` and `adapt` find them again.
        provenance = {
            "data": str(data_path),
            "columns": dataset.meta.get("column_mapping"),
            "sampling_interval_s": interval,
        }
        run.start(prep, labels, req.rnn, req.seed, provenance=provenance, estimators=estimators)
        scaling = describe_scaling(preset.train.scaling, scenario)
        t = preset.train
        say(
            f"data: {data_path} ({len(dataset.configurations)} configurations); scenario {scenario.name}: "
            f"source {'+'.join(scenario.source)} -> target {'+'.join(scenario.target)}; preset {preset.name}; seed "
            f"{req.seed}"
        )
        say(f"scaling: {scaling}")
        for line in wrap_lines(dataset, scenario, prep.scalers.y):
            say(line)
        say(f"device: {device}, {threads} torch thread{'s' if threads > 1 else ''}")
        say(
            f"training windows: {prep.windows.n_source} source, {prep.windows.n_target} target "
            f"(length {_samples_and_seconds(t.seq_len, interval)}, "
            f"stride {_samples_and_seconds(t.stride, interval)}; "
            f"test windows stitched at stride {_samples_and_seconds(t.eval_stride, interval)})"
        )
        n_source = prep.windows.n_source
        if planned_epochs(t, n_source) > t.epochs:
            say(
                f"budget: {planned_epochs(t, n_source)} epochs, not {t.epochs}: {n_source} source windows "
                f"make {source_batches(t, n_source)} batches of {t.batch_size} per epoch, and the preset trains at "
                "least "
                f"{t.min_source_batches} (--epochs N for exactly N epochs)"
            )
        if t.target_label_s:
            when = ""
            if t.label_select in ACTIVE_LABEL_SELECTIONS:
                when = (
                    " (chosen after half the epochs)"
                    if t.pretrain_labels
                    else " (chosen after the zero-shot first stage of dsvb+-ft)"
                )
            held = (
                f", the last {t.calibration_s:g} s of them held out from training: half set the intervals, half "
                "choose the model to deploy"
                if t.calibration_s
                else ""
            )
            say(
                f"target labels: {t.target_label_s:g} s of each target configuration's Train split, "
                f"{t.label_select}{when}{held}; the rest unlabelled"
            )
        say(expected_time_line(estimators, labels, prep))
        ranges = outside_ranges(dataset, scenario, prep.scalers)
        for line in range_warnings(ranges, clip=prep.scalers.x.clip):
            warn(line)
        trained = {}
        for model in estimators:
            model.fit(prep, run=run, progress=progress, log_dir=req.log_dir)
            cost = model.meta["cost"]
            say(
                f"{model.label}: trained in {cost['train_s']:.0f} s "
                f"({cost['steps']} steps, {model.meta['epochs_completed']} epochs)"
            )
            if model.meta.get("calibration"):
                say(f"{model.label}: {calibration_line(model.meta['calibration'])}")
            if model.has_posterior:
                gap = run.gaps[model.label]
                for line in coverage_line(model.label, model.meta, model.coverage(), gap and gap["accuracy"]):
                    (warn if line.startswith("warning: ") else say)(line.removeprefix("warning: "))
            trained[model.label] = model
        deploy = choose_for_run(trained, dataset, say)
        if deploy:
            run.write(DEPLOY_FILE, deploy)
        notes = metric_notes(run.results, dataset, scenario)
        run.finish(
            config={"command": " ".join(["python -m dsvb_pyro.fit", *sys.argv[1:]])},
            metrics={"scaling": scaling, "outside_scaler_range": ranges, "notes": notes},
        )
    return FitResult(
        run.results,
        run.summary,
        dataset.state_groups,
        scaling,
        notes,
        out,
        time.perf_counter() - t0,
        [s["dir"] + "/model.pt" for s in run.summary.values()],
        run.gaps,
    )


def table(results: dict, groups) -> str:
    """One row per method and domain: RMSE in physical units per state group first, then in scaled units.
    A metric that is not defined (no labels) is shown as n/a."""
    import pandas as pd

    rows = []
    for label, m in results.items():
        for domain in ("source", "target"):
            r = m[domain]
            row = {"method": label, "domain": domain}
            for g in groups:
                if metric_key(g, physical=True) in r:  # only groups whose states share one unit
                    row[f"{g} ({r[f'unit_{g}']})"] = r[metric_key(g, physical=True)]
            row["all (scaled)"] = r[metric_key()]
            for g in groups:
                row[f"{g} (scaled)"] = r[metric_key(g)]
            rows.append(row)
    return pd.DataFrame(rows).to_string(index=False, float_format=lambda v: f"{v:.4f}", na_rep="n/a")
