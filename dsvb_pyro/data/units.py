"""Units of a column, and data brought into the units a model was trained in.

A model learns numbers, not quantities: pressures fed in Pa to a model trained in kPa are a thousand times
its training range, and its estimates are nonsense with nothing said. A data set declares one unit per
column (a columns TOML, a Parquet file's metadata); where it declares one that differs from the model's,
the values are converted when both units are known here (SI prefixes of Pa, m, N, s, rad, g, V, A; psi,
bar, atm, inch, degree, minute, hour) and refused otherwise. An empty unit on either side is taken to be
the other's: a table that declares nothing is read as the model's units.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from .schema import DataError, RobotDataset

#: SI prefixes: symbol -> factor. Both micro signs are accepted, and ``u`` as their ASCII stand-in.
PREFIXES = {
    "G": 1e9,
    "M": 1e6,
    "k": 1e3,
    "h": 1e2,
    "da": 1e1,
    "d": 1e-1,
    "c": 1e-2,
    "m": 1e-3,
    "u": 1e-6,
    "µ": 1e-6,
    "μ": 1e-6,
    "n": 1e-9,
    "p": 1e-12,
}
#: Units that take a prefix: symbol -> (quantity, factor to the quantity's SI unit).
BASE_UNITS = {
    "Pa": ("pressure", 1.0),
    "m": ("length", 1.0),
    "N": ("force", 1.0),
    "s": ("time", 1.0),
    "rad": ("angle", 1.0),
    "g": ("mass", 1e-3),
    "V": ("voltage", 1.0),
    "A": ("current", 1.0),
}
#: Units without a prefix.
OTHER_UNITS = {
    "psi": ("pressure", 6894.757293168361),
    "bar": ("pressure", 1e5),
    "mbar": ("pressure", 1e2),
    "atm": ("pressure", 101325.0),
    "in": ("length", 0.0254),
    "inch": ("length", 0.0254),
    "deg": ("angle", math.pi / 180),
    "degree": ("angle", math.pi / 180),
    "degrees": ("angle", math.pi / 180),
    "°": ("angle", math.pi / 180),
    "min": ("time", 60.0),
    "h": ("time", 3600.0),
}


def parse_unit(unit: str) -> tuple[str, float] | None:
    """``"kPa"`` -> ("pressure", 1000.0): the quantity a unit measures and its factor to SI; None if unknown."""
    u = str(unit).strip()
    if u in OTHER_UNITS:
        return OTHER_UNITS[u]
    if u in BASE_UNITS:
        return BASE_UNITS[u]
    for prefix, factor in PREFIXES.items():
        base = u[len(prefix) :]
        if u.startswith(prefix) and base in BASE_UNITS:
            quantity, to_si = BASE_UNITS[base]
            return quantity, factor * to_si
    return None


def conversion_factor(given: str, wanted: str) -> float | None:
    """The factor that turns values in `given` into values in `wanted` (1 where they are the same or either is
    empty); None where the package does not know both, or they measure different quantities."""
    given, wanted = str(given).strip(), str(wanted).strip()
    if given == wanted or not given or not wanted:
        return 1.0
    a, b = parse_unit(given), parse_unit(wanted)
    if a is None or b is None or a[0] != b[0]:
        return None
    return a[1] / b[1]


def _factors(kind: str, names, given, wanted, name: str) -> tuple[np.ndarray, list[str]]:
    factors, said = [], []
    for col, g, w in zip(names, given, wanted):
        f = conversion_factor(g, w)
        if f is None:
            raise DataError(
                f"{name}: {kind} {col!r} is declared in {g!r}, but the model was trained in {w!r}, and the package "
                f"cannot convert one into the other; convert the column, or declare {w!r} if its values are in it"
            )
        if f != 1.0:
            said.append(f"{kind} {col} from {g} to {w} (x {f:g})")
        factors.append(f)
    return np.asarray(factors, dtype=np.float64), said


def in_units(
    dataset: RobotDataset, measurement_units, state_units, name: str = "the data"
) -> tuple[RobotDataset, list[str]]:
    """`dataset` with its values in `measurement_units` / `state_units` (the model's), and one phrase per
    converted column; a DataError names the column whose unit cannot be converted.

    Parameters
    ----------
    dataset : RobotDataset
        Recordings with the model's measurement and state names, in the units they declare.
    measurement_units, state_units : sequence of str
        The units the model was trained in, one per column.
    name : str
        The data's name in messages.

    Returns
    -------
    (RobotDataset, list of str)
        The converted data set (the same object where nothing changes) and what was converted.
    """
    fy, said_y = _factors("measurement", dataset.measurement_names, dataset.measurement_units, measurement_units, name)
    fx, said_x = _factors("state", dataset.state_names, dataset.state_units, state_units, name)
    if not (said_y or said_x):
        return dataset, []
    recs = {k: replace(r, y=r.y * fy, x=r.x * fx) for k, r in dataset.recordings.items()}
    converted = replace(
        dataset,
        recordings=recs,
        measurement_units=tuple(w or g for g, w in zip(dataset.measurement_units, measurement_units)),
        state_units=tuple(w or g for g, w in zip(dataset.state_units, state_units)),
        meta=dict(dataset.meta, converted_units=said_y + said_x),
    )
    return converted, said_y + said_x
