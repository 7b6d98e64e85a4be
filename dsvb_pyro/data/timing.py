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
from .units import conversion_factor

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


#: A numeric time column of undeclared unit stepping by this much per sample or more is not seconds of a
#: robot's log (integer nanoseconds, micro- or milliseconds): refused until ``time_unit`` says its unit.
UNDECLARED_STEP_LIMIT = 1000.0


def time_column_seconds(values, column: str, unit: str | None, path, numeric) -> np.ndarray:
    """A table's time column (a pandas Series) in seconds: date-times (or ISO date-time text) from their first
    stamp, durations as seconds, numbers times their declared `unit`; numbers of undeclared unit that cannot
    be seconds are refused, naming the unit they likely are. `numeric()`: the column as numbers (its reader's
    rule, naming a bad row); `path`: the table's name in messages."""
    import pandas as pd

    if pd.api.types.is_timedelta64_dtype(values):
        return values.dt.total_seconds().to_numpy(dtype=np.float64, na_value=np.nan)
    stamps = None
    if pd.api.types.is_datetime64_any_dtype(values):
        stamps = values
    elif not (pd.api.types.is_numeric_dtype(values) or pd.api.types.is_bool_dtype(values)):
        coerced = pd.to_numeric(values, errors="coerce")
        if (coerced.isna() & values.notna()).any():
            try:
                stamps = pd.to_datetime(values, format="ISO8601")
            except (ValueError, TypeError):
                stamps = None  # neither numbers nor date-times: _numeric names the first bad row
    if stamps is not None:
        if getattr(stamps.dt, "tz", None) is not None:
            stamps = stamps.dt.tz_convert("UTC").dt.tz_localize(None)
        if stamps.isna().any():
            row = int(np.flatnonzero(stamps.isna().to_numpy())[0])
            raise DataError(f"{str(path)!r}: time column {column!r} holds no date-time at row {row}")
        return (stamps - stamps.min()).dt.total_seconds().to_numpy(dtype=np.float64)
    time = numeric()
    if unit is not None:
        return time * conversion_factor(unit, "s")
    steps = np.abs(np.diff(time[np.isfinite(time)]))
    step = float(np.median(steps)) if len(steps) else 0.0
    if step >= UNDECLARED_STEP_LIMIT:
        kind = "integers" if pd.api.types.is_integer_dtype(values) else "numbers"
        guess = "ns" if step >= 1e6 else ("us" if step >= 1e4 else "ms")
        raise DataError(
            f"{str(path)!r}: time column {column!r} holds {kind} that step by a median {step:.6g} per sample, not "
            f'seconds a robot samples at; declare their unit in the columns file (time_unit = "{guess}", or "s" '
            "if they are seconds)"
        )
    return time


#: An interval this many times the recording's median one is a gap (a pause in logging, two sessions joined).
GAP_FACTOR = 100.0
#: Median sampling intervals outside this range (seconds) are not those of a robot's log: a unit slip.
PLAUSIBLE_INTERVAL = (1e-6, 60.0)


def time_problems(dataset: RobotDataset) -> list[str]:
    """One line per recording whose time looks wrong: a gap inside it, or an implausible median interval.

    Such data are read (a slow logger, a long pause may be real), but a gap joins what came before and after it
    into one motion, and an interval of a nanosecond or an hour is more often a unit slip than a robot."""
    out = []
    for (cfg, split), rec in dataset.recordings.items():
        dt = np.diff(rec.time)
        if len(dt) == 0:
            continue
        med = float(np.median(dt))
        where = f"configuration {cfg!r} ({split})"
        if not PLAUSIBLE_INTERVAL[0] <= med <= PLAUSIBLE_INTERVAL[1]:
            out.append(
                f"{where}: the median sampling interval is {med:.3g} s, outside the {PLAUSIBLE_INTERVAL[0]:g}-"
                f"{PLAUSIBLE_INTERVAL[1]:g} s of a robot's log; check the time column's unit (time_unit) or dt"
            )
        elif dt.max() > GAP_FACTOR * med:
            i = int(np.argmax(dt))
            out.append(
                f"{where}: a gap of {dt[i]:.4g} s after t = {rec.time[i]:.6g} s ({dt[i] / med:.3g} times the median "
                f"interval of {med:.3g} s); the samples either side of it are read as one motion: split the "
                "recording there (another configuration or trial) if it is a pause"
            )
    return out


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
