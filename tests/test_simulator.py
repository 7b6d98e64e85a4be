"""Acceptance checks of the PSF simulator (docs/data.md, "Model" and "Realism check").

Short recordings (600 training, 300 test samples) keep the whole file fast.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from dsvb_pyro.data.schema import PSF_CONFIGURATIONS, PSF_STATE_GROUPS, PSF_STATES, RobotDataset
from dsvb_pyro.data.simulator import (
    OUTPUT_DT_S,
    SIMULATOR_VERSION,
    PSFParams,
    channel_step,
    markers_from_angles,
    simulate_psf,
    simulate_response,
    static_shape,
)

TRAIN, TEST = 600, 300
N = 10
SEG = PSFParams().segment_mm
# Penetration tolerance: a marker lies on the base layer, front_thickness_mm behind the
# contact surface, so it may come no closer to the bulb centre than R + h - (a few Hertz
# penetrations). At 3 N, the largest force we allow, delta = (3 / k)^(2/3) = 2.4 mm.
MAX_PENETRATION_MM = 2.5


@pytest.fixture(scope="module")
def ds() -> RobotDataset:
    return simulate_psf(seed=0, train_len=TRAIN, test_len=TEST)


@pytest.fixture(scope="module")
def long_contact() -> RobotDataset:
    """Five minutes of each contact configuration: enough for contact statistics."""
    return simulate_psf(
        seed=3, train_len=3000, test_len=10, configurations=[c for c in PSF_CONFIGURATIONS if "_free_" not in c]
    )


def _markers(rec):
    return np.stack([rec.x[:, 2 : 2 + N], rec.x[:, 2 + N : 2 + 2 * N]], axis=-1)  # [T, N, (x, z)]


def _force(rec):
    return rec.x[:, :2]


def test_shapes_names_and_meta(ds):
    assert ds.configurations == PSF_CONFIGURATIONS
    assert ds.state_names == PSF_STATES and ds.state_groups == PSF_STATE_GROUPS
    assert ds.measurement_names == ("flex", "pressure")
    for cfg in PSF_CONFIGURATIONS:
        for split, T in (("Train", TRAIN), ("Test", TEST)):
            rec = ds.get(cfg, split)
            assert rec.y.shape == (T, 2) and rec.x.shape == (T, 22)
            assert rec.mask.all() and np.isfinite(rec.x).all()
            np.testing.assert_allclose(rec.time, OUTPUT_DT_S * np.arange(T))
    m = ds.meta
    assert m["source"] == "simulator" and m["simulator_version"] == SIMULATOR_VERSION
    assert (m["seed"], m["train_len"], m["test_len"]) == (0, TRAIN, TEST)
    assert m["params"] == dataclasses.asdict(PSFParams())
    json.dumps(m)  # JSON-serialisable provenance


def test_train_and_test_are_separate_trajectories(ds):
    for cfg in PSF_CONFIGURATIONS:
        tr, te = ds.get(cfg, "Train"), ds.get(cfg, "Test")
        assert not np.allclose(tr.y[:TEST, 1], te.y[:, 1], atol=1.0)


def test_marker_spacing_is_exact(ds):
    for rec in ds.recordings.values():
        m = np.concatenate([np.zeros((rec.length, 1, 2)), _markers(rec)], axis=1)
        gaps = np.linalg.norm(np.diff(m, axis=1), axis=-1)
        assert np.abs(gaps - SEG).max() < 1e-6


def test_static_tip_bending_grows_with_pressure():
    p = np.linspace(0, PSFParams().pressure_max_kpa, 13)
    r = static_shape(p)
    angle = r["tip_angle_deg"]
    assert angle[0] == pytest.approx(0.0, abs=1e-9)
    assert np.all(np.diff(angle) > 0)
    assert 90.0 <= angle[-1] <= 180.0  # free bending at full pressure (spec magnitude)
    assert np.all(np.diff(r["flex"]) > 0)  # the flex reading is monotone in bending
    np.testing.assert_allclose(r["force"], 0.0)


def test_free_configurations_have_exactly_zero_force(ds):
    for (cfg, _), rec in ds.recordings.items():
        if "_free_" in cfg:
            assert np.all(_force(rec) == 0.0)


def test_contact_force_positive_normal_and_plausible(ds, long_contact):
    P = PSFParams()
    reach = P.bulb_radius_mm + P.front_thickness_mm
    for cfg in long_contact.configurations:
        share = (np.linalg.norm(_force(long_contact.get(cfg, "Train")), axis=1) > 0).mean()
        assert 0.15 <= share <= 0.85, (cfg, share)  # contact a real share of the time
    n_contact = 0
    for seed, data in ((0, ds), (3, long_contact)):
        for (cfg, split), rec in data.recordings.items():
            if "_free_" in cfg:
                continue
            f = _force(rec)
            mag = np.linalg.norm(f, axis=1)
            c = _bulb_track(cfg, split, rec.length, P, seed=seed)
            q = _closest_point_on_finger(_markers(rec), c)
            gap = np.linalg.norm(c - q, axis=1) - reach  # < 0: the front surface is pressed in
            assert np.all(mag[gap > 0] == 0.0), cfg  # no contact, no force: exactly
            assert np.all(mag[gap < -0.5] > 0.0), cfg
            on = mag > 0
            n_contact += on.sum()
            if not on.any():
                continue
            # positive normal force: the finger pushes the bulb away from its nearest point
            assert np.all(np.sum(f[on] * (c - q)[on], axis=1) > 0), cfg
            if on.sum() >= 100:
                assert 0.1 <= np.percentile(mag[on], 90) <= 3.0, cfg
            assert mag.max() <= 4.0, cfg
    assert n_contact > 1000
    # blocked tip force at full pressure: of the order of 0.5 to 2 N
    r = static_shape([P.pressure_max_kpa], contact="tip")
    assert 0.5 <= np.linalg.norm(r["force"][0]) <= 2.0


def _bulb_track(cfg, split, T, P, seed=0):
    """Bulb centre in the finger-base frame at the output samples (re-derived from the streams)."""
    from dsvb_pyro.data.psf_sim.generate import _internal_grid, _stream
    from dsvb_pyro.data.simulator import surface_bulb_z

    if "_tip_" in cfg:
        return np.tile([P.tip_bulb_x_mm, P.tip_bulb_z_mm], (T, 1))
    t, n_sub, n_warm = _internal_grid(T, P)
    _, s_arm, _ = _stream(seed, cfg, split).spawn(3)
    z = surface_bulb_z(t, s_arm, P)[n_warm::n_sub][:T]
    return np.stack([np.full(T, P.surface_bulb_x_mm), z], axis=1)


def _closest_point_on_finger(markers, c):
    """Closest point of the base-layer polyline [T, N, 2] (from the base at 0) to points c [T, 2]."""
    pts = np.concatenate([np.zeros((len(markers), 1, 2)), markers], axis=1)
    a, b = pts[:, :-1], pts[:, 1:]
    ab = b - a
    s = np.clip(np.sum((c[:, None] - a) * ab, -1) / np.sum(ab * ab, -1), 0.0, 1.0)
    q = a + s[..., None] * ab
    k = np.argmin(np.linalg.norm(c[:, None] - q, axis=-1), axis=1)
    return q[np.arange(len(q)), k]


def test_no_marker_penetrates_the_bulb(ds, long_contact):
    P = PSFParams()
    reach = P.bulb_radius_mm + P.front_thickness_mm
    for seed, data in ((0, ds), (3, long_contact)):
        for (cfg, split), rec in data.recordings.items():
            if "_free_" in cfg:
                continue
            c = _bulb_track(cfg, split, rec.length, P, seed=seed)
            d = np.linalg.norm(_markers(rec) - c[:, None, :], axis=-1)
            assert d.min() >= reach - MAX_PENETRATION_MM, (cfg, split, d.min())
            # and the bulb really is touched where the load cell says so
            on = np.linalg.norm(_force(rec), axis=1) > 0
            if on.any():
                assert d[on].min(axis=1).max() < reach + SEG


def test_surface_contact_wanders_along_the_finger(long_contact):
    P = PSFParams()
    rec = long_contact.get("rand_rand_60", "Train")
    c = _bulb_track("rand_rand_60", "Train", rec.length, P, seed=3)
    assert np.ptp(c[:, 1]) > 25.0  # the arm moves the base by tens of mm
    on = np.linalg.norm(_force(rec), axis=1) > 0
    d = np.linalg.norm(_markers(rec) - c[:, None, :], axis=-1)
    touching = d[on].argmin(axis=1)  # nearest marker while in contact
    assert len(np.unique(touching)) >= 4  # contact moves along the front surface
    # contact begins at different pressures
    p = rec.y[:, 1]
    onset = np.nonzero(on[1:] & ~on[:-1])[0] + 1
    assert len(onset) >= 5 and np.ptp(p[onset]) > 10.0


def _loop_area(period_s, P=PSFParams()):
    T = int(round(5 * period_s / OUTPUT_DT_S)) + 1
    t = OUTPUT_DT_S * np.arange(T)
    r = simulate_response(30.0 + 25.0 * np.sin(2 * np.pi * t / period_s), "free", P, warmup=True)
    n = int(round(period_s / OUTPUT_DT_S)) + 1
    p, a = r["pressure"][0, -n:], r["tip_angle_deg"][0, -n:]
    return 0.5 * abs(np.sum(p[:-1] * a[1:] - p[1:] * a[:-1]))  # shoelace, kPa * deg


def test_hysteresis_loop_area_grows_with_actuation_speed():
    areas = [_loop_area(per) for per in (40.0, 16.0, 6.0)]
    assert areas[0] > 100.0  # a real loop, not numerical noise (kPa * deg)
    assert areas[0] < areas[1] < areas[2]
    # without viscoelasticity and damping-free-ish settings the loop nearly closes
    P0 = dataclasses.replace(
        PSFParams(), maxwell_fast_ratio=0.0, maxwell_slow_ratio=0.0, relaxation_time_s=0.05, channel_lag_tip_s=0.0
    )
    assert _loop_area(40.0, P0) < 0.25 * areas[0]


def test_loading_and_unloading_differ_with_rate():
    """The same chamber pressure gives different shapes after fast and slow loading."""
    t = OUTPUT_DT_S * np.arange(101)
    fast = np.minimum(30.0, 300.0 * t)  # 0 -> 30 kPa in 0.1 s
    slow = np.minimum(30.0, 3.0 * t)  # 0 -> 30 kPa in 10 s
    r = simulate_response(np.stack([fast, slow]), "free")
    i = np.argmax(r["pressure"][1] > 29.0)  # slow ramp's arrival at ~30 kPa
    assert abs(r["pressure"][0, i] - r["pressure"][1, i]) < 1.0
    assert r["tip_angle_deg"][0, i] - r["tip_angle_deg"][1, i] > 2.0  # fast: more creep time at 30 kPa


def test_deterministic_given_seed():
    a = simulate_psf(seed=5, train_len=200, test_len=100, configurations=["rand_rand_60", "osc_tip_30"])
    b = simulate_psf(seed=5, train_len=200, test_len=100, configurations=["rand_rand_60", "osc_tip_30"])
    c = simulate_psf(seed=6, train_len=200, test_len=100, configurations=["rand_rand_60", "osc_tip_30"])
    for k in a.recordings:
        np.testing.assert_array_equal(a.recordings[k].y, b.recordings[k].y)
        np.testing.assert_array_equal(a.recordings[k].x, b.recordings[k].x)
        assert not np.allclose(a.recordings[k].y, c.recordings[k].y)


def test_recording_does_not_depend_on_other_configurations(ds):
    one = simulate_psf(seed=0, train_len=TRAIN, test_len=TEST, configurations=["osc_rand_30"])
    for split in ("Train", "Test"):
        np.testing.assert_array_equal(one.get("osc_rand_30", split).x, ds.get("osc_rand_30", split).x)


def test_output_independent_of_internal_step(ds):
    fine = simulate_psf(
        seed=0, train_len=TRAIN, test_len=TEST, params=dataclasses.replace(PSFParams(), internal_dt_s=0.005)
    )
    for k, rec in ds.recordings.items():
        other = fine.recordings[k]
        dm = np.abs(_markers(rec) - _markers(other))
        assert dm.max() < 1.0, k  # mm, over a finger that moves by tens of mm
        assert np.sqrt(np.mean(dm**2)) < 0.15, k
        assert np.sqrt(np.mean((_force(rec) - _force(other)) ** 2)) < 0.03, k
        assert np.abs(rec.y[:, 1] - other.y[:, 1]).max() < 0.5, k  # kPa
        assert np.abs(rec.y[:, 0] - other.y[:, 0]).max() <= 3.0, k  # ADC counts (rounding)


def test_flex_reading_is_a_plausible_adc_signal(ds):
    P = PSFParams()
    full = 2**P.adc_bits - 1
    for rec in ds.recordings.values():
        flex = rec.y[:, 0]
        assert np.all(flex == np.round(flex)) and flex.min() >= 0 and flex.max() <= full
    flat = full * P.flex_r_flat_kohm / (P.flex_r_flat_kohm + P.flex_divider_kohm)
    bent = full * P.flex_r_bent_kohm / (P.flex_r_bent_kohm + P.flex_divider_kohm)
    r = static_shape([0.0, P.pressure_max_kpa])
    assert r["flex"][0] == pytest.approx(flat, abs=0.5)
    assert flat < r["flex"][1] < bent
    # the same flex reading means different shapes in different contact configurations
    tip = static_shape([P.pressure_max_kpa], contact="tip")
    free = static_shape(np.linspace(0, P.pressure_max_kpa, 61))
    i = np.argmin(np.abs(free["flex"] - tip["flex"][0]))
    assert abs(free["flex"][i] - tip["flex"][0]) < 5.0
    assert np.linalg.norm(free["markers"][i, -1] - tip["markers"][0, -1]) > 4.0  # mm
    assert np.linalg.norm(tip["force"][0]) - np.linalg.norm(free["force"][i]) > 0.3  # N


def test_pressure_range_is_shared_by_both_patterns(ds):
    P = PSFParams()
    for pattern in ("osc", "rand"):
        p = np.concatenate([r.y[:, 1] for (c, _), r in ds.recordings.items() if c.startswith(pattern + "_")])
        assert p.min() < 0.15 * P.pressure_max_kpa and p.max() > 0.85 * P.pressure_max_kpa
        assert p.max() < P.pressure_max_kpa + 3.0


def test_markers_from_angles_straight_finger():
    m = markers_from_angles(np.zeros(N))
    np.testing.assert_allclose(m[:, 0], 0.0)
    np.testing.assert_allclose(m[:, 1], SEG * np.arange(1, N + 1))


def test_params_validation():
    with pytest.raises(ValueError, match="relaxation_time_s"):
        PSFParams(relaxation_time_s=-1.0)
    with pytest.raises(ValueError, match="internal_dt_s"):
        PSFParams(internal_dt_s=0.03)
    with pytest.raises(ValueError, match="positive"):
        simulate_psf(train_len=0)


def test_stable_at_range_edges():
    """Stiff contact, little damping, fastest relaxation: still finite and bounded."""
    P = dataclasses.replace(
        PSFParams(),
        hertz_stiffness_n_per_mm15=20.0,
        hertz_damping_ns_per_mm15=0.0,
        relaxation_time_s=0.05,
        lag_inflate_s=0.02,
        rand_ramp_s=0.0,
    )
    d = simulate_psf(seed=1, train_len=300, test_len=10, params=P, configurations=["rand_tip_30", "rand_rand_60"])
    for rec in d.recordings.values():
        assert np.isfinite(rec.x).all()
        assert np.linalg.norm(_force(rec), axis=1).max() < 10.0


def _held_gap(gap0, steps, tau=0.5, p_ref=None, dt=0.01):
    """Gap inlet - chamber after `steps` internal steps with the inlet held `gap0` above the chamber."""
    p_j = np.zeros((1, 1))
    inlet = np.array([float(gap0)])
    a_ch = np.array([1.0 - np.exp(-dt / tau)])
    k_or = None if p_ref is None else np.array([np.sqrt(p_ref) * dt / (2 * tau)])
    for _ in range(steps):
        p_j = channel_step(p_j, inlet, a_ch, k_or)
    return float(inlet[0] - p_j[0, 0])


def test_laminar_channel_is_the_exact_first_order_lag():
    tau, dt = 0.5, 0.01
    assert _held_gap(20.0, 100, tau) == pytest.approx(20.0 * np.exp(-100 * dt / tau), rel=1e-12)


def test_orifice_channel_follows_the_square_root_law():
    """d|D|/dt = -sqrt(|D| p_ref) / tau: sqrt|D| falls linearly and the gap closes in 2 tau sqrt(D0 / p_ref)."""
    tau, p_ref, dt = 0.5, 10.0, 0.01
    for gap0 in (40.0, -40.0):  # filling and venting
        after = _held_gap(gap0, 50, tau, p_ref)
        expect = np.sign(gap0) * (np.sqrt(abs(gap0)) - 50 * np.sqrt(p_ref) * dt / (2 * tau)) ** 2
        assert after == pytest.approx(expect, rel=1e-9)
    close_s = 2 * tau * np.sqrt(40.0 / p_ref)  # 2.0 s
    assert _held_gap(40.0, int(round(close_s / dt)) + 1, tau, p_ref) == 0.0
    assert _held_gap(40.0, int(round(close_s / dt)) - 10, tau, p_ref) > 0.0
    # at D = p_ref both laws give the same flow; below it the orifice is faster, above it slower
    one = lambda g, p: g - _held_gap(g, 1, tau, p)  # noqa: E731 - flow over one step
    assert one(p_ref, p_ref) == pytest.approx(one(p_ref, None), rel=0.02)
    assert one(1.0, p_ref) > one(1.0, None) and one(40.0, p_ref) < one(40.0, None)


def test_orifice_channels_make_the_lag_along_the_finger_rate_dependent():
    """A slow ramp leaves a smaller distal lag than laminar channels, a fast step a larger one."""
    dt, tau, p_ref = 0.01, 0.5, 10.0
    a_ch = np.array([1.0 - np.exp(-dt / tau)])
    k_or = np.array([np.sqrt(p_ref) * dt / (2 * tau)])

    def lag(inlet, k):
        p_j = np.zeros((1, 1))
        out = []
        for v in inlet:
            p_j = channel_step(p_j, np.array([v]), a_ch, k)
            out.append(v - p_j[0, 0])
        return np.array(out)

    slow = np.linspace(
        0.0, 20.0, 1001
    )  # 2 kPa/s for 10 s: steady lag tau r = 1 kPa laminar, (tau r)^2 / p_ref = 0.1 kPa orifice
    assert lag(slow, k_or)[-1] < 0.2 < 0.9 < lag(slow, None)[-1]
    step = np.full(50, 40.0)  # 0.5 s after a 40 kPa step
    assert lag(step, k_or)[-1] > 1.2 * lag(step, None)[-1]


def test_orifice_channels_simulate_stably():
    P = dataclasses.replace(
        PSFParams(),
        channel_orifice_kpa=0.5,
        channel_lag_tip_s=1.0,
        relaxation_time_s=0.05,
        lag_inflate_s=0.02,
        rand_ramp_s=0.0,
    )
    d = simulate_psf(seed=1, train_len=300, test_len=10, params=P, configurations=["rand_tip_30", "osc_rand_30"])
    base = simulate_psf(seed=1, train_len=300, test_len=10, configurations=["rand_tip_30"])
    for rec in d.recordings.values():
        assert np.isfinite(rec.x).all() and np.isfinite(rec.y).all()
    key = next(k for k in d.recordings if k[0] == "rand_tip_30")
    assert not np.allclose(d.recordings[key].x, base.recordings[key].x)  # the option changes the physics


def test_simulate_cli_writes_the_three_files_and_rejects_bad_lengths(tmp_path):
    import subprocess
    import sys

    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "dsvb_pyro.simulate",
            "--out",
            str(tmp_path),
            "--train-len",
            "300",
            "--test-len",
            "120",
            "--seed",
            "2",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    assert {p.name for p in tmp_path.iterdir()} >= {"new_soro_all.pkl", "psf.parquet", "simulation.json"}
    for bad in (["--train-len", "-3"], ["--seed", "abc"], ["--test-len", "0"]):
        r = subprocess.run(
            [sys.executable, "-m", "dsvb_pyro.simulate", "--out", str(tmp_path), *bad],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert (
            r.returncode == 2
            and "Traceback" not in r.stderr
            and r.stderr.strip().splitlines()[-1].startswith("python -m dsvb_pyro.simulate: error:")
        )


def test_simulate_cli_set_changes_and_records_a_parameter(tmp_path):
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "dsvb_pyro.simulate", "--out", str(tmp_path), "--train-len", "200", "--test-len", "50"]
    # values other than the defaults (1.2.0: orifice 10 kPa, distal lag 0.5 s), so the test sees the change
    assert (PSFParams().channel_orifice_kpa, PSFParams().channel_lag_tip_s) != (0.0, 0.25)
    r = subprocess.run(
        [*cmd, "--set", "channel_orifice_kpa=0", "--set", "channel_lag_tip_s=0.25"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    params = json.loads((tmp_path / "simulation.json").read_text())["params"]
    assert params["channel_orifice_kpa"] == 0.0 and params["channel_lag_tip_s"] == 0.25
    for bad, says in (
        ("chanel_orifice_kpa=3", "did you mean 'channel_orifice_kpa'"),
        ("channel_orifice_kpa=300", "channel_orifice_kpa = 300.0 is outside"),
        ("adc_bits=1.5", "expected an integer"),
        ("adc_bits", "NAME=VALUE"),
    ):
        r = subprocess.run([*cmd, "--set", bad], capture_output=True, text=True, timeout=60)
        last = r.stderr.strip().splitlines()[-1]
        assert r.returncode == 2 and "Traceback" not in r.stderr and says in last, r.stderr
