"""Which column of a tidy table is which: :class:`ColumnMapping`, read from code or a TOML file.

A tidy table has a column naming the configuration (domain), optionally a
column naming the split (``Train`` / ``Test``) and a time column, then one
column per measurement and one per state. A :class:`ColumnMapping` names them
(in code, or in a TOML file: see ``docs/examples/columns.toml``);
:data:`PSF_COLUMNS` is the mapping of the PSF tidy layout written by
:func:`~dsvb_pyro.data.tidy_writer.write_tidy` and the simulator. How the reader uses
a mapping (optional default columns, chronological split, time) is described
in :mod:`dsvb_pyro.data.tidy`.
"""

from __future__ import annotations

import tomllib
from dataclasses import MISSING, asdict, dataclass, fields
from pathlib import Path

from .schema import (
    PSF_MEASUREMENT_UNITS,
    PSF_MEASUREMENTS,
    PSF_STATE_GROUPS,
    PSF_STATE_UNITS,
    PSF_STATES,
    DataError,
)
from .units import parse_unit


@dataclass(frozen=True)
class ColumnMapping:
    """Which column of a tidy table is which.

    measurements / states: column names, in the order of the data set's dims.
    configuration: column naming the configuration (domain) of each row.
    split: column with ``Train`` / ``Test``; ``None`` (or a default ``"split"``
        column absent from the file): chronological split, the last
        ``test_share`` of each configuration's samples is ``Test``.
    time: column with sample times; ``None`` (or a default ``"time"``
        column absent from the file): ``dt * arange(n)``. A date-time column is read as
        seconds from its first stamp.
    time_unit: the unit of a numeric time column (``"s"``, ``"ms"``, ``"us"``, ``"ns"``,
        ``"min"``, ...); ``None``: seconds, and a column stepping by 1000 or more per sample
        (integer nanoseconds, say) is refused until its unit is declared.
    mask_suffix: if set, each state has an explicit 0/1 column
        ``<state><mask_suffix>`` (1 = labelled); NaN states are unlabelled anyway.
    state_groups: group name -> state names (e.g. ``{"force": ("fx", "fz")}``);
        ``None``: one group ``all``.
    measurement_units / state_units: one unit string per column, or ``None``.
    """

    measurements: tuple[str, ...]
    states: tuple[str, ...]
    configuration: str = "configuration"
    split: str | None = "split"
    time: str | None = "time"
    time_unit: str | None = None
    mask_suffix: str | None = None
    test_share: float = 0.2
    state_groups: dict[str, tuple[str, ...]] | None = None
    measurement_units: tuple[str, ...] | None = None
    state_units: tuple[str, ...] | None = None
    dt: float = 0.1

    def __post_init__(self):
        """Refuse a mapping without measurements or states, or one that names a column twice."""

        def names(value, what):
            if isinstance(value, str):
                value = (value,)
            value = tuple(str(v) for v in value)
            if not value:
                raise DataError(f"column mapping: {what} must name at least one column")
            dup = sorted({v for v in value if value.count(v) > 1})
            if dup:
                raise DataError(f"column mapping: {what} names columns more than once: {dup}")
            return value

        object.__setattr__(self, "measurements", names(self.measurements, "measurements"))
        object.__setattr__(self, "states", names(self.states, "states"))
        both = sorted(set(self.measurements) & set(self.states))
        if both:
            raise DataError(f"column mapping: columns {both} are both measurements and states")
        for what, units, cols in (
            ("measurement_units", self.measurement_units, self.measurements),
            ("state_units", self.state_units, self.states),
        ):
            if units is not None:
                units = tuple(str(u) for u in units)
                if len(units) != len(cols):
                    raise DataError(f"column mapping: {what} has {len(units)} entries for {len(cols)} columns")
                object.__setattr__(self, what, units)
        if self.state_groups is not None:
            groups = {
                str(k): tuple(str(s) for s in ([v] if isinstance(v, str) else v)) for k, v in self.state_groups.items()
            }
            for g, members in groups.items():
                unknown = [s for s in members if s not in self.states]
                if unknown:
                    raise DataError(
                        f"column mapping: state group {g!r} names unknown states {unknown}; states: {list(self.states)}"
                    )
            object.__setattr__(self, "state_groups", groups)
        if not (0.0 <= float(self.test_share) < 1.0):
            raise DataError(f"column mapping: test_share must be in [0, 1); got {self.test_share}")
        if not float(self.dt) > 0:
            raise DataError(f"column mapping: dt must be positive; got {self.dt}")
        if self.time_unit is not None and (parse_unit(self.time_unit) or ("",))[0] != "time":
            raise DataError(
                f"column mapping: time_unit {self.time_unit!r} is not a unit of time; give one of s, ms, us, ns, min, h"
            )

    @classmethod
    def from_toml(cls, path) -> ColumnMapping:
        """Read a mapping from a TOML file whose keys are named like the fields.

        Scalars at the top level, ``state_groups`` as a table; see
        ``docs/examples/columns.toml``. ``split = ""`` / ``time = ""`` /
        ``mask_suffix = ""`` mean None (TOML has no null).
        """
        path = Path(path)
        try:
            with open(path, "rb") as fh:
                raw = tomllib.load(fh)
        except FileNotFoundError:
            raise DataError(f"column mapping file {str(path)!r} does not exist") from None
        except tomllib.TOMLDecodeError as exc:
            raise DataError(f"column mapping file {str(path)!r} is not valid TOML: {exc}") from exc
        if "columns" in raw and isinstance(raw["columns"], dict) and "measurements" not in raw:
            raw = raw["columns"]  # allow the keys under a [columns] table
        return cls.from_dict(raw, source=str(path))

    @classmethod
    def from_dict(cls, raw: dict, source: str = "column mapping") -> ColumnMapping:
        """Make a mapping from a TOML table's dict; `source` names it in errors."""
        raw = {k: v for k, v in raw.items() if k not in IGNORED_TABLES}
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(raw) - known)
        if unknown:
            raise DataError(f"{source}: unknown keys {unknown}; known keys: {sorted(known)}")
        required = [f.name for f in fields(cls) if f.default is MISSING and f.name not in raw]
        if required:
            raise DataError(f"{source}: missing required keys {required}")
        for key, value in raw.items():
            _check_type(key, value, source)
        kw = dict(raw)
        for key in ("split", "time", "time_unit", "mask_suffix"):
            if kw.get(key, None) == "":
                kw[key] = None
        for key in ("measurements", "states", "measurement_units", "state_units"):
            if kw.get(key) is not None:
                kw[key] = tuple(kw[key])
        return cls(**kw)

    def to_dict(self) -> dict:
        """Return the mapping as a TOML-ready dict (the inverse of :meth:`from_dict`)."""
        d = asdict(self)
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}


#: Tables of a columns TOML that describe something else than the table's columns: ``[sources]``, how
#: ``python -m dsvb_pyro.convert`` made the table from robot logs (data/logs/sources.py).
IGNORED_TABLES = ("sources",)

#: What each key of a column mapping holds, as said in the error for a value of another type.
_KINDS = {
    "measurements": "a list of column names",
    "states": "a list of column names",
    "configuration": "a column name",
    "split": 'a column name, or ""',
    "time": 'a column name, or ""',
    "time_unit": 'a unit of time (s, ms, us, ns), or ""',
    "mask_suffix": 'a suffix, or ""',
    "test_share": "a number",
    "dt": "a number",
    "state_groups": "a table of lists of state names",
    "measurement_units": "a list of unit strings",
    "state_units": "a list of unit strings",
}


def _check_type(key: str, value, source: str) -> None:
    """DataError naming `key` and the type it expects, for a value of another type."""
    kind = _KINDS.get(key)
    if kind is None or (value is None and key not in ("measurements", "states", "configuration")):
        return  # null (JSON metadata): the default
    names = lambda v: isinstance(v, str) or (isinstance(v, (list, tuple)) and all(isinstance(x, str) for x in v))  # noqa: E731
    ok = {
        "a list of column names": names,
        "a list of unit strings": names,
        "a column name": lambda v: isinstance(v, str),
        "a number": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
        "a table of lists of state names": lambda v: isinstance(v, dict) and all(names(x) for x in v.values()),
    }.get(kind, lambda v: isinstance(v, str) or v is None)
    if not ok(value):
        raise DataError(f"{source}: key {key!r} holds {value!r} ({type(value).__name__}); expected {kind}")


#: The PSF tidy layout: what :func:`~dsvb_pyro.data.tidy_writer.write_tidy` writes for PSF data and the simulator's
#: ``psf.parquet``.
PSF_COLUMNS = ColumnMapping(
    measurements=PSF_MEASUREMENTS,
    states=PSF_STATES,
    measurement_units=PSF_MEASUREMENT_UNITS,
    state_units=PSF_STATE_UNITS,
    state_groups={g: tuple(PSF_STATES[i] for i in idx) for g, idx in PSF_STATE_GROUPS.items()},
)


__all__ = ["ColumnMapping", "PSF_COLUMNS"]
