"""Physics simulator of the pneumatic soft finger (PSF) rig.

The real PSF recordings are not public, so this module simulates the same rig
(see ``docs/data.md`` for the model, the equations and the reasons behind
every parameter value). In short:

* **Mechanics** -- a pseudo-rigid-body chain of ``N = 10`` segments of
  ``L/N = 10 mm`` on an inextensible base layer. Joint ``i`` (relative angle
  ``theta_i``, at the proximal end of segment ``i``) carries a mildly
  stiffening torsional spring (stiffer toward the base) in parallel with a
  Maxwell element (a standard linear solid), and a viscous damper. The chain
  is overdamped: it relaxes toward the minimum of elastic energy minus
  pressure work plus contact energy with a time constant of ~0.1 s.
* **Pneumatics** -- the chamber pressure follows the commanded pressure with
  a first-order lag (faster inflating than deflating); the chambers along the
  finger fill in series through orifice channels (flow ~ sqrt of the pressure
  difference), so the distal chambers lag after fast steps but hardly under
  slow oscillation. Pressure produces a bending moment at every joint that
  saturates in ``p``.
* **Contact** -- a rigid circular bulb on a load cell; the finger's front
  surface (a capsule of radius ``front_thickness_mm`` around the base layer)
  touches it through a Hertz penalty law ``F = k * delta**1.5`` plus
  Hunt-Crossley damping. The load cell reports the total reaction on the bulb.
  Tip contact: the bulb is fixed near the tip's bending path. Surface
  contact: a robot arm moves the finger base smoothly and randomly along the
  finger axis, so the bulb (in the finger-base frame) wanders along the front
  surface. Free: no bulb, force identically zero.
* **Sensors** -- a resistive flex sensor (Spectra Symbol type) along joints
  2..9 with a saturating resistance curve, creep, contact-pressure
  sensitivity, read through a voltage divider by a 10-bit ADC with noise and a
  slow drift; a pressure sensor with white noise.

Integration is linearly implicit (a Rosenbrock-Euler step with the exact
elastic and contact stiffness), so it is stable for every parameter inside
the ranges :meth:`PSFParams.validate` enforces. All recordings of a data set
are integrated as one batch in one vectorised time loop.

Coordinates (all in the finger-base frame, mm): ``z`` along the unactuated
finger (base at 0, tip at 100), ``x`` the bending direction, toward the bulb.
"""

from __future__ import annotations

import dataclasses
import json
import time as _time
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from .schema import N_MARKERS, PSF_CONFIGURATIONS, Recording, RobotDataset, psf_dataset

SIMULATOR_VERSION = "1.2.0"
"""Bumped whenever the simulated data change for a given seed and parameter set."""

OUTPUT_DT_S = 0.1
"""Output sample interval (10 Hz, as the rig's motion capture and load cell logs)."""


@dataclass(frozen=True)
class PSFParams:
    """Physical, sensor and actuation parameters of the simulated PSF rig.

    Units are in the field names. ``docs/data.md`` gives the reason for each
    default; :meth:`validate` (run on construction) enforces the documented
    ranges, inside which the integrator is stable. Change values with
    ``dataclasses.replace(PSFParams(), field=value)``.
    """

    # --- geometry ---------------------------------------------------------
    finger_length_mm: float = 100.0  # base-layer length L (N = 10 segments of L/N)
    front_thickness_mm: float = 3.0  # skin + sensor layer between base layer and front surface

    # --- joint elasticity (generalised Maxwell / standard linear solid with two arms):
    #     tau_el = k_inf theta (1 + b theta^2) + sum_j k_j (theta - theta_vj),  eta_j d(theta_vj)/dt = k_j (theta - theta_vj)
    stiffness_base_nmm_per_rad: float = 520.0  # long-term spring k_inf at joint 1 (N mm / rad)
    stiffness_tip_nmm_per_rad: float = 260.0  # k_inf at joint N; linear in between
    stiffening_per_rad2: float = 1.0  # b: mild stiffening of the spring
    maxwell_fast_ratio: float = 0.45  # k_1 / k_inf: fast viscoelastic arm
    creep_fast_s: float = 0.4  # eta_1 / k_1: its relaxation time
    maxwell_slow_ratio: float = 0.35  # k_2 / k_inf: slow viscoelastic arm (elastomer creep)
    creep_slow_s: float = 2.5  # eta_2 / k_2
    relaxation_time_s: float = 0.1  # c / (k_inf + k_1 + k_2): overdamped chain relaxation time

    # --- pressure moment: M(p) = m p / (1 + p / p_sat), same at every joint ---
    moment_nmm_per_kpa: float = 3.6  # initial slope m
    moment_saturation_kpa: float = 60.0  # p_sat
    moment_tip_factor: float = 0.8  # moment at joint N relative to joint 1 (end cap chamber)

    # --- pneumatics -------------------------------------------------------
    pressure_max_kpa: float = 60.0  # range of every actuation pattern: [0, pressure_max]
    lag_inflate_s: float = 0.10  # first-order lag of the chamber when filling
    lag_deflate_s: float = 0.12  # ... and when venting (slower: exhaust through the valve)
    pressure_noise_kpa: float = 0.25  # std of the pressure sensor's white noise
    channel_lag_tip_s: float = 0.5  # extra lag of the distal chamber behind the inlet chamber (linear along the finger)
    # 0: laminar channels, flow ~ pressure difference D (a linear lag); > 0: orifice (turbulent) channels,
    # flow ~ sqrt(|D| p_ref), equal to the laminar flow at D = p_ref = this value
    channel_orifice_kpa: float = 10.0

    # --- contact ----------------------------------------------------------
    bulb_radius_mm: float = 10.0
    hertz_stiffness_n_per_mm15: float = 0.5  # F = k delta^1.5 (soft silicone skin on a rigid bulb)
    hertz_damping_ns_per_mm15: float = 0.002  # Hunt-Crossley damping: + c sqrt(delta) d(delta)/dt
    tip_bulb_x_mm: float = 64.0  # tip contact: bulb centre (finger-base frame)
    tip_bulb_z_mm: float = 50.0
    surface_bulb_x_mm: float = 36.0  # surface contact: bulb centre's distance from the finger axis
    surface_bulb_z_min_mm: float = 35.0  # ... its position along the finger axis, as the arm moves
    surface_bulb_z_max_mm: float = 92.0
    arm_move_min_s: float = 2.0  # duration of one smooth arm move (cosine profile)
    arm_move_max_s: float = 8.0
    arm_hold_max_s: float = 4.0  # pause between moves, uniform in [0, this]

    # --- actuation patterns -------------------------------------------------
    osc_period_min_s: float = 4.0  # oscillatory: sinusoid period, log-uniform waypoints
    osc_period_max_s: float = 12.0
    osc_mean_min_frac: float = 0.3  # mean pressure, as a fraction of pressure_max
    osc_mean_max_frac: float = 0.7
    osc_amp_min_frac: float = 0.5  # amplitude, as a fraction of the largest in-range amplitude
    osc_change_min_s: float = 15.0  # spacing of the slowly varying mean/amplitude/period waypoints
    osc_change_max_s: float = 40.0
    rand_hold_min_s: float = 0.3  # random: level hold time, log-uniform
    rand_hold_max_s: float = 3.0
    rand_ramp_s: float = 0.08  # valve transition time between levels

    # --- flex sensor ----------------------------------------------------------
    flex_first_joint: int = 2  # joints (1-based, inclusive) under the sensor
    flex_last_joint: int = 9
    flex_r_flat_kohm: float = 25.0  # resistance when flat
    flex_r_bent_kohm: float = 100.0  # resistance at a 180 degree bend of the sensor
    flex_curve_rad: float = 2.5  # saturation scale of the resistance curve (monotone)
    flex_divider_kohm: float = 47.0  # fixed divider resistor; ADC reads R / (R + R_div)
    adc_bits: int = 10
    flex_creep_fraction: float = 0.15  # share of a bend the reading reaches only after the fast creep
    flex_creep_time_s: float = 0.8  # its time constant
    flex_creep_slow_fraction: float = 0.10  # share reached only after the slow creep
    flex_creep_slow_time_s: float = 5.0  # its time constant
    flex_contact_sensitivity_per_n: float = 0.02  # relative resistance change per N of contact on the sensor
    flex_noise_counts: float = 1.0  # std of white ADC noise (before rounding)
    flex_drift_counts: float = 3.0  # amplitude of the slow drift within a recording
    flex_drift_time_s: float = 200.0  # time scale of that drift

    # --- integration ------------------------------------------------------------
    internal_dt_s: float = 0.01  # internal step; OUTPUT_DT_S must be a multiple of it
    warmup_s: float = 10.0  # simulated (and discarded) before each recording starts

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first parameter outside its documented range."""
        ranges = {
            "finger_length_mm": (20.0, 300.0),
            "front_thickness_mm": (0.5, 10.0),
            "stiffness_base_nmm_per_rad": (50.0, 5000.0),
            "stiffness_tip_nmm_per_rad": (50.0, 5000.0),
            "stiffening_per_rad2": (0.0, 10.0),
            "maxwell_fast_ratio": (0.0, 3.0),
            "creep_fast_s": (0.1, 5.0),
            "maxwell_slow_ratio": (0.0, 3.0),
            "creep_slow_s": (0.5, 30.0),
            "relaxation_time_s": (0.05, 1.0),
            "moment_nmm_per_kpa": (0.0, 20.0),
            "moment_saturation_kpa": (10.0, 1000.0),
            "moment_tip_factor": (0.2, 2.0),
            "pressure_max_kpa": (5.0, 150.0),
            "lag_inflate_s": (0.02, 1.0),
            "lag_deflate_s": (0.02, 1.0),
            "pressure_noise_kpa": (0.0, 5.0),
            "channel_lag_tip_s": (0.0, 1.0),
            "channel_orifice_kpa": (0.0, 100.0),
            "bulb_radius_mm": (2.0, 30.0),
            "hertz_stiffness_n_per_mm15": (0.05, 20.0),
            "hertz_damping_ns_per_mm15": (0.0, 1.0),
            "arm_move_min_s": (0.5, 60.0),
            "arm_move_max_s": (0.5, 60.0),
            "arm_hold_max_s": (0.0, 60.0),
            "osc_period_min_s": (0.5, 120.0),
            "osc_period_max_s": (0.5, 120.0),
            "osc_mean_min_frac": (0.0, 1.0),
            "osc_mean_max_frac": (0.0, 1.0),
            "osc_amp_min_frac": (0.0, 1.0),
            "osc_change_min_s": (1.0, 600.0),
            "osc_change_max_s": (1.0, 600.0),
            "rand_hold_min_s": (0.1, 60.0),
            "rand_hold_max_s": (0.1, 60.0),
            "rand_ramp_s": (0.0, 1.0),
            "flex_r_flat_kohm": (1.0, 1000.0),
            "flex_r_bent_kohm": (1.0, 1000.0),
            "flex_curve_rad": (0.2, 100.0),
            "flex_divider_kohm": (1.0, 1000.0),
            "flex_creep_fraction": (0.0, 0.5),
            "flex_creep_time_s": (0.1, 60.0),
            "flex_creep_slow_fraction": (0.0, 0.5),
            "flex_creep_slow_time_s": (0.1, 60.0),
            "flex_contact_sensitivity_per_n": (0.0, 0.5),
            "flex_noise_counts": (0.0, 50.0),
            "flex_drift_counts": (0.0, 100.0),
            "flex_drift_time_s": (1.0, 1e5),
            "internal_dt_s": (0.001, 0.01),
            "warmup_s": (0.0, 600.0),
        }
        for name, (lo, hi) in ranges.items():
            v = getattr(self, name)
            if not (np.isfinite(v) and lo <= v <= hi):
                raise ValueError(f"PSFParams.{name} = {v!r} is outside its documented range [{lo}, {hi}]")
        for lo_name, hi_name in [
            ("arm_move_min_s", "arm_move_max_s"),
            ("osc_period_min_s", "osc_period_max_s"),
            ("osc_mean_min_frac", "osc_mean_max_frac"),
            ("osc_change_min_s", "osc_change_max_s"),
            ("rand_hold_min_s", "rand_hold_max_s"),
            ("surface_bulb_z_min_mm", "surface_bulb_z_max_mm"),
            ("flex_first_joint", "flex_last_joint"),
            ("flex_r_flat_kohm", "flex_r_bent_kohm"),
        ]:
            if getattr(self, lo_name) > getattr(self, hi_name):
                raise ValueError(f"PSFParams.{lo_name} must not exceed PSFParams.{hi_name}")
        if not (1 <= self.flex_first_joint and self.flex_last_joint <= N_MARKERS):
            raise ValueError(f"PSFParams flex joints must lie in 1..{N_MARKERS}")
        if self.rand_ramp_s >= self.rand_hold_min_s:
            raise ValueError("PSFParams.rand_ramp_s must be shorter than rand_hold_min_s")
        n_sub = OUTPUT_DT_S / self.internal_dt_s
        if abs(n_sub - round(n_sub)) > 1e-6:
            raise ValueError(f"PSFParams.internal_dt_s = {self.internal_dt_s} must divide the output interval {OUTPUT_DT_S} s")
        if not 8 <= self.adc_bits <= 16:
            raise ValueError("PSFParams.adc_bits must be in 8..16")

    # --- derived per-joint quantities -------------------------------------------
    @property
    def segment_mm(self) -> float:
        return self.finger_length_mm / N_MARKERS

    def joint_stiffness(self) -> np.ndarray:
        """Long-term spring k_inf per joint (N mm / rad), base to tip."""
        return np.linspace(self.stiffness_base_nmm_per_rad, self.stiffness_tip_nmm_per_rad, N_MARKERS)

    def joint_moment_weights(self) -> np.ndarray:
        return np.linspace(1.0, self.moment_tip_factor, N_MARKERS)

    def flex_weights(self) -> np.ndarray:
        w = np.zeros(N_MARKERS)
        w[self.flex_first_joint - 1 : self.flex_last_joint] = 1.0
        return w

    def pressure_moment(self, p_kpa):
        """Bending moment per unit joint weight (N mm) at chamber pressure ``p_kpa`` (saturating)."""
        p = np.maximum(np.asarray(p_kpa, dtype=float), 0.0)
        return self.moment_nmm_per_kpa * p / (1.0 + p / self.moment_saturation_kpa)


# ----------------------------------------------------------------------------
# actuation patterns and arm motion (continuous functions of time, so the
# output does not depend on the internal step)
# ----------------------------------------------------------------------------


def _piecewise_cosine(t: np.ndarray, knot_t: np.ndarray, knot_v: np.ndarray) -> np.ndarray:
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
    knot_t, (u_mean, u_amp, u_per, u_phase) = _random_waypoints(seq, duration, P.osc_change_min_s, P.osc_change_max_s, 4)
    knot_t = knot_t + t[0]
    mean = P.osc_mean_min_frac + (P.osc_mean_max_frac - P.osc_mean_min_frac) * u_mean
    amp_frac = P.osc_amp_min_frac + (1.0 - P.osc_amp_min_frac) * u_amp
    log_per = np.log(P.osc_period_min_s) + (np.log(P.osc_period_max_s) - np.log(P.osc_period_min_s)) * u_per
    m = _piecewise_cosine(t, knot_t, mean)
    a = _piecewise_cosine(t, knot_t, amp_frac) * np.minimum(m, 1.0 - m)
    freq = 1.0 / np.exp(_piecewise_cosine(t, knot_t, log_per))
    dt = np.diff(t)
    phase = 2 * np.pi * (u_phase[0] + np.concatenate([[0.0], np.cumsum(0.5 * (freq[1:] + freq[:-1]) * dt)]))
    return P.pressure_max_kpa * np.clip(m + a * np.sin(phase), 0.0, 1.0)


def random_command(t: np.ndarray, seq: np.random.SeedSequence, params: PSFParams) -> np.ndarray:
    """Pseudo-random levels in [0, pressure_max] held for random durations, fast transitions."""
    P = params
    g_hold, g_level = [np.random.default_rng(s) for s in seq.spawn(2)]
    duration = float(t[-1] - t[0])
    n = int(np.ceil((duration + 1.0) / P.rand_hold_min_s)) + 2
    starts = t[0] - 1.0 + np.concatenate([[0.0], np.cumsum(_log_uniform(g_hold, P.rand_hold_min_s, P.rand_hold_max_s, n - 1))])
    levels = g_level.uniform(0.0, P.pressure_max_kpa, n)
    knot_t = np.empty(2 * n)
    knot_v = np.empty(2 * n)
    knot_t[0::2] = starts
    knot_t[1::2] = starts + P.rand_ramp_s
    knot_v[0::2] = np.concatenate([[levels[0]], levels[:-1]])
    knot_v[1::2] = levels
    return _piecewise_cosine(t, knot_t, knot_v)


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
    return _piecewise_cosine(t, knot_t, knot_v)


def _pattern_of(configuration: str) -> str:
    pattern = configuration.split("_")[0]
    if pattern not in ("osc", "rand"):
        raise ValueError(f"configuration {configuration!r}: actuation prefix must be 'osc' or 'rand'")
    return pattern


def _contact_of(configuration: str) -> str:
    parts = configuration.split("_")
    mid = parts[1] if len(parts) > 1 else ""
    kinds = {"free": "free", "tip": "tip", "rand": "surface", "surface": "surface"}
    if mid not in kinds:
        raise ValueError(f"configuration {configuration!r}: contact part must be 'free', 'tip' or 'rand'")
    return kinds[mid]


# ----------------------------------------------------------------------------
# the batched integrator
# ----------------------------------------------------------------------------

_FAR = 1.0e6  # bulb position for free recordings: never reached, so the force is exactly 0


def channel_step(p_j: np.ndarray, p_inlet: np.ndarray, a_ch: np.ndarray, k_or: np.ndarray | None) -> np.ndarray:
    """Chamber pressures [B, N] after one internal step, the inlet pressure [B] held over the step.

    Laminar channels (``k_or`` None): the exact first-order lag, D <- (1 - a_ch) D for
    the gap D = p_inlet - p_j. Orifice channels: d|D|/dt = -sqrt(|D| p_ref) / tau, whose
    exact solution lowers sqrt|D| by ``k_or`` = sqrt(p_ref) dt / (2 tau) per step and
    stops at zero. Small gaps close faster than a linear lag, large ones (fast steps)
    slower, so the lag along the finger grows with how fast the pressure moves.
    """
    gap = p_inlet[:, None] - p_j
    if k_or is None:
        return p_j + a_ch * gap
    root = np.maximum(np.sqrt(np.abs(gap)) - k_or, 0.0)
    return p_inlet[:, None] - np.sign(gap) * root * root


def _integrate(p_cmd: np.ndarray, bulb_x: np.ndarray, bulb_z: np.ndarray, params: PSFParams, n_sub: int) -> dict:
    """Integrate a batch of B recordings.

    p_cmd, bulb_z: [B, S] commanded pressure (kPa) and bulb z (mm) at the internal
    steps (S = n_out * n_sub + 1, the first n_warm... handled by the caller);
    bulb_x: [B]. Returns arrays sampled every ``n_sub`` steps (including step 0):
    pressure [B, n], theta [B, n, N], force [B, n, 2], flex bend (instantaneous
    and creep-filtered) [B, n], contact force on the sensor region [B, n].
    """
    P = params
    B, S = p_cmd.shape
    N = N_MARKERS
    dt = P.internal_dt_s
    seg = P.segment_mm
    k_inf = P.joint_stiffness()
    # Maxwell arms, implicit Euler: over a step the arm's force is k_j' (theta_new - theta_vj_old)
    # with k_j' = k_j / (1 + dt / tau_j), then theta_vj <- theta_vj + (theta_new - theta_vj) dt / (tau_j + dt)
    k_1 = P.maxwell_fast_ratio * k_inf
    k_2 = P.maxwell_slow_ratio * k_inf
    c_visc = P.relaxation_time_s * (k_inf + k_1 + k_2)
    k_1e = k_1 / (1.0 + dt / P.creep_fast_s)
    k_2e = k_2 / (1.0 + dt / P.creep_slow_s)
    a_1 = dt / (P.creep_fast_s + dt)
    a_2 = dt / (P.creep_slow_s + dt)
    beta = P.stiffening_per_rad2
    m_w = P.joint_moment_weights()
    w_flex = P.flex_weights()
    sensor_seg = np.zeros(N)
    # segment k lies between joints k and k+1 (1-based): on the sensor if both ends are
    sensor_seg[P.flex_first_joint - 1 : P.flex_last_joint - 1] = 1.0
    a_in = 1.0 - np.exp(-dt / P.lag_inflate_s)
    a_out = 1.0 - np.exp(-dt / P.lag_deflate_s)
    a_f = 1.0 - np.exp(-dt / P.flex_creep_time_s)
    a_f2 = 1.0 - np.exp(-dt / P.flex_creep_slow_time_s)
    tau_ch = P.channel_lag_tip_s * np.arange(N) / (N - 1)  # chamber j fills through j-1 narrow channels
    k_or = np.sqrt(P.channel_orifice_kpa) * dt / (2.0 * np.maximum(tau_ch, 1e-12)) if P.channel_orifice_kpa > 0 else None
    a_ch = np.where(tau_ch > 0, 1.0 - np.exp(-dt / np.maximum(tau_ch, 1e-12)), 1.0)
    kH = P.hertz_stiffness_n_per_mm15
    cH = P.hertz_damping_ns_per_mm15
    reach = P.bulb_radius_mm + P.front_thickness_mm
    m_sat = P.moment_nmm_per_kpa
    inv_psat = 1.0 / P.moment_saturation_kpa
    margin = 0.5 * P.segment_mm  # segments closer than this to the bulb are checked for impact
    diag_base = c_visc / dt
    tril = np.tril(np.ones((N, N)))  # [k, i]: joint i moves segment k if i <= k
    idx_diag = np.arange(N)

    theta = np.zeros((B, N))
    theta_1 = np.zeros((B, N))  # Maxwell arm internal angles
    theta_2 = np.zeros((B, N))
    p = np.zeros(B)  # inlet chamber pressure (what the sensor reads)
    p_j = np.zeros((B, N))  # pressure in the chamber at each joint
    u = np.zeros(B)  # creep-filtered flex bend (fast creep)
    u2 = np.zeros(B)  # ... slow creep
    delta_prev = np.full((B, N), -1.0)
    Px = np.zeros((B, N + 1))
    Pz = np.zeros((B, N + 1))
    bx = bulb_x[:, None]
    nvec = np.zeros((B, N, 2))
    Pmat = np.zeros((B, 2, N))

    n_out = (S - 1) // n_sub + 1
    out_p = np.empty((B, n_out))
    out_theta = np.empty((B, n_out, N))
    out_force = np.zeros((B, n_out, 2))
    out_bend = np.empty((B, n_out))
    out_u = np.empty((B, n_out))
    out_u2 = np.empty((B, n_out))
    out_fsens = np.zeros((B, n_out))
    any_bulb = bool(np.any(bulb_x < _FAR / 2))

    for s in range(S):
        # kinematics of the base layer
        phi = np.cumsum(theta, axis=1)
        sn = np.sin(phi)
        cs = np.cos(phi)
        np.cumsum(seg * sn, axis=1, out=Px[:, 1:])
        np.cumsum(seg * cs, axis=1, out=Pz[:, 1:])
        # chamber pressure over the step (exact first-order lag, midpoint command)
        pc = 0.5 * (p_cmd[:, s] + p_cmd[:, min(s + 1, S - 1)])
        p_new = p + np.where(pc > p, a_in, a_out) * (pc - p)
        th2 = theta * theta
        tau_el = k_inf * theta * (1.0 + beta * th2) + k_1e * (theta - theta_1) + k_2e * (theta - theta_2)
        diag = diag_base + k_inf * (1.0 + 3.0 * beta * th2) + k_1e + k_2e
        p_j = channel_step(p_j, p_new, a_ch, k_or)
        rhs = m_sat * p_j / (1.0 + p_j * inv_psat) * m_w - tau_el
        contact = False
        if any_bulb:
            bz = bulb_z[:, s : s + 1]
            vx = bx - Px[:, :-1]
            vz = bz - Pz[:, :-1]
            proj = np.clip(vx * sn + vz * cs, 0.0, seg)
            qx = Px[:, :-1] + proj * sn
            qz = Pz[:, :-1] + proj * cs
            dx = bx - qx
            dz = bz - qz
            dist = np.sqrt(dx * dx + dz * dz)
            delta = reach - dist
            near = delta > -margin
            if near.any():
                contact = True
                act = delta > 0.0
                dpos = np.where(act, delta, 0.0)
                sq = np.sqrt(dpos)
                nx = dx / dist
                nz = dz / dist
                f_el = kH * dpos * sq
                vel = (delta - delta_prev) / dt
                f_rep = np.where(act, np.maximum(f_el + cH * sq * vel, 0.0), 0.0)  # reported, on the bulb
                stiff = np.where(act, 1.5 * kH * sq + cH * sq / dt, 0.0)
                # J[b, k, i] = d(delta_k) / d(theta_i): normal motion of segment k's closest point
                nvec[:, :, 0] = nx
                nvec[:, :, 1] = -nz
                Pmat[:, 0] = Pz[:, :N]
                Pmat[:, 1] = Px[:, :N]
                J = ((nx * qz - nz * qx)[:, :, None] - np.matmul(nvec, Pmat)) * tril
                dcz = (bulb_z[:, s + 1 : s + 2] - bz) if s + 1 < S else np.zeros((B, 1))
                shift = delta - nz * dcz  # penetration after the step if the finger did not move
                # linearly implicit step: force after the step = f_el + stiff (J dtheta - n.dc)
                f0 = f_el - stiff * nz * dcz
                rhs_c = rhs - np.matmul(f0[:, None, :], J)[:, 0]
                JT = J.transpose(0, 2, 1)
                A = np.matmul(JT * stiff[:, None, :], J)
                A[:, idx_diag, idx_diag] += diag
                dtheta = np.linalg.solve(A, rhs_c[:, :, None])[:, :, 0]
                # segments that would newly penetrate during this step: add them with a
                # secant stiffness and solve again (no penetration overshoot at impact)
                pred = shift + np.matmul(J, dtheta[:, :, None])[:, :, 0]
                new = (~act) & (pred > 0.0)
                if new.any():
                    s_new = np.where(new, kH * np.sqrt(np.maximum(pred, 0.0)), 0.0)
                    rhs_c = rhs_c - np.matmul((s_new * shift)[:, None, :], J)[:, 0]
                    A += np.matmul(JT * s_new[:, None, :], J)
                    dtheta = np.linalg.solve(A, rhs_c[:, :, None])[:, :, 0]
            delta_prev = delta
        if not contact:
            dtheta = rhs / diag
        if s % n_sub == 0:
            j = s // n_sub
            out_p[:, j] = p
            out_theta[:, j] = theta
            out_bend[:, j] = theta @ w_flex
            out_u[:, j] = u
            out_u2[:, j] = u2
            if contact:
                out_force[:, j, 0] = np.sum(f_rep * nx, axis=1)
                out_force[:, j, 1] = np.sum(f_rep * nz, axis=1)
                out_fsens[:, j] = f_rep @ sensor_seg
        # advance
        theta = theta + dtheta
        theta_1 = theta_1 + a_1 * (theta - theta_1)
        theta_2 = theta_2 + a_2 * (theta - theta_2)
        bend_new = theta @ w_flex
        u = u + a_f * (bend_new - u)
        u2 = u2 + a_f2 * (bend_new - u2)
        p = p_new
    return {"pressure": out_p, "theta": out_theta, "force": out_force, "bend": out_bend, "bend_slow": out_u, "bend_slow2": out_u2, "f_sensor": out_fsens}


def markers_from_angles(theta: np.ndarray, params: PSFParams = PSFParams()) -> np.ndarray:
    """Marker positions [..., N, 2] (x, z in mm, finger-base frame) from relative joint angles [..., N].

    Marker k sits at the distal end of segment k; consecutive markers are exactly L/N apart.
    """
    phi = np.cumsum(theta, axis=-1)
    seg = params.segment_mm
    return np.stack([np.cumsum(seg * np.sin(phi), axis=-1), np.cumsum(seg * np.cos(phi), axis=-1)], axis=-1)


def flex_adc(bend: np.ndarray, bend_slow: np.ndarray, f_sensor: np.ndarray, params: PSFParams = PSFParams(), bend_slow2=None) -> np.ndarray:
    """Noise-free flex-sensor reading in ADC counts (before noise, drift and rounding).

    ``bend`` is the summed joint angle under the sensor (rad), ``bend_slow`` its
    creep-filtered copy (fast creep) and ``bend_slow2`` the slow-creep copy
    (``bend_slow`` if not given); ``f_sensor`` the contact force pressing on the sensor (N).
    """
    P = params
    if bend_slow2 is None:
        bend_slow2 = bend_slow
    s_eff = bend - P.flex_creep_fraction * (bend - bend_slow) - P.flex_creep_slow_fraction * (bend - bend_slow2)
    c = P.flex_curve_rad
    shape = (1.0 - np.exp(-s_eff / c)) / (1.0 - np.exp(-np.pi / c))  # monotone, 1 at 180 degrees
    r = P.flex_r_flat_kohm + (P.flex_r_bent_kohm - P.flex_r_flat_kohm) * shape
    r = np.maximum(r, 0.5 * P.flex_r_flat_kohm) * (1.0 + P.flex_contact_sensitivity_per_n * f_sensor)
    full = 2**P.adc_bits - 1
    return full * r / (r + P.flex_divider_kohm)


# ----------------------------------------------------------------------------
# public entry points
# ----------------------------------------------------------------------------


def _internal_grid(n_out: int, params: PSFParams) -> tuple[np.ndarray, int, int]:
    n_sub = int(round(OUTPUT_DT_S / params.internal_dt_s))
    n_warm = int(round(params.warmup_s / params.internal_dt_s))
    n_warm -= n_warm % n_sub
    S = n_warm + (n_out - 1) * n_sub + 1
    t = (np.arange(S) - n_warm) * params.internal_dt_s
    return t, n_sub, n_warm


def simulate_response(
    pressure_command_kpa,
    contact: str = "free",
    params: PSFParams = PSFParams(),
    bulb_z_mm=None,
    warmup: bool = False,
) -> dict:
    """Noise-free response of the finger to given command pressures.

    ``pressure_command_kpa``: [T] or [B, T] commanded pressure at the 10 Hz output
    rate (linearly interpolated at the internal steps; held constant during the
    warm-up if ``warmup``). ``contact``: "free", "tip" or "surface" (surface
    needs ``bulb_z_mm``, scalar or [B, T]). Returns dict with ``pressure``
    (chamber, [B, T]), ``theta`` [B, T, N], ``markers`` [B, T, N, 2] (x, z),
    ``tip_angle_deg`` [B, T], ``force`` [B, T, 2] (on the bulb) and
    ``flex`` (noise-free ADC counts, [B, T]).
    """
    cmd = np.atleast_2d(np.asarray(pressure_command_kpa, dtype=float))
    B, T = cmd.shape
    P = params
    t, n_sub, n_warm = _internal_grid(T, P)
    if not warmup:
        t, n_warm = t[n_warm:], 0
    t_out = OUTPUT_DT_S * np.arange(T)
    p_cmd = np.stack([np.interp(t, t_out, c) for c in cmd])
    bz = np.zeros((B, len(t)))
    if contact == "free":
        bx = np.full(B, _FAR)
    elif contact == "tip":
        bx = np.full(B, P.tip_bulb_x_mm)
        bz[:] = P.tip_bulb_z_mm
    elif contact == "surface":
        if bulb_z_mm is None:
            raise ValueError("surface contact needs bulb_z_mm")
        bx = np.full(B, P.surface_bulb_x_mm)
        z = np.broadcast_to(np.asarray(bulb_z_mm, dtype=float), (B, T)) if np.ndim(bulb_z_mm) else np.full((B, T), float(bulb_z_mm))
        bz = np.stack([np.interp(t, t_out, zz) for zz in z])
    else:
        raise ValueError(f"contact must be 'free', 'tip' or 'surface'; got {contact!r}")
    raw = _integrate(p_cmd, bx, bz, P, n_sub)
    k0 = n_warm // n_sub
    raw = {k: v[:, k0:] for k, v in raw.items()}
    theta = raw["theta"]
    return {
        "pressure": raw["pressure"],
        "theta": theta,
        "markers": markers_from_angles(theta, P),
        "tip_angle_deg": np.degrees(theta.sum(-1)),
        "force": raw["force"],
        "flex": flex_adc(raw["bend"], raw["bend_slow"], raw["f_sensor"], P, raw["bend_slow2"]),
    }


def static_shape(pressure_kpa, params: PSFParams = PSFParams(), contact: str = "free", bulb_z_mm=None, hold_s: float = 20.0) -> dict:
    """Steady shape at constant pressure(s): the finger is inflated from rest and held for ``hold_s``.

    Returns ``markers`` [B, N, 2] (x, z), ``tip_angle_deg`` [B], ``force`` [B, 2],
    ``flex`` [B] (noise-free counts) and ``theta`` [B, N], one row per pressure.
    """
    p = np.atleast_1d(np.asarray(pressure_kpa, dtype=float))
    T = int(round(hold_s / OUTPUT_DT_S)) + 1
    cmd = np.repeat(p[:, None], T, axis=1)
    r = simulate_response(cmd, contact=contact, params=params, bulb_z_mm=bulb_z_mm)
    return {k: v[:, -1] for k, v in r.items()}


def _stream(seed: int, configuration: str, split: str) -> np.random.SeedSequence:
    """The random stream of one recording: depends only on seed, configuration name and split."""
    return np.random.SeedSequence([int(seed), zlib.crc32(configuration.encode()), {"Train": 0, "Test": 1}[split]])


def simulate_psf(
    seed: int = 0,
    train_len: int = 15000,
    test_len: int = 3000,
    params: PSFParams = PSFParams(),
    configurations: Sequence[str] = PSF_CONFIGURATIONS,
) -> RobotDataset:
    """Simulate the PSF data set: per configuration a Train and a Test recording (separate trajectories).

    Deterministic given ``seed``; each recording has its own random stream
    (seeded from seed, configuration name and split), so a recording does not
    depend on which other configurations are simulated. All recordings are
    integrated together in one vectorised loop.
    """
    if int(train_len) < 1 or int(test_len) < 1:
        raise ValueError(f"train_len and test_len must be positive; got {train_len} and {test_len}")
    configurations = tuple(configurations)
    if not configurations:
        raise ValueError("no configurations to simulate")
    P = params
    keys = [(cfg, split) for cfg in configurations for split in ("Train", "Test")]
    lengths = {"Train": int(train_len), "Test": int(test_len)}
    T_max = max(lengths.values())
    t, n_sub, n_warm = _internal_grid(T_max, P)
    B = len(keys)
    p_cmd = np.empty((B, len(t)))
    bz = np.zeros((B, len(t)))
    bx = np.full(B, _FAR)
    noise_seqs = []
    for b, (cfg, split) in enumerate(keys):
        pattern, contact = _pattern_of(cfg), _contact_of(cfg)
        s_pat, s_arm, s_noise = _stream(seed, cfg, split).spawn(3)
        noise_seqs.append(s_noise)
        p_cmd[b] = (oscillatory_command if pattern == "osc" else random_command)(t, s_pat, P)
        if contact == "tip":
            bx[b] = P.tip_bulb_x_mm
            bz[b] = P.tip_bulb_z_mm
        elif contact == "surface":
            bx[b] = P.surface_bulb_x_mm
            bz[b] = surface_bulb_z(t, s_arm, P)
    raw = _integrate(p_cmd, bx, bz, P, n_sub)
    k0 = n_warm // n_sub
    full = 2**P.adc_bits - 1
    recordings = {}
    for b, (cfg, split) in enumerate(keys):
        T = lengths[split]
        sl = slice(k0, k0 + T)
        theta = raw["theta"][b, sl]
        markers = markers_from_angles(theta, P)  # [T, N, 2]
        force = raw["force"][b, sl]
        g_p, g_f, g_d = [np.random.default_rng(s) for s in noise_seqs[b].spawn(3)]
        pressure = raw["pressure"][b, sl] + P.pressure_noise_kpa * g_p.standard_normal(T)
        # slow drift: smooth random waypoints, zero mean
        t_out = OUTPUT_DT_S * np.arange(T)
        n_knots = int(np.ceil(t_out[-1] / P.flex_drift_time_s)) + 2
        drift = _piecewise_cosine(t_out, P.flex_drift_time_s * np.arange(n_knots), P.flex_drift_counts * g_d.uniform(-1.0, 1.0, n_knots))
        flex = flex_adc(raw["bend"][b, sl], raw["bend_slow"][b, sl], raw["f_sensor"][b, sl], P, raw["bend_slow2"][b, sl])
        flex = np.clip(np.round(flex + drift + P.flex_noise_counts * g_f.standard_normal(T)), 0, full)
        y = np.stack([flex, pressure], axis=1)
        x = np.concatenate([force, markers[:, :, 0], markers[:, :, 1]], axis=1)
        recordings[(cfg, split)] = Recording(y=y, x=x, mask=np.ones_like(x, dtype=bool), time=t_out)
    return psf_dataset(
        recordings,
        meta={
            "source": "simulator",
            "simulator_version": SIMULATOR_VERSION,
            "seed": int(seed),
            "train_len": int(train_len),
            "test_len": int(test_len),
            "configurations": list(configurations),
            "params": dataclasses.asdict(P),
        },
    )


# ----------------------------------------------------------------------------
# cached simulation on disk
# ----------------------------------------------------------------------------


def default_data_dir(train_len: int = 15000, test_len: int = 3000) -> Path:
    """Where simulated data go by default, relative to the working directory.

    ``data/psf_sim`` at the default lengths, ``data/psf_sim_<train>_<test>``
    otherwise, so that a small preset never overwrites the full-size data.
    """
    base = Path("data") / "psf_sim"
    return base if (train_len, test_len) == (15000, 3000) else base.with_name(f"psf_sim_{train_len}_{test_len}")


def _simulation_record(seed: int, train_len: int, test_len: int, params: PSFParams) -> dict:
    return {
        "simulator_version": SIMULATOR_VERSION,
        "seed": int(seed),
        "train_len": int(train_len),
        "test_len": int(test_len),
        "params": dataclasses.asdict(params),
    }


def write_simulation(dataset: RobotDataset, out_dir, wall_time_s: float | None = None) -> list[Path]:
    """Write ``new_soro_all.pkl`` (original pickle layout), ``psf.parquet`` (tidy) and ``simulation.json``."""
    from .psf_pickle import write_psf_pickle
    from .tidy import write_tidy

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    meta = dataset.meta
    paths = [out / "new_soro_all.pkl", out / "psf.parquet", out / "simulation.json"]
    write_psf_pickle(dataset, paths[0])
    write_tidy(dataset, paths[1])
    P = PSFParams(**meta["params"])
    record = _simulation_record(meta["seed"], meta["train_len"], meta["test_len"], P)
    record["configurations"] = list(dataset.configurations)
    record["wall_time_s"] = None if wall_time_s is None else round(float(wall_time_s), 3)
    from ..atomic import write_json

    write_json(paths[2], record)
    return paths


def read_simulation_record(out_dir) -> dict | None:
    """The ``simulation.json`` of a simulated data folder (seed, lengths, parameters, version), or None."""
    path = Path(out_dir) / "simulation.json"
    if not path.is_file():
        return None
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return record if isinstance(record, dict) else None


def ensure_simulated(
    out_dir=None,
    seed: int = 0,
    train_len: int = 15000,
    test_len: int = 3000,
    params: PSFParams = PSFParams(),
    progress: bool = True,
) -> RobotDataset:
    """Return the simulated data set, reading ``out_dir`` if it already holds the same simulation.

    A cache hit needs ``psf.parquet`` and a ``simulation.json`` with the same
    seed, lengths, parameters and simulator version; otherwise the data are
    simulated and all three files are (re)written.
    """
    out = Path(out_dir) if out_dir is not None else default_data_dir()
    parquet = out / "psf.parquet"
    wanted = _simulation_record(seed, train_len, test_len, params)
    if parquet.is_file():
        have = read_simulation_record(out)
        if have is not None and all(have.get(k) == v for k, v in json.loads(json.dumps(wanted)).items()):
            from .tidy import read_tidy

            if progress:
                print(f"reading simulated PSF data from {parquet}")
            return read_tidy(parquet)
    if progress:
        print(f"simulating PSF data (seed {seed}, {train_len}+{test_len} samples per configuration) into {out} ...")
    t0 = _time.perf_counter()
    ds = simulate_psf(seed=seed, train_len=train_len, test_len=test_len, params=params)
    wall = _time.perf_counter() - t0
    write_simulation(ds, out, wall)
    if progress:
        print(f"simulated in {wall:.1f} s")
    return ds


__all__: Iterable[str] = [
    "SIMULATOR_VERSION",
    "OUTPUT_DT_S",
    "PSFParams",
    "simulate_psf",
    "simulate_response",
    "static_shape",
    "markers_from_angles",
    "flex_adc",
    "oscillatory_command",
    "random_command",
    "surface_bulb_z",
    "default_data_dir",
    "ensure_simulated",
    "read_simulation_record",
    "write_simulation",
]
