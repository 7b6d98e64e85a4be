"""What `stream` does: measurement rows in, one line of state means and stds out per row, flushed as it goes.

The input grammar:

* comment lines (``#``) and blank lines are skipped;
* the first other line is a header when it is not all numbers: its names give the columns' order (the
  model's measurements, in any order, and any others, which are read past); with ``--labels`` the
  columns named after the model's states carry state labels;
* fields are separated by commas, or by white space where a line has no comma;
* a measurement is a plain decimal number (``-1.5``, ``2e-3``; not ``2_5`` or ``0x10``); a label is one
  too, or empty or ``nan`` where the row has no label; a column the model does not read may hold anything;
* a row has as many fields as the header (or, without one, as the model has measurements).

A bad row (text, the wrong number of fields, NaN or inf in a measurement, a line longer than
``MAX_LINE`` bytes) gets one line on stderr naming its row number, and the stream goes on: the filter's
memory carries over it, as over a sample the robot never sent. A reader that leaves (``| head``) ends
the stream quietly; an output that cannot be written is exit 3.
"""

from __future__ import annotations

import json
import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..data.schema import DataError
from ..evaluation.model_folders import find_model
from ..models.onestep import CARRY_HALF_LIFE
from ..streaming import StateEstimator

MAX_LINE = 1 << 20  # bytes: a longer line is refused, never read whole into memory


@dataclass
class StreamStats:
    rows: int = 0
    bad: int = 0
    labelled: int = 0  # rows that carried a label


def _lines(stream):
    """(row number, text or None for a line too long) of a binary stream, reading at most MAX_LINE bytes at once."""
    n = 0
    while True:
        chunk = stream.readline(MAX_LINE + 1)
        if not chunk:
            return
        n += 1
        if len(chunk) > MAX_LINE and not chunk.endswith(b"\n"):
            while chunk and not chunk.endswith(b"\n"):  # skip the rest of the line
                chunk = stream.readline(MAX_LINE + 1)
            yield n, None
            continue
        yield n, chunk.decode("utf-8", errors="replace").strip()


_NUMBER = re.compile(r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?|[+-]?(?:nan|inf|infinity)", re.IGNORECASE)
MAX_PARTICLES = 10_000  # sampled paths: each holds the filter's memory, so memory grows with them


def _fields(text: str) -> list[str]:
    """The fields of a line: comma-separated (each stripped, empty ones kept) or, without a comma, by spaces."""
    return [f.strip() for f in text.split(",")] if "," in text else text.split()


def _is_number(field: str) -> bool:
    return _NUMBER.fullmatch(field) is not None


@dataclass
class StreamRequest:
    """Which model estimates states from which rows: the options of `python -m dsvb_pyro.stream`."""

    model: Path  # a model folder (or its model.pt)
    input: Path | None = None  # default: stdin
    format: str = "csv"  # or jsonl
    header: bool = False
    particles: int | None = None
    labels: bool = False  # read state labels from the header's state columns
    carry_half_life: float = CARRY_HALF_LIFE  # rows over which a label's correction halves, at the shortest


@dataclass
class _Layout:
    """Where a row's values go: the measurements' fields, the labels' fields, the width a row must have."""

    measurements: list
    labels: dict  # state index -> field
    width: int
    named: bool  # from a header


def _layout_from_header(parts, est, labels: bool, stderr) -> _Layout:
    names, states = list(est.measurement_names), list(est.state_names)
    seen = [p for i, p in enumerate(parts) if p in parts[:i]]
    if seen:
        raise DataError(f"header {', '.join(parts)}: column {seen[0]!r} is named twice")
    missing = [n for n in names if n not in parts]
    if missing:
        raise DataError(
            f"header {', '.join(parts)}: no column {', '.join(missing)} of the model's measurements "
            f"({', '.join(names)})"
        )
    state_cols = {states.index(p): i for i, p in enumerate(parts) if p in states}
    if state_cols and not labels:
        print(
            f"stream: header columns {', '.join(states[j] for j in state_cols)} are the model's states; they are "
            "read past (give --labels to correct the estimates with them)",
            file=stderr,
            flush=True,
        )
    if labels and not state_cols:
        raise DataError(
            f"--labels: the header ({', '.join(parts)}) names none of the model's states ({', '.join(states)})"
        )
    return _Layout([parts.index(n) for n in names], state_cols if labels else {}, len(parts), True)


def run(req: StreamRequest, stdin=None, stdout=None, stderr=None, estimator=None) -> StreamStats:
    """Estimate the states of every row of `req.input` (or stdin) and write one line per row to stdout.

    `estimator`: a :class:`StateEstimator` to use instead of loading `req.model` (tests, notebooks)."""
    if req.particles is not None and not 1 <= req.particles <= MAX_PARTICLES:
        raise DataError(f"--particles must be in [1, {MAX_PARTICLES}], got {req.particles}")
    stdout = stdout or sys.stdout
    if stdout is None:  # started with its standard output closed: nothing it estimates could reach anyone
        raise DataError("standard output is closed: nothing could be written; redirect it to a file or a pipe")
    stderr = stderr or sys.stderr
    est = estimator or StateEstimator(
        find_model(req.model), particles=req.particles, offset_half_life=req.carry_half_life
    )
    stdin = stdin if stdin is not None else (open(req.input, "rb") if req.input else sys.stdin.buffer)
    names = list(est.measurement_names)
    layout = _Layout(list(range(len(names))), {}, len(names), False)
    out_names = [f"{s}_{k}" for s in est.state_names for k in ("mean", "std")]
    if req.header and req.format == "csv":
        print(",".join(out_names), file=stdout, flush=True)
    stats = StreamStats()
    first = True  # no header or row read yet

    def bad(row, why):
        stats.bad += 1
        print(f"row {row}: {why}, skipped", file=stderr, flush=True)

    try:
        for row, text in _lines(stdin):
            if text is None:
                bad(row, f"longer than {MAX_LINE} bytes")
                continue
            if not text or text.startswith("#"):
                continue
            parts = _fields(text)
            if first and not all(_is_number(p) for p in parts):
                layout, first = _layout_from_header(parts, est, req.labels, stderr), False
                continue
            if first and req.labels:
                raise DataError(
                    "--labels needs a header line naming the columns (the model's measurements and the states "
                    "a row may label)"
                )
            first = False
            # the measurements' and labels' fields must be numbers (a label may be empty); others are read past
            label_fields = set(layout.labels.values())
            wrong = [
                p
                for i, p in enumerate(parts)
                if (i in layout.measurements and not _is_number(p)) or (i in label_fields and p and not _is_number(p))
            ]
            if wrong:
                bad(row, f"not a number: {wrong[0][:40]!r}")
                continue
            if len(parts) != layout.width:
                what = "the header's" if layout.named else "the model's measurements"
                bad(row, f"{len(parts)} fields, expected {layout.width} ({what}: {', '.join(names)})")
                continue
            y = np.asarray([float(parts[i]) for i in layout.measurements])
            if not np.all(np.isfinite(y)):
                bad(row, f"NaN or inf in a measurement ({text[:60]!r})")
                continue
            observed = None
            if layout.labels:
                observed = np.full(est.n_x, np.nan)
                for j, i in layout.labels.items():
                    observed[j] = float(parts[i]) if parts[i] else np.nan
                if np.isinf(observed).any():
                    bad(row, f"inf in a label ({text[:60]!r})")
                    continue
                if np.isnan(observed).all():
                    observed = None
            try:
                mean, std = est.step(y, observed)
            except DataError as exc:  # a value the model cannot take (a unit slip, a sensor fault): a bad row
                bad(row, str(exc))
                continue
            stats.rows += 1
            stats.labelled += observed is not None
            if req.format == "csv":
                line = ",".join(f"{v:.6g}" for pair in zip(mean, std) for v in pair)
            else:
                line = json.dumps(
                    {
                        "row": row,
                        **{
                            n: (float(v) if math.isfinite(v) else None)
                            for n, v in zip(out_names, [v for pair in zip(mean, std) for v in pair])
                        },
                    }
                )
            print(line, file=stdout, flush=True)
    finally:
        if req.input:
            stdin.close()
    return stats
