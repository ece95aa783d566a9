"""The per-slot convex subproblem (19), described once as a cvxpy DPP problem whose
numbers (linearisation points, forecast, state, energy budget) are parameters, so it is
compiled once and re-solved (docs/model.md, *The convex subproblem*).
"""

from __future__ import annotations

import time
import warnings

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from planner.contingency import Branches
from planner.envelope import envelope_of
from planner.grid import Grid, set_graded_linearisation, stage_point_pads
from planner.power import projection_lambda, rotary_power_w
from planner.problem_power import (
    envelope_rows,
    fixed_wing_power,
    negative_power_bound,
    rotary_power,
    set_envelope_frames,
    set_negative_power_bound,
)
from planner.reachable import trail_band
from planner.settings import PlannerSettings, RobustBand, RotaryWingSettings, VehicleModel
from planner.subproblem_data import EDGE, K_E, K_XI, Linearisation, SolveOutput, SolveStatus
from planner.taylor import cube_tangent, distance_tangent, norm_tangent

__all__ = ["EDGE", "K_E", "K_XI", "Linearisation", "SolveOutput", "SolveStatus", "SubProblem"]

_CVXPY_STATUS = {
    cp.OPTIMAL: SolveStatus.OPTIMAL, cp.OPTIMAL_INACCURATE: SolveStatus.OPTIMAL_INACCURATE,
    cp.INFEASIBLE: SolveStatus.INFEASIBLE, cp.INFEASIBLE_INACCURATE: SolveStatus.INFEASIBLE,
    cp.UNBOUNDED: SolveStatus.INFEASIBLE, cp.UNBOUNDED_INACCURATE: SolveStatus.INFEASIBLE,
    cp.USER_LIMIT: SolveStatus.MAX_ITERATIONS,
}


def grid_supported(settings: PlannerSettings, airframe: str = "fixed-wing") -> bool:
    """Whether the graded grid models this configuration (else the planner is uniform)."""
    return (airframe == "fixed-wing" and settings.load_factor_bound == "projection"
            and settings.power_mode != "abs"
            and settings.robust_band is not RobustBand.CONTINGENCY)


class SubProblem:
    """Problem (19) for one airframe, horizon and settings; call ``solve(lin)``."""

    def __init__(self, settings: PlannerSettings, vehicle: VehicleModel,
                 airframe: str = "fixed-wing", rotary: RotaryWingSettings | None = None,
                 horizon: int | None = None, mu: tuple[float, float] | None = None,
                 grid: Grid | None = None) -> None:
        self.settings = settings
        self.vehicle = vehicle
        self.airframe = airframe
        self.rotary = rotary or RotaryWingSettings()
        self.slots = int(horizon or settings.horizon)  # uniform slots of the returned plan
        self.mu = mu if mu is not None else (settings.mu_horizontal, settings.mu_vertical)
        af = vehicle.airframe
        dt = settings.slot_s
        if grid is None:  # the grid the settings ask for (uniform where graded is unsupported)
            grid = (Grid.graded(self.slots, dt, settings.grid_fine_slots,
                                settings.grid_coarse_slots)
                    if settings.grid == "graded" and grid_supported(settings, airframe)
                    else Grid.uniform(self.slots, dt))
        self.grid = grid
        if self.grid.horizon != self.slots:
            raise ValueError(f"the grid covers {self.grid.horizon} slots, not {self.slots}")
        self.coarse = not self.grid.is_uniform
        if self.coarse and not grid_supported(settings, airframe):
            raise ValueError("a graded grid needs the fixed wing, the projection load-factor "
                             "bound, power_mode clip or signed and robust_band not contingency")
        self.L = L = self.grid.stages  # stages: decisions a_0..a_{L-1}
        self.stage_s = self.grid.duration_s  # (L,) stage lengths, s
        if self.coarse:  # power velocity w_k = v_k + (h_k - delta)/2 a_k, stages 1..L-1
            self._w_coef = np.repeat(((self.stage_s[1:] - dt) / 2)[:, None], 3, axis=1)
        m = af.mass_kg if airframe == "fixed-wing" else self.rotary.mass_kg
        g = af.gravity_m_s2
        self._m, self._g, self._dt = m, g, dt

        # ---- variables ------------------------------------------------------------
        self.A = A = cp.Variable((L, 3), name="a")  # a_0..a_{L-1}
        self.V = V = cp.Variable((L, 3), name="v")  # v_1..v_L
        self.Q = Q = cp.Variable((L, 3), name="q")  # q_1..q_L relative to q0
        self.p = p = cp.Variable(L, name="p")  # slot power epigraph, W
        self.e = e = cp.Variable(L, name="e")  # battery above reserve after slot k, kJ
        self.s_d = s_d = cp.Variable(L, nonneg=True, name="s_d")
        self.s_e = s_e = cp.Variable(nonneg=True, name="s_e")  # kJ

        # ---- parameters -----------------------------------------------------------
        P = cp.Parameter
        self.v0 = P(3, name="v0")
        self.e0 = P(name="e0")  # kJ
        self.B = P((L, 3), name="b")
        self.Nrm = P((L, 3), name="n")
        self.nb = P(L, name="nb")
        self.dmax = P(L, nonneg=True, name="dmax")
        self.dmin = P(L, name="dmin")
        self.zmin = P(name="zmin")
        self.zmax = P(name="zmax")
        self.sol_slope = P(name="sol_slope")
        self.sol_int = P(name="sol_int")
        nf = self.slots if self.coarse else L  # disguise terms: one per slot point
        self.Fh = P((nf, 2), name="fh")
        self.Fz = P(nf, name="fz")
        self.obj_const = P(name="obj_const")
        self.pconst = P(L, name="pconst")

        cons: list[cp.Constraint] = []
        v_prev = cp.vstack([cp.reshape(self.v0, (1, 3), order="C"), V[:-1]])  # v_0..v_{L-1}
        q_prev = cp.vstack([np.zeros((1, 3)), Q[:-1]])  # q_0..q_{L-1}
        if self.coarse:  # (12c)-(12d) integrated exactly over each stage's length
            h3 = np.repeat(self.stage_s[:, None], 3, axis=1)
            cons += [V == v_prev + cp.multiply(h3, A),
                     Q == q_prev + cp.multiply(h3, v_prev) + cp.multiply(0.5 * h3**2, A)]
            self._slot_points()
        else:
            cons += [V == v_prev + dt * A,  # (12d)
                     Q == q_prev + dt * v_prev + 0.5 * dt**2 * A]  # (12c)
        a_max = af.a_max_m_s2 if airframe == "fixed-wing" else self.rotary.a_max_m_s2
        v_max = af.v_max_m_s if airframe == "fixed-wing" else self.rotary.v_max_m_s
        # the acceleration bound: the paper's ball, or the fixed wing's envelope about the
        # reference direction of flight (linear rows; the ball only where it cuts the box)
        self.envelope = envelope_of(af) if airframe == "fixed-wing" else None
        if self.envelope is None or a_max < self.envelope.magnitude_max:
            cons += [cp.norm(A, 2, axis=1) <= a_max - 0.1 * EDGE]
        if self.envelope is not None:
            envelope_rows(self, cons)
        cons += [cp.norm(V, 2, axis=1) <= v_max - EDGE]  # (12e)

        # distance band (12f), (16c) with elastic slack, altitude (12f)
        cons += [cp.norm(Q - self.B, 2, axis=1) <= self.dmax + s_d,
                 cp.sum(cp.multiply(self.Nrm, Q), axis=1) - self.nb >= self.dmin - s_d]
        self.pads = stage_point_pads(self.grid, af, a_max, self.envelope) \
            if self.coarse else None
        if self.pads is None:
            cons += [Q[:, 2] >= self.zmin, Q[:, 2] <= self.zmax]
        else:  # the floor and ceiling inside coarse stages, held by the stage points' pads
            cons += [Q[:, 2] - self.pads.altitude_m >= self.zmin,
                     Q[:, 2] + self.pads.altitude_m <= self.zmax]
        if self.coarse:
            self._interior_constraints(cons, af)
        self.branches = None  # robust_band = "contingency": planner/contingency.py
        if settings.robust_band is RobustBand.CONTINGENCY:
            # the branches keep a ball (planner/contingency.py); under the envelope, the
            # along-track limit: a sharp turn is recovered by speed as much as by banking
            a_branch = a_max if self.envelope is None else min(
                a_max, max(self.envelope.along_max, self.envelope.brake_max))
            self.branches = Branches(self, cons, a_branch, v_max)

        if airframe == "fixed-wing":
            p_hat = fixed_wing_power(self, cons)
        else:
            p_hat = rotary_power(self, cons)
        self.power_bound_expr = p_hat  # kept for tests: P_hat_k per slot
        cons += [p >= p_hat]
        if settings.power_mode != "signed":
            cons += [p >= 0]
        if settings.power_mode == "abs" and airframe == "fixed-wing":
            self.negative_power_bound_expr = negative_power_bound(self)
            cons += [p >= self.negative_power_bound_expr]  # |F V| >= -F V too

        # reserve (18) as a recursion: e_k = e_{k-1} - delta (p_k - Ps_k), e_k >= -s_E
        z_prev = cp.hstack([np.zeros(1), Q[:-1, 2]])
        e_prev = cp.hstack([cp.reshape(self.e0, (1,), order="C"), e[:-1]])
        if self.coarse:
            # the mean altitude over the stage's slot starts (the harvest line is linear),
            # from the stage's end state (no parameter enters: DPP)
            n = self.grid.slots.astype(float)
            c1 = dt * (n + 1) / 2
            c2 = dt**2 * (n + 1) * (2 * n + 1) / 12
            z_mean = Q[:, 2] - cp.multiply(c1, V[:, 2]) + cp.multiply(c2, A[:, 2])
            hk = self.stage_s / K_E  # kept apart from the parameters (DPP)
            cons += [e == e_prev - cp.multiply(hk, p) + self.sol_slope * cp.multiply(hk, z_mean)
                     + self.sol_int * hk, e >= -s_e]
        else:
            harvest = self.sol_slope * z_prev + self.sol_int
            cons += [e == e_prev - (dt / K_E) * (p - harvest), e >= -s_e]

        # objective (19): delta sum (P_hat - f_hat) + penalties
        if self.coarse:  # f at every slot point, from its stage's (q, v, a)
            f_lin = (cp.sum(cp.multiply(self.Fh, self._qf[:, :2]))
                     + cp.sum(cp.multiply(self.Fz, self._dzf)))
            self.energy_expr = cp.sum(cp.multiply(self.stage_s, p))
        else:
            z_all = cp.hstack([np.zeros(1), Q[:, 2]])
            f_lin = (cp.sum(cp.multiply(self.Fh, Q[:, :2]))
                     + cp.sum(cp.multiply(self.Fz, z_all[1:] - z_all[:-1])))
            self.energy_expr = dt * cp.sum(p)
        self.objective_expr = (self.energy_expr - dt * f_lin + self.obj_const
                               + settings.slack_penalty_dist_per_m * cp.sum(s_d)
                               + settings.slack_penalty_energy_per_j * K_E * s_e)
        if self.branches is not None:
            self.objective_expr = (self.objective_expr
                                   + settings.slack_penalty_dist_per_m * self.branches.slack_sum)
        if settings.terminal_kinetic_credit and airframe == "fixed-wing":
            # Kinetic energy left at the horizon's end is stored energy, not spent
            # energy: credit m/2 |v_L|^2 (concave, so its tangent: an upper bound).
            self.lin_vL = cp.Parameter(3, name="lin_vL")
            self.objective_expr = self.objective_expr + self.lin_vL @ V[-1]
        self.problem = cp.Problem(cp.Minimize(self.objective_expr), cons)
        # Solve path: "direct" (planner/fastsolve.py, the default) or "cvxpy".
        self.backend = "direct"
        self.clarabel_options = None  # fastsolve.ClarabelOptions; None = its defaults
        self._direct = None
        self.time_limit_s: float | None = None  # cap of the next direct solve, s

    # ---- the slot points of a graded grid ------------------------------------------
    def _slot_points(self) -> None:
        """Every slot point i = 1..slots as affine expressions of its stage's end state
        and acceleration (exact: constant acceleration within a stage). From the end, not
        the start, so that no parameter (v0) enters and the program stays DPP."""
        gr, dt = self.grid, self._dt
        k = gr.stage_of_slot
        j = gr.offset_of_slot + 1  # slots of the stage flown at slot point i
        sel = sp.csr_matrix((np.ones(self.slots), (np.arange(self.slots), k)),
                            shape=(self.slots, self.L))
        back = dt * (gr.slots[k] - j)  # time from slot point i to its stage's end
        tau = np.repeat(back[:, None], 3, axis=1)
        sv, sa = sel @ self.V, sel @ self.A
        self._qf = sel @ self.Q - cp.multiply(tau, sv) + cp.multiply(0.5 * tau**2, sa)
        self._dzf = dt * sv[:, 2] - cp.multiply(dt * (back + 0.5 * dt), sa[:, 2])
        # slot points strictly inside a stage (its end is a stage point of the program)
        self._inner = np.flatnonzero(j < gr.slots[k])
        self._inner_sel = sel[self._inner]

    def _interior_constraints(self, cons: list, af) -> None:
        """The band's lower edge (its tangent (15c)) at the slot points inside coarse
        stages; the altitude, speed floor, climb and dive hold there by the stage
        points' pads (``stage_point_pads``), the speed cap and the ball by convexity,
        the band's upper edge (a cone) at the stage points only."""
        M = self._inner.size
        P = cp.Parameter
        qi = self._qf[self._inner]
        self.Nrm_i = P((M, 3), name="n_i")
        self.nb_i = P(M, name="nb_i")
        self.dmin_i = P(M, name="dmin_i")
        cons += [cp.sum(cp.multiply(self.Nrm_i, qi), axis=1) - self.nb_i
                 >= self.dmin_i - self._inner_sel @ self.s_d]

    # ---- numbers --------------------------------------------------------------------
    def set_linearisation(self, lin: Linearisation) -> None:
        if self.envelope is not None:  # the path frames of the reference's stage starts
            set_envelope_frames(self, lin.ref_velocity_m_s[:self.L])
        if self.coarse:  # reference on the stage points, forecast on the slot points
            set_graded_linearisation(self, lin)
            return
        st, af = self.settings, self.vehicle.airframe
        L, dt, m, g = self.L, self._dt, self._m, self._g
        mu1, mu2 = self.mu
        q0 = lin.q0
        qr = lin.ref_position_m - q0  # (L+1, 3) relative
        vr = lin.ref_velocity_m_s
        ar = lin.ref_accel_m_s2
        b = lin.target_m - q0
        self.v0.value = lin.v0
        self.e0.value = lin.battery_above_reserve_j / K_E
        self.B.value = b
        n, minus_nb = distance_tangent(qr[1:], b)  # (15c), corrected gradient
        self.Nrm.value = n
        self.nb.value = -minus_nb
        margin = np.minimum(lin.margin_m, 0.45 * (st.d_max_m - st.d_min_m))
        self.dmax.value = st.d_max_m - margin - EDGE
        self.dmin.value = st.d_min_m + margin + EDGE
        if st.robust_band is RobustBand.TRAIL:  # planner/reachable.py: behind the target
            centre, active, radius, _ = trail_band(st, b)
            if np.any(active):
                self.B.value = centre
                n, minus_nb = distance_tangent(qr[1:], centre)
                self.Nrm.value, self.nb.value = n, -minus_nb
                # inside the disc every point is in the band: no lower edge about it
                self.dmax.value = np.where(active, radius - EDGE, self.dmax.value)
                self.dmin.value = np.where(active, -1.0, self.dmin.value)
        if self.branches is not None:
            self.branches.set(q0, lin.v0, lin.target_m, lin.ref_position_m, vr)
        self.zmin.value = st.z_min_m + EDGE - q0[2]
        self.zmax.value = st.z_max_m - q0[2]
        self.sol_slope.value = lin.solar_slope_w_m
        self.sol_int.value = lin.solar_intercept_w + lin.solar_slope_w_m * q0[2]
        # disguise tangent f_hat: gradient terms and constants
        ch = qr[1:, :2] - b[:, :2]
        dz = qr[1:, 2] - qr[:-1, 2]
        self.Fh.value = 2 * mu1 * ch
        self.Fz.value = 2 * mu2 * dz
        f_const = np.sum(mu1 * np.sum(ch * ch, axis=1) - 2 * mu1 * np.sum(ch * qr[1:, :2], axis=1)
                         - mu2 * dz**2)
        obj_const = -dt * f_const
        if hasattr(self, "lin_vL"):
            self.lin_vL.value = -m * vr[L]
            obj_const += 0.5 * m * float(vr[L] @ vr[L])
        self.obj_const.value = obj_const
        if self.airframe == "fixed-wing":
            self.lin_a.value = -m * dt * ar  # tangent of -m delta/2 |a|^2
            pconst = 0.5 * m * dt * np.sum(ar * ar, axis=1)
            self.U.value = norm_tangent(vr[1:])[0]  # (15a)
            v0 = lin.v0
            s0 = max(float(np.linalg.norm(v0)), 1e-6)
            self.s0.value = s0
            vs = vr[1:L]
            self.lin_v.value = -(m / dt) * vs
            pconst[1:] += (m / (2 * dt)) * np.sum(vs * vs, axis=1)
            pconst[0] += af.c1_kg_m * s0**3 + m * g * v0[2] - (m / (2 * dt)) * float(v0 @ v0)
            if st.load_factor_bound == "projection":
                lam = projection_lambda(vr[:L], ar, g)
                self.c0.value = np.array([0.0, 0.0, g]) - lam[0] * v0
                self.Lam.value = np.repeat(lam[1:, None], 3, axis=1)
            else:
                grad, const = cube_tangent(vs)  # (15b)
                self.G2.value = grad / K_XI
                self.g2c.value = const / K_XI
                pconst[0] += af.c2_kg_m3_s4 * float(np.sum(v0[:2] ** 2)) / s0**3
        else:
            rw = self.rotary
            v0r = rw.induced_velocity_m_s
            vh = vr[1:L, :2]
            vh2 = np.sum(vh * vh, axis=1)
            y_ref = np.sqrt(np.sqrt(1 + vh2**2 / (4 * v0r**4)) - vh2 / (2 * v0r**2))
            self.y_ref.value = y_ref
            self.vh_ref.value = 2 * vh / v0r**2
            self.y_const.value = -y_ref**2 - vh2 / v0r**2
            pconst = np.zeros(L)  # (20)-(21) have no m a.v term
            v0 = lin.v0
            pconst[0] = float(rotary_power_w(np.linalg.norm(v0[:2]), v0[2], rw, "signed"))

        self.pconst.value = pconst
        if hasattr(self, "neg_c"):
            set_negative_power_bound(self, lin.v0, vr)

    def prepare(self) -> None:
        """Compile the direct path now (cvxpy's one-off canonicalisation, ~0.2-1 s)
        rather than inside the first slot. Parameters without a value get zeros:
        placeholders only, every solve writes all of them."""
        if self.backend != "direct":
            return
        for param in self.problem.parameters():
            if param.value is None:
                param.value = np.zeros(param.shape)
        if self._direct is None:
            from planner.fastsolve import DirectSolver

            self._direct = DirectSolver(self, self.clarabel_options)
        self._direct.build()

    def solve(self, lin: Linearisation, time_limit_s: float | None = None) -> SolveOutput:
        """Solve (19) at ``lin``: by the direct Clarabel path (``backend = "direct"``,
        planner/fastsolve.py) or through cvxpy (``backend = "cvxpy"``); both solve the
        same compiled conic program. ``time_limit_s`` (default: the attribute
        ``self.time_limit_s``, set by the anytime SCA) caps the direct solve; a solve
        cut short is reported as failed (status "time_limit"), never half-done."""
        if time_limit_s is None:
            time_limit_s = self.time_limit_s
        if self.backend == "direct":
            if self._direct is None:
                from planner.fastsolve import DirectSolver

                self._direct = DirectSolver(self, self.clarabel_options)
            out = self._direct.solve(lin, time_limit_s)
            if out.ok and self.branches is not None:
                self.branches.store([self._direct.value(br.A) for br in self.branches.branches])
            return out
        out = self.solve_cvxpy(lin)
        if out.ok and self.branches is not None:
            self.branches.store([br.A.value for br in self.branches.branches])
        return out

    def solve_cvxpy(self, lin: Linearisation) -> SolveOutput:
        """The reference path: cvxpy's per-solve chain and Clarabel with default
        refinement, at ``settings.solver_tol``."""
        self.set_linearisation(lin)
        tol = self.settings.solver_tol
        t0 = time.perf_counter()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # inaccurate: see status
                self.problem.solve(solver=cp.CLARABEL, warm_start=False, tol_gap_abs=tol,
                               tol_gap_rel=tol, tol_feas=tol, max_iter=100)
            status = self.problem.status
        except cp.error.SolverError as exc:  # numerical failure is a status, not a crash
            status = f"solver_error: {exc}"
        wall = time.perf_counter() - t0
        stats = self.problem.solver_stats
        solver_time = float(stats.solve_time) if stats and stats.solve_time else wall
        typed = _CVXPY_STATUS.get(status, SolveStatus.NUMERICAL_ERROR)
        ok = typed.ok and self.A.value is not None and bool(np.all(np.isfinite(self.A.value)))
        if not ok:
            if typed.ok:
                typed = SolveStatus.NUMERICAL_ERROR
            return SolveOutput(False, typed, None, np.nan, np.nan, 0.0, 0.0, wall,
                               solver_time, str(status))
        return SolveOutput(True, typed, np.array(self.A.value), float(self.problem.value),
                           float(self.energy_expr.value), float(np.max(self.s_d.value)),
                           float(self.s_e.value) * K_E, wall, solver_time, str(status))
