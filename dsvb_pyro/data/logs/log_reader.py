"""What every log reader is (``data.logs.readers``, ``data.logs.ros_reader``): topics of time-stamped values.

:class:`LogReader` gives :meth:`~LogReader.topics` (name -> type and message count) and
:meth:`~LogReader.read` (a topic's time stamps and the values of some of its fields); :class:`TreeLayout`
says how an HDF5 or MATLAB file is laid out where it differs from a time field and rows of samples.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..schema import DataError
from .sources import FieldPath


@dataclass(frozen=True)
class TreeLayout:
    """How the topics of an HDF5 or MATLAB file are laid out, where they differ from a time field and rows of
    samples: the field that holds the time (`time_column`: a name, or a table's column ``data[0]``), fields
    stored one row per signal (`transpose`: k x N), a sample time in seconds where no time field exists."""

    time_column: FieldPath | None = None
    transpose: bool = False
    sample_time: float | None = None


@dataclass(frozen=True)
class TopicInfo:
    type: str
    count: int


def listing(topics: dict[str, TopicInfo]) -> str:
    return (
        "; ".join(f"{name} ({info.type}, {info.count} messages)" for name, info in sorted(topics.items())) or "(none)"
    )


def element_indices(ix: str, n: int, where: str) -> list[int]:
    """The element indices an index text (``2``, ``0:3``, ``1:``) selects of an array of length `n`."""
    if ":" in ix:
        a, b = ix.split(":", 1)
        start = int(a) if a else 0
        stop = int(b) if b else n
        out = list(range(n))[slice(start, stop)]
        if not out or (b and stop > n):
            raise DataError(f"{where}: slice [{ix}] of an array of {n} elements")
        return out
    i = int(ix)
    if not -n <= i < n:
        raise DataError(f"{where}: index [{ix}] of an array of {n} elements")
    return [i % n]


class LogReader:
    """Topics of one log file or folder (see the module docstring)."""

    def __init__(self, path: Path):
        self.path = Path(path)

    @property
    def notes(self) -> list[str]:
        """What the reader left out of the log, one line each (a bag's service events)."""
        return []

    def topics(self) -> dict[str, TopicInfo]:
        raise NotImplementedError

    def read(
        self, topic: str, fields: tuple[FieldPath, ...], time: str = "auto", layout: TreeLayout | None = None
    ) -> tuple[np.ndarray, np.ndarray, list[str]]:
        """(times [N] in seconds, values [N, k] float64, one label per column "field" or "field[i]").

        `time`: where a ROS message's stamp comes from; `layout`: how an HDF5 or MATLAB topic is laid out."""
        raise NotImplementedError

    def close(self) -> None:
        pass

    def _topic(self, topic: str) -> TopicInfo:
        topics = self.topics()
        if topic not in topics:
            raise DataError(f"{self.path}: no topic {topic!r}; the topics are: {listing(topics)}")
        if topics[topic].count == 0:
            raise DataError(f"{self.path}: topic {topic!r} ({topics[topic].type}) holds no messages")
        return topics[topic]
