"""The airframe terms of the subproblem (planner/problem.py): the fixed wing's P_hat of
(13) with the load-factor bound and the telescoped m a.v, the upper bound of -F V for
``power_mode = "abs"``, the rotary wing's (20)-(21), and the fixed wing's acceleration
envelope about the reference direction of flight. Each adds to ``cons`` of ``sub``."""

from __future__ import annotations

import cvxpy as cp
import numpy as np

from planner.envelope import path_frame
from planner.subproblem_data import EDGE, K_XI
from planner.taylor import cube_tangent


def fixed_wing_power(sub, cons: list) -> cp.Expression:
    """P_hat_k of (13) with the load-factor bound and the telescoped m a.v."""
    L, dt, m, g = sub.L, sub._dt, sub._m, sub._g
    af = sub.vehicle.airframe
    A, V = sub.A, sub.V
    Vk = V[:-1]  # v_1..v_{L-1}: power slots 1..L-1 (slot 0 uses the known v0)
    Vs = Vk
    P = cp.Parameter
    if sub.coarse:
        # a coarse stage's power at the mean velocity of its slots' starts, the
        # midpoint rule of the uniform grid's per-slot sum (docs/planner.md)
        Vs = Vk + cp.multiply(sub._w_coef, A[1:])
        sub.Uw = P((L - 1, 3), name="uw")  # unit vectors of that velocity's reference
    sub.U = P((L, 3), name="u")  # unit vectors of v^(l)_1..v^(l)_L
    sub.s0 = P(nonneg=True, name="s0")  # |v0|
    sub.lin_v = P((L - 1, 3), name="lin_v")  # -m/delta v^(l)_k, k = 1..L-1
    sub.lin_a = P((L, 3), name="lin_a")  # -m delta a^(l)_k
    gamma1 = cp.sum(cp.multiply(sub.U, V), axis=1)  # (15a) at v_1..v_L
    zeta = cp.Variable(L, name="zeta")  # (14c) slack, slots 0..L-1
    gg = cp.Variable(L, name="gg")  # >= |u_k|^2 / zeta_k (induced-drag term)
    r = cp.Variable(L - 1, name="r")  # >= |v_k|, k = 1..L-1
    pads = sub.pads  # a coarse grid's stage points hold the bounds inside its stages
    pad_v, pad_c, pad_d = ((0.0, 0.0, 0.0) if pads is None else
                           (pads.speed_m_s, pads.climb_m_s, pads.dive_m_s))
    cons += [gamma1 - pad_v >= af.v_min_m_s + EDGE,  # (16a)
             V[:, 2] + pad_c <= (af.sin_climb_max - 0.1 * EDGE) * gamma1,  # (1f), (16a)
             -V[:, 2] + pad_d <= (af.sin_dive_max - 0.1 * EDGE) * gamma1,  # dive (model-notes 8)
             zeta[0] <= sub.s0, zeta >= af.v_min_m_s,  # (14e)
             cp.norm(Vs, 2, axis=1) <= r]
    if sub.coarse:
        cons += [zeta[1:] <= cp.sum(cp.multiply(sub.Uw, Vs), axis=1)]
    else:
        cons += [zeta[1:] <= gamma1[:-1]]
    extra = 0
    if sub.settings.load_factor_bound == "projection":
        sub.c0 = P(3, name="c0")  # g e_z - lambda_0 v0
        sub.Lam = P((L - 1, 3), name="lam")  # lambda_k repeated on 3 columns
        u = cp.vstack([cp.reshape(A[0] + sub.c0, (1, 3), order="C"),
                       A[1:] + np.array([0.0, 0.0, g]) - cp.multiply(sub.Lam, Vs)])
    else:  # the paper's (13): c2 (v_x^2 + v_y^2) / xi + c2 |a|^2 / (g^2 zeta)
        sub.G2 = P((L - 1, 3), name="g2")  # 3 |v| v at v^(l)_k, / K_XI
        sub.g2c = P(L - 1, name="g2c")  # -2 |v|^3 at v^(l)_k, / K_XI
        xi = cp.Variable(L - 1, name="xi")  # in units of K_XI
        h = cp.Variable(L - 1, name="h")  # >= |v_h|^2 / xi
        cons += [xi <= cp.sum(cp.multiply(sub.G2, Vs), axis=1) + sub.g2c,  # (16b)
                 xi >= af.v_min_m_s**3 / K_XI,  # (14e)
                 cp.SOC(xi + h, cp.hstack([2 * Vs[:, :2],
                                           cp.reshape(xi - h, (L - 1, 1), order="C")]),
                        axis=1)]
        u = A
        extra = cp.hstack([np.zeros(1), (af.c2_kg_m3_s4 / K_XI) * h])
    sub.epigraph = {"zeta": zeta, "gg": gg, "r": r, "u": u, "gamma1": gamma1}  # for tests
    cons += [cp.SOC(zeta + gg, cp.hstack([2 * u, cp.reshape(zeta - gg, (L, 1), order="C")]),
                    axis=1)]
    if sub.coarse:  # m/(2 h_k) |v_{k+1}|^2
        kin_next = cp.multiply(m / (2 * sub.stage_s), cp.sum_squares(V, axis=1))
    else:
        kin_next = (m / (2 * dt)) * cp.sum_squares(V, axis=1)  # m/(2 delta) |v_{k+1}|^2
    lin_a = cp.sum(cp.multiply(sub.lin_a, A), axis=1)  # tangent of -m delta/2 |a_k|^2
    rest = cp.hstack([np.zeros(1),
                      af.c1_kg_m * 1000.0 * cp.power(r / 10.0, 3) + m * g * Vs[:, 2]
                      + cp.sum(cp.multiply(sub.lin_v, Vk), axis=1)])
    return (rest + extra + (af.c2_kg_m3_s4 / g**2) * gg + kin_next + lin_a
            + sub.pconst)

def negative_power_bound(sub) -> cp.Expression:
    """A convex upper bound of -F V (for power_mode "abs", the paper's |F| V).

    -F V = -c1 V^3 - c2 n^2/V - m g v_z - m a.v <= -c1 Gamma2(v) - m g v_z
    - m/(2 delta) tangent(|v_{k+1}|^2) + m/(2 delta) |v_k|^2 + m delta/2 |a_k|^2
    (the induced-drag term is dropped, being <= 0). Slot 0 is exact but for that term.
    """
    L, dt, m, g = sub.L, sub._dt, sub._m, sub._g
    A, V = sub.A, sub.V
    Vs = V[:-1]
    P = cp.Parameter
    sub.neg_a0 = P(3, name="neg_a0")  # -m v0
    sub.neg_c = P(L, name="neg_c")  # constants
    sub.neg_G2 = P((L - 1, 3), name="neg_g2")  # -c1 grad of Gamma2 at v^(l)_k
    sub.neg_vn = P((L - 1, 3), name="neg_vn")  # -m/delta v^(l)_{k+1}
    rest = (cp.sum(cp.multiply(sub.neg_G2, Vs), axis=1) - m * g * Vs[:, 2]
            + cp.sum(cp.multiply(sub.neg_vn, V[1:]), axis=1)
            + (m / (2 * dt)) * cp.sum_squares(Vs, axis=1)
            + (m * dt / 2) * cp.sum_squares(A[1:], axis=1))
    return cp.hstack([cp.reshape(sub.neg_a0 @ A[0], (1,), order="C"), rest]) + sub.neg_c

def set_negative_power_bound(sub, v0: np.ndarray, vr: np.ndarray) -> None:
    L, dt, m, g = sub.L, sub._dt, sub._m, sub._g
    c1 = sub.vehicle.airframe.c1_kg_m
    grad, const = cube_tangent(vr[1:L])  # (15b) at v^(l)_1..v^(l)_{L-1}
    vn = vr[2:L + 1]
    sub.neg_a0.value = -m * v0
    sub.neg_G2.value = -c1 * grad
    sub.neg_vn.value = -(m / dt) * vn
    neg_c = np.empty(L)
    neg_c[0] = -c1 * float(np.linalg.norm(v0)) ** 3 - m * g * v0[2]
    neg_c[1:] = -c1 * const + (m / (2 * dt)) * np.sum(vn * vn, axis=1)
    sub.neg_c.value = neg_c

def rotary_power(sub, cons: list) -> cp.Expression:
    """Rotary-wing power (20)+(21) with the SCA bound of the induced term."""
    L = sub.L
    rw = sub.rotary
    V = sub.V
    P = cp.Parameter
    sub.y_ref = P(L - 1, nonneg=True, name="y_ref")
    sub.vh_ref = P((L - 1, 2), name="vh_ref")  # 2 v_h^(l) / v0^2
    sub.y_const = P(L - 1, name="y_const")
    Vs = V[:-1]
    y = cp.Variable(L - 1, name="y")
    r = cp.Variable(L - 1, name="r")
    cons += [cp.norm(Vs[:, :2], 2, axis=1) <= r, y >= 1e-3,
             # 1/y^2 <= y^2 + |v_h|^2/v0^2, right side linearised (a lower bound)
             cp.power(y, -2) <= cp.multiply(2 * sub.y_ref, y)
             + cp.sum(cp.multiply(sub.vh_ref, Vs[:, :2]), axis=1) + sub.y_const]
    parasite = 0.5 * rw.fuselage_drag_ratio * rw.air_density_kg_m3 * rw.rotor_solidity \
        * rw.disc_area_m2
    rest = (rw.blade_profile_power_w * (1 + 3 * cp.sum_squares(Vs[:, :2], axis=1)
                                        / rw.tip_speed_m_s**2)
            + rw.induced_power_w * y + parasite * 1000.0 * cp.power(r / 10.0, 3)
            + rw.mass_kg * rw.gravity_m_s2 * Vs[:, 2])
    return cp.hstack([cp.Constant(np.zeros(1)), rest]) + sub.pconst


def envelope_rows(sub, cons: list) -> None:
    """The fixed-wing envelope as six linear rows per stage: the acceleration's components
    along (t), across (h) and normal to (n) the reference velocity at the stage's start
    (parameters), inside the box of ``sub.envelope``. About the reference this is the exact
    envelope (planner/envelope.py); stage 0's frame is the known v0, so the executed
    acceleration keeps the exact envelope. No cone, unlike the paper's ball."""
    env, L, A = sub.envelope, sub.L, sub.A
    P = cp.Parameter
    sub.Et, sub.Eh, sub.En = P((L, 3), name="env_t"), P((L, 3), name="env_h"), P(
        (L, 3), name="env_n")
    along = cp.sum(cp.multiply(sub.Et, A), axis=1)
    lat = cp.sum(cp.multiply(sub.Eh, A), axis=1)
    nrm = cp.sum(cp.multiply(sub.En, A), axis=1)
    tight = 0.1 * EDGE
    cons += [along <= env.along_max - tight, -along <= env.brake_max - tight,
             lat <= env.lateral_max - tight, -lat <= env.lateral_max - tight,
             nrm <= env.normal_max - tight, -nrm <= env.normal_max - tight]


def set_envelope_frames(sub, ref_velocity_m_s: np.ndarray) -> None:
    """The path frames of the reference velocities at the stage starts (L, 3)."""
    t, h, n = path_frame(ref_velocity_m_s)
    sub.Et.value, sub.Eh.value, sub.En.value = t, h, n
