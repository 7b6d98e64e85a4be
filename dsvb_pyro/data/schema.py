"""What a data set is: recordings of measurements and (partially labelled) states.

A :class:`RobotDataset` holds, per configuration (domain) and split ("Train" /
"Test"), one :class:`Recording`: measurements ``y [T, n_y]``, states
``x [T, n_x]`` (NaN where no label exists), a per-element label mask
``[T, n_x]`` (True = labelled) and the sample times ``[T]`` in seconds.
Names and units of every dimension travel with the data.

Everything here is plain numpy; nothing imports torch.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

SPLITS = ("Train", "Test")

# The PSF (pneumatic soft finger) layout of the paper: 2 measurements, 22 states
# in the order [F1, F2, PosX1..PosX10, PosY1..PosY10]. PosX is the bending
# direction (x), PosY the finger axis (called z in docs/data.md).
N_MARKERS = 10
PSF_MEASUREMENTS = ("flex", "pressure")
PSF_MEASUREMENT_UNITS = ("ADC counts", "kPa")
PSF_STATES = (
    ("force_x", "force_z")
    + tuple(f"marker_{i}_x" for i in range(1, N_MARKERS + 1))
    + tuple(f"marker_{i}_z" for i in range(1, N_MARKERS + 1))
)
PSF_STATE_UNITS = ("N", "N") + ("mm",) * (2 * N_MARKERS)
PSF_STATE_GROUPS = {"force": (0, 1), "markers": tuple(range(2, 2 + 2 * N_MARKERS))}
PSF_CONFIGURATIONS = (
    "osc_free_30",
    "osc_tip_30",
    "osc_rand_30",
    "rand_tip_30",
    "rand_free_30",
    "rand_rand_60",
)


class DataError(ValueError):
    """Bad input data: the message names the column, shape or value at fault."""


class DataWarning(UserWarning):
    """Data that are read, but look wrong (a gap in a recording, an implausible sampling interval).

    The message names the configuration; the commands print it as one ``warning:`` line.
    """


@dataclass(frozen=True)
class Recording:
    """One configuration's recording of one split.

    y: measurements [T, n_y] (finite floats); x: states [T, n_x], NaN where not
    labelled; mask: [T, n_x] bool, True where the label exists; time: [T] seconds.
    """

    y: np.ndarray
    x: np.ndarray
    mask: np.ndarray
    time: np.ndarray

    def __post_init__(self):
        """Refuse arrays of the wrong shapes or types, and a mask that does not match the states."""
        y = np.asarray(self.y, dtype=np.float64)
        x = np.asarray(self.x, dtype=np.float64)
        mask = np.asarray(self.mask, dtype=bool)
        time = np.asarray(self.time, dtype=np.float64)
        if y.ndim != 2 or x.ndim != 2:
            raise DataError(f"measurements must be [T, n_y] and states [T, n_x]; got shapes {y.shape} and {x.shape}")
        if y.shape[0] != x.shape[0]:
            raise DataError(
                f"measurement and state lengths differ: {y.shape[0]} measurement samples vs {x.shape[0]} state samples"
            )
        if mask.shape != x.shape:
            raise DataError(f"label mask shape {mask.shape} differs from state shape {x.shape}")
        if time.shape != (y.shape[0],):
            raise DataError(f"time must have shape ({y.shape[0]},); got {time.shape}")
        if not np.all(np.isfinite(y)):
            t, j = np.argwhere(~np.isfinite(y))[0]
            raise DataError(f"measurements contain NaN or inf (first at sample {t}, measurement dim {j})")
        if np.any(np.isinf(x)):
            t, j = np.argwhere(np.isinf(x))[0]
            raise DataError(
                f"states contain inf (first at sample {t}, state dim {j}); a missing label is NaN, never inf"
            )
        if np.any(mask & ~np.isfinite(x)):
            raise DataError("label mask marks a NaN state value as labelled")
        x = np.where(mask, x, np.nan)
        object.__setattr__(self, "y", y)
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "mask", mask)
        object.__setattr__(self, "time", time)

    @property
    def length(self) -> int:
        """Return the number of samples."""
        return int(self.y.shape[0])

    @classmethod
    def fully_labelled(cls, y, x, dt: float = 0.1, t0: float = 0.0) -> Recording:
        """Make a recording whose every state is labelled, sampled every `dt` seconds from `t0`."""
        x = np.asarray(x, dtype=np.float64)
        return cls(y=y, x=x, mask=np.isfinite(x), time=t0 + dt * np.arange(len(x)))


@dataclass
class RobotDataset:
    """Recordings keyed by (configuration, split), with the names and units of each dim.

    ``meta`` records provenance: for simulated data the simulator parameters and
    seed; for read data the source path and column mapping.
    """

    recordings: dict[tuple[str, str], Recording]
    measurement_names: tuple[str, ...]
    state_names: tuple[str, ...]
    measurement_units: tuple[str, ...] = ()
    state_units: tuple[str, ...] = ()
    state_groups: Mapping[str, tuple[int, ...]] = field(default_factory=dict)
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        """Refuse recordings whose widths do not match the names, units and groups."""
        self.measurement_names = tuple(self.measurement_names)
        self.state_names = tuple(self.state_names)
        self.measurement_units = tuple(self.measurement_units) or ("",) * len(self.measurement_names)
        self.state_units = tuple(self.state_units) or ("",) * len(self.state_names)
        if not self.recordings:
            raise DataError("data set holds no recordings")
        for (cfg, split), rec in self.recordings.items():
            if split not in SPLITS:
                raise DataError(f"configuration {cfg!r}: unknown split {split!r}; expected one of {SPLITS}")
            if rec.y.shape[1] != len(self.measurement_names):
                raise DataError(
                    f"configuration {cfg!r} ({split}): {rec.y.shape[1]} measurement dims, "
                    f"but {len(self.measurement_names)} names {self.measurement_names}"
                )
            if rec.x.shape[1] != len(self.state_names):
                raise DataError(
                    f"state dims differ across configurations: {cfg!r} ({split}) has {rec.x.shape[1]}, "
                    f"expected {len(self.state_names)} ({', '.join(self.state_names[:4])}, ...)"
                )
        if not self.state_groups:
            self.state_groups = {"all": tuple(range(len(self.state_names)))}
        self.state_groups = {k: tuple(int(i) for i in v) for k, v in self.state_groups.items()}

    @property
    def configurations(self) -> tuple[str, ...]:
        """Configuration names in first-seen order."""
        return tuple(dict.fromkeys(cfg for cfg, _ in self.recordings))

    @property
    def n_y(self) -> int:
        """Return the number of measurements."""
        return len(self.measurement_names)

    @property
    def n_x(self) -> int:
        """Return the number of states."""
        return len(self.state_names)

    def get(self, configuration: str, split: str) -> Recording:
        """Return the recording of `configuration` in `split` (Train or Test); a DataError names the choices."""
        try:
            return self.recordings[(configuration, split)]
        except KeyError:
            have = ", ".join(f"{c}/{s}" for c, s in self.recordings)
            raise DataError(
                f"no recording for configuration {configuration!r}, split {split!r}; have: {have}"
            ) from None

    def has(self, configuration: str, split: str) -> bool:
        """Say whether the data set holds `configuration` in `split`."""
        return (configuration, split) in self.recordings


PROVENANCE_KEYS = ("simulator_version", "seed", "train_len", "test_len", "configurations", "params")
"""The entries of a data set's ``meta`` that identify simulated data (see ``simulator.ensure_simulated``)."""


def provenance(meta: dict) -> dict:
    """Return the identifying part of a data set's ``meta``: empty for data that carry none (a user's table)."""
    return {k: meta[k] for k in PROVENANCE_KEYS if k in meta}


def provenance_differences(trained: dict, now: dict) -> list[str]:
    """How the data `now` differ from the data a model was `trained` on, one phrase per entry both record."""
    out = []
    for k in PROVENANCE_KEYS:
        if k in trained and k in now and json.dumps(trained[k], sort_keys=True) != json.dumps(now[k], sort_keys=True):
            if k == "params":
                diff = sorted(n for n in set(trained[k]) | set(now[k]) if trained[k].get(n) != now[k].get(n))
                out.append(f"simulator parameters differ: {', '.join(diff[:5])}{' ...' if len(diff) > 5 else ''}")
            else:
                out.append(f"{k} {now[k]!r}, trained on {trained[k]!r}")
    return out


def psf_dataset(recordings: dict[tuple[str, str], Recording], meta: dict | None = None) -> RobotDataset:
    """Make a data set in the PSF layout: 2 measurements, 22 states, their units and groups."""
    return RobotDataset(
        recordings=recordings,
        measurement_names=PSF_MEASUREMENTS,
        state_names=PSF_STATES,
        measurement_units=PSF_MEASUREMENT_UNITS,
        state_units=PSF_STATE_UNITS,
        state_groups=dict(PSF_STATE_GROUPS),
        meta=dict(meta or {}),
    )
