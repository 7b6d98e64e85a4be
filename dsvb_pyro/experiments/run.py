"""One run of the grid, (scenario, method, seed), as a worker process does it: train, save, evaluate.

:func:`run_one` takes and returns small dicts (a spec; the CSV rows or a traceback), so any
executor can carry it; it never raises.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import os
import platform
import shutil
import time
import traceback
from pathlib import Path

import torch

from .. import __version__
from ..config import ACTIVE_LABEL_SELECTIONS
from ..data.io import load_dataset
from ..data.requests import load_data_file
from ..data.scenarios import custom_scenario, get_scenario
from ..data.schema import DataError
from ..estimator import Estimator
from ..evaluation.states import split_scores
from ..files.atomic import atomic_write
from ..methods import get_spec
from ..runs.run_folder import RunFolder
from ..training.pipeline import prepare
from ..training.trainers import get_trainer, pretrained_label
from .presets import resolve_preset, train_overrides
from .store import COVERAGE, METRICS, label_settings, run_alpha


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


_PREP_CACHE: dict = {}


def table_scenario(table: dict):
    """The custom scenario of a grid on a table: its source and target configurations."""
    return custom_scenario(tuple(table["source"]), tuple(table["target"]), name=table.get("name") or "table")


def _prepared(data: str, scenario: int, preset_name: str, trust_pickle: bool | None = None, table=None):
    """Scaled windows per (data, scenario, preset), cached in the worker (the last one only). `table`:
    {"columns", "source", "target"} of a grid on a table of the user's (scenario store.TABLE_SCENARIO)."""
    key = (data, scenario, preset_name, repr(table))
    if key not in _PREP_CACHE:
        _PREP_CACHE.clear()
        if table:
            dataset, sc = load_data_file(Path(data), table.get("columns"), trust_pickle), table_scenario(table)
        else:
            dataset, sc = load_dataset(data, trust_pickle=trust_pickle), get_scenario(scenario)
        _PREP_CACHE[key] = prepare(dataset, sc, resolve_preset(preset_name))
    return _PREP_CACHE[key]


#: Settings that matter only once target labels exist, or only after the first stage: a zero-shot first
#: stage (pretrain_labels=False) is the run of the preset without them.
_LABEL_AND_SECOND_STAGE = (
    "target_label_s",
    "calibration_s",
    "label_select",
    "label_segment_s",
    "labelled_share",
    "pretrain_labels",
    "adapt_epochs",
    "adapt_lr",
    "finetune_epochs",
    "finetune_lr",
)


def _zero_shot_dir(out: Path, preset: str, method: str) -> Path:
    """The run folder of `method` in this grid cell (same scenario and seed) under the zero-shot preset:
    `preset` without its label and second-stage settings (run_dir's layout)."""
    name, *items = preset.split("+")
    zero_shot = "+".join([name, *(i for i in items if i.partition("=")[0] not in _LABEL_AND_SECOND_STAGE)])
    return out.parents[3] / zero_shot / out.parents[1].name / method / out.name


def first_stage_dir(out: Path, method: str, preset: str) -> Path | None:
    """The run folder of the method whose finished training is the first stage of `method` in this grid
    cell (same scenario and seed): the same preset, or its zero-shot preset for a first stage trained
    without the target labels. None for a method trained in one stage."""
    first = pretrained_label(method)
    if first is None:
        return None
    t = resolve_preset(preset).train
    if t.target_label_s > 0 and not t.pretrain_labels:
        return _zero_shot_dir(out, preset, first)
    return out.parent.parent / first / out.name


#: The model that chooses active labels after pretraining: the zero-shot first stage of dsvb+-gru-ft.
_ACTIVE_LABELLER = pretrained_label("dsvb+-gru-ft")


def _labels_itself(method: str) -> bool:
    """DSVB chooses its seconds by its own posterior, and the oracle sees every target label."""
    trainer = get_trainer(get_spec(method).trainer)
    return trainer.has_posterior or trainer.sees_every_target_label


def _label_as_after_pretraining(prep, out: Path, method: str, preset: str) -> None:
    """A baseline (gru, gru-ft) of a cell whose seconds are chosen after pretraining by DSVB's posterior
    (label_select uncertain or diverse, pretrain_labels=False) gets the seconds dsvb+-gru-ft of the same
    cell labels: the finished zero-shot dsvb+-gru of the cell chooses them, the same way (`prep` is labelled
    in place). So the GRUs and DSVB compare at the same labels."""
    t = prep.preset.train
    if (
        _labels_itself(method)
        or not t.target_label_s > 0
        or t.label_select not in ACTIVE_LABEL_SELECTIONS
        or t.pretrain_labels
    ):
        return
    labeller = _zero_shot_dir(out, preset, _ACTIVE_LABELLER)
    if not (labeller / "model.pt").is_file():
        raise DataError(
            f"{method} with label_select={t.label_select} and pretrain_labels=false is given the seconds "
            f"that the zero-shot {_ACTIVE_LABELLER} of the same scenario and seed chooses; {labeller} holds "
            f"no finished run: run {_ACTIVE_LABELLER} without the label settings in the same --out first"
        )
    Estimator.load(labeller).label_by_posterior(prep, prep.preset)


def _reuse_pretraining(out: Path, method: str, preset: str) -> None:
    """A method trained in two stages whose first stage is another method of the grid (dsvb+-gru-ft after
    dsvb+-gru, or after the zero-shot dsvb+-gru with pretrain_labels=False): where that run has finished
    in the same --out, its last checkpoint becomes this run's pretraining checkpoint, which training
    resumes from as from its own (the data are checked there). Training would give the same weights;
    this saves the time."""
    sibling = first_stage_dir(out, method, preset)
    mine = out / "checkpoint_pretrain.pt"
    if sibling is None or mine.exists():
        return
    if (sibling / "model.pt").is_file() and (sibling / "checkpoint.pt").is_file():
        with atomic_write(mine) as tmp:
            shutil.copyfile(sibling / "checkpoint.pt", tmp)


def run_one(spec: dict) -> dict:
    """Train, save and evaluate one (scenario, method, seed); returns {"rows": [...]} or {"error": traceback}.

    Runs in a worker process; never raises (the parent reports errors).
    """
    t0 = time.perf_counter()
    try:
        method = spec["method"]
        get_spec(method)  # an unknown label fails here, naming the choices
        # A copy: active labelling (label_select=uncertain or diverse) labels its own copy, never the worker's cache.
        prep = dataclasses.replace(
            _prepared(spec["data"], spec["scenario"], spec["preset"], spec.get("trust_pickle"), spec.get("table"))
        )
        out = Path(spec["dir"])
        out.mkdir(parents=True, exist_ok=True)
        _reuse_pretraining(out, method, spec["preset"])
        _label_as_after_pretraining(prep, out, method, spec["preset"])
        model = Estimator(
            method,
            preset=prep.preset,
            seed=spec["seed"],
            device=spec.get("device", "cpu"),
            train=train_overrides(spec["preset"]),
        )
        # the grid knows which cells are done (its CSV) and that they share the data: each cell resumes
        # from its checkpoint where it has one
        with RunFolder(out, resume=True, one_model=True, warn=lambda line: None) as run:
            label = model.label_for(prep.preset)
            run.start(
                prep, [label], model.rnn, spec["seed"], provenance={"data": spec["data"], "experiment_method": method}
            )
            model.fit(prep, run=run, progress=False)
        metrics = run.results[model.label]
        device = model.device
        coverage = model.coverage() if model.has_posterior else {}
        wall = time.perf_counter() - t0
        common = {
            "scenario": spec["scenario"],
            "method": method,
            "seed": spec["seed"],
            "preset": spec["preset"],
            **label_settings(spec["preset"]),
            "alpha": run_alpha(method, spec["preset"]),
            "wall_s": round(wall, 2),
            "train_s": round(model.meta["train_seconds"], 2),
            "epochs": model.meta["epochs_completed"],
            "steps": model.meta["cost"]["steps"],
            "threads": model.meta["cost"]["threads"],
            "scenario_name": prep.scenario.name,
            "data": spec["data"],
            "simulator": prep.dataset.meta.get("simulator_version", ""),
            "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "host": platform.node(),
            "cpu": _cpu_name(),
            "cpus": os.cpu_count(),
            "workers": spec.get("workers"),
            "torch": torch.__version__,
            "version": __version__,
            "device": str(device),
        }
        rows = []
        for domain in ("source", "target"):
            m = metrics[domain]
            samples = sum(c["samples"] for c in metrics["configurations"].values() if c["domain"] == domain)
            covered = {
                f"coverage90_{g}": share
                for g, share in coverage.get(domain, {}).items()
                if f"coverage90_{g}" in COVERAGE
            }
            if model.has_posterior:
                configs = prep.scenario.source if domain == "source" else prep.scenario.target
                for g, entry in split_scores(model, prep.dataset, configs).items():
                    for what, key in (
                        ("coverage50", "coverage_50"),
                        ("coverage80", "coverage_80"),
                        ("width90", "width_90"),
                        ("interval_score90", "interval_score_90"),
                    ):
                        if f"{what}_{g}" in COVERAGE and key in entry:
                            covered[f"{what}_{g}"] = round(entry[key], 6)
            rows.append({**common, "domain": domain, "samples": samples, **{k: m.get(k) for k in METRICS}, **covered})
        return {"rows": rows, "wall_s": wall}
    except Exception:  # noqa: BLE001 - the parent reports it and the grid goes on
        return {"error": traceback.format_exc(), "wall_s": time.perf_counter() - t0}
