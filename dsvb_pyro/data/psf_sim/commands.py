"""What drives the simulated finger: commanded pressure patterns and the arm's motion.

All are continuous functions of time drawn from a random stream, so the output
does not depend on the internal step:

* :func:`oscillatory_command` -- a sinusoid whose mean, amplitude and period
  drift slowly between random waypoints ("osc" configurations);
* :func:`random_command` -- random pressure levels held for log-uniform
  durations, with fast valve transitions ("rand" configurations);
* :func:`surface_bulb_z` -- surface contact: the robot arm moves the finger
  base along its axis in smooth (cosine-profile) moves with random pauses, so
  the bulb wanders along the front surface in the finger-base frame.

:func:`pattern_of` and :func:`contact_of` read a configuration's name
(``<pattern>_<contact>_...``) into its actuation pattern and contact kind.
"""

from __future__ import annotations

import numpy as np

from .params import PSFParams


def piecewise_cosine(t: np.ndarray, knot_t: np.ndarray, knot_v: np.ndarray) -> np.ndarray:
    """Interpolate knots with a cosine (smooth-step) profile between consecutive knots."""
    idx = np.clip(np.searchsorted(knot_t, t, side="right") - 1, 0, len(knot_t) - 2)
    t0, t1 = knot_t[idx], knot_t[idx + 1]
    frac = np.clip((t - t0) / np.maximum(t1 - t0, 1e-12), 0.0, 1.0)
    w = 0.5 - 0.5 * np.cos(np.pi * frac)
    return knot_v[idx] + (knot_v[idx + 1] - knot_v[idx]) * w


def _log_uniform(rng: np.random.Generator, lo: float, hi: float, n: int) -> np.ndarray:
    return np.exp(rng.uniform(np.log(lo), np.log(hi), n))


def _random_waypoints(seq: np.random.SeedSequence, duration: float, gap_lo: float, gap_hi: float, n_quant: int):
    """Knot times covering [-1, duration] and ``n_quant`` independent uniform(0, 1) value streams."""
    g_t, *g_v = [np.random.default_rng(s) for s in seq.spawn(1 + n_quant)]
    n = int(np.ceil((duration + 1.0) / gap_lo)) + 2
    knot_t = -1.0 + np.concatenate([[0.0], np.cumsum(g_t.uniform(gap_lo, gap_hi, n - 1))])
    return knot_t, [g.uniform(0.0, 1.0, n) for g in g_v]


def oscillatory_command(t: np.ndarray, seq: np.random.SeedSequence, params: PSFParams) -> np.ndarray:
    """Gradual oscillation: sinusoid whose mean, amplitude and period drift slowly and randomly."""
    P = params
    duration = float(t[-1] - t[0])
    knot_t, (u_mean, u_amp, u_per, u_phase) = _random_waypoints(
        seq, duration, P.osc_change_min_s, P.osc_change_max_s, 4
    )
    knot_t = knot_t + t[0]
    mean = P.osc_mean_min_frac + (P.osc_mean_max_frac - P.osc_mean_min_frac) * u_mean
    amp_frac = P.osc_amp_min_frac + (1.0 - P.osc_amp_min_frac) * u_amp
    log_per = np.log(P.osc_period_min_s) + (np.log(P.osc_period_max_s) - np.log(P.osc_period_min_s)) * u_per
    m = piecewise_cosine(t, knot_t, mean)
    a = piecewise_cosine(t, knot_t, amp_frac) * np.minimum(m, 1.0 - m)
    freq = 1.0 / np.exp(piecewise_cosine(t, knot_t, log_per))
    dt = np.diff(t)
    phase = 2 * np.pi * (u_phase[0] + np.concatenate([[0.0], np.cumsum(0.5 * (freq[1:] + freq[:-1]) * dt)]))
    return P.pressure_max_kpa * np.clip(m + a * np.sin(phase), 0.0, 1.0)


def random_command(t: np.ndarray, seq: np.random.SeedSequence, params: PSFParams) -> np.ndarray:
    """Pseudo-random levels in [0, pressure_max] held for random durations, fast transitions."""
    P = params
    g_hold, g_level = [np.random.default_rng(s) for s in seq.spawn(2)]
    duration = float(t[-1] - t[0])
    n = int(np.ceil((duration + 1.0) / P.rand_hold_min_s)) + 2
    starts = (
        t[0]
        - 1.0
        + np.concatenate([[0.0], np.cumsum(_log_uniform(g_hold, P.rand_hold_min_s, P.rand_hold_max_s, n - 1))])
    )
    levels = g_level.uniform(0.0, P.pressure_max_kpa, n)
    knot_t = np.empty(2 * n)
    knot_v = np.empty(2 * n)
    knot_t[0::2] = starts
    knot_t[1::2] = starts + P.rand_ramp_s
    knot_v[0::2] = np.concatenate([[levels[0]], levels[:-1]])
    knot_v[1::2] = levels
    return piecewise_cosine(t, knot_t, knot_v)


def surface_bulb_z(t: np.ndarray, seq: np.random.SeedSequence, params: PSFParams) -> np.ndarray:
    """Bulb position along the finger axis in the finger-base frame while the arm moves the base."""
    P = params
    g_hold, g_move, g_target = [np.random.default_rng(s) for s in seq.spawn(3)]
    duration = float(t[-1] - t[0])
    n = int(np.ceil((duration + 1.0) / P.arm_move_min_s)) + 2
    holds = g_hold.uniform(0.0, P.arm_hold_max_s, n)
    moves = g_move.uniform(P.arm_move_min_s, P.arm_move_max_s, n)
    targets = g_target.uniform(P.surface_bulb_z_min_mm, P.surface_bulb_z_max_mm, n + 1)
    # knots: (start of hold j, v_j), (end of hold j, v_j), (end of move j, v_{j+1}), ...
    steps = np.empty(2 * n)
    steps[0::2] = holds
    steps[1::2] = moves
    knot_t = t[0] - 1.0 + np.concatenate([[0.0], np.cumsum(steps)])
    knot_v = np.empty(2 * n + 1)
    knot_v[0] = targets[0]
    knot_v[1::2] = targets[:-1]
    knot_v[2::2] = targets[1:]
    return piecewise_cosine(t, knot_t, knot_v)


def pattern_of(configuration: str) -> str:
    """The actuation pattern of a configuration: "osc" or "rand" (its name's first part)."""
    pattern = configuration.split("_")[0]
    if pattern not in ("osc", "rand"):
        raise ValueError(f"configuration {configuration!r}: actuation prefix must be 'osc' or 'rand'")
    return pattern


def contact_of(configuration: str) -> str:
    """The contact kind of a configuration: "free", "tip" or "surface" (its name's second part; "rand" is surface)."""
    parts = configuration.split("_")
    mid = parts[1] if len(parts) > 1 else ""
    kinds = {"free": "free", "tip": "tip", "rand": "surface", "surface": "surface"}
    if mid not in kinds:
        raise ValueError(f"configuration {configuration!r}: contact part must be 'free', 'tip' or 'rand'")
    return kinds[mid]
