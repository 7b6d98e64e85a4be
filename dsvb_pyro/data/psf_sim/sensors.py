"""What the rig measures: marker positions, the flex sensor's ADC counts and the noisy readings.

* **Motion capture** -- :func:`markers_from_angles`: marker k at the distal end
  of segment k of the inextensible base layer, from the relative joint angles.
* **Flex sensor** -- :func:`flex_adc`: a resistive (Spectra Symbol type) sensor
  along joints ``flex_first_joint..flex_last_joint`` whose resistance follows
  the summed bend under it through a saturating curve, lags it by a fast and a
  slow creep, rises with contact force pressing on it, and is read through a
  voltage divider by an ``adc_bits`` ADC. :func:`flex_drift` is the reading's
  slow zero-mean drift within a recording.
* **Readings** -- :func:`noisy_readings`: the inlet pressure plus white noise,
  and the flex counts plus drift and white noise, rounded and clipped to the
  ADC's range, as the logs of the rig hold them.
"""

from __future__ import annotations

import numpy as np

from .commands import piecewise_cosine
from .params import OUTPUT_DT_S, PSFParams


def markers_from_angles(theta: np.ndarray, params: PSFParams = PSFParams()) -> np.ndarray:
    """Marker positions [..., N, 2] (x, z in mm, finger-base frame) from relative joint angles [..., N].

    Marker k sits at the distal end of segment k; consecutive markers are exactly L/N apart.
    """
    phi = np.cumsum(theta, axis=-1)
    seg = params.segment_mm
    return np.stack([np.cumsum(seg * np.sin(phi), axis=-1), np.cumsum(seg * np.cos(phi), axis=-1)], axis=-1)


def flex_adc(
    bend: np.ndarray, bend_slow: np.ndarray, f_sensor: np.ndarray, params: PSFParams = PSFParams(), bend_slow2=None
) -> np.ndarray:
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


def flex_drift(t_out: np.ndarray, rng: np.random.Generator, params: PSFParams = PSFParams()) -> np.ndarray:
    """Slow drift of the flex reading (counts) at times ``t_out``: smooth random waypoints, zero mean."""
    P = params
    n_knots = int(np.ceil(t_out[-1] / P.flex_drift_time_s)) + 2
    return piecewise_cosine(
        t_out, P.flex_drift_time_s * np.arange(n_knots), P.flex_drift_counts * rng.uniform(-1.0, 1.0, n_knots)
    )


def noisy_readings(
    pressure: np.ndarray,
    bend: np.ndarray,
    bend_slow: np.ndarray,
    bend_slow2: np.ndarray,
    f_sensor: np.ndarray,
    seq: np.random.SeedSequence,
    params: PSFParams = PSFParams(),
) -> tuple[np.ndarray, np.ndarray]:
    """The flex counts and the pressure (kPa) the rig logs for one recording ([T] each), from its noise-free response.

    ``seq`` is the recording's noise stream; it is split into the pressure
    noise, the flex noise and the flex drift, each its own generator.
    """
    P = params
    T = len(pressure)
    g_p, g_f, g_d = [np.random.default_rng(s) for s in seq.spawn(3)]
    pressure = pressure + P.pressure_noise_kpa * g_p.standard_normal(T)
    drift = flex_drift(OUTPUT_DT_S * np.arange(T), g_d, P)
    flex = flex_adc(bend, bend_slow, f_sensor, P, bend_slow2)
    full = 2**P.adc_bits - 1
    flex = np.clip(np.round(flex + drift + P.flex_noise_counts * g_f.standard_normal(T)), 0, full)
    return flex, pressure
