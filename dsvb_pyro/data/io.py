"""One entry point for reading a data set from disk: :func:`load_dataset` (and :func:`save_dataset`)."""

from __future__ import annotations

from pathlib import Path

from .psf_pickle import read_psf_pickle, write_psf_pickle
from .schema import DataError, RobotDataset
from .tidy import CSV_SUFFIXES, PARQUET_SUFFIXES, ColumnMapping, read_tidy, write_tidy

PICKLE_SUFFIXES = (".pkl", ".pickle")
#: Files looked for, in this order, when a directory is given.
DIRECTORY_FILES = ("psf.parquet", "new_soro_all.pkl")


def load_dataset(path, mapping: ColumnMapping | None = None) -> RobotDataset:
    """Read a data set, dispatching on the suffix.

    ``.pkl`` / ``.pickle``: the original PSF pickle layout (:func:`read_psf_pickle`;
    a pickle is code, open only trusted files). ``.parquet`` / ``.pq`` / ``.csv``:
    a tidy table (:func:`read_tidy` with ``mapping``). A directory: its
    ``psf.parquet`` if present, else its ``new_soro_all.pkl`` (the simulator
    writes both). Raises :class:`DataError` for a missing file or an unknown suffix.
    """
    path = Path(path)
    if path.is_dir():
        for name in DIRECTORY_FILES:
            if (path / name).is_file():
                return load_dataset(path / name, mapping)
        raise DataError(f"directory {str(path)!r} holds none of {list(DIRECTORY_FILES)}")
    if not path.exists():
        raise DataError(f"data file {str(path)!r} does not exist")
    suffix = path.suffix.lower()
    if suffix in PICKLE_SUFFIXES:
        if mapping is not None:
            raise DataError(f"{str(path)!r}: a column mapping applies to tidy tables, not to the PSF pickle layout")
        return read_psf_pickle(path)
    if suffix in PARQUET_SUFFIXES + CSV_SUFFIXES:
        return read_tidy(path, mapping)
    raise DataError(
        f"{str(path)!r}: unknown data file suffix {path.suffix!r}; expected one of "
        f"{PICKLE_SUFFIXES + PARQUET_SUFFIXES + CSV_SUFFIXES} or a directory"
    )


def save_dataset(dataset: RobotDataset, path) -> Path:
    """Write a data set by suffix: ``.pkl``/``.pickle`` (PSF layout), ``.parquet``/``.pq``/``.csv`` (tidy)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in PICKLE_SUFFIXES:
        return write_psf_pickle(dataset, path)
    if suffix in PARQUET_SUFFIXES + CSV_SUFFIXES:
        return write_tidy(dataset, path)
    raise DataError(
        f"{str(path)!r}: unknown data file suffix {path.suffix!r}; expected one of "
        f"{PICKLE_SUFFIXES + PARQUET_SUFFIXES + CSV_SUFFIXES}"
    )
