"""What `predict` does: load a saved model, read a recording, write its predicted states (and, where the
recording holds labels, score them)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..data.schema import DataError
from ..estimator import Estimator
from ..evaluation.model_folders import find_model
from ..evaluation.states import scores_against_labels, states_frame
from ..evaluation.target_intervals import interval_method
from ..files.atomic import atomic_write
from ..files.locks import WriterLock
from ..runs.outputs import refuse_inputs_as_outputs

SUFFIXES = (".parquet", ".pq", ".csv")


@dataclass
class PredictResult:
    out: Path
    rows: int
    columns: list
    model: Path
    label: str
    units: dict
    scores: dict
    levels: tuple
    intervals: str = ""  # what set the intervals (evaluation.target_intervals.interval_method)
    converted: tuple = ()  # the columns read in other units than the model's, and how they were converted


@dataclass
class PredictRequest:
    """Which model predicts which recordings into which table: the options of `python -m dsvb_pyro.predict`."""

    model: Path  # a model folder (or its model.pt)
    data: Path  # recordings with the model's measurements
    out: Path  # the states table (.parquet or .csv)
    columns: Path | None = None
    level: tuple = (90.0,)  # interval levels in percent
    nan: str = "error"
    overwrite: bool = False
    trust_pickle: bool = False


def run(req: PredictRequest) -> PredictResult:
    out = Path(req.out)
    if out.suffix.lower() not in SUFFIXES:
        raise DataError(f"--out {out}: give a .parquet or .csv file name")
    if out.exists() and not req.overwrite:
        raise DataError(f"--out {out} exists: pass --overwrite to replace it, or choose another name")
    model_dir = find_model(req.model)
    refuse_inputs_as_outputs(
        [out], {req.data: "the --data file", req.columns: "the --columns file", model_dir / "model.pt": "the model"}
    )
    est = Estimator.load(model_dir)
    ds = est.read_recordings(req.data, req.columns, req.nan, trust_pickle=True if req.trust_pickle else None)
    levels = tuple(sorted(set(req.level)))
    frame = states_frame(est, ds, levels=levels, nan=req.nan)
    scores = scores_against_labels(frame, ds, est, levels)
    with WriterLock(out, folder=False), atomic_write(out) as tmp:
        if out.suffix.lower() == ".csv":
            frame.to_csv(tmp, index=False)
        else:
            import json

            import pyarrow as pa
            import pyarrow.parquet as pq

            table = pa.Table.from_pandas(frame, preserve_index=False)
            meta = {
                "model": str(model_dir),
                "method": est.label,
                "levels": list(levels),
                "units": dict(zip(est.state_names, est.state_units)),
                "std_scale": est.std_scale.tolist(),
            }
            table = table.replace_schema_metadata(
                {**(table.schema.metadata or {}), b"dsvb_pyro": json.dumps(meta).encode()}
            )
            pq.write_table(table, tmp)
    return PredictResult(
        out,
        len(frame),
        list(frame.columns),
        model_dir,
        est.label,
        dict(zip(est.state_names, est.state_units)),
        scores,
        levels,
        interval_method(est.meta) if est.has_posterior else "",
        tuple(ds.meta.get("converted_units", ())),
    )
