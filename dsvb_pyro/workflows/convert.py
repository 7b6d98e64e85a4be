"""What `convert` does: read the logs, put their topics on one clock, write the tidy table and its columns TOML."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..data.logs import Sources, convert_logs, parse_spec, sources_from_toml, write_converted
from ..data.logs.readers import open_log
from ..data.logs.sources import OPTION_KEYS
from ..data.schema import DataError
from ..files.locks import WriterLock
from ..runs.outputs import refuse_inputs_as_outputs


@dataclass
class ConvertRequest:
    """Which logs to convert into which table: the options of `python -m dsvb_pyro.convert`, one field each
    (a setting left None: the --columns file's [sources] table, else the default of data/logs/sources.py)."""

    logs: tuple  # log files or ROS 2 bag folders, one per trial
    out: Path | None = None  # the table; its columns TOML goes beside it
    measure: tuple | None = None  # TOPIC[:FIELDS] specs
    state: tuple | None = None
    columns: Path | None = None  # a TOML file whose [sources] table names the topics
    rate: float | None = None
    clock: str | None = None
    interpolation: str | None = None
    max_gap: float | None = None
    gaps: str | None = None
    time: str | None = None
    time_unit: str | None = None
    time_column: str | None = None
    transpose: bool | None = None
    sample_time: float | None = None
    configuration: str | None = None
    configuration_pattern: str | None = None
    configuration_topic: str | None = None
    split_pattern: str | None = None
    msg_dir: Path | None = None  # a folder of .msg files: the lab's own ROS message types
    each: str | None = None  # a struct array of trials: every element a trial
    lag: tuple | None = None  # TOPIC=SECONDS items: a sensor's stamps run that late
    overwrite: bool = False


@dataclass
class ConvertResult:
    table: Path
    columns: Path
    rows: int
    trials: dict
    measurements: tuple
    states: tuple
    notes: list


def sources_from(req: ConvertRequest) -> Sources:
    """The source mapping of a request: its --columns file's [sources] table, then the settings over it."""
    base = sources_from_toml(req.columns) if req.columns is not None else None
    specs = [parse_spec(t, "measurement") for t in req.measure or []] + [
        parse_spec(t, "state") for t in req.state or []
    ]
    if base is not None and not specs:
        specs = list(base.specs)
    elif base is not None:
        raise DataError(
            "give the topics once: --measure/--state on the command line, or the [sources] table of --columns"
        )
    kw = {}
    if req.lag:
        kw["lag"] = parse_lags(req.lag)
    elif base is not None and base.lag:
        kw["lag"] = dict(base.lag)
    for key in OPTION_KEYS:
        v = getattr(req, key, None)
        if v is not None:
            kw[key] = v
        elif base is not None and getattr(base, key) is not None:
            kw[key] = getattr(base, key)
    return Sources(tuple(specs), **kw)


def parse_lags(items) -> dict[str, float]:
    """``["mocap=0.04", "/motor/state=-0.01"]`` -> {topic: seconds}; a DataError names the item at fault."""
    out = {}
    for item in items:
        topic, sep, seconds = str(item).rpartition("=")
        try:
            value = float(seconds)
        except ValueError:
            value = None
        if not sep or not topic or value is None:
            raise DataError(f"--lag {item!r}: expected TOPIC=SECONDS, e.g. mocap=0.04")
        out[topic] = value
    return out


def list_topics(paths, msg_dir=None) -> str:
    """Each log's topics, types and message counts (``convert --list``)."""
    lines = []
    for p in paths:
        reader = open_log(p, msg_dir)
        try:
            lines.append(f"{p}:")
            for name, info in sorted(reader.topics().items()):
                lines.append(f"  {name}  {info.type}  {info.count} messages")
            lines += [f"  note: {note}" for note in reader.notes]
        finally:
            reader.close()
    return "\n".join(lines)


def run(req: ConvertRequest) -> ConvertResult:
    sources = sources_from(req)
    out = Path(req.out)
    inputs = {p: "one of the logs being converted" for p in req.logs}
    refuse_inputs_as_outputs(
        (out, out.with_suffix(".toml")), {**inputs, req.columns: "the --columns file this conversion reads"}
    )
    if out.exists() and not req.overwrite:
        raise DataError(f"--out {out} exists: pass --overwrite to replace it (and its .toml), or choose another name")
    if out.with_suffix(".toml").exists() and not req.overwrite:
        raise DataError(
            f"--out {out}: its columns file {out.with_suffix('.toml')} exists (of another table?): pass --overwrite "
            "to replace it, or choose another name"
        )
    if out.exists() and out.is_dir():
        raise DataError(f"--out {out}: is a folder; give a .parquet or .csv file name")
    conv = convert_logs(req.logs, sources)  # everything is read and checked before anything is written
    with WriterLock(out, folder=False):
        table, columns = write_converted(conv, sources, out)
    return ConvertResult(
        table, columns, len(conv.frame), conv.trials, conv.mapping.measurements, conv.mapping.states, conv.notes
    )
