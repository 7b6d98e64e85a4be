"""Which topics and fields of a robot's logs become which columns of the tidy table: the source mapping.

One *spec* per group of columns, on the command line (``--measure``, ``--state``) or in the columns TOML's
``[sources]`` table, written as

    TOPIC:FIELD[,FIELD...][=NAME[,NAME...]][@UNIT][#GROUP]

    /valve/pressure:data[0:3]=p1,p2,p3@kPa
    /mocap/tip:pose.position.x,pose.position.y=tip_x,tip_y@m#tip

A FIELD is a path of message attributes (ROS), or of a group's datasets (HDF5) or a struct's fields
(MATLAB), each part optionally indexed: ``data[2]``, ``data[0:3]`` (a slice: one column per element),
``position[1:]``. Without names, a column is named after its topic and field (``valve_pressure_data_0``).
The unit, if given, is every column's of the spec; a state spec's columns form one state group (its
``#GROUP``, else the topic's last part), in which fit reports the RMSE in that unit.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from ..schema import DataError
from ..units import conversion_factor

#: The units a file's time field may count (convert --time-unit), in seconds.
TIME_UNITS = {u: conversion_factor(u, "s") for u in ("s", "ms", "us", "ns")}
INTERPOLATIONS = ("linear", "nearest")
GAP_POLICIES = ("refuse", "flag")
TIME_SOURCES = ("auto", "header", "log")

_PART = re.compile(r"^(?P<name>[A-Za-z_][A-Za-z0-9_]*)(?:\[(?P<index>-?\d*(?::-?\d*)?)\])?$")


@dataclass(frozen=True)
class FieldPath:
    """One FIELD of a spec: attribute parts, and an index or slice on the last part that has one."""

    text: str
    parts: tuple[tuple[str, str | None], ...]  # (name, index text or None)

    @property
    def is_slice(self) -> bool:
        return any(ix is not None and ":" in ix for _, ix in self.parts)


def parse_field(text: str, spec: str) -> FieldPath:
    text = text.strip()
    if not text:
        raise DataError(f"{spec!r}: an empty field; write TOPIC:FIELD[,FIELD...], e.g. /valve/pressure:data[0:3]")
    parts = []
    for piece in text.split("."):
        m = _PART.match(piece)
        if m is None:
            raise DataError(
                f"{spec!r}: field {text!r}: {piece!r} is not a name with an optional [index] or [start:stop]"
            )
        parts.append((m["name"], m["index"]))
    if sum(ix is not None and ":" in ix for _, ix in parts) > 1:
        raise DataError(f"{spec!r}: field {text!r} holds more than one slice; give one slice per field")
    return FieldPath(text, tuple(parts))


@dataclass(frozen=True)
class Spec:
    """One --measure or --state argument: a topic, its fields, and the columns' names and unit."""

    role: str  # "measurement" or "state"
    topic: str
    fields: tuple[FieldPath, ...]
    names: tuple[str, ...] | None = None
    unit: str = ""
    text: str = ""
    group: str = ""

    @property
    def group_name(self) -> str:
        return self.group or re.sub(r"[^A-Za-z0-9_]+", "_", self.topic.rstrip("/").rsplit("/", 1)[-1]) or "states"


def parse_spec(text: str, role: str) -> Spec:
    """``TOPIC:FIELD[,FIELD...][=NAME[,NAME...]][@UNIT][#GROUP]`` -> :class:`Spec` (DataError naming the spec)."""
    raw = str(text).strip()
    body, group = (raw.rsplit("#", 1) + [""])[:2] if "#" in raw else (raw, "")
    body, unit = (body.rsplit("@", 1) + [""])[:2] if "@" in body else (body, "")
    body, names = (body.split("=", 1) + [""])[:2] if "=" in body else (body, "")
    if ":" not in body:
        raise DataError(
            f"{raw!r}: expected TOPIC:FIELD[,FIELD...][=NAME,...][@UNIT], e.g. /valve/pressure:data[0:3]=p1,p2,p3@kPa"
        )
    topic, fields = body.split(":", 1)
    topic = topic.strip()
    if not topic:
        raise DataError(f"{raw!r}: no topic before ':'")
    paths = tuple(parse_field(f, raw) for f in _split_fields(fields))
    out_names = tuple(n.strip() for n in names.split(",")) if names.strip() else None
    if out_names is not None and any(not n for n in out_names):
        raise DataError(f"{raw!r}: an empty column name after '='")
    return Spec(role, topic, paths, out_names, unit.strip(), raw, group.strip())


def _split_fields(text: str) -> list[str]:
    """Split on commas outside brackets."""
    out, depth, cur = [], 0, ""
    for ch in text:
        if ch == "[":
            depth += 1
        elif ch == "]":
            depth -= 1
        if ch == "," and depth == 0:
            out.append(cur)
            cur = ""
        else:
            cur += ch
    out.append(cur)
    return out


def column_name(topic: str, field: str, index: int | None = None) -> str:
    """A column name made of a topic, a field and an element: ``valve_pressure_data_0``."""
    bare = re.sub(r"\[.*?\]", "", field)
    base = re.sub(r"[^A-Za-z0-9]+", "_", f"{topic}_{bare}").strip("_")
    return base if index is None else f"{base}_{index}"


@dataclass(frozen=True)
class Sources:
    """Everything `convert` needs to know besides the files: the specs and how to put them on one clock."""

    specs: tuple[Spec, ...]
    rate: float | None = None  # output rate in Hz; else the clock of `clock`
    clock: str | None = None  # a topic whose own time stamps are the output clock
    interpolation: str = "linear"
    max_gap: float | None = None  # seconds; None: 5 times each topic's median interval
    gaps: str = "refuse"  # a measurement gap longer than max_gap: refuse the file, or flag its rows
    time: str = "auto"  # ROS: the header stamp where the message has one ("auto", "header"), or the log time
    # HDF5 and MATLAB: the unit of the files' time fields (TIME_UNITS); None: seconds, and a median step
    # implausible for seconds is refused (a clock in milliseconds)
    time_unit: str | None = None
    # HDF5 and MATLAB layouts: the field holding each topic's time stamps (a name, or a table's column
    # ``data[0]``); fields stored with one row per signal (k x N); a sample time where no time field exists
    time_column: str | None = None
    transpose: bool = False
    sample_time: float | None = None
    configuration: str | None = None  # one configuration for every file
    configuration_pattern: str | None = None  # a regular expression on the file name; its first group
    configuration_topic: str | None = None  # TOPIC:FIELD of a message naming the configuration
    split_pattern: str | None = None  # a regular expression on the trial name whose first group is train or test
    msg_dir: str | None = None  # ROS: a folder of .msg files defining the lab's own message types
    # MATLAB and HDF5: a struct array of trials whose every element is a trial of its own (its topics
    # `each[i]`); the specs and the clock name it `each`
    each: str | None = None
    # topic -> seconds its time stamps run late (a sensor's fixed lag): subtracted from its stamps on reading
    lag: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        roles = {s.role for s in self.specs}
        if "measurement" not in roles:
            raise DataError("convert needs at least one --measure TOPIC:FIELD (the measurements the estimator reads)")
        if self.rate is not None and self.clock is not None:
            raise DataError("give the output clock once: --rate HZ or --clock TOPIC, not both")
        if self.rate is not None and not (self.rate > 0 and self.rate < 1e6):
            raise DataError(f"--rate must be a positive number of Hz, got {self.rate}")
        if self.max_gap is not None and not self.max_gap > 0:
            raise DataError(f"--max-gap must be a positive number of seconds, got {self.max_gap}")
        if self.interpolation not in INTERPOLATIONS:
            raise DataError(f"interpolation must be one of {', '.join(INTERPOLATIONS)}, got {self.interpolation!r}")
        if self.gaps not in GAP_POLICIES:
            raise DataError(f"gaps must be one of {', '.join(GAP_POLICIES)}, got {self.gaps!r}")
        if self.time not in TIME_SOURCES:
            raise DataError(f"time must be one of {', '.join(TIME_SOURCES)}, got {self.time!r}")
        if self.time_unit is not None and self.time_unit not in TIME_UNITS:
            raise DataError(f"time_unit must be one of {', '.join(TIME_UNITS)}, got {self.time_unit!r}")
        if self.sample_time is not None and not (self.sample_time > 0 and math.isfinite(self.sample_time)):
            raise DataError(f"--sample-time must be a positive number of seconds, got {self.sample_time}")
        if self.time_column is not None:
            parse_field(self.time_column, f"--time-column {self.time_column}")
        given = [k for k in ("configuration", "configuration_pattern", "configuration_topic") if getattr(self, k)]
        if len(given) > 1:
            raise DataError(f"name the configuration one way: {', '.join(given)} are all given")
        if self.configuration_pattern:
            try:
                re.compile(self.configuration_pattern)
            except re.error as exc:
                raise DataError(
                    f"--configuration-pattern {self.configuration_pattern!r}: not a regular expression ({exc})"
                ) from None
        if self.msg_dir is not None:  # a path given as one (the command line's), kept as the TOML writes it
            object.__setattr__(self, "msg_dir", str(self.msg_dir))
        for topic, seconds in self.lag.items():
            if isinstance(seconds, bool) or not isinstance(seconds, (int, float)) or not math.isfinite(seconds):
                raise DataError(f"lag of topic {topic!r} must be a finite number of seconds, got {seconds!r}")
        asked = {s.topic for s in self.specs} | ({self.clock} if self.clock else set())
        unknown = sorted(set(self.lag) - asked)
        if unknown:
            raise DataError(
                f"--lag names {', '.join(map(repr, unknown))}, which no --measure, --state or --clock reads; "
                f"the topics read are: {', '.join(sorted(asked))}"
            )
        if self.split_pattern:
            try:
                re.compile(self.split_pattern)
            except re.error as exc:
                raise DataError(f"--split-pattern {self.split_pattern!r}: not a regular expression ({exc})") from None

    @property
    def measurements(self) -> tuple[Spec, ...]:
        return tuple(s for s in self.specs if s.role == "measurement")

    @property
    def states(self) -> tuple[Spec, ...]:
        return tuple(s for s in self.specs if s.role == "state")

    def to_toml_table(self) -> dict:
        """The ``[sources]`` table that records (and can redo) this conversion."""
        d = {
            "measure": [s.text for s in self.measurements],
            "state": [s.text for s in self.states],
            "interpolation": self.interpolation,
            "gaps": self.gaps,
            "time": self.time,
        }
        if self.transpose:
            d["transpose"] = True
        if self.lag:
            d["lag"] = {k: float(v) for k, v in self.lag.items()}
        for k in (
            "rate",
            "clock",
            "max_gap",
            "time_unit",
            "time_column",
            "sample_time",
            "configuration",
            "configuration_pattern",
            "configuration_topic",
            "split_pattern",
            "msg_dir",
            "each",
        ):
            if getattr(self, k) is not None:
                d[k] = getattr(self, k)
        return d


#: The conversion's options besides the topics: a [sources] key and a ``convert`` flag each.
OPTION_KEYS = (
    "rate",
    "clock",
    "interpolation",
    "max_gap",
    "gaps",
    "time",
    "time_unit",
    "time_column",
    "transpose",
    "sample_time",
    "configuration",
    "configuration_pattern",
    "configuration_topic",
    "split_pattern",
    "msg_dir",
    "each",
)
_NUMBER_KEYS = ("rate", "max_gap", "sample_time")
_BOOL_KEYS = ("transpose",)
_TABLE_KEYS = {"measure", "state", "lag", *OPTION_KEYS}


def sources_from_toml(path: Path) -> Sources:
    """The ``[sources]`` table of a columns TOML file (DataError naming the file and key)."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            raw = tomllib.load(fh)
    except FileNotFoundError:
        raise DataError(f"columns file {str(path)!r} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise DataError(f"columns file {str(path)!r} is not valid TOML: {exc}") from None
    table = raw.get("sources")
    if not isinstance(table, dict):
        raise DataError(f"{path}: no [sources] table; it names the topics and fields to convert (docs/walkthrough.md)")
    unknown = sorted(set(table) - _TABLE_KEYS)
    if unknown:
        raise DataError(f"{path}: [sources] has unknown keys {unknown}; known keys: {sorted(_TABLE_KEYS)}")
    for key in ("measure", "state"):
        v = table.get(key, [])
        if not (isinstance(v, list) and all(isinstance(x, str) for x in v)):
            raise DataError(f"{path}: [sources] {key} must be a list of TOPIC:FIELD strings, got {v!r}")
    for key in _NUMBER_KEYS:
        v = table.get(key)
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))):
            raise DataError(f"{path}: [sources] {key} must be a number, got {v!r} ({type(v).__name__})")
    for key in _BOOL_KEYS:
        v = table.get(key)
        if v is not None and not isinstance(v, bool):
            raise DataError(f"{path}: [sources] {key} must be true or false, got {v!r} ({type(v).__name__})")
    for key in (k for k in OPTION_KEYS if k not in _NUMBER_KEYS and k not in _BOOL_KEYS):
        v = table.get(key)
        if v is not None and not isinstance(v, str):
            raise DataError(f"{path}: [sources] {key} must be a string, got {v!r} ({type(v).__name__})")
    specs = [parse_spec(t, "measurement") for t in table.get("measure", [])] + [
        parse_spec(t, "state") for t in table.get("state", [])
    ]
    kw = {k: table[k] for k in OPTION_KEYS if k in table}
    for k in _NUMBER_KEYS:
        if k in kw:
            kw[k] = float(kw[k])
    lag = table.get("lag", {})
    if not isinstance(lag, dict):
        raise DataError(f"{path}: [sources] lag must be a table of TOPIC = SECONDS, got {lag!r}")
    return Sources(tuple(specs), lag=dict(lag), **kw)
