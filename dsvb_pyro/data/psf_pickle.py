"""Reader and writer for the original PSF pickle layout (``new_soro_all.pkl``).

The layout of the paper's published data is one pandas
``DataFrame``:

* rows: a MultiIndex ``(field, split)`` with fields ``Flex``, ``Pressure``,
  ``Force``, ``PosX``, ``PosY`` and splits ``Train``, ``Test``;
* columns: one per configuration (``osc_tip_30``, ...);
* cells: a list of 1-D arrays, 1, 1, 2, 10 and 10 of them for the five fields.

The state vector order is ``[F1, F2, PosX1..PosX10, PosY1..PosY10]``, i.e.
:data:`~dsvb_pyro.data.schema.PSF_STATES`. The pickle holds no time stamps;
recordings get ``time = 0.1 * arange(T)`` (10 Hz).

A file written by :func:`write_psf_pickle` is read unchanged by code written for
the real data (``table.xs("Train", axis=0, level=1)["osc_tip_30"]["Flex"][0]``).
It additionally stores the data set's ``meta`` in ``DataFrame.attrs["dsvb_pyro"]``,
which the original code ignores.
"""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pandas as pd

from ..files.atomic import atomic_write
from .schema import (
    N_MARKERS,
    PSF_MEASUREMENTS,
    PSF_STATES,
    SPLITS,
    DataError,
    Recording,
    RobotDataset,
    psf_dataset,
)

#: Fields of the original layout and the number of 1-D arrays in each cell.
PSF_FIELDS = {"Flex": 1, "Pressure": 1, "Force": 2, "PosX": N_MARKERS, "PosY": N_MARKERS}
MEASUREMENT_FIELDS = ("Flex", "Pressure")
STATE_FIELDS = ("Force", "PosX", "PosY")
PSF_DT = 0.1  # seconds; the rig samples at 10 Hz
ATTRS_KEY = "dsvb_pyro"


def _load_table(path: Path) -> pd.DataFrame:
    if not path.exists():
        raise DataError(f"PSF pickle {str(path)!r} does not exist")
    try:
        table = pd.read_pickle(path)
    except Exception as exc:  # EOFError, UnpicklingError, ValueError, ... on truncated or corrupted files
        raise DataError(
            f"cannot read PSF pickle {str(path)!r}: the file is truncated or corrupted ({type(exc).__name__}: {exc})"
        ) from exc
    if not isinstance(table, pd.DataFrame):
        raise DataError(f"PSF pickle {str(path)!r} holds a {type(table).__name__}, expected a pandas DataFrame")
    if not isinstance(table.index, pd.MultiIndex) or table.index.nlevels != 2:
        raise DataError(
            f"PSF pickle {str(path)!r}: rows must be a 2-level MultiIndex (field, split); got {table.index!r:.200}"
        )
    return table


def _cell_arrays(cell, cfg: str, split: str, field: str, path: Path) -> list[np.ndarray]:
    where = f"PSF pickle {str(path)!r}, configuration {cfg!r}, split {split!r}, field {field!r}"
    n = PSF_FIELDS[field]
    if cell is None or (np.ndim(cell) == 0 and pd.isna(cell)):
        raise DataError(f"{where}: missing (empty cell)")
    try:
        arrays = [np.asarray(a, dtype=np.float64) for a in cell]
    except (TypeError, ValueError) as exc:
        raise DataError(f"{where}: expected a list of {n} numeric 1-D arrays ({exc})") from exc
    if len(arrays) != n:
        raise DataError(f"{where}: expected {n} arrays, found {len(arrays)}")
    for i, a in enumerate(arrays):
        if a.ndim != 1:
            raise DataError(f"{where}: array {i} has shape {a.shape}, expected 1-D")
    lengths = {a.shape[0] for a in arrays}
    if len(lengths) != 1:
        raise DataError(f"{where}: arrays of different lengths {sorted(lengths)}")
    return arrays


def read_psf_pickle(path, configurations=None) -> RobotDataset:
    """Read the original PSF pickle layout into a :class:`RobotDataset`.

    Every configuration (column) must have both splits and all five fields.
    ``configurations``: read only these columns (default: all), in this order;
    a name absent from the file is an error listing the available ones.
    Non-finite state values (NaN) mean "no label" (mask False); measurements
    must be finite.

    .. warning:: A pickle is code: unpickling runs whatever the file says. Only
       open files you trust (your own, or the authors' ``new_soro_all.pkl``).
       The safe alternative is the Parquet tidy table
       (:func:`dsvb_pyro.data.tidy.read_tidy` / :func:`~dsvb_pyro.data.tidy_writer.write_tidy`).

    Raises :class:`DataError` naming the file for a truncated or corrupted file,
    naming the field / configuration / split when one is missing, and when the
    measurement and state arrays have different lengths.
    """
    path = Path(path)
    table = _load_table(path)
    fields_present = list(dict.fromkeys(table.index.get_level_values(0)))
    splits_present = list(dict.fromkeys(table.index.get_level_values(1)))
    for split in SPLITS:
        if split not in splits_present:
            raise DataError(
                f"PSF pickle {str(path)!r}: split {split!r} missing from the row index level 1; found {splits_present}"
            )
    for field_name in PSF_FIELDS:
        if field_name not in fields_present:
            raise DataError(
                f"PSF pickle {str(path)!r}: field {field_name!r} missing from the row index level 0; found "
                f"{fields_present}"
            )
    available = [str(c) for c in table.columns]
    if not available:
        raise DataError(f"PSF pickle {str(path)!r} holds no configuration columns")
    if configurations is None:
        configurations = available
    else:
        configurations = [configurations] if isinstance(configurations, str) else [str(c) for c in configurations]
        for cfg in configurations:
            if cfg not in available:
                raise DataError(
                    f"PSF pickle {str(path)!r}: configuration {cfg!r} missing; available configurations: "
                    f"{', '.join(available)}"
                )
    table.columns = available

    recordings: dict[tuple[str, str], Recording] = {}
    for cfg in configurations:
        for split in SPLITS:
            # The access pattern of the published loader.
            column = table.xs(split, axis=0, level=1)[cfg]
            cells = {}
            for field_name in PSF_FIELDS:
                if field_name not in column.index:
                    raise DataError(
                        f"PSF pickle {str(path)!r}: field {field_name!r} missing for configuration {cfg!r}, split "
                        f"{split!r}"
                    )
                cell = column[field_name]
                if isinstance(cell, pd.Series):  # duplicated row label
                    raise DataError(f"PSF pickle {str(path)!r}: row ({field_name!r}, {split!r}) appears more than once")
                cells[field_name] = _cell_arrays(cell, cfg, split, field_name, path)
            for group in (MEASUREMENT_FIELDS, STATE_FIELDS):
                if len({cells[f][0].shape[0] for f in group}) != 1:
                    lengths = ", ".join(f"{f}: {cells[f][0].shape[0]}" for f in group)
                    raise DataError(
                        f"PSF pickle {str(path)!r}, configuration {cfg!r}, split {split!r}: "
                        f"arrays of different lengths ({lengths})"
                    )
            y = np.stack([cells["Flex"][0], cells["Pressure"][0]], axis=1)
            x = np.stack(cells["Force"] + cells["PosX"] + cells["PosY"], axis=1)
            if y.shape[0] != x.shape[0]:
                raise DataError(
                    f"PSF pickle {str(path)!r}, configuration {cfg!r}, split {split!r}: measurement and state lengths "
                    f"differ: {y.shape[0]} measurement samples (Flex, Pressure) vs {x.shape[0]} state samples "
                    "(Force, PosX, PosY)"
                )
            try:
                recordings[(cfg, split)] = Recording(y=y, x=x, mask=np.isfinite(x), time=PSF_DT * np.arange(y.shape[0]))
            except DataError as exc:
                raise DataError(f"PSF pickle {str(path)!r}, configuration {cfg!r}, split {split!r}: {exc}") from exc

    stored = table.attrs.get(ATTRS_KEY, {}) if isinstance(table.attrs, dict) else {}
    meta = dict(stored.get("meta", {})) if isinstance(stored, dict) else {}
    meta.update({"source": str(path), "format": "psf_pickle"})
    return psf_dataset(recordings, meta)


def psf_table(dataset: RobotDataset) -> pd.DataFrame:
    """The data set as the original PSF DataFrame (rows (field, split), one column per configuration)."""
    if dataset.n_y != len(PSF_MEASUREMENTS) or dataset.n_x != len(PSF_STATES):
        raise DataError(
            f"the PSF pickle layout holds 2 measurements and 22 states; this data set has {dataset.n_y} measurements "
            f"{dataset.measurement_names} and {dataset.n_x} states: write it as a tidy table (write_tidy) instead"
        )
    index = pd.MultiIndex.from_product([list(PSF_FIELDS), list(SPLITS)])
    columns = {}
    for cfg in dataset.configurations:
        cells = []
        for field_name, split in index:
            rec = dataset.get(cfg, split)
            if field_name == "Flex":
                arrays = [rec.y[:, 0]]
            elif field_name == "Pressure":
                arrays = [rec.y[:, 1]]
            elif field_name == "Force":
                arrays = [rec.x[:, 0], rec.x[:, 1]]
            elif field_name == "PosX":
                arrays = [rec.x[:, 2 + i] for i in range(N_MARKERS)]
            else:
                arrays = [rec.x[:, 2 + N_MARKERS + i] for i in range(N_MARKERS)]
            cells.append([np.array(a, dtype=np.float64) for a in arrays])
        columns[cfg] = pd.Series(cells, index=index, dtype=object)
    table = pd.DataFrame(columns)
    table.attrs[ATTRS_KEY] = {"meta": dict(dataset.meta)}
    return table


def write_psf_pickle(dataset: RobotDataset, path) -> Path:
    """Write a PSF-shaped data set (2 measurements, 22 states) in the original pickle layout.

    Every configuration needs both a ``Train`` and a ``Test`` recording. Unlabelled
    state values are written as NaN. Written atomically (temporary file, then rename).
    Returns the path written.
    """
    path = Path(path)
    table = psf_table(dataset)
    with atomic_write(path) as tmp, open(tmp, "wb") as fh:
        pickle.dump(table, fh, protocol=pickle.HIGHEST_PROTOCOL)
    return path
