"""Robot logs to the tidy table that ``fit`` reads: :func:`convert_logs`, and :func:`write_converted`.

Each file or folder is one trial. Its topics are read (readers.py), put on one clock (clock.py) and
become one row per output sample: ``trial``, ``configuration``, ``time`` (seconds from the trial's first
output sample), the measurement columns, the state columns (NaN where a state was not recorded: a
missing label) and, with ``gaps="flag"``, ``measurement_gap`` (1 in a measurement gap).

The configuration of a trial is ``Sources.configuration``, or the first group of
``configuration_pattern`` matched on the file name, or the value of ``configuration_topic``'s first
message, or else the trial's name (its file name without suffix). With ``split_pattern`` a trial's
name also says whether it is Train or Test (``osc_30_train``), the rest of the name being its
configuration: the two trials of one configuration stay one configuration, in a ``split`` column.
``fit`` reads one recording per configuration and split: where a configuration has several trials of
one split, the columns TOML names the ``trial`` column as the configuration (each trial its own
recording), and a note says so.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..columns import ColumnMapping
from ..schema import DataError
from .clock import check_stream, default_max_gap, gap_spans, output_clock, resample
from .log_reader import TreeLayout
from .readers import open_log
from .ros_reader import RosReader
from .sources import TIME_UNITS, Sources, Spec, column_name, parse_field


@dataclass
class Converted:
    frame: pd.DataFrame
    mapping: ColumnMapping
    notes: list[str]
    trials: dict[str, str]  # trial -> configuration


def trial_name(path: Path) -> str:
    name = path.name
    for suffix in (".bag", ".mcap", ".db3", ".h5", ".hdf5", ".hdf", ".mat"):
        if name.lower().endswith(suffix):
            return name[: -len(suffix)]
    return name


def _split(path: Path, sources: Sources, name: str | None = None) -> tuple[str | None, str]:
    """(the trial's split, Train or Test, or None without a split pattern; its name without the split's part)."""
    name = name or trial_name(path)
    if not sources.split_pattern:
        return None, name
    m = re.search(sources.split_pattern, name)
    if m is None:
        raise DataError(f"{path}: --split-pattern {sources.split_pattern!r} does not match the trial name {name!r}")
    value = (m.group(1) if m.groups() else m.group(0)) or ""
    split = {"train": "Train", "test": "Test"}.get(value.strip().lower())
    if split is None:
        raise DataError(
            f"{path}: --split-pattern {sources.split_pattern!r} gives {value!r} for {name!r}; its first group must "
            "read train or test"
        )
    rest = (name[: m.start()] + name[m.end() :]).strip("_-. ")
    if not rest:
        raise DataError(f"{path}: --split-pattern {sources.split_pattern!r} leaves nothing of {name!r} to name it")
    return split, rest


def _configuration(path: Path, reader, sources: Sources, name: str | None = None) -> str:
    if sources.configuration:
        return sources.configuration
    if sources.configuration_pattern:
        m = re.search(sources.configuration_pattern, path.name)
        if m is None:
            raise DataError(
                f"{path}: --configuration-pattern {sources.configuration_pattern!r} does not match the file name "
                f"{path.name!r}"
            )
        return m.group(1) if m.groups() else m.group(0)
    if sources.configuration_topic:
        topic, _, field = sources.configuration_topic.partition(":")
        if not field:
            raise DataError(
                f"--configuration-topic {sources.configuration_topic!r}: expected TOPIC:FIELD, e.g. /config:data"
            )
        return _first_text(reader, topic, field, path)
    return _split(path, sources, name)[1]  # the trial's name, less its split's part


def _first_text(reader, topic: str, field: str, path: Path) -> str:
    """The first message's value at `field` of `topic`, as text (a configuration's name)."""
    if not isinstance(reader, RosReader):
        raise DataError(
            f"{path}: --configuration-topic reads a ROS message; name the configuration with "
            "--configuration or --configuration-pattern for this file"
        )
    reader._topic(topic)
    conns = [c for c in reader._reader.connections if c.topic == topic]
    for conn, _, raw in reader._reader.messages(connections=conns):
        msg = reader._reader.deserialize(raw, conn.msgtype)
        cur = msg
        for name, _ in parse_field(field, f"{topic}:{field}").parts:
            if not hasattr(cur, name):
                raise DataError(f"{path}: --configuration-topic {topic}:{field}: the message has no field {name!r}")
            cur = getattr(cur, name)
        return str(cur)
    raise DataError(f"{path}: topic {topic!r} holds no messages")


def _spec_columns(spec: Spec, labels: list[str]) -> list[str]:
    if spec.names is not None:
        if len(spec.names) != len(labels):
            raise DataError(f"{spec.text!r}: {len(spec.names)} names for {len(labels)} columns ({', '.join(labels)})")
        return list(spec.names)
    out = []
    for lab in labels:
        m = re.match(r"^(.*)\[(\d+)\]$", lab)
        out.append(column_name(spec.topic, m.group(1), int(m.group(2))) if m else column_name(spec.topic, lab))
    return out


#: The median step above which a file's time field is not taken for seconds unless --time-unit s says so:
#: under 2 Hz, where a clock counting milliseconds at 1 kHz or slower steps by 1 or more.
MAX_SECONDS_STEP = 0.5


def _in_seconds(t: np.ndarray, reader, sources: Sources, where: str) -> np.ndarray:
    """A file's time stamps in seconds: ROS stamps are; HDF5, MATLAB and CSV time fields count `time_unit`."""
    if isinstance(reader, RosReader):
        return t
    if sources.time_unit is not None:
        return t * TIME_UNITS[sources.time_unit]
    if sources.sample_time is not None and sources.time_column is None:
        return t  # counted by the sample time, in seconds
    step = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    if step > MAX_SECONDS_STEP:
        raise DataError(
            f"{where}: its time field steps by {step:.4g} in the median, {1 / step:.3g} Hz if that is seconds: "
            "give --time-unit ms (or us, ns) for the unit it counts, or --time-unit s if it is seconds"
        )
    return t


def _layout(sources: Sources) -> TreeLayout:
    """How the HDF5 and MATLAB files are laid out, from the sources' options (the default where none is given)."""
    column = parse_field(sources.time_column, f"--time-column {sources.time_column}") if sources.time_column else None
    return TreeLayout(column, sources.transpose, sources.sample_time)


def _convert_one(
    path: Path, sources: Sources, name: str | None = None, element: int | None = None, reader=None
) -> tuple[pd.DataFrame, list, list, list[str], str, str | None]:
    """One trial: its rows, the measurement and state (column, unit) lists, notes, its configuration, its split.

    `element`: with ``sources.each``, the element of that struct array this trial is (its topic ``each[i]``
    read wherever a spec or the clock names ``each``); `name`: the trial's name; `reader`: the log, open already
    (the caller closes it), where several trials come from one file."""
    name = name or trial_name(path)
    split = _split(path, sources, name)[0]  # before the log is opened: a name that does not match is refused at once
    topic_of = (lambda t: f"{t}[{element}]" if t == sources.each else t) if element is not None else (lambda t: t)
    layout = _layout(sources)
    own = reader is None
    reader = open_log(path, sources.msg_dir) if own else reader
    try:
        streams = {}
        for spec in sources.specs:
            t, values, labels = reader.read(topic_of(spec.topic), spec.fields, time=sources.time, layout=layout)
            t = _in_seconds(t, reader, sources, f"{path}, topic {spec.topic!r}") - sources.lag.get(spec.topic, 0.0)
            check_stream(t, f"{path}, topic {spec.topic!r}")
            streams[spec.text] = (t, values, labels)
        clock = None
        if sources.clock is not None:
            named = [s.text for s in sources.specs if s.topic == sources.clock]
            if named:
                clock = streams[named[0]][0]
            else:
                where = f"{path}, topic {sources.clock!r}"
                clock = reader.read(topic_of(sources.clock), (), time=sources.time, layout=layout)[0]
                clock = _in_seconds(clock, reader, sources, where) - sources.lag.get(sources.clock, 0.0)
                check_stream(clock, where)
        configuration = _configuration(path, reader, sources, name)
        skipped = reader.notes
    finally:
        if own:
            reader.close()
    meas_t = {s.topic: streams[s.text][0] for s in sources.measurements}
    if sources.rate is None and clock is None:
        # default clock: the fastest measurement topic's own stamps
        fastest = min(meas_t, key=lambda k: float(np.median(np.diff(meas_t[k]))) if meas_t[k].size > 1 else np.inf)
        clock = meas_t[fastest]
    out = output_clock(meas_t, sources.rate, clock, str(path))
    cols, meas, states, notes, noted = {}, [], [], list(skipped), set()
    flagged = np.zeros(out.size, dtype=bool)
    for spec in sources.specs:
        t, values, labels = streams[spec.text]
        names = _spec_columns(spec, labels)
        gap = sources.max_gap if sources.max_gap is not None else default_max_gap(t)
        res, in_gap = resample(t, values, out, sources.interpolation, gap)
        if spec.role == "measurement":
            if in_gap.any():
                spans = gap_spans(out - out[0], in_gap)
                shown = ", ".join(f"{a:.3f}..{b:.3f} s" for a, b in spans[:3]) + (" ..." if len(spans) > 3 else "")
                if sources.gaps == "refuse":
                    raise DataError(
                        f"{path}, topic {spec.topic!r}: measurement gap longer than {gap:.3g} s at {shown} "
                        f"(from the first output sample); --max-gap S allows longer ones, --gaps flag keeps them "
                        "in a measurement_gap column"
                    )
                notes.append(
                    f"{path.name}: topic {spec.topic} has gaps longer than {gap:.3g} s at {shown}: flagged in "
                    "measurement_gap"
                )
                flagged |= in_gap
            meas += [(n, spec.unit) for n in names]
        else:
            res = np.where(in_gap[:, None], np.nan, res)
            missing = float(np.isnan(res).all(axis=1).mean())
            if missing > 0 and spec.topic not in noted:
                noted.add(spec.topic)
                notes.append(
                    f"{path.name}: topic {spec.topic}: {100 * missing:.1f} % of the output samples fall in gaps "
                    f"longer than {gap:.3g} s: those states are missing (unlabelled)"
                )
            states += [(n, spec.unit, spec.group_name) for n in names]
        for j, n in enumerate(names):
            if n in cols:
                raise DataError(f"column {n!r} is named twice; give each spec its own names (=NAME,...)")
            cols[n] = res[:, j]
    frame = pd.DataFrame({"trial": name, "configuration": configuration, "time": out - out[0], **cols})
    if split is not None:
        frame.insert(2, "split", split)
    if sources.gaps == "flag":
        frame["measurement_gap"] = flagged.astype(np.int8)
    return frame, meas, states, notes, configuration, split


def _trials_of(path: Path, sources: Sources) -> list[tuple[Path, str, int | None]]:
    """The trials a log holds: itself, or with ``sources.each`` every element of that struct array of trials
    (``trials[0]``, ``trials[1]``, ...: trial ``<file>_<each><i>``)."""
    if not sources.each:
        return [(path, trial_name(path), None)]
    reader = open_log(path, sources.msg_dir)
    try:
        topics = reader.topics()
    finally:
        reader.close()
    pattern = re.compile(rf"^{re.escape(sources.each)}\[(\d+)\]$")
    found = sorted(int(m.group(1)) for m in (pattern.match(t) for t in topics) if m)
    if not found:
        raise DataError(
            f"{path}: --each {sources.each!r}: no struct array of that name (its elements would be topics "
            f"{sources.each}[0], {sources.each}[1], ...); the topics are: {', '.join(sorted(topics))}"
        )
    return [(path, f"{trial_name(path)}_{sources.each}{i}", i) for i in found]


def convert_logs(paths, sources: Sources) -> Converted:
    """Each of `paths` (files or bag folders) is one trial; returns the tidy rows and their column mapping."""
    paths = [Path(p) for p in paths]
    if not paths:
        raise DataError("convert needs at least one log file or bag folder")
    units = [unit for p in paths for unit in _trials_of(p, sources)]  # (path, trial name, element)
    names = [name for _, name, _ in units]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise DataError(f"two logs make the same trial name {dup[0]!r}: rename one (a trial is named after its file)")
    frames, notes, trials, splits, layout = [], [], {}, {}, None
    shared = None  # (path, reader): a file of several trials (--each) is opened once for all of them
    try:
        for p, name, element in units:
            if element is not None and (shared is None or shared[0] != p):
                if shared is not None:
                    shared[1].close()
                shared = (p, open_log(p, sources.msg_dir))
            reader = shared[1] if element is not None else None
            frame, meas, states, n, cfg, split = _convert_one(p, sources, name, element, reader)
            if layout is None:
                layout = (meas, states)
            elif (meas, states) != layout:
                raise DataError(
                    f"{p}: its columns ({', '.join(c[0] for c in meas + states)}) differ from the first log's "
                    f"({', '.join(c[0] for c in layout[0] + layout[1])})"
                )
            frames.append(frame)
            notes += n
            trials[name] = cfg
            splits[name] = split
    finally:
        if shared is not None:
            shared[1].close()
    meas, states = layout
    per_cfg = {}
    for trial, cfg in trials.items():
        per_cfg.setdefault((cfg, splits[trial]), []).append(trial)
    shared = {c: ts for (c, _), ts in per_cfg.items() if len(ts) > 1}
    config_col = "configuration"
    if shared:
        config_col = "trial"
        c, ts = next(iter(shared.items()))
        notes.append(
            f"configuration {c!r} has {len(ts)} trials ({', '.join(ts)}): fit reads one recording per configuration, "
            "so the columns file names the trial column as fit's configuration; give --source and --target trial names"
        )
    groups: dict[str, tuple] = {}
    for name, _, group in states:
        groups[group] = groups.get(group, ()) + (name,)
    mapping = ColumnMapping(
        measurements=tuple(c for c, _ in meas),
        states=tuple(c for c, _, _ in states) or ("state",),
        configuration=config_col,
        split="split" if sources.split_pattern else None,
        time="time",
        measurement_units=tuple(u for _, u in meas),
        state_units=tuple(u for _, u, _ in states) or ("",),
        state_groups=groups or None,
    )
    frame = pd.concat(frames, ignore_index=True)
    if not states:
        frame["state"] = np.nan
        notes.append("no --state given: the table has an empty state column (for predict and stream; fit needs labels)")
    return Converted(frame, mapping, notes, trials)


def write_converted(conv: Converted, sources: Sources, out: Path) -> tuple[Path, Path]:
    """The table (Parquet, or CSV by suffix) at `out` and its columns TOML beside it (same stem, ``.toml``)."""
    from ...files.atomic import atomic_write

    out = Path(out)
    if out.suffix.lower() not in (".parquet", ".pq", ".csv"):
        raise DataError(f"--out {out}: give a .parquet (or .csv) file name")
    with atomic_write(out) as tmp:
        if out.suffix.lower() == ".csv":
            conv.frame.to_csv(tmp, index=False)
        else:
            conv.frame.to_parquet(tmp, index=False)
    toml_path = out.with_suffix(".toml")
    with atomic_write(toml_path) as tmp:
        tmp.write_text(columns_toml(conv.mapping, sources))
    return out, toml_path


def _toml_value(v) -> str:
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):  # an inline table; keys quoted (a topic such as /mocap/tip is no bare key)
        return "{ " + ", ".join(f"{_toml_value(str(k))} = {_toml_value(x)}" for k, x in v.items()) + " }"
    return repr(v)


def columns_toml(mapping: ColumnMapping, sources: Sources) -> str:
    """The columns TOML of a converted table: what `fit` reads, and a [sources] table with what made it."""
    lines = [
        "# Column mapping of a table written by python -m dsvb_pyro.convert.",
        f"measurements = {_toml_value(mapping.measurements)}",
        f"states = {_toml_value(mapping.states)}",
        f"configuration = {_toml_value(mapping.configuration)}",
        f"split = {_toml_value(mapping.split)}  # the Train or Test of each row"
        if mapping.split
        else 'split = ""  # none: the last test_share of each configuration is Test',
        f"test_share = {mapping.test_share!r}",
        f"time = {_toml_value(mapping.time)}",
        f"measurement_units = {_toml_value(mapping.measurement_units)}",
        f"state_units = {_toml_value(mapping.state_units)}",
        "",
        "[state_groups]",
        *[f"{g} = {_toml_value(v)}" for g, v in (mapping.state_groups or {}).items()],
        "",
        "# How the table was made from the logs (convert reads it back with --columns FILE).",
        "[sources]",
    ]
    lines += [f"{k} = {_toml_value(v)}" for k, v in sources.to_toml_table().items()]
    text = "\n".join(lines) + "\n"
    tomllib.loads(text)  # what is written must read back
    return text
