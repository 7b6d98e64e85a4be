"""Reading and writing tidy tables (CSV or Parquet) for any soft robot: one row per sample.

Which column is which is said by a :class:`~dsvb_pyro.data.columns.ColumnMapping`
(:mod:`dsvb_pyro.data.columns`); without one, :func:`read_tidy` uses the names
stored in a Parquet file written by :func:`write_tidy`, else the PSF layout
(:data:`~dsvb_pyro.data.columns.PSF_COLUMNS`).

Conventions of :func:`read_tidy`:

* Missing state values (empty / NaN, or ``0`` in an explicit mask column
  ``<state><mask_suffix>``) mean "no label here": mask False, not an error.
* Measurements must be finite; a NaN or inf is an error naming the column,
  configuration and row.
* Split values are ``Train`` / ``Test`` (case-insensitive). Without a split column, each
  configuration is split **chronologically**: the last ``round(test_share * n)`` samples in
  time order are ``Test`` (no shuffling: neighbouring samples are strongly correlated).
* Without a time column, time is ``dt * arange(n)`` in file order within each
  (configuration, split). With one, time must increase strictly in file order
  within each (configuration, split): a repeated or backward time stamp is an
  error naming the configuration and the row (a merge fault, not something to
  re-sort silently).
* The default column names (``configuration`` aside) are optional: a default
  ``split`` or ``time`` column that is absent triggers the fallback above; a
  column you name explicitly must exist.
* Parquet files written by :func:`write_tidy` carry the data set's names,
  units, state groups and ``meta`` as JSON in the Parquet schema metadata
  (key ``dsvb_pyro``); they are read back so that the round trip is lossless
  (up to JSON types: tuples come back as lists). CSV carries only the columns.
"""

from __future__ import annotations

import csv
import io as _io
import json
import os
import warnings
from dataclasses import fields
from pathlib import Path

import numpy as np
import pandas as pd

from .columns import PSF_COLUMNS, ColumnMapping
from .schema import SPLITS, DataError, DataWarning, Recording, RobotDataset
from .timing import time_column_seconds, time_problems

PARQUET_SUFFIXES = (".parquet", ".pq")
CSV_SUFFIXES = (".csv",)
METADATA_KEY = b"dsvb_pyro"

# The mapping's default column names: a default split / time column may be absent from a file.
_DEFAULTS = {f.name: f.default for f in fields(ColumnMapping)}


# ---------------------------------------------------------------------------------------------- reading


def _suffix(path: Path) -> str:
    s = path.suffix.lower()
    if s not in PARQUET_SUFFIXES + CSV_SUFFIXES:
        raise DataError(
            f"{str(path)!r}: unknown tidy-table suffix {path.suffix!r}; expected one of "
            f"{PARQUET_SUFFIXES + CSV_SUFFIXES}"
        )
    return s


def _read_parquet(path: Path) -> tuple[pd.DataFrame, dict | None]:
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path)
        frame = table.to_pandas()
    except Exception as exc:  # ArrowInvalid, OSError, ... on truncated or corrupted files
        raise DataError(
            f"cannot read Parquet file {str(path)!r}: the file is truncated or corrupted ({type(exc).__name__}: {exc})"
        ) from exc
    stored = None
    md = table.schema.metadata or {}
    if METADATA_KEY in md:
        try:
            stored = json.loads(md[METADATA_KEY].decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise DataError(f"Parquet file {str(path)!r}: unreadable dsvb_pyro metadata ({exc})") from exc
    return frame, stored


def _read_csv(path: Path) -> pd.DataFrame:
    try:
        frame = pd.read_csv(path)
    except pd.errors.EmptyDataError as exc:
        raise DataError(f"CSV file {str(path)!r} is empty") from exc
    except Exception as exc:  # ParserError, UnicodeDecodeError, ...
        raise DataError(
            f"cannot read CSV file {str(path)!r}: truncated or corrupted ({type(exc).__name__}: {exc})"
        ) from exc
    # A truncated CSV usually ends in a partial row, which pandas pads with NaN silently
    # (and a NaN state would read as "no label"): compare the last line's field count.
    n_header = len(frame.columns)
    last = _last_line(path)
    if last is not None and len(frame) > 0:
        try:
            n_last = len(next(csv.reader(_io.StringIO(last))))
        except (csv.Error, StopIteration):
            n_last = n_header
        if n_last < n_header:
            raise DataError(f"CSV file {str(path)!r} looks truncated: its last line has {n_last} of {n_header} fields")
    return frame


def _last_line(path: Path) -> str | None:
    with open(path, "rb") as fh:
        fh.seek(0, os.SEEK_END)
        size = fh.tell()
        fh.seek(max(0, size - 65536))
        tail = fh.read().decode("utf-8", errors="replace")
    lines = [ln for ln in tail.splitlines() if ln.strip()]
    return lines[-1] if lines else None


def _numeric(frame: pd.DataFrame, column: str, path: Path) -> np.ndarray:
    values = frame[column]
    if pd.api.types.is_bool_dtype(values):
        return values.to_numpy(dtype=np.float64)
    if pd.api.types.is_numeric_dtype(values):
        return values.to_numpy(dtype=np.float64, na_value=np.nan)
    coerced = pd.to_numeric(values, errors="coerce")
    bad = coerced.isna() & values.notna()
    if bad.any():
        row = int(np.flatnonzero(bad.to_numpy())[0])
        raise DataError(
            f"{str(path)!r}: column {column!r} is not numeric (dtype {values.dtype}; "
            f"row {row} holds {values.iloc[row]!r})"
        )
    return coerced.to_numpy(dtype=np.float64, na_value=np.nan)


def _fill_forward(y: np.ndarray, configs: np.ndarray) -> np.ndarray:
    """NaN measurements filled with the last finite value before them in their configuration (the first
    finite one at its start); a column with no finite value stays NaN (and is refused)."""
    frame = pd.DataFrame(y)
    frame["_cfg"] = configs
    filled = frame.groupby("_cfg", sort=False).transform(lambda c: c.ffill().bfill())
    return filled.to_numpy(dtype=np.float64)


def _require(frame: pd.DataFrame, column: str, path: Path, what: str):
    if column not in frame.columns:
        available = ", ".join(map(str, frame.columns))
        raise DataError(f"{str(path)!r}: {what} column {column!r} missing; available columns: {available}")


def _optional(frame, mapping: ColumnMapping, key: str, path: Path) -> str | None:
    """The column for `key` ('split' / 'time') if it is to be used; None for the fallback."""
    name = getattr(mapping, key)
    if name is None:
        return None
    if name in frame.columns:
        return name
    if name == _DEFAULTS[key]:
        return None  # the default name is optional
    _require(frame, name, path, key)


def _normalise_split(values: pd.Series, configs: np.ndarray, path: Path) -> np.ndarray:
    lookup = {s.lower(): s for s in SPLITS}
    raw = values.astype("string")
    out = raw.str.strip().str.lower().map(lambda v: lookup.get(v) if isinstance(v, str) else None)
    bad = out.isna().to_numpy()
    if bad.any():
        found = sorted({repr(v) for v in values[bad].unique()})
        row = int(np.flatnonzero(bad)[0])
        raise DataError(
            f"{str(path)!r}: unknown split values {', '.join(found)} (first at row {row}, configuration "
            f"{configs[row]!r}); expected one of {SPLITS}"
        )
    return out.to_numpy(dtype=object)


def _check_time_order(time: np.ndarray, rows: np.ndarray, cfg: str, column: str, path: Path) -> None:
    """Within a configuration (and split), time must increase strictly in file order.

    A repeated or backward time stamp is a merge or logging fault that re-sorting would hide.
    """
    if len(rows) < 2:
        return
    dt = np.diff(time[rows])
    bad = np.flatnonzero(dt <= 0)
    if len(bad) == 0:
        return
    i = int(bad[0])
    a, b = int(rows[i]), int(rows[i + 1])
    what = "repeats" if dt[i] == 0 else "runs backwards"
    raise DataError(
        f"{str(path)!r}: time column {column!r} {what} in configuration {cfg!r}: row {b} has t={time[b]:g} "
        f"after row {a} with t={time[a]:g}; times must increase within a configuration ({len(bad)} such rows)"
    )


def read_tidy(
    path, mapping: ColumnMapping | None = None, require_states: bool = True, nan: str = "error"
) -> RobotDataset:
    """Read a tidy CSV / Parquet table (suffix ``.csv``, ``.parquet``, ``.pq``) into a :class:`RobotDataset`.

    ``mapping=None``: the names stored in a Parquet file written by :func:`write_tidy`
    if any, else :data:`~dsvb_pyro.data.columns.PSF_COLUMNS`. See the module docstring
    for the conventions (missing labels, chronological split, time, metadata).
    `require_states=False` reads a table without (some of) its state columns: they are unlabelled
    (``predict`` on a recording of measurements alone). `nan`: a NaN measurement is an error
    (``"error"``) or takes the last finite value before it in its recording (``"ffill"``; the first
    finite one at the start); never a NaN state.
    """
    path = Path(path)
    if not path.exists():
        raise DataError(f"tidy table {str(path)!r} does not exist")
    suffix = _suffix(path)
    stored = None
    if suffix in PARQUET_SUFFIXES:
        frame, stored = _read_parquet(path)
    else:
        frame = _read_csv(path)
    return tidy_dataset(
        frame,
        mapping,
        require_states=require_states,
        nan=nan,
        name=str(path),
        stored=stored,
        file_format="parquet" if suffix in PARQUET_SUFFIXES else "csv",
    )


def tidy_dataset(
    frame: pd.DataFrame,
    mapping: ColumnMapping | None = None,
    require_states: bool = True,
    nan: str = "error",
    name: str = "the DataFrame",
    stored: dict | None = None,
    file_format: str = "dataframe",
) -> RobotDataset:
    """Return the :class:`RobotDataset` of a tidy table held as a DataFrame (the rules of :func:`read_tidy`).

    `name` stands for the table in error messages; `stored`: what a Parquet file of the package records
    beside its table (names, units, groups); `file_format`: recorded in the data set's meta.
    """
    path = name  # the messages' name of the table
    stored = stored or {}
    if mapping is None:
        if stored.get("columns"):
            mapping = ColumnMapping.from_dict(stored["columns"], source=f"{str(path)!r} metadata")
        else:
            mapping = PSF_COLUMNS
    elif not isinstance(mapping, ColumnMapping):
        raise DataError(f"mapping must be a ColumnMapping or None; got {type(mapping).__name__}")
    if len(frame) == 0:
        raise DataError(f"tidy table {str(path)!r} has no rows")

    _require(frame, mapping.configuration, path, "configuration")
    for c in mapping.measurements:
        _require(frame, c, path, "measurement")
    for c in mapping.states:
        if require_states:
            _require(frame, c, path, "state")
        elif c not in frame.columns:
            frame = frame.assign(**{c: np.nan})
    mask_cols = None
    if mapping.mask_suffix:
        mask_cols = [s + mapping.mask_suffix for s in mapping.states]
        for c in mask_cols:
            _require(frame, c, path, "label-mask")
    split_col = _optional(frame, mapping, "split", path)
    time_col = _optional(frame, mapping, "time", path)

    cfg_values = frame[mapping.configuration]
    if cfg_values.isna().any():
        row = int(np.flatnonzero(cfg_values.isna().to_numpy())[0])
        raise DataError(f"{str(path)!r}: column {mapping.configuration!r} is empty at row {row}")
    configs = cfg_values.astype(str).to_numpy(dtype=object)
    y = np.stack([_numeric(frame, c, path) for c in mapping.measurements], axis=1)
    x = np.stack([_numeric(frame, c, path) for c in mapping.states], axis=1)
    if nan == "ffill" and np.isnan(y).any():
        y = _fill_forward(y, configs)
    bad = ~np.isfinite(y)
    if bad.any():
        row, j = np.argwhere(bad)[0]
        raise DataError(
            f"{str(path)!r}: measurement column {mapping.measurements[j]!r} holds {y[row, j]} (NaN or inf) in "
            f"configuration {configs[row]!r}, row {row}; measurements must be finite"
        )
    infinite = np.isinf(x)
    if infinite.any():
        row, j = np.argwhere(infinite)[0]
        raise DataError(
            f"{str(path)!r}: state column {mapping.states[j]!r} holds {x[row, j]} in configuration {configs[row]!r}, "
            f"row {row}; a missing label is an empty cell or NaN, never inf"
        )
    mask = np.isfinite(x)
    if mask_cols is not None:
        m = np.stack([_numeric(frame, c, path) for c in mask_cols], axis=1)
        invalid = ~np.isin(m, (0.0, 1.0))
        if invalid.any():
            row, j = np.argwhere(invalid)[0]
            raise DataError(
                f"{str(path)!r}: label-mask column {mask_cols[j]!r} holds {m[row, j]} at row {row}; expected 0 or 1"
            )
        marked = m == 1.0
        contradiction = marked & ~mask
        if contradiction.any():
            row, j = np.argwhere(contradiction)[0]
            raise DataError(
                f"{str(path)!r}: label-mask column {mask_cols[j]!r} marks row {row} as labelled but state "
                f"{mapping.states[j]!r} is {x[row, j]}"
            )
        mask = marked
    time = None
    if time_col is not None:
        time = time_column_seconds(
            frame[time_col], time_col, mapping.time_unit, path, lambda: _numeric(frame, time_col, path)
        )
        if not np.all(np.isfinite(time)):
            row = int(np.flatnonzero(~np.isfinite(time))[0])
            raise DataError(f"{str(path)!r}: time column {time_col!r} holds {time[row]} at row {row}")
    splits = _normalise_split(frame[split_col], configs, path) if split_col is not None else None

    recordings: dict[tuple[str, str], Recording] = {}
    order = list(dict.fromkeys(configs))
    for cfg in order:
        rows = np.flatnonzero(configs == cfg)
        if time is not None:
            for s in SPLITS if splits is not None else (None,):
                _check_time_order(time, rows if s is None else rows[splits[rows] == s], cfg, time_col, path)
        if splits is None:
            n_test = min(int(round(mapping.test_share * len(rows))), len(rows) - 1)
            parts = {"Train": rows[: len(rows) - n_test], "Test": rows[len(rows) - n_test :]}
        else:
            parts = {s: rows[splits[rows] == s] for s in SPLITS}
        for split in SPLITS:
            r = parts[split]
            if len(r) == 0:
                continue
            if time is not None:
                t = time[r]
            else:
                t = mapping.dt * np.arange(len(r))
            try:
                recordings[(cfg, split)] = Recording(y=y[r], x=np.where(mask[r], x[r], np.nan), mask=mask[r], time=t)
            except DataError as exc:
                raise DataError(f"{str(path)!r}, configuration {cfg!r} ({split}): {exc}") from exc

    # Units and groups: the mapping's if given, else those stored with the same columns.
    stored_cols = stored.get("columns") or {}
    same = (
        tuple(stored_cols.get("measurements") or ()) == mapping.measurements
        and tuple(stored_cols.get("states") or ()) == mapping.states
    )
    meas_units = mapping.measurement_units or (tuple(stored.get("measurement_units") or ()) if same else ())
    state_units = mapping.state_units or (tuple(stored.get("state_units") or ()) if same else ())
    if mapping.state_groups is not None:
        groups = {g: tuple(mapping.states.index(s) for s in members) for g, members in mapping.state_groups.items()}
    elif same and stored.get("state_groups"):
        groups = {g: tuple(int(i) for i in idx) for g, idx in stored["state_groups"].items()}
    else:
        groups = {}
    meta = dict(stored.get("meta") or {})
    meta.update(
        {
            "source": str(path),
            "format": file_format,
            "column_mapping": mapping.to_dict(),
            "split_from": "column" if splits is not None else f"chronological (test_share={mapping.test_share})",
        }
    )
    dataset = RobotDataset(
        recordings=recordings,
        measurement_names=mapping.measurements,
        state_names=mapping.states,
        measurement_units=meas_units,
        state_units=state_units,
        state_groups=groups,
        meta=meta,
    )
    for line in time_problems(dataset):
        warnings.warn(f"{str(path)!r}, {line}", DataWarning, stacklevel=2)
    return dataset
