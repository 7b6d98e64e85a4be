"""Robot logs opened as topics of time-stamped values, whatever the format.

:func:`open_log` picks the reader by what the path is:

* ROS 1 ``.bag`` files, ROS 2 bag folders (sqlite3 ``.db3`` or MCAP storage) and bare ``.mcap``
  files, through ``rosbags`` (pure Python, no ROS install; ``data.logs.ros_reader``); a topic is a ROS
  topic, its time the message header's stamp where it has one (else the log time), its fields the
  message's attributes, an element of an array of messages by an index.
* HDF5 files (``.h5``, ``.hdf5``), through ``h5py``: a topic is a group holding a time dataset
  (``time``, ``t``, ``timestamp`` or ``stamp``, in seconds) and datasets of one row per time stamp, or
  a table (a 2-D dataset whose columns an attribute names, ``COLUMN_ATTRIBUTES``), its columns its fields.
  A :class:`TreeLayout` says where else the time is (a field of another name, a table's column, a
  sample time) and whether the fields hold one row per signal.
* MATLAB ``.mat`` files, through ``scipy.io`` (v7.3 files through ``h5py``): a topic is a struct with a
  time field and fields of one row per time stamp, each element of a struct array (``trials[0]``,
  ``trials[1]``, ...: one trial each), or the file's top level. Text, struct and cell fields are listed
  as such and refused by name where a column is asked of them.
* A folder of per-sensor CSV files (a motion-capture export, a motor log), through pandas: a topic is one
  file, named by its stem (``mocap.csv`` is ``mocap``), with its own clock (a time column, as in HDF5),
  its fields its columns. The whole folder is one trial; a fixed lag per sensor is ``--lag TOPIC=SECONDS``.

Every reader gives :meth:`topics` (name -> type and message count) and :meth:`read` (a topic's time
stamps and the values of some of its fields, [N, k]). Errors name the file and the topic, and list
what is there: the topics with their types and counts, or a message's fields.

This module is long because the HDF5, MATLAB and CSV readers share the tree reader and its checks here,
so that what a field holds and how its time is found read the same in every format.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..schema import DataError
from .log_reader import LogReader, TopicInfo, TreeLayout, element_indices, listing
from .ros_reader import RosReader
from .sources import FieldPath

TIME_NAMES = ("time", "t", "timestamp", "stamp", "times")
ROS_SUFFIXES = (".bag", ".mcap", ".db3")
HDF5_SUFFIXES = (".h5", ".hdf5", ".hdf")
MAT_SUFFIXES = (".mat",)


# ---------------------------------------------------------------------------- HDF5 and MATLAB
class _TreeReader(LogReader):
    """Topics from a tree of arrays: ``self._tree`` maps a topic to {name: array [N, ...]} with a time array."""

    def _topics_tree(self) -> dict[str, dict[str, np.ndarray]]:
        raise NotImplementedError

    def topics(self):
        out = {}
        for name, fields in self._topics_tree().items():
            tname = _time_name(fields)
            kind = "group" if tname else "group without a time field"
            other = sorted(k for k in fields if k != tname and _kind_of(fields[k]) != "numbers")
            if other:  # named in the listing, so that a text or struct field is not a surprise on reading
                kind += f"; not numbers: {', '.join(f'{k} ({_kind_of(fields[k])})' for k in other)}"
            out[name] = TopicInfo(kind, int(np.size(fields[tname])) if tname else 0)
        return out

    def _time(self, group: dict, fields, layout: TreeLayout, where: str) -> tuple[np.ndarray, str | None]:
        """A topic's time stamps and the name of the field they are (None where they are not a field)."""
        if layout.time_column is not None:
            return _column_time(group, layout.time_column, where)
        tname = _time_name(group)
        if tname is not None:
            return np.asarray(group[tname], dtype=np.float64).reshape(-1), tname
        if layout.sample_time is not None:
            asked = [p.parts[0][0] for p in fields if p.parts[0][0] in group]
            numbers = [k for k in (*asked, *sorted(group)) if _kind_of(group[k]) == "numbers"]
            if not numbers:
                raise DataError(f"{where}: no numeric field to count samples in; its fields are: {', '.join(group)}")
            return np.arange(len(np.asarray(group[numbers[0]]))) * layout.sample_time, None
        texts = [k for k in TIME_NAMES if k in group]
        why = f" (its {texts[0]!r} holds {_kind_of(group[texts[0]])}, not numbers)" if texts else ""
        raise DataError(
            f"{where}: no time field ({', '.join(TIME_NAMES)}){why}; its fields are: {', '.join(sorted(group))}; "
            "give --time-column FIELD (or data[0], a column of a table), or --sample-time S"
        )

    def read(self, topic, fields, time="auto", layout=None):
        layout = layout or TreeLayout()
        tree = self._topics_tree()
        topics = self.topics()
        if topic not in tree:
            raise DataError(
                f"{self.path}: no topic {topic!r}; the topics (groups with a time field) are: {listing(topics)}"
            )
        group = tree[topic]
        if layout.transpose:  # one row per signal: the samples are the columns
            group = {k: (v.T if _kind_of(v) == "numbers" and np.ndim(v) == 2 else v) for k, v in group.items()}
        where = f"{self.path}, topic {topic!r}"
        t, tname = self._time(group, fields, layout, where)
        if t.size == 0:
            raise DataError(f"{where} holds no samples")
        cols, labels = [np.zeros((t.size, 0))], []
        for path in fields:
            if len(path.parts) != 1:
                raise DataError(
                    f"{where}: field {path.text!r}: a group's fields are one level deep; its fields are: "
                    f"{', '.join(sorted(k for k in group if k != tname))}"
                )
            name, ix = path.parts[0]
            if name not in group:
                raise DataError(
                    f"{where}: no field {name!r}; its fields are: {', '.join(sorted(k for k in group if k != tname))}"
                )
            kind = _kind_of(group[name])
            if kind != "numbers":
                raise DataError(f"{where}: field {name!r} holds {kind}, not numbers; convert reads numeric fields only")
            a = np.asarray(group[name], dtype=np.float64)
            # an array per time stamp (a 3 x 3 rotation) is indexed in its row-major order, and said so
            per_row = f" (a {' x '.join(map(str, a.shape[1:]))} array per row, indexed in row-major order)"
            per_row = per_row if a.ndim > 2 else ""
            a = a.reshape(len(a), -1) if a.ndim > 1 else a.reshape(-1, 1)
            if a.shape[0] != t.size:
                raise DataError(f"{where}: field {name!r} has {a.shape[0]} rows for {t.size} time stamps")
            sel = element_indices(ix, a.shape[1], f"{where}: field {path.text!r}{per_row}") if ix is not None else None
            if sel is None and a.shape[1] != 1:
                raise DataError(
                    f"{where}: field {name!r} holds {a.shape[1]} values per row{per_row}; index it, e.g. "
                    f"{name}[0:{a.shape[1]}]"
                )
            sel = sel if sel is not None else [0]
            cols.append(a[:, sel])
            labels.extend([name] if ix is None else [f"{name}[{i}]" for i in sel])
        return t, np.concatenate(cols, axis=1), labels


def _column_time(group: dict, column: FieldPath, where: str) -> tuple[np.ndarray, str | None]:
    """The time stamps `column` names in `group` (a field, or a column of a 2-D field); the field's name
    where the whole field is the time (so that it is not read as a value)."""
    name, ix = column.parts[0]
    if len(column.parts) != 1 or name not in group or _kind_of(group[name]) != "numbers":
        numbers = sorted(k for k, v in group.items() if _kind_of(v) == "numbers")
        raise DataError(
            f"{where}: --time-column {column.text!r}: no such numeric field; its fields are: {', '.join(numbers)}"
        )
    a = np.asarray(group[name], dtype=np.float64)
    if ix is None:
        if a.ndim > 1 and a.shape[1] != 1:
            raise DataError(f"{where}: --time-column {name!r} holds {a.shape[1]} columns; name one, e.g. {name}[0]")
        return a.reshape(-1), name
    a = a.reshape(len(a), -1)
    sel = element_indices(ix, a.shape[1], f"{where}: --time-column {column.text!r}")
    if len(sel) != 1:
        raise DataError(f"{where}: --time-column {column.text!r}: name one column, e.g. {name}[{sel[0]}]")
    return a[:, sel[0]], None


def _kind_of(a) -> str:
    """What an array of a file holds, in words: ``numbers``, ``text``, ``structs``, ``cells`` or its dtype."""
    a = np.asarray(a) if not hasattr(a, "dtype") else a
    if a.dtype.kind in "biuf":
        return "numbers"
    if a.dtype.kind in "USa":
        return "text"
    if a.dtype.kind == "O":
        items = np.asarray(a).reshape(-1)
        if items.size and all(hasattr(v, "_fieldnames") for v in items):
            return "structs"
        if items.size and all(isinstance(v, (str, bytes)) for v in items):
            return "text"
        return "cells"
    if a.dtype.kind == "V":
        return "records (a compound type)"
    return f"values of type {a.dtype}"


def _time_name(fields: dict) -> str | None:
    """The first field named as a time field (TIME_NAMES) that holds numbers."""
    return next((k for k in TIME_NAMES if k in fields and _kind_of(fields[k]) == "numbers"), None)


#: The attributes that name the columns of a 2-D HDF5 dataset (a table exported with its header).
COLUMN_ATTRIBUTES = ("columns", "column_names", "names", "header", "labels", "fields")


def _column_names(dataset) -> list[str] | None:
    """The column names of a 2-D numeric dataset, from the first attribute of ``COLUMN_ATTRIBUTES`` that holds
    one distinct name per column; None for any other dataset."""
    if dataset.ndim != 2 or dataset.dtype.kind not in "biuf":
        return None
    for key in COLUMN_ATTRIBUTES:
        if key in dataset.attrs:
            raw = np.asarray(dataset.attrs[key]).reshape(-1)
            names = [v.decode() if isinstance(v, bytes) else str(v) for v in raw]
            if len(names) == dataset.shape[1] and len(set(names)) == len(names):
                return names
    return None


class _LazyArray:
    """An HDF5 dataset (or one column of it) read only when its values are asked for (``np.asarray``): listing
    a file, or reading some of its fields, leaves the others (an image stack beside the signals) on disk."""

    def __init__(self, dataset, transpose: bool = False, column: int | None = None):
        self._ds, self._transpose, self._column = dataset, transpose, column
        self.dtype = dataset.dtype
        shape = tuple(dataset.shape) if column is None else (dataset.shape[0],)
        self.shape = shape[::-1] if transpose else shape
        self.ndim, self.size = len(self.shape), int(np.prod(self.shape)) if self.shape else 1

    @property
    def T(self):
        return _LazyArray(self._ds, not self._transpose, self._column)

    def __len__(self) -> int:
        return self.shape[0] if self.shape else 1

    def __array__(self, dtype=None, copy=None):
        a = self._ds[()] if self._column is None else self._ds[:, self._column]
        a = np.asarray(a)
        a = a.T if self._transpose else a
        return a.astype(dtype) if dtype is not None else a


class HDF5Reader(_TreeReader):
    def __init__(self, path: Path, matlab: bool = False):
        super().__init__(path)
        import h5py

        self.matlab = matlab
        try:
            self._file = h5py.File(self.path, "r")
        except OSError as exc:
            raise DataError(f"{self.path}: not a readable HDF5 file ({' '.join(str(exc).split())[:160]})") from None
        self._cache = None

    def _topics_tree(self):
        if self._cache is None:
            import h5py

            tree: dict[str, dict] = {}

            def visit(name, obj):
                if isinstance(obj, h5py.Group):
                    arrays = {k: v for k, v in obj.items() if isinstance(v, h5py.Dataset)}
                    if arrays:
                        tree["/" + name if name else "/"] = arrays
                elif isinstance(obj, h5py.Dataset) and not self.matlab:
                    names = _column_names(obj)
                    if names:  # a table whose columns are named in an attribute: a topic of its own
                        tree["/" + name] = {n: _LazyArray(obj, column=i) for i, n in enumerate(names)}

            visit("", self._file)
            self._file.visititems(visit)
            lazy = lambda v: v if isinstance(v, _LazyArray) else _LazyArray(v)  # noqa: E731
            if self.matlab:  # MATLAB stores arrays column-major: an N x k array reads as k x N
                tree = {t: {k: lazy(v).T for k, v in g.items() if not k.startswith("#")} for t, g in tree.items()}
                tree = {t.lstrip("/") or "/": g for t, g in tree.items()}
            else:
                tree = {t: {k: lazy(v) for k, v in g.items()} for t, g in tree.items()}
            self._cache = tree
        return self._cache

    def close(self):
        f = getattr(self, "_file", None)
        if f is not None:
            f.close()


#: MATLAB classes (``scipy.io.whosmat``) -> the dtype of the array they load as.
_MAT_DTYPES = {
    "double": np.float64,
    "single": np.float32,
    "logical": np.bool_,
    "char": np.str_,
    **{
        f"{kind}{bits}": np.dtype(f"{kind[0] if kind == 'int' else 'u'}{bits // 8}")
        for kind in ("int", "uint")
        for bits in (8, 16, 32, 64)
    },
}


class _LazyMatVariable:
    """A MATLAB file's top-level array, loaded only when its values are asked for (``np.asarray``)."""

    def __init__(self, path: Path, name: str, shape: tuple, dtype, transpose: bool = False):
        self._path, self._name, self._whos_shape, self._transpose = path, name, tuple(shape), transpose
        self.dtype = np.dtype(dtype)
        squeezed = tuple(d for d in shape if d != 1)  # as loadmat's squeeze_me gives it
        self.shape = squeezed[::-1] if transpose else squeezed
        self.ndim, self.size = len(self.shape), int(np.prod(shape))

    @property
    def T(self):
        return _LazyMatVariable(self._path, self._name, self._whos_shape, self.dtype, not self._transpose)

    def __len__(self) -> int:
        return self.shape[0] if self.shape else 1

    def __array__(self, dtype=None, copy=None):
        import scipy.io

        a = np.asarray(scipy.io.loadmat(self._path, squeeze_me=True, variable_names=[self._name])[self._name])
        a = a.T if self._transpose else a
        return a.astype(dtype) if dtype is not None else a


class MatReader(_TreeReader):
    """A MATLAB (v5) file: its structs and struct arrays loaded (a topic each), its other arrays listed from
    ``scipy.io.whosmat`` and loaded one by one when a field asks for them."""

    def __init__(self, path: Path):
        super().__init__(path)
        import scipy.io

        try:
            self._variables = scipy.io.whosmat(self.path)
            structs = [name for name, _, cls in self._variables if cls not in _MAT_DTYPES]
            self._data = (
                scipy.io.loadmat(self.path, squeeze_me=True, struct_as_record=False, variable_names=structs)
                if structs
                else {}
            )
        except Exception as exc:  # noqa: BLE001
            raise DataError(
                f"{self.path}: not a readable MATLAB file ({type(exc).__name__}: {' '.join(str(exc).split())[:160]})"
            ) from None

    def _topics_tree(self):
        tree, top = {}, {}
        for name, shape, cls in self._variables:
            if cls in _MAT_DTYPES:
                top[name] = _LazyMatVariable(self.path, name, shape, _MAT_DTYPES[cls])
                continue
            v = self._data.get(name)
            if v is None:
                continue
            if hasattr(v, "_fieldnames"):
                tree[name] = _struct_fields(v)
            elif _kind_of(v) == "structs":  # a struct array, e.g. one element per trial: a topic each, k[i]
                for i, item in enumerate(np.asarray(v).reshape(-1)):
                    tree[f"{name}[{i}]"] = _struct_fields(item)
            else:
                top[name] = np.asarray(v)
        if top:
            tree["/"] = top
        return tree


class CsvFolderReader(_TreeReader):
    """A folder of CSV files, one sensor each: every file is a topic (its stem), every column a field."""

    def __init__(self, path: Path):
        super().__init__(path)
        self._tree: dict | None = None

    def _topics_tree(self):
        if self._tree is None:
            import pandas as pd

            tree = {}
            for f in sorted(self.path.glob("*.csv")):
                try:
                    frame = pd.read_csv(f)
                except (ValueError, UnicodeDecodeError, pd.errors.ParserError) as exc:
                    raise DataError(f"{f}: not a readable CSV file ({type(exc).__name__}: {exc})") from None
                tree[f.stem] = {str(c): frame[c].to_numpy() for c in frame.columns}
            self._tree = tree
        return self._tree


def _struct_fields(v) -> dict[str, np.ndarray]:
    return {f: np.asarray(getattr(v, f)) for f in v._fieldnames}


def open_log(path, msg_dir=None) -> LogReader:
    """The reader of a log file or folder (see the module docstring); DataError naming it otherwise. `msg_dir`: a
    folder of ``.msg`` files defining a lab's own ROS messages (``ros_reader.message_types``)."""
    path = Path(path)
    if path.is_symlink() and not path.exists():
        raise DataError(f"log {str(path)!r} is a symbolic link that leads nowhere (broken, or a loop)")
    if not path.exists():
        raise DataError(f"log {str(path)!r} does not exist")
    if path.is_dir():
        if (path / "metadata.yaml").is_file() or any(path.glob("*.db3")) or any(path.glob("*.mcap")):
            return RosReader(path, msg_dir)
        if any(path.glob("*.csv")):
            return CsvFolderReader(path)
        raise DataError(
            f"folder {str(path)!r} is neither a ROS 2 bag (no metadata.yaml, .db3 or .mcap file in it) nor a "
            "folder of per-sensor CSV files (no .csv file in it)"
        )
    suffix = path.suffix.lower()
    if path.stat().st_size == 0:
        raise DataError(f"log {str(path)!r} is empty (0 bytes)")
    if suffix in ROS_SUFFIXES:
        return RosReader(path, msg_dir)
    if suffix in HDF5_SUFFIXES:
        return HDF5Reader(path)
    if suffix in MAT_SUFFIXES:
        with open(path, "rb") as fh:
            head = fh.read(128)
        return HDF5Reader(path, matlab=True) if head.startswith(b"MATLAB 7.3") else MatReader(path)
    raise DataError(
        f"{str(path)!r}: unknown log format {path.suffix!r}; convert reads ROS 1 .bag, ROS 2 bag folders, "
        ".mcap, .db3, HDF5 (.h5, .hdf5) and MATLAB .mat files"
    )
