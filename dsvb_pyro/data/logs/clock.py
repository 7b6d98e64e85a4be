"""Streams at their own rates put on one clock: the output time stamps, and each stream resampled onto them.

* :func:`check_stream` refuses a stream whose clock runs backwards or repeats a stamp (a logging fault
  that re-sorting would hide), naming the file, the topic and the first such message.
* :func:`output_clock` is ``--rate HZ`` over the span where every measurement stream has samples, or
  the stamps of one named topic inside that span.
* :func:`resample` puts one stream on the clock, linearly or to the nearest sample, low-passed first
  where the clock is coarser than the stream (:func:`antialiased`). A stream's *gap*
  is a stretch between two of its samples longer than ``max_gap`` (by default 5 times its median
  interval). Measurements must not have gaps: they are refused, or with ``gaps="flag"`` kept and their
  rows flagged. A state inside a gap is missing (NaN): a masked label site, never a made-up value.
"""

from __future__ import annotations

import numpy as np

from ..schema import DataError

GAP_FACTOR = 5.0


def check_stream(t: np.ndarray, where: str) -> None:
    if t.size == 0:
        raise DataError(f"{where}: holds no messages")
    if not np.all(np.isfinite(t)):
        raise DataError(f"{where}: a time stamp is not finite (message {int(np.flatnonzero(~np.isfinite(t))[0])})")
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        i = int(bad[0])
        what = "repeats a time stamp" if dt[i] == 0 else "runs backwards"
        raise DataError(
            f"{where}: its clock {what}: message {i + 1} at t={t[i + 1]:.6f} s after message {i} at "
            f"t={t[i]:.6f} s ({bad.size} such messages)"
        )


def default_max_gap(t: np.ndarray) -> float:
    return GAP_FACTOR * float(np.median(np.diff(t))) if t.size > 1 else float("inf")


def output_clock(
    measurements: dict[str, np.ndarray], rate: float | None, clock: np.ndarray | None, where: str
) -> np.ndarray:
    """The output time stamps: `rate` Hz, or the stamps `clock`, inside [latest first stamp, earliest last stamp]
    of the measurement streams (`measurements`: topic -> its stamps)."""
    start = max(float(t[0]) for t in measurements.values())
    stop = min(float(t[-1]) for t in measurements.values())
    if not stop > start:
        spans = ", ".join(f"{k} {t[0]:.3f}..{t[-1]:.3f} s" for k, t in measurements.items())
        raise DataError(f"{where}: the measurement topics share no time span ({spans})")
    if clock is not None:
        out = clock[(clock >= start) & (clock <= stop)]
    else:
        n = int(np.floor((stop - start) * rate + 1e-9)) + 1
        out = start + np.arange(n) / rate
    if out.size < 2:
        raise DataError(f"{where}: fewer than 2 output samples in the shared span {start:.3f}..{stop:.3f} s")
    return out


def _gap_mask(t: np.ndarray, out: np.ndarray, max_gap: float) -> np.ndarray:
    """True where an output stamp lies in a gap of the stream `t` (between two samples further apart than
    `max_gap`), or outside the stream's span."""
    right = np.searchsorted(t, out, side="left")
    exact = (right < t.size) & (t[np.minimum(right, t.size - 1)] == out)
    left = np.clip(right - 1, 0, t.size - 1)
    right_c = np.clip(right, 0, t.size - 1)
    span = t[right_c] - t[left]
    outside = (out < t[0]) | (out > t[-1])
    return ~exact & (outside | (span > max_gap))


#: A stream is low-passed before it is resampled where the output's step is this many times its own or more.
DOWNSAMPLING = 1.5
#: The low-pass corner as a share of the output's Nyquist rate, and the Butterworth filter's order.
CORNER_SHARE, FILTER_ORDER = 0.8, 4


def antialiased(t: np.ndarray, values: np.ndarray, out_step: float) -> tuple[np.ndarray, np.ndarray]:
    """The stream (`t`, `values` [N, k]) ready to be sampled every `out_step` seconds without aliasing.

    Where the output samples the stream more coarsely than it was recorded (`out_step` at least
    ``DOWNSAMPLING`` times the stream's median step), what the output cannot carry would fold into it as
    slow, made-up motion. The stream is then put on a uniform grid at its own median step (irregular
    stamps too), filtered forward and backward (zero phase) by a Butterworth low-pass at ``CORNER_SHARE`` of
    the output's Nyquist rate, and returned on that grid; otherwise (or for a short or non-finite stream)
    unchanged.
    """
    from scipy.signal import butter, sosfiltfilt

    step = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    if not step > 0 or out_step < DOWNSAMPLING * step or values.shape[1] == 0 or not np.isfinite(values).all():
        return t, values
    grid = t[0] + step * np.arange(int(np.floor((t[-1] - t[0]) / step + 1e-9)) + 1)
    sos = butter(FILTER_ORDER, CORNER_SHARE * 0.5 / out_step, fs=1.0 / step, output="sos")
    if grid.size <= 3 * (2 * len(sos) + 1):  # too short for the filter's edge padding
        return t, values
    on_grid = np.stack([np.interp(grid, t, values[:, j]) for j in range(values.shape[1])], axis=1)
    return grid, sosfiltfilt(sos, on_grid, axis=0)


def resample(
    t: np.ndarray, values: np.ndarray, out: np.ndarray, method: str, max_gap: float
) -> tuple[np.ndarray, np.ndarray]:
    """`values` [N, k] at stamps `t` on the clock `out`: (resampled [M, k], in_gap [M] bool).

    A stream recorded faster than the output is low-passed first (:func:`antialiased`); the gaps are those
    of its own stamps."""
    in_gap = _gap_mask(t, out, max_gap)
    if out.size > 1:
        t, values = antialiased(t, values, float(np.median(np.diff(out))))
    if method == "linear":
        res = np.stack([np.interp(out, t, values[:, j]) for j in range(values.shape[1])], axis=1)
    else:
        idx = np.clip(np.searchsorted(t, out), 1, t.size - 1) if t.size > 1 else np.zeros(out.size, dtype=int)
        if t.size > 1:
            idx = np.where(np.abs(out - t[idx - 1]) <= np.abs(t[idx] - out), idx - 1, idx)
        res = values[idx]
    return res, in_gap


def gap_spans(out: np.ndarray, in_gap: np.ndarray) -> list[tuple[float, float]]:
    """The (start, stop) output times of each run of flagged rows."""
    spans, start = [], None
    for i, g in enumerate(in_gap):
        if g and start is None:
            start = out[i]
        if not g and start is not None:
            spans.append((start, out[i - 1]))
            start = None
    if start is not None:
        spans.append((start, out[-1]))
    return spans
