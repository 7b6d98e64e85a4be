"""The finger's dynamics: pneumatics, joint mechanics and bulb contact, integrated in one batched time loop.

* **Pneumatics** -- the inlet chamber follows the command with a first-order
  lag (faster filling than venting); the chamber at each joint fills from the
  inlet in series through orifice (or laminar) channels, :func:`channel_step`.
  The chamber pressure bends every joint with the saturating moment
  ``m p / (1 + p / p_sat)``, weighted along the finger.
* **Joints** -- a pseudo-rigid-body chain of ``N`` segments; joint i carries a
  mildly stiffening spring ``k_inf theta (1 + b theta^2)`` in parallel with two
  Maxwell arms (a standard linear solid with a fast and a slow creep) and a
  viscous damper: an overdamped chain, so a step needs no inertia.
* **Contact** -- the front surface (a capsule of radius ``front_thickness_mm``
  around the base layer) against a rigid bulb: Hertz penalty ``k delta^1.5``
  plus Hunt-Crossley damping ``c sqrt(delta) d(delta)/dt``, per segment at the
  segment's point closest to the bulb centre.

:func:`integrate` takes one linearly implicit (Rosenbrock-Euler) step per
internal step: the joint increments solve ``(c/dt + K_el + J^T K_c J) dtheta =
rhs``, with the exact elastic stiffness ``K_el`` and contact stiffness ``K_c``
and the contact Jacobian ``J``; segments that would newly penetrate during the
step join with a secant stiffness, so impact does not overshoot. This is
stable for every parameter inside :meth:`PSFParams.validate`'s ranges. While no
segment is near a bulb the system is diagonal and the solve is one division.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..schema import N_MARKERS
from .params import PSFParams

FAR_MM = 1.0e6
"""Bulb position of free recordings: never reached, so the force is exactly 0."""

_TRIL = np.tril(np.ones((N_MARKERS, N_MARKERS)))  # [k, i]: joint i moves segment k if i <= k
_DIAG = np.arange(N_MARKERS)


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


@dataclass(frozen=True)
class StepCoefficients:
    """The integrator's constants for one parameter set and internal step ``dt``.

    Per joint ([N]) where an array, else scalars. The ``a_*`` are the exact
    one-step gains of first-order lags, ``1 - exp(-dt / tau)``, except the
    Maxwell arms' ``a_1``, ``a_2``, which are implicit Euler's.
    """

    dt: float
    seg: float  # segment length L/N (mm)
    k_inf: np.ndarray  # long-term spring
    beta: float  # its stiffening
    # Maxwell arms, implicit Euler: over a step the arm's force is k_j' (theta_new - theta_vj_old)
    # with k_j' = k_j / (1 + dt / tau_j), then theta_vj <- theta_vj + (theta_new - theta_vj) dt / (tau_j + dt)
    k_1e: np.ndarray
    k_2e: np.ndarray
    a_1: float
    a_2: float
    diag_base: np.ndarray  # viscous damping c / dt
    m_sat: float  # pressure moment: m, 1 / p_sat and the weights along the finger
    inv_psat: float
    m_w: np.ndarray
    a_in: float  # inlet chamber filling / venting
    a_out: float
    a_ch: np.ndarray  # laminar channel gain per chamber
    k_or: np.ndarray | None  # orifice channel: sqrt|gap| decrease per step (None: laminar)
    kH: float  # Hertz stiffness and Hunt-Crossley damping
    cH: float
    reach: float  # bulb radius + front thickness: contact when a base-layer point is closer than this
    margin: float  # segments closer than this to contact are checked for impact
    w_flex: np.ndarray  # joints under the flex sensor
    sensor_seg: np.ndarray  # segments under it (contact there presses on it)
    a_f: float  # flex creep filters: fast and slow
    a_f2: float

    @classmethod
    def of(cls, params: PSFParams) -> StepCoefficients:
        P = params
        dt = P.internal_dt_s
        N = N_MARKERS
        k_inf = P.joint_stiffness()
        k_1 = P.maxwell_fast_ratio * k_inf
        k_2 = P.maxwell_slow_ratio * k_inf
        c_visc = P.relaxation_time_s * (k_inf + k_1 + k_2)
        tau_ch = P.channel_lag_tip_s * np.arange(N) / (N - 1)  # chamber j fills through j-1 narrow channels
        return cls(
            dt=dt,
            seg=P.segment_mm,
            k_inf=k_inf,
            beta=P.stiffening_per_rad2,
            k_1e=k_1 / (1.0 + dt / P.creep_fast_s),
            k_2e=k_2 / (1.0 + dt / P.creep_slow_s),
            a_1=dt / (P.creep_fast_s + dt),
            a_2=dt / (P.creep_slow_s + dt),
            diag_base=c_visc / dt,
            m_sat=P.moment_nmm_per_kpa,
            inv_psat=1.0 / P.moment_saturation_kpa,
            m_w=P.joint_moment_weights(),
            a_in=1.0 - np.exp(-dt / P.lag_inflate_s),
            a_out=1.0 - np.exp(-dt / P.lag_deflate_s),
            a_ch=np.where(tau_ch > 0, 1.0 - np.exp(-dt / np.maximum(tau_ch, 1e-12)), 1.0),
            k_or=np.sqrt(P.channel_orifice_kpa) * dt / (2.0 * np.maximum(tau_ch, 1e-12))
            if P.channel_orifice_kpa > 0
            else None,
            kH=P.hertz_stiffness_n_per_mm15,
            cH=P.hertz_damping_ns_per_mm15,
            reach=P.bulb_radius_mm + P.front_thickness_mm,
            margin=0.5 * P.segment_mm,
            w_flex=P.flex_weights(),
            sensor_seg=P.flex_segment_weights(),
            a_f=1.0 - np.exp(-dt / P.flex_creep_time_s),
            a_f2=1.0 - np.exp(-dt / P.flex_creep_slow_time_s),
        )


@dataclass
class ChainState:
    """What carries over from one internal step to the next, for a batch of B recordings."""

    theta: np.ndarray  # [B, N] relative joint angles
    theta_1: np.ndarray  # [B, N] Maxwell arms' internal angles: fast
    theta_2: np.ndarray  # ... slow
    p: np.ndarray  # [B] inlet chamber pressure (what the sensor reads)
    p_j: np.ndarray  # [B, N] pressure in the chamber at each joint
    u: np.ndarray  # [B] creep-filtered flex bend: fast creep
    u2: np.ndarray  # ... slow creep
    delta_prev: np.ndarray  # [B, N] last step's penetration per segment (for the contact damping)

    @classmethod
    def at_rest(cls, B: int) -> ChainState:
        N = N_MARKERS
        z = np.zeros
        return cls(z((B, N)), z((B, N)), z((B, N)), z(B), z((B, N)), z(B), z(B), np.full((B, N), -1.0))


def base_layer(theta: np.ndarray, seg: float, Px: np.ndarray, Pz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Joint positions of the base layer into ``Px``, ``Pz`` [B, N+1] (index 0 the base, left at 0).

    Returns sin and cos of each segment's absolute angle [B, N].
    """
    phi = np.cumsum(theta, axis=1)
    sn = np.sin(phi)
    cs = np.cos(phi)
    np.cumsum(seg * sn, axis=1, out=Px[:, 1:])
    np.cumsum(seg * cs, axis=1, out=Pz[:, 1:])
    return sn, cs


def pressure_step(state: ChainState, p_cmd_mid: np.ndarray, c: StepCoefficients) -> tuple[np.ndarray, np.ndarray]:
    """Inlet pressure [B] and chamber pressures [B, N] at the end of the step (exact lags, midpoint command)."""
    p = state.p
    p_new = p + np.where(p_cmd_mid > p, c.a_in, c.a_out) * (p_cmd_mid - p)
    return p_new, channel_step(state.p_j, p_new, c.a_ch, c.k_or)


def joint_torques(state: ChainState, p_j: np.ndarray, c: StepCoefficients) -> tuple[np.ndarray, np.ndarray]:
    """Net torque without contact (pressure moment minus elastic torque) and the diagonal of the step matrix, [B, N]
    each.

    The diagonal is damping / dt plus the elastic stiffness d(tau_el)/d(theta).
    """
    theta = state.theta
    th2 = theta * theta
    tau_el = (
        c.k_inf * theta * (1.0 + c.beta * th2) + c.k_1e * (theta - state.theta_1) + c.k_2e * (theta - state.theta_2)
    )
    diag = c.diag_base + c.k_inf * (1.0 + 3.0 * c.beta * th2) + c.k_1e + c.k_2e
    rhs = c.m_sat * p_j / (1.0 + p_j * c.inv_psat) * c.m_w - tau_el
    return rhs, diag


def segment_gaps(Px, Pz, sn, cs, bx, bz, c: StepCoefficients):
    """Per segment [B, N]: the base-layer point q closest to the bulb centre, the vector d from q to the centre,
    its length and the penetration ``delta = reach - |d|`` (positive in contact)."""
    vx = bx - Px[:, :-1]
    vz = bz - Pz[:, :-1]
    proj = np.clip(vx * sn + vz * cs, 0.0, c.seg)
    qx = Px[:, :-1] + proj * sn
    qz = Pz[:, :-1] + proj * cs
    dx = bx - qx
    dz = bz - qz
    dist = np.sqrt(dx * dx + dz * dz)
    return qx, qz, dx, dz, dist, c.reach - dist


def hertz_forces(delta: np.ndarray, delta_prev: np.ndarray, c: StepCoefficients):
    """Hertz + Hunt-Crossley contact per segment: in-contact mask, elastic force, reported force and step stiffness.

    The reported force (on the bulb) includes the damping and never pulls; the
    stiffness is d(force)/d(delta) over one step, elastic and damping parts.
    """
    act = delta > 0.0
    dpos = np.where(act, delta, 0.0)
    sq = np.sqrt(dpos)
    f_el = c.kH * dpos * sq
    vel = (delta - delta_prev) / c.dt
    f_rep = np.where(act, np.maximum(f_el + c.cH * sq * vel, 0.0), 0.0)
    stiff = np.where(act, 1.5 * c.kH * sq + c.cH * sq / c.dt, 0.0)
    return act, f_el, f_rep, stiff


def contact_jacobian(nx, nz, qx, qz, Px, Pz, nvec: np.ndarray, Pmat: np.ndarray) -> np.ndarray:
    """J[b, k, i] = d(delta_k) / d(theta_i): the normal motion of segment k's closest point when joint i turns.

    ``nvec`` [B, N, 2] and ``Pmat`` [B, 2, N] are work buffers, overwritten.
    """
    N = N_MARKERS
    nvec[:, :, 0] = nx
    nvec[:, :, 1] = -nz
    Pmat[:, 0] = Pz[:, :N]
    Pmat[:, 1] = Px[:, :N]
    return ((nx * qz - nz * qx)[:, :, None] - np.matmul(nvec, Pmat)) * _TRIL


def implicit_contact_step(rhs, diag, J, delta, act, f_el, stiff, nz, dcz, kH: float) -> np.ndarray:
    """Joint increments [B, N] of the linearly implicit step with contact.

    The force after the step is linearised as ``f_el + stiff (J dtheta - n.dc)``,
    ``dc`` the bulb's motion over the step (along z only).
    """
    shift = delta - nz * dcz  # penetration after the step if the finger did not move
    f0 = f_el - stiff * nz * dcz
    rhs_c = rhs - np.matmul(f0[:, None, :], J)[:, 0]
    JT = J.transpose(0, 2, 1)
    A = np.matmul(JT * stiff[:, None, :], J)
    A[:, _DIAG, _DIAG] += diag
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
    return dtheta


def advance(state: ChainState, dtheta: np.ndarray, p_new: np.ndarray, c: StepCoefficients) -> None:
    """Apply the step: joints, Maxwell arms (implicit Euler), flex creep filters and the inlet pressure."""
    state.theta = state.theta + dtheta
    state.theta_1 = state.theta_1 + c.a_1 * (state.theta - state.theta_1)
    state.theta_2 = state.theta_2 + c.a_2 * (state.theta - state.theta_2)
    bend_new = state.theta @ c.w_flex
    state.u = state.u + c.a_f * (bend_new - state.u)
    state.u2 = state.u2 + c.a_f2 * (bend_new - state.u2)
    state.p = p_new


def integrate(p_cmd: np.ndarray, bulb_x: np.ndarray, bulb_z: np.ndarray, params: PSFParams, n_sub: int) -> dict:
    """Integrate a batch of B recordings.

    p_cmd, bulb_z: [B, S] commanded pressure (kPa) and bulb z (mm) at the internal
    steps (S = (n_out - 1) * n_sub + 1, any warm-up included; the caller drops it);
    bulb_x: [B] (``FAR_MM``: no bulb). Returns arrays sampled every ``n_sub`` steps
    (including step 0): ``pressure`` [B, n] (inlet), ``theta`` [B, n, N],
    ``force`` [B, n, 2] (on the bulb, x and z), flex ``bend`` (instantaneous) and its
    creep-filtered copies ``bend_slow``, ``bend_slow2`` [B, n], and ``f_sensor``, the
    contact force on the sensor region [B, n].
    """
    c = StepCoefficients.of(params)
    B, S = p_cmd.shape
    N = N_MARKERS
    state = ChainState.at_rest(B)
    Px = np.zeros((B, N + 1))  # work buffers, reused every step
    Pz = np.zeros((B, N + 1))
    nvec = np.zeros((B, N, 2))
    Pmat = np.zeros((B, 2, N))
    bx = bulb_x[:, None]
    any_bulb = bool(np.any(bulb_x < FAR_MM / 2))

    n_out = (S - 1) // n_sub + 1
    out_p = np.empty((B, n_out))
    out_theta = np.empty((B, n_out, N))
    out_force = np.zeros((B, n_out, 2))
    out_bend = np.empty((B, n_out))
    out_u = np.empty((B, n_out))
    out_u2 = np.empty((B, n_out))
    out_fsens = np.zeros((B, n_out))

    for s in range(S):
        sn, cs = base_layer(state.theta, c.seg, Px, Pz)
        p_cmd_mid = 0.5 * (p_cmd[:, s] + p_cmd[:, min(s + 1, S - 1)])
        p_new, state.p_j = pressure_step(state, p_cmd_mid, c)
        rhs, diag = joint_torques(state, state.p_j, c)
        contact = False
        if any_bulb:
            bz = bulb_z[:, s : s + 1]
            qx, qz, dx, dz, dist, delta = segment_gaps(Px, Pz, sn, cs, bx, bz, c)
            if (delta > -c.margin).any():
                contact = True
                act, f_el, f_rep, stiff = hertz_forces(delta, state.delta_prev, c)
                nx = dx / dist
                nz = dz / dist
                J = contact_jacobian(nx, nz, qx, qz, Px, Pz, nvec, Pmat)
                dcz = (bulb_z[:, s + 1 : s + 2] - bz) if s + 1 < S else np.zeros((B, 1))  # bulb motion over the step
                dtheta = implicit_contact_step(rhs, diag, J, delta, act, f_el, stiff, nz, dcz, c.kH)
            state.delta_prev = delta
        if not contact:
            dtheta = rhs / diag
        if s % n_sub == 0:  # an output sample: the state at the start of the step
            j = s // n_sub
            out_p[:, j] = state.p
            out_theta[:, j] = state.theta
            out_bend[:, j] = state.theta @ c.w_flex
            out_u[:, j] = state.u
            out_u2[:, j] = state.u2
            if contact:
                out_force[:, j, 0] = np.sum(f_rep * nx, axis=1)
                out_force[:, j, 1] = np.sum(f_rep * nz, axis=1)
                out_fsens[:, j] = f_rep @ c.sensor_seg
        advance(state, dtheta, p_new, c)
    return {
        "pressure": out_p,
        "theta": out_theta,
        "force": out_force,
        "bend": out_bend,
        "bend_slow": out_u,
        "bend_slow2": out_u2,
        "f_sensor": out_fsens,
    }
