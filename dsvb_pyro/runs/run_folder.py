"""The folder a training run writes: every fit (`fit`, `adapt`, the grid, ``Estimator.fit(run=...)``) writes
through a :class:`RunFolder`, so every run folder holds the same records, written the same way.

A run folder holds its fingerprint (``fingerprint.json``: what it was trained on), its manifest
(``manifest.json``: every file the package wrote), and per model: the checkpoint of every epoch,
``history.json``, ``model.pt`` with its checksum and ``metrics.json`` (the evaluation, the training cost,
the labelled target seconds, the domain gap where measured). A folder of several models (`fit`, `adapt`)
holds each in a subfolder named by its label, and ``config.json`` and ``metrics.json`` for the whole run;
a folder of one model (a grid cell, ``Estimator.fit(run=path)``) holds the model's files itself.

    with RunFolder(out, resume=False, overwrite=False) as run:   # the folder's lock
        run.check(labels)                      # before any data is read
        ...                                    # read and prepare the data
        run.start(prep, labels, rnn, seed)     # fingerprint; the old run set aside under overwrite
        for est in estimators:
            est.fit(prep, run=run)             # trains into run.model_dir(label), then run.save_model(est)
        run.finish(config={...}, metrics={...})

The estimator is handed in (duck-typed: ``evaluate``, ``save``, ``domain_gap``, ``meta``, ``prep``), since
this layer sits below it.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

from .. import __version__
from ..config import to_dict
from ..data.schema import DataError
from ..files.atomic import write_json
from ..training.trainers import check_resumable
from . import fingerprint
from .fingerprint import CHECKPOINTS
from .folder import MANIFEST, RefusedError, Writing, check, lock_run

#: The files a model's folder holds.
MODEL_FILES = (*CHECKPOINTS, "model.pt", "model.pt.sha256", "metrics.json", "history.json")
#: The files of a run folder of several models besides its models' own.
RUN_RECORDS = ("config.json", "metrics.json", fingerprint.FILE, MANIFEST)


def _warn(message: str) -> None:
    print(f"warning: {message}", file=sys.stderr, flush=True)


class RunFolder:
    """The run folder `out`: locked while open, its records written as the run goes.

    Parameters
    ----------
    out : path
        The folder.
    resume : bool
        Continue each model from its checkpoint where it has one (:meth:`check` refuses a folder without
        any).
    overwrite : bool
        Replace a run the folder holds: its files are set aside at :meth:`start` and deleted once the new
        run has its first checkpoint (``runs.folder.Writing``).
    one_model : bool
        The folder holds one model's files itself, not in a subfolder named by its label.
    measure_gap : bool
        Measure each saved model's domain gap (``Estimator.domain_gap``: a pass over its windows) into its
        ``metrics.json``.
    warn : callable, optional
        Receives the warnings (default: a line on stderr).
    """

    def __init__(
        self,
        out: Path,
        resume: bool = False,
        overwrite: bool = False,
        one_model: bool = False,
        measure_gap: bool = False,
        warn=None,
    ):
        self.out = Path(out)
        self.resume = bool(resume)
        self.overwrite = bool(overwrite)
        self.one_model = bool(one_model)
        self.measure_gap = bool(measure_gap)
        self.warn = warn or _warn
        self.results: dict = {}  # label -> the model's evaluation
        self.summary: dict = {}  # label -> {"dir", **the model's meta}
        self.gaps: dict = {}  # label -> its domain gap (None where not measured)
        self.fingerprint: dict | None = None
        self.provenance: dict = {}
        self._lock = None
        self._writing: Writing | None = None
        self._start: dict = {}

    # ------------------------------------------------------------------ the folder's life
    def __enter__(self) -> RunFolder:
        self._lock = lock_run(self.out)  # before the checks: a second writer is refused before it reads data
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if self._writing is not None:
                self._writing.__exit__(exc_type, exc, tb)
                line = self._writing.interrupted_line()
                if line and isinstance(exc, KeyboardInterrupt) and not exc.args:
                    exc.args = (line,)  # the command's interruption line says this, not "rerun with --resume"
        finally:
            self._writing = None
            self._lock.release()

    def model_dir(self, label: str) -> Path:
        """The folder of the model `label`."""
        return self.out if self.one_model else self.out / label

    def will_write(self, labels) -> list[str]:
        """The files (relative to the folder) a run of the models `labels` writes."""
        if self.one_model:
            return [*MODEL_FILES, fingerprint.FILE, MANIFEST]
        return [*RUN_RECORDS, *(f"{label}/{f}" for label in labels for f in MODEL_FILES)]

    def check(self, labels, also: tuple[str, ...] = ()) -> None:
        """Refuse, before any data is read, what the run may not do with the folder (``runs.folder.check``):
        a folder holding a run without resume or overwrite, a file of the user's it would write over,
        resume without a checkpoint. `also`: further files the command writes in the folder."""
        prefix = "" if self.one_model else "{}/"
        checkpoints = [prefix.format(label) + name for label in labels for name in CHECKPOINTS]
        check(self.out, [*self.will_write(labels), *also], self.resume, self.overwrite, checkpoints=checkpoints)

    def start(self, prep, labels, rnn: str, seed: int, provenance: dict | None = None, estimators=()) -> dict:
        """Begin writing: the fingerprint of the run (the data of `prep`, its scenario and settings, the
        models `labels`, the memory cell and the seed) is compared with the folder's on resume (a difference
        is refused, naming it), then each of `estimators` (in the order of `labels`) is checked to resume
        from its checkpoint, and the fingerprint is written; `provenance` (where the data came from:
        ``data``, ``columns``, ...) goes into every saved model's meta, with the data hash. Returns the
        fingerprint."""
        fp = fingerprint.make(prep.dataset, prep.scenario, prep.preset, list(labels), rnn, seed)
        if self.resume:
            trained = fingerprint.read(self.out)
            if trained is None:
                self.warn(f"{self.out} records no {fingerprint.FILE}: resuming on the checkpoints' own data check only")
            else:
                diffs = fingerprint.differences(trained, fp)
                if diffs:
                    raise RefusedError(
                        f"--resume: {self.out} was trained on other data or settings: {'; '.join(diffs)}; "
                        "start without --resume in another --out"
                    )
            for est, label in zip(estimators, labels):
                check_resumable(prep, est.trainer, est.rnn, self.model_dir(label))
        self._writing = Writing(self.out, overwrite=self.overwrite, lock=self._lock).__enter__()
        fingerprint.write(self.out, fp)
        self._writing.record(fingerprint.FILE)
        self.fingerprint = fp
        self.provenance = {**(provenance or {}), "data_hash": fp["data_hash"]}
        self._start = {"prep": prep, "labels": list(labels), "rnn": rnn, "seed": int(seed)}
        return fp

    def _started(self) -> Writing:
        if self._writing is None:
            raise RuntimeError(f"the run folder {self.out} is not started: call start(prep, labels, rnn, seed)")
        return self._writing

    # ------------------------------------------------------------------ the models' records
    def model_files(self, label: str) -> list[Path]:
        """The files of the model `label` that exist now."""
        mdir = self.model_dir(label)
        return [mdir / f for f in MODEL_FILES if (mdir / f).is_file()]

    def on_epoch(self, label: str):
        """What to call after each checkpoint of the model `label`: its files go into the manifest, and the
        first checkpoint makes the new run stand (an old run it replaces is deleted then)."""
        writing = self._started()

        def recorded(record=None) -> None:
            writing.record(*self.model_files(label))
            writing.commit()

        return recorded

    def save_model(self, est) -> dict:
        """Save the trained model `est` in its folder: its meta takes the run's provenance, ``model.pt``
        and ``metrics.json`` (its evaluation, cost, labelled target seconds, domain gap) are written and
        recorded. Returns the evaluation (``Estimator.evaluate``)."""
        writing = self._started()
        label = est.label
        mdir = self.model_dir(label)
        est.meta.update(self.provenance)
        metrics = est.evaluate()
        record = {**metrics, "cost": est.meta["cost"]}
        labelled = getattr(est, "prep", None) and est.prep.target_labels
        if labelled:
            record["target_labels"] = labelled  # which target seconds were labelled
        gap = None
        if self.measure_gap:
            try:
                gap = est.domain_gap()
            except DataError as exc:
                self.warn(f"{label}: domain gap not measured: {exc}")
            record["domain_gap"] = gap
        est.save(mdir)
        write_json(mdir / "metrics.json", record)
        writing.record(*self.model_files(label))
        self.results[label], self.gaps[label] = metrics, gap
        self.summary[label] = {"dir": str(mdir), **est.meta}
        return metrics

    # ------------------------------------------------------------------ the run's records
    def write(self, name: str, obj) -> Path:
        """Write the JSON `obj` as `name` in the folder and record it."""
        path = write_json(self.out / name, obj)
        self._started().record(name)
        return path

    def finish(self, config: dict | None = None, metrics: dict | None = None) -> None:
        """Write the run's ``config.json`` (the package version, settings, scenario, seed, models, data;
        `config` adds or replaces entries) and ``metrics.json`` (every model's evaluation and meta;
        `metrics` adds entries). A folder of one model has its ``metrics.json`` already and writes neither."""
        self._started()
        if self.one_model:
            return
        prep = self._start["prep"]
        base = {
            "version": __version__,
            "preset": to_dict(prep.preset),
            "scenario": dataclasses.asdict(prep.scenario),
            "seed": self._start["seed"],
            "methods": self._start["labels"],
            "rnn": self._start["rnn"],
            "data": self.provenance.get("data"),
            "data_hash": self.fingerprint["data_hash"],
            "data_meta": prep.dataset.meta,
        }
        self.write("config.json", {**base, **(config or {})})
        self.write("metrics.json", {"results": self.results, "runs": self.summary, **(metrics or {})})


__all__ = ["MODEL_FILES", "RUN_RECORDS", "RunFolder"]
