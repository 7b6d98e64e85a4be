"""Writing tidy tables (CSV or Parquet): :func:`write_tidy`, the inverse of :func:`~dsvb_pyro.data.tidy.read_tidy`.

Parquet files carry the data set's names, units, state groups and ``meta`` as JSON in the Parquet
schema metadata (key ``dsvb_pyro``), so that reading them back is lossless; CSV carries the columns.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, is_dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..files.atomic import atomic_write
from .columns import ColumnMapping
from .schema import DataError, RobotDataset
from .tidy import METADATA_KEY, PARQUET_SUFFIXES, _suffix


def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if is_dataclass(obj) and not isinstance(obj, type):
        return asdict(obj)
    if isinstance(obj, (Path, os.PathLike)):
        return str(obj)
    if isinstance(obj, (set, frozenset)):
        return sorted(obj)
    raise TypeError(f"meta value of type {type(obj).__name__} is not JSON-serialisable")


def tidy_frame(dataset: RobotDataset) -> pd.DataFrame:
    """The data set as one tidy DataFrame: configuration, split, time, measurements, states (NaN = no label)."""
    clash = {"configuration", "split", "time"} & set(dataset.measurement_names + dataset.state_names)
    if clash:
        raise DataError(f"measurement/state names {sorted(clash)} clash with the tidy table's own columns")
    parts = []
    for (cfg, split), rec in dataset.recordings.items():
        part = {
            "configuration": np.full(rec.length, cfg, dtype=object),
            "split": np.full(rec.length, split, dtype=object),
            "time": rec.time,
        }
        for j, name in enumerate(dataset.measurement_names):
            part[name] = rec.y[:, j]
        for j, name in enumerate(dataset.state_names):
            part[name] = rec.x[:, j]
        parts.append(pd.DataFrame(part))
    return pd.concat(parts, ignore_index=True)


def write_tidy(dataset: RobotDataset, path) -> Path:
    """Write the data set as a tidy table, Parquet (``.parquet``/``.pq``) or CSV (``.csv``), by suffix.

    Columns: ``configuration, split, time, <measurement names>, <state names>``,
    one row per sample; unlabelled states are empty / NaN. Parquet additionally
    stores names, units, state groups and ``meta`` (JSON) in the schema metadata.
    Written atomically. Returns the path written.
    """
    path = Path(path)
    suffix = _suffix(path)
    frame = tidy_frame(dataset)
    with atomic_write(path) as tmp:
        if suffix in PARQUET_SUFFIXES:
            import pyarrow as pa
            import pyarrow.parquet as pq

            table = pa.Table.from_pandas(frame, preserve_index=False)
            info = {
                "columns": ColumnMapping(
                    measurements=dataset.measurement_names,
                    states=dataset.state_names,
                    measurement_units=dataset.measurement_units,
                    state_units=dataset.state_units,
                ).to_dict(),
                "measurement_units": list(dataset.measurement_units),
                "state_units": list(dataset.state_units),
                "state_groups": {g: list(idx) for g, idx in dataset.state_groups.items()},
                "meta": dataset.meta,
            }
            try:
                blob = json.dumps(info, default=_json_default, allow_nan=True).encode("utf-8")
            except TypeError as exc:
                raise DataError(f"cannot store the data set's meta in {str(path)!r}: {exc}") from exc
            md = dict(table.schema.metadata or {})
            md[METADATA_KEY] = blob
            pq.write_table(table.replace_schema_metadata(md), tmp)
        else:
            frame.to_csv(tmp, index=False)
    return path


__all__ = ["tidy_frame", "write_tidy"]
