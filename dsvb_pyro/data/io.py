"""One entry point for reading a data set from disk: :func:`load_dataset` (and :func:`save_dataset`)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from .columns import ColumnMapping
from .psf_pickle import read_psf_pickle, write_psf_pickle
from .schema import DataError, RobotDataset
from .tidy import CSV_SUFFIXES, PARQUET_SUFFIXES, read_tidy
from .tidy_writer import write_tidy

PICKLE_SUFFIXES = (".pkl", ".pickle")
#: Files looked for, in this order, when a directory is given.
DIRECTORY_FILES = ("psf.parquet", "new_soro_all.pkl")
#: Environment variable that, set to 1, trusts pickles as --trust-pickle does.
TRUST_ENV = "DSVB_TRUST_PICKLE"


def pickle_trusted(trust_pickle: bool | None = None) -> bool:
    """`trust_pickle` if given, else whether the environment sets ``DSVB_TRUST_PICKLE=1``."""
    if trust_pickle is not None:
        return bool(trust_pickle)
    return os.environ.get(TRUST_ENV, "").strip().lower() in ("1", "true", "yes")


def refuse_untrusted_pickle(file: Path, trust_pickle: bool | None = None, folder: Path | None = None) -> None:
    """DataError unless the pickle `file` is trusted (see :func:`pickle_trusted`); `folder`: the folder given
    for it, which held no psf.parquet."""
    if pickle_trusted(trust_pickle):
        return
    where = (
        f"folder {str(folder)!r} holds no psf.parquet, only the pickle {str(file)!r}"
        if folder is not None
        else f"{str(file)!r} is a pickle"
    )
    raise DataError(
        f"{where}, and opening a pickle runs the code it holds: refused unless you trust the file; pass "
        f"--trust-pickle (or set {TRUST_ENV}=1; in Python load_dataset(path, trust_pickle=True)), or convert it "
        "once to a Parquet table"
    )


def resolve_directory(path) -> Path:
    """The file :func:`load_dataset` reads for a directory: its ``psf.parquet``, else its ``new_soro_all.pkl``."""
    path = Path(path)
    for name in DIRECTORY_FILES:
        if (path / name).is_file():
            return path / name
    raise DataError(f"directory {str(path)!r} holds none of {list(DIRECTORY_FILES)}")


def load_dataset(
    path,
    mapping: ColumnMapping | None = None,
    trust_pickle: bool | None = None,
    require_states: bool = True,
    nan: str = "error",
) -> RobotDataset:
    """Read a data set, dispatching on the suffix.

    ``.pkl`` / ``.pickle``: the original PSF pickle layout (:func:`read_psf_pickle`).
    A pickle is code: unpickling runs whatever the file says, so a pickle is only
    opened when the caller trusts it: ``trust_pickle=True``, or, with the default
    ``trust_pickle=None``, the environment variable ``DSVB_TRUST_PICKLE=1``;
    otherwise :class:`DataError` says why it is refused and how to allow it.
    ``.parquet`` / ``.pq`` / ``.csv``: a tidy table (:func:`read_tidy` with
    ``mapping``). A directory: its ``psf.parquet`` if present, else its
    ``new_soro_all.pkl`` (the simulator writes both; the pickle needs the trust
    too). Raises :class:`DataError` for a missing file or an unknown suffix. `require_states` and `nan`:
    see :func:`read_tidy` (tidy tables only).
    """
    path = Path(path)
    if path.is_dir():
        return load_dataset(resolve_directory(path), mapping, trust_pickle, require_states, nan)
    if not path.exists():
        raise DataError(f"data file {str(path)!r} does not exist")
    suffix = path.suffix.lower()
    if suffix in PICKLE_SUFFIXES:
        if mapping is not None:
            raise DataError(f"{str(path)!r}: a column mapping applies to tidy tables, not to the PSF pickle layout")
        refuse_untrusted_pickle(path, trust_pickle)
        return read_psf_pickle(path)
    if suffix in PARQUET_SUFFIXES + CSV_SUFFIXES:
        return read_tidy(path, mapping, require_states=require_states, nan=nan)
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


def data_file(path: Path, trust_pickle: bool | None = None) -> Path:
    """The file `path` names (a folder: the file in it that is read), after a note on stderr when a folder
    falls back to its pickle; DataError for an untrusted pickle, before anything is read."""
    path = Path(path)
    if path.is_symlink() and not path.exists():
        raise DataError(f"data file {str(path)!r} is a symbolic link that leads nowhere (broken, or a loop)")
    if not path.exists():
        raise DataError(f"data file {str(path)!r} does not exist")
    file = resolve_directory(path) if path.is_dir() else path
    if file.suffix.lower() in PICKLE_SUFFIXES:
        if path.is_dir():
            print(f"note: {path} holds no psf.parquet: reading its pickle {file}", file=sys.stderr, flush=True)
        refuse_untrusted_pickle(file, trust_pickle, folder=path if path.is_dir() else None)
    return file
