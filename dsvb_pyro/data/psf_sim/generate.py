"""Entry points of the PSF simulator: the response to a given command, steady shapes, and the data set.

* :func:`simulate_response` -- the noise-free response of the finger (free, tip
  or surface contact) to commanded pressures given at the output rate;
* :func:`static_shape` -- the steady shape at constant pressures;
* :func:`simulate_psf` -- the six-configuration data set, per configuration a
  Train and a Test recording, each from its own random stream, all integrated
  as one batch, with the rig's sensor noise.

Every call simulates ``warmup_s`` before a recording starts (discarded) on the
internal grid of :func:`_internal_grid`, then samples at ``OUTPUT_DT_S``.
"""

from __future__ import annotations

import dataclasses
import zlib
from collections.abc import Sequence

import numpy as np

from ..schema import PSF_CONFIGURATIONS, Recording, RobotDataset, psf_dataset
from .commands import contact_of, oscillatory_command, pattern_of, random_command, surface_bulb_z
from .dynamics import FAR_MM, integrate
from .params import OUTPUT_DT_S, SIMULATOR_VERSION, PSFParams
from .sensors import flex_adc, markers_from_angles, noisy_readings


def _internal_grid(n_out: int, params: PSFParams) -> tuple[np.ndarray, int, int]:
    """Internal step times (s, 0 where the recording starts), steps per output sample, warm-up steps.

    The warm-up is a whole number of output samples, so output samples fall on internal steps.
    """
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
        bx = np.full(B, FAR_MM)
    elif contact == "tip":
        bx = np.full(B, P.tip_bulb_x_mm)
        bz[:] = P.tip_bulb_z_mm
    elif contact == "surface":
        if bulb_z_mm is None:
            raise ValueError("surface contact needs bulb_z_mm")
        bx = np.full(B, P.surface_bulb_x_mm)
        z = (
            np.broadcast_to(np.asarray(bulb_z_mm, dtype=float), (B, T))
            if np.ndim(bulb_z_mm)
            else np.full((B, T), float(bulb_z_mm))
        )
        bz = np.stack([np.interp(t, t_out, zz) for zz in z])
    else:
        raise ValueError(f"contact must be 'free', 'tip' or 'surface'; got {contact!r}")
    raw = integrate(p_cmd, bx, bz, P, n_sub)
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


def static_shape(
    pressure_kpa, params: PSFParams = PSFParams(), contact: str = "free", bulb_z_mm=None, hold_s: float = 20.0
) -> dict:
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
    bx = np.full(B, FAR_MM)
    noise_seqs = []
    for b, (cfg, split) in enumerate(keys):
        pattern, contact = pattern_of(cfg), contact_of(cfg)
        s_pat, s_arm, s_noise = _stream(seed, cfg, split).spawn(3)
        noise_seqs.append(s_noise)
        p_cmd[b] = (oscillatory_command if pattern == "osc" else random_command)(t, s_pat, P)
        if contact == "tip":
            bx[b] = P.tip_bulb_x_mm
            bz[b] = P.tip_bulb_z_mm
        elif contact == "surface":
            bx[b] = P.surface_bulb_x_mm
            bz[b] = surface_bulb_z(t, s_arm, P)
    raw = integrate(p_cmd, bx, bz, P, n_sub)
    k0 = n_warm // n_sub
    recordings = {}
    for b, (cfg, split) in enumerate(keys):
        T = lengths[split]
        sl = slice(k0, k0 + T)
        markers = markers_from_angles(raw["theta"][b, sl], P)  # [T, N, 2]
        force = raw["force"][b, sl]
        flex, pressure = noisy_readings(
            raw["pressure"][b, sl],
            raw["bend"][b, sl],
            raw["bend_slow"][b, sl],
            raw["bend_slow2"][b, sl],
            raw["f_sensor"][b, sl],
            noise_seqs[b],
            P,
        )
        y = np.stack([flex, pressure], axis=1)
        x = np.concatenate([force, markers[:, :, 0], markers[:, :, 1]], axis=1)
        recordings[(cfg, split)] = Recording(
            y=y, x=x, mask=np.ones_like(x, dtype=bool), time=OUTPUT_DT_S * np.arange(T)
        )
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
