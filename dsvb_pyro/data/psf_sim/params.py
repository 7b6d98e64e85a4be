"""Parameters of the simulated PSF rig: :class:`PSFParams`, its ranges and derived per-joint quantities.

One frozen dataclass holds every physical, sensor, actuation and integration
parameter (units in the field names; ``docs/data.md`` gives the reason for each
default). :meth:`PSFParams.validate` runs on construction and enforces the
documented ranges, inside which the integrator of :mod:`.dynamics` is stable.
The derived quantities are the joint stiffness profile (linear from base to
tip), the pressure-moment weights, the joints under the flex sensor and the
saturating pressure moment ``M(p) = m p / (1 + p / p_sat)``.

Also here: the two constants every part of the simulator shares, the output
interval (10 Hz) and the simulator version.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..schema import N_MARKERS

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
    #     tau_el = k_inf theta (1 + b theta^2) + sum_j k_j (theta - theta_vj),  eta_j d(theta_vj)/dt = k_j (theta -
    #     theta_vj)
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
            raise ValueError(
                f"PSFParams.internal_dt_s = {self.internal_dt_s} must divide the output interval {OUTPUT_DT_S} s"
            )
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
        """1 at the joints under the flex sensor, 0 elsewhere: the sensor's bend is their summed angle."""
        w = np.zeros(N_MARKERS)
        w[self.flex_first_joint - 1 : self.flex_last_joint] = 1.0
        return w

    def flex_segment_weights(self) -> np.ndarray:
        """1 at the segments the flex sensor covers (both end joints under it): contact there presses on it."""
        w = np.zeros(N_MARKERS)
        # segment k lies between joints k and k+1 (1-based)
        w[self.flex_first_joint - 1 : self.flex_last_joint - 1] = 1.0
        return w

    def pressure_moment(self, p_kpa):
        """Bending moment per unit joint weight (N mm) at chamber pressure ``p_kpa`` (saturating)."""
        p = np.maximum(np.asarray(p_kpa, dtype=float), 0.0)
        return self.moment_nmm_per_kpa * p / (1.0 + p / self.moment_saturation_kpa)
