"""Time in a data set: sample rates, regularity, and lengths given in seconds.

Recordings of real robots come at many rates (the PSF's 10 Hz, a motion-capture
arm's 12 Hz, a 100 Hz proprioceptive sensor), so a window of "100 samples" means
different things on each. Window lengths and strides can therefore be given as
``"100"`` (samples) or ``"8s"`` (seconds), converted here with the data's own
median sampling interval.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from .schema import DataError, Recording, RobotDataset

#: An interval further than this (relative) from the median interval counts as irregular.
IRREGULAR_TOLERANCE = 0.10
#: A recording is called irregular when more than this share of its intervals are.
IRREGULAR_SHARE = 0.01


@dataclass(frozen=True)
class Sampling:
    """How one recording is sampled: the median interval (s), its rate (Hz), and how regular it is."""

    samples: int
    duration: float  # seconds from the first to the last sample
    interval: float  # median sampling interval, seconds
    min_interval: float
    max_interval: float
    irregular_share: float  # share of intervals further than IRREGULAR_TOLERANCE from the median

    @property
    def rate(self) -> float:
        return 1.0 / self.interval if self.interval > 0 else float("nan")

    @property
    def regular(self) -> bool:
        return self.irregular_share <= IRREGULAR_SHARE


def sampling(rec: Recording) -> Sampling:
    """The sampling of one recording (a recording of one sample has interval NaN)."""
    dt = np.diff(rec.time)
    if len(dt) == 0:
        nan = float("nan")
        return Sampling(rec.length, 0.0, nan, nan, nan, 0.0)
    med = float(np.median(dt))
    off = np.abs(dt - med) > IRREGULAR_TOLERANCE * abs(med)
    return Sampling(
        rec.length, float(rec.time[-1] - rec.time[0]), med, float(dt.min()), float(dt.max()), float(off.mean())
    )


def dataset_interval(dataset: RobotDataset, configurations=None) -> float:
    """The median sampling interval (s) over the Train recordings of `configurations` (all if None)."""
    configs = dataset.configurations if configurations is None else tuple(configurations)
    dts = [np.diff(dataset.get(c, "Train").time) for c in configs if dataset.has(c, "Train")]
    dts = np.concatenate([d for d in dts if len(d)] or [np.array([])])
    if len(dts) == 0 or not np.median(dts) > 0:
        raise DataError("cannot tell the sampling interval: no Train recording has two samples with increasing time")
    return float(np.median(dts))


_LENGTH = re.compile(r"^\s*(\d+(?:\.\d*)?|\.\d+)\s*(s|samples?)?\s*$", re.IGNORECASE)


def parse_length(text: str, what: str = "length") -> tuple[float, str]:
    """``"100"`` -> (100, "samples"); ``"8s"`` / ``"8.5 s"`` -> (8.5, "s"). Raises DataError naming `what`."""
    m = _LENGTH.match(str(text))
    if not m:
        raise DataError(
            f"{what} {text!r}: expected a number of samples (e.g. 100) or seconds with an s suffix (e.g. 8s)"
        )
    value, unit = float(m.group(1)), (m.group(2) or "samples").lower()
    unit = "s" if unit == "s" else "samples"
    if unit == "samples" and value != int(value):
        raise DataError(f"{what} {text!r}: a number of samples must be a whole number (or add s for seconds)")
    if value <= 0:
        raise DataError(f"{what} {text!r}: must be positive")
    return value, unit


def to_samples(text: str, interval: float | None, what: str = "length") -> int:
    """A length given as samples or seconds (see :func:`parse_length`) in samples, at least 1.

    Seconds need the data's sampling `interval` (s); they are rounded to the nearest sample.
    """
    value, unit = parse_length(text, what)
    if unit == "samples":
        return int(value)
    if interval is None:
        raise DataError(f"{what} {text!r}: a length in seconds needs data with a time column")
    n = int(round(value / interval))
    if n < 1:
        raise DataError(f"{what} {text!r} is shorter than one sample ({interval:g} s)")
    return n
