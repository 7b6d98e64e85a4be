"""A small synthetic soft arm recorded as a tidy table, shaped like a real motion-capture recording.

Three pneumatic chambers at 0, 120 and 240 degrees around a 20 cm arm; each trial
(a configuration) drives one pair of chambers with smooth random pressure
commands, so that a trial alone explores only a wedge of the workspace, as
trials of real arms do. Chamber pressure follows its command with a lag; the
curvature follows the pressures with a slower, viscoelastic lag and saturates;
the tip position of the constant-curvature arm (cm, in the base plane) is the
state, the three measured pressures (kPa) are the measurements. Trials with
``load`` carry a tip payload: 25 % less bending for the same pressure and a
slower response, a domain shift that the unlabelled data carry and the labels
reveal; ``payload`` scales that shift (1: the full payload, 0: loaded trials
behave as free ones, 0.1: a small domain gap). Sampled at about 12 Hz with 2 %
timing jitter.

Used by the tests (data that no one tuned the package to) and by the worked
example of docs/data.md ("Your own robot").
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from .columns import ColumnMapping

RATE_HZ = 12.0
ARM_LENGTH_CM = 20.0
P_MAX_KPA = 80.0
CHAMBER_ANGLES = np.deg2rad([0.0, 120.0, 240.0])
PAIRS = {"12": (0, 1), "23": (1, 2), "13": (0, 2)}

#: Free trials (no payload) and loaded ones, one per chamber pair.
FREE = tuple(f"free_{p}" for p in PAIRS)
LOADED = tuple(f"load_{p}" for p in PAIRS)

COLUMNS = ColumnMapping(
    measurements=("p1", "p2", "p3"),
    states=("tip_x", "tip_y"),
    configuration="trial",
    split=None,
    time="t",
    test_share=0.2,
    measurement_units=("kPa", "kPa", "kPa"),
    state_units=("cm", "cm"),
    state_groups={"tip": ("tip_x", "tip_y")},
)


def _lag(u: np.ndarray, dt: np.ndarray, tau: float) -> np.ndarray:
    """First-order lag of u [T, d] with time constant tau (s), exact for piecewise-constant input."""
    out = np.empty_like(u)
    out[0] = u[0]
    for n in range(1, len(u)):
        a = np.exp(-dt[n - 1] / tau)
        out[n] = a * out[n - 1] + (1.0 - a) * u[n - 1]
    return out


def _commands(rng, t: np.ndarray, pair: tuple[int, int], p_max: float) -> np.ndarray:
    """Smooth random pressure commands [T, 3] on the two chambers of `pair`: random levels every 0.8-3 s, eased."""
    cmd = np.zeros((len(t), 3))
    for c in pair:
        knots = [0.0]
        while knots[-1] < t[-1]:
            knots.append(knots[-1] + rng.uniform(0.8, 3.0))
        levels = rng.uniform(0.0, p_max, len(knots))
        cmd[:, c] = np.interp(t, knots, levels)
    return cmd


def _toward_payload(free: float, loaded: float, payload: float) -> float:
    """The loaded trials' value of a parameter, `payload` of the way from the free value to the full payload's
    (written so that payload 0 and 1 give the end values exactly)."""
    return (1.0 - payload) * free + payload * loaded


def simulate_trial(name: str, n_samples: int, seed: int, payload: float = 1.0) -> pd.DataFrame:
    """One trial: ``free_12`` / ``load_23`` ... (`FREE`, `LOADED`); rows of time, 3 pressures, tip x/y.
    `payload` (>= 0) scales how much a loaded trial differs from a free one (1: the full payload)."""
    if not (np.isfinite(payload) and payload >= 0):
        raise ValueError(f"payload must be a finite number >= 0, got {payload}")
    kind, pair_name = name.split("_")
    if kind not in ("free", "load") or pair_name not in PAIRS:
        raise ValueError(f"unknown trial {name!r}; trials are {FREE + LOADED}")
    loaded = kind == "load"
    rng = np.random.default_rng([seed, list(PAIRS).index(pair_name), int(loaded)])
    dt = (1.0 / RATE_HZ) * (1.0 + 0.02 * rng.uniform(-1, 1, n_samples - 1))
    t = np.concatenate([[0.0], np.cumsum(dt)])
    w = payload if loaded else 0.0
    # the payload trials stay a little below the free trials' pressures
    p_max = P_MAX_KPA * _toward_payload(1.0, 0.9, w)
    pressure = _lag(_commands(rng, t, PAIRS[pair_name], p_max), dt, tau=0.25)
    gain = 0.022 * _toward_payload(1.0, 0.75, w)  # curvature per kPa, 1/cm per 100 kPa scale
    drive = gain * pressure @ np.stack([np.cos(CHAMBER_ANGLES), np.sin(CHAMBER_ANGLES)], axis=1)  # [T, 2]
    bend = _lag(drive, dt, tau=_toward_payload(0.6, 0.9, w))
    theta = 2.2 * np.tanh(np.linalg.norm(bend, axis=1) / 2.2)  # bending angle, saturating (rad)
    phi = np.arctan2(bend[:, 1], bend[:, 0])
    r = ARM_LENGTH_CM * (1.0 - np.cos(theta)) / np.maximum(theta, 1e-9)
    tip = np.stack([r * np.cos(phi), r * np.sin(phi)], axis=1) + rng.normal(0.0, 0.03, (n_samples, 2))  # mocap noise
    measured = pressure + rng.normal(0.0, 0.4, pressure.shape)
    measured, tip = np.round(measured, 2), np.round(tip, 3)  # sensor resolution: 0.01 kPa, 0.01 mm
    return pd.DataFrame(
        {
            "trial": name,
            "t": np.round(t, 4),
            "p1": measured[:, 0],
            "p2": measured[:, 1],
            "p3": measured[:, 2],
            "tip_x": tip[:, 0],
            "tip_y": tip[:, 1],
        }
    )


def toy_arm_frame(trials=FREE + LOADED, n_samples: int = 600, seed: int = 0, payload: float = 1.0) -> pd.DataFrame:
    """A tidy table of `trials` (`n_samples` each, about 12 Hz), columns as in :data:`COLUMNS`; `payload` scales
    the loaded trials' difference from the free ones (:func:`simulate_trial`)."""
    return pd.concat([simulate_trial(name, n_samples, seed, payload) for name in trials], ignore_index=True)


def columns_toml() -> str:
    """The TOML column mapping of the table, for ``--columns``."""
    return (
        'measurements = ["p1", "p2", "p3"]\nstates = ["tip_x", "tip_y"]\nconfiguration = "trial"\n'
        'split = ""\ntest_share = 0.2\ntime = "t"\n'
        'measurement_units = ["kPa", "kPa", "kPa"]\nstate_units = ["cm", "cm"]\n\n[state_groups]\ntip = ["tip_x", '
        '"tip_y"]\n'
    )
