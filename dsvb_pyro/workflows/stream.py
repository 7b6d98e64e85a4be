"""What `stream` does: measurement rows in, one line of state means and stds out per row, flushed as it goes.

Rows are comma- or whitespace-separated numbers in the model's measurement order; a first line that is
not numeric is a header, whose names then give the order. A bad row (text, the wrong number of
values, NaN or inf, a line longer than ``MAX_LINE`` bytes) gets one line on stderr naming its row number,
and the stream goes on: the filter's memory carries over it, as over a sample the robot never sent.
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
from ..streaming import StateEstimator

MAX_LINE = 1 << 20  # bytes: a longer line is refused, never read whole into memory
_SPLIT = re.compile(r"[,\s]+")


@dataclass
class StreamStats:
    rows: int = 0
    bad: int = 0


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


def _numbers(text: str):
    parts = [p for p in _SPLIT.split(text) if p]
    try:
        return [float(p) for p in parts], parts
    except ValueError:
        return None, parts


@dataclass
class StreamRequest:
    """Which model estimates states from which rows: the options of `python -m dsvb_pyro.stream`."""

    model: Path  # a model folder (or its model.pt)
    input: Path | None = None  # default: stdin
    format: str = "csv"  # or jsonl
    header: bool = False
    particles: int | None = None


def run(req: StreamRequest, stdin=None, stdout=None, stderr=None) -> StreamStats:
    stdin = stdin if stdin is not None else (open(req.input, "rb") if req.input else sys.stdin.buffer)
    stdout = stdout or sys.stdout
    stderr = stderr or sys.stderr
    est = StateEstimator(find_model(req.model), particles=req.particles)
    names = list(est.measurement_names)
    order = list(range(len(names)))
    out_names = [f"{s}_{k}" for s in est.state_names for k in ("mean", "std")]
    if req.header and req.format == "csv":
        print(",".join(out_names), file=stdout, flush=True)
    stats = StreamStats()
    try:
        for row, text in _lines(stdin):
            if text is None:
                stats.bad += 1
                print(f"row {row}: longer than {MAX_LINE} bytes, skipped", file=stderr, flush=True)
                continue
            if not text or text.startswith("#"):
                continue
            values, parts = _numbers(text)
            if values is None:
                if stats.rows == 0 and stats.bad == 0 and row == 1:  # a header: its names give the order
                    missing = [n for n in names if n not in parts]
                    if missing:
                        raise DataError(
                            f"header {', '.join(parts)}: no column {', '.join(missing)} of the model's "
                            f"measurements ({', '.join(names)})"
                        )
                    order = [parts.index(n) for n in names]
                    continue
                stats.bad += 1
                print(f"row {row}: not numbers ({text[:60]!r}), skipped", file=stderr, flush=True)
                continue
            if len(values) < len(order) or (order == list(range(len(names))) and len(values) != len(names)):
                stats.bad += 1
                print(
                    f"row {row}: {len(values)} values, expected {len(names)} ({', '.join(names)}), skipped",
                    file=stderr,
                    flush=True,
                )
                continue
            y = np.asarray([values[i] for i in order])
            if not np.all(np.isfinite(y)):
                stats.bad += 1
                print(f"row {row}: NaN or inf ({text[:60]!r}), skipped", file=stderr, flush=True)
                continue
            mean, std = est.step(y)
            stats.rows += 1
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
