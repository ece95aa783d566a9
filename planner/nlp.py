"""The exact-problem planner for one slot: problem (12) with the objective of (19), solved
through CasADi by fatrop or by IPOPT, the checked reference (docs/model.md, *The
exact-problem planner*). CasADi is optional (``pip install shadowwing[nlp]``).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from planner.envelope import envelope_of
from planner.power import _EXPONENT, _Z_SCALE
from planner.sca import clip_accel, disguise_m2, rollout
from planner.settings import PlannerSettings, VehicleModel
from planner.slotscore import band_margin_m, score_plan
from planner.subproblem_data import EDGE, K_E
from planner.types import MonitorState, Plan, PlanResult, PlanStatus, TargetForecast

SOLVERS = ("fatrop", "ipopt")
NX, NU = 8, 5
# the power epigraph variable in units of P_SCALE_W (fatrop does not scale variables: in W
# its values and the epigraph residuals reach 1e3 next to O(1) accelerations)
P_SCALE_W = 100.0


@dataclass(frozen=True)
class NlpOptions:
    solver: str = "fatrop"  # IPOPT: the checked reference (service/bench/per_slot.py)
    # the interior-point method's optimality tolerance (fatrop: on the scaled objective;
    # 1e-6 there stalls at the iteration cap on a third of the slots, docs/bench.md)
    tol: float = 1e-4
    max_iter: int = 300
    # fatrop scales nothing and the objective's gradient reaches 2e4, so unscaled it stalls
    # at its iteration cap (IPOPT scales its own and gets it unscaled). 1e-2 gives closer
    # plans per slot but worse whole missions (docs/bench.md, objective scaled by 1e-2).
    objective_scale: float = 1e-3
    # compile the program's functions to C (CasADi's JIT through the system's C
    # compiler) whenever the solver is built, i.e. on the first solve after
    # construction and after each cold start's reconfiguration: 1-2 min each at L = 100,
    # then the Hessian costs about a third (docs/bench.md). Off by default.
    jit: bool = False
    # the planner's start without a previous plan (planner/mpc.py): "sca" = the SCA
    # converged, then the NLP warm from its plan (the better of both; 6-7 s at L = 100);
    # "nlp" = ``cold_solve`` from constant velocity (under 1 s, but it can end in a worse
    # local optimum: +2.7 % on the slot of tests/unit/test_mpc.py)
    cold_start: str = "sca"
    cold_mu_init: float = 1e-1
    cold_max_iter: int = 1000
    # warm-start the multipliers from the last solve, shifted (IPOPT: with a small
    # initial barrier parameter, warm_start_init_point)
    warm_duals: bool = True
    # the warm slot's initial barrier parameter: 1e-2 rather than 1e-4 costs about 30 %
    # more iterations per slot but lets the closed loop leave a poor local optimum (the
    # mission gate, docs/bench.md: paper-linear +16.7 % above the reference at 1e-4,
    # -5.3 % at 1e-2)
    mu_init: float = 1e-2
    # wall-time cap of one solve, s (IPOPT's max_wall_time; fatrop: iterations only)
    time_limit_s: float | None = None

    def __post_init__(self) -> None:
        if self.solver not in SOLVERS:
            raise ValueError(f"NLP solver must be one of {SOLVERS}, got {self.solver!r}")
        if self.cold_start not in ("sca", "nlp"):
            raise ValueError(f"NLP cold start must be 'sca' or 'nlp', got {self.cold_start!r}")
        if not self.tol > 0 or self.max_iter < 1 or not self.objective_scale > 0:
            raise ValueError("NlpOptions: tol and objective_scale must be > 0, max_iter >= 1")


class NlpPlanner:
    """Solves one slot's exact problem from a warm start (accelerations), within an
    optional deadline (the interior-point method's wall-time limit)."""

    def __init__(self, settings: PlannerSettings, vehicle: VehicleModel, horizon: int,
                 mu: tuple[float, float] | None = None,
                 options: NlpOptions | None = None) -> None:
        self.settings, self.vehicle = settings, vehicle
        self.L = int(horizon)
        self.mu = mu if mu is not None else (settings.mu_horizontal, settings.mu_vertical)
        self.options = options or NlpOptions()
        self.a_max = vehicle.airframe.a_max_m_s2
        self.envelope = envelope_of(vehicle.airframe)  # None: the isotropic ball only
        self._build()

    # ---- the program, built once --------------------------------------------------------
    def _power(self, v, a):
        af = self.vehicle.airframe
        g = af.gravity_m_s2
        w = a + ca.vertcat(0, 0, g)
        vv = ca.dot(v, v)
        speed = ca.sqrt(vv)
        n2g2 = ca.dot(w, w) - ca.dot(w, v) ** 2 / vv
        return (af.c1_kg_m * speed**3 + af.c2_kg_m3_s4 * n2g2 / (g**2 * speed)
                + af.mass_kg * g * v[2] + af.mass_kg * ca.dot(a, v))

    def _envelope(self, v, a) -> list:
        """The exact fixed-wing envelope (planner/envelope.py) in the path frame of the
        slot's start velocity v: along t = v/|v|, across h = e_z x v / |e_z x v|, normal
        n = t x h; the lateral limit at the slot's own speed when a stall speed is set."""
        env, af = self.envelope, self.vehicle.airframe
        speed = ca.sqrt(ca.dot(v, v))
        vh = ca.sqrt(v[0] ** 2 + v[1] ** 2 + 1e-9)
        t = v / speed
        h = ca.vertcat(-v[1], v[0], 0) / vh
        n = ca.cross(t, h)
        along, lat, nrm = ca.dot(a, t), ca.dot(a, h), ca.dot(a, n)
        tight = 0.1 * EDGE
        cons = [along <= env.along_max - tight, -along <= env.brake_max - tight,
                nrm <= env.normal_max - tight, -nrm <= env.normal_max - tight]
        g = af.gravity_m_s2
        lat_max = g * math.tan(math.radians(af.bank_max_deg)) - tight
        cons += [lat <= lat_max, -lat <= lat_max]
        if af.stall_speed_m_s > 0:  # lat^2 <= g^2 (n^2 - 1), n = (V / V_stall)^2
            n_load2 = (ca.dot(v, v) / af.stall_speed_m_s**2) ** 2
            cons.append(lat**2 <= g**2 * (n_load2 - 1) - tight)
        return cons

    def _harvest(self, z):
        sol = self.vehicle.solar
        if not sol.enabled:
            return 0
        base = ca.fmax(1.0 - _Z_SCALE * (z + self.vehicle.home_alt_m), 0.0)
        return sol.efficiency * sol.panel_area_m2 * sol.irradiance_w_m2 * ca.exp(
            -sol.extinction * base**_EXPONENT)

    def _build(self) -> None:
        st, af, L = self.settings, self.vehicle.airframe, self.L
        dt = st.slot_s
        mu1, mu2 = self.mu
        opti = ca.Opti()
        self._par_v0 = opti.parameter(3)
        self._par_z0 = opti.parameter()  # absolute start altitude (harvest, bounds)
        self._par_e0 = opti.parameter()  # kJ above the reserve
        self._par_b = opti.parameter(3, L)  # forecast relative to q0
        self._par_dmax = opti.parameter(1, L)
        self._par_dmin = opti.parameter(1, L)
        xs, us = [], []
        for _k in range(L):  # stage order (x_k, u_k): fatrop's structure detection
            xs.append(opti.variable(NX))
            us.append(opti.variable(NU))
        xs.append(opti.variable(NX))
        x0 = xs[0]
        opti.subject_to(x0[0:3] == 0)
        opti.subject_to(x0[3:6] == self._par_v0)
        opti.subject_to(x0[6] == self._par_e0)
        cost = 0
        for k in range(L):
            x, u, xn = xs[k], us[k], xs[k + 1]
            q, v, e, c = x[0:3], x[3:6], x[6], x[7]
            a, p, s = u[0:3], P_SCALE_W * u[3], u[4]
            q_next = q + dt * v + 0.5 * dt**2 * a
            v_next = v + dt * a
            harvest = self._harvest(self._par_z0 + q[2])
            opti.subject_to(xn == ca.vertcat(q_next, v_next,
                                             e - (dt / K_E) * (p - harvest), c))
            fv = self._power(v, a)
            cons = [ca.dot(a, a) <= (self.a_max - 0.1 * EDGE) ** 2,
                    (p - fv) / P_SCALE_W >= 0, s >= 0]
            if self.envelope is not None:
                cons += self._envelope(v, a)
            if st.power_mode != "signed":
                cons.append(u[3] >= 0)
            if st.power_mode == "abs":
                cons.append((p + fv) / P_SCALE_W >= 0)
            wn2 = ca.dot(v_next, v_next)
            speed_next = ca.sqrt(wn2)
            b = self._par_b[:, k]
            dist = ca.sqrt(ca.sumsqr(q_next - b) + 1e-9)
            z_abs = self._par_z0 + q_next[2]
            cons += [wn2 <= (af.v_max_m_s - EDGE) ** 2, wn2 >= (af.v_min_m_s + EDGE) ** 2,
                     v_next[2] - (af.sin_climb_max - 0.1 * EDGE) * speed_next <= 0,
                     -v_next[2] - (af.sin_dive_max - 0.1 * EDGE) * speed_next <= 0,
                     z_abs >= st.z_min_m + EDGE, z_abs <= st.z_max_m - EDGE,
                     dist - s <= self._par_dmax[k], dist + s >= self._par_dmin[k]]
            if k >= 1:
                cons.append(e + c >= 0)
            else:
                cons.append(c >= 0)
            for con in cons:
                opti.subject_to(con)
            f = mu1 * ca.sumsqr(q_next[0:2] - b[0:2]) + mu2 * (q_next[2] - q[2]) ** 2
            cost += dt * p - dt * f + st.slack_penalty_dist_per_m * s
        xl = xs[L]
        opti.subject_to(xl[6] + xl[7] >= 0)
        cost += st.slack_penalty_energy_per_j * K_E * xl[7]
        if st.terminal_kinetic_credit:
            cost -= 0.5 * af.mass_kg * ca.dot(xl[3:6], xl[3:6])
        o = self.options
        opti.minimize((o.objective_scale if o.solver == "fatrop" else 1.0) * cost)
        self._opti, self._xs, self._us = opti, xs, us
        self._configure(cold=False)
        self._opti, self._xs, self._us = opti, xs, us
        self._ng = int(opti.ng)
        # where each u_k's acceleration sits in the flat primal vector (one value() call
        # per solve instead of one per stage: Opti's value() is slow after a failed solve)
        starts = np.arange(L) * (NX + NU) + NX
        self._accel_index = starts[:, None] + np.arange(3)[None, :]
        assert int(opti.nx) == L * (NX + NU) + NX
        # rows: the 7 start equalities, L stages of equal size, the terminal row
        self._rows_per_stage = (self._ng - 8) // L
        self._lam: np.ndarray | None = None  # multipliers of the last solve

    def _configure(self, cold: bool) -> None:
        """The solver and its options: ``cold`` for a start without a previous plan
        (a large initial barrier parameter, mu_init = cold_mu_init, and more iterations),
        else the warm slot's. Changing it rebuilds the solver on its next solve."""
        o, opti = self.options, self._opti
        mu_init = o.cold_mu_init if cold else o.mu_init
        max_iter = o.cold_max_iter if cold else o.max_iter
        jit = {"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O1"]}} \
            if o.jit else {}
        if o.solver == "fatrop":
            opti.solver("fatrop", {"structure_detection": "auto", "expand": True,
                                   "print_time": False, "debug": False, **jit},
                        {"print_level": 0, "tol": o.tol, "max_iter": max_iter,
                         "mu_init": mu_init})
        else:
            limit = {} if o.time_limit_s is None or cold \
                else {"max_wall_time": o.time_limit_s}
            opti.solver("ipopt", {"expand": True, "print_time": False, **jit},
                        {**limit, "print_level": 0, "tol": o.tol, "max_iter": max_iter,
                         "sb": "yes", "mu_init": mu_init,
                         "warm_start_init_point": "yes" if o.warm_duals and not cold
                         else "no",
                         "warm_start_bound_push": 1e-6, "warm_start_mult_bound_push": 1e-6})

    def cold_solve(self, state: MonitorState, forecast: TargetForecast,
                   init_accel: np.ndarray) -> PlanResult:
        """The slot's plan without a previous plan: converged with the cold options from
        ``init_accel`` (zero acceleration: on paper-linear's first slot at L = 100 fatrop
        converged from it in 68 iterations, 0.47 s CPU, where the SCA needed 145
        iterations, 6.1 s, for a 0.5 % worse plan), then solved once more with the warm
        options from that plan, which also builds the warm solver now rather than in
        the first budgeted slot. The better of the two feasible plans."""
        t0 = time.perf_counter()
        self.reset()
        self._configure(cold=True)
        first = self.solve(state, forecast, init_accel)
        self._configure(cold=False)
        second = self.solve(state, forecast, first.plan.accel_m_s2)
        best = second if second.status is not PlanStatus.FALLBACK and (
            first.status is PlanStatus.FALLBACK or second.objective_j <= first.objective_j) \
            else first
        return dataclasses.replace(best, iterations=first.iterations + second.iterations,
                                   solve_time_s=time.perf_counter() - t0)

    def flat_primal(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """States (L+1, NX) and controls (L, NU) as the flat primal vector, in the
        stage order the variables were declared in (x_0, u_0, x_1, ..., x_L)."""
        return np.concatenate([np.hstack([x[:-1], u]).ravel(), x[-1]])

    def _accel_of(self, w: np.ndarray) -> np.ndarray:
        """The accelerations (L, 3) in the flat primal vector (stage order x_k, u_k)."""
        return w[self._accel_index]

    # ---- one slot -------------------------------------------------------------------------
    def initial_guess(self, state: MonitorState, forecast: TargetForecast,
                      init_accel: np.ndarray) -> tuple[np.ndarray, np.ndarray, Plan]:
        """Primal values (states (L+1, NX), controls (L, NU)) of the warm start's rollout,
        with the epigraph and slack variables at their smallest feasible values."""
        st, vehicle = self.settings, self.vehicle
        q0 = np.asarray(state.position_m, float)
        v0 = np.asarray(state.velocity_m_s, float)
        plan = rollout(q0, v0, clip_accel(init_accel, self.a_max), st.slot_s)
        from planner.power import count_power, solar_power_w, thrust_power_w

        fv = thrust_power_w(plan.velocity_m_s[:-1], plan.accel_m_s2, vehicle.airframe)
        p = count_power(fv, st.power_mode) + 1e-3
        harvest = solar_power_w(plan.position_m[:-1, 2], vehicle.solar, vehicle.home_alt_m)
        e = np.concatenate([[state.battery_j - vehicle.battery.reserve_j],
                            state.battery_j - vehicle.battery.reserve_j
                            - np.cumsum(st.slot_s * (p - harvest))]) / K_E
        c = max(0.0, -float(np.min(e[1:]))) + 1e-3
        margin = band_margin_m(st, forecast)
        dist = np.linalg.norm(plan.position_m[1:] - forecast.position_m, axis=1)
        s = np.maximum.reduce([np.zeros(self.L), dist - (st.d_max_m - margin - EDGE),
                               (st.d_min_m + margin + EDGE) - dist]) + 1e-3
        x = np.column_stack([plan.position_m - q0, plan.velocity_m_s, e,
                             np.full(self.L + 1, c)])
        u = np.column_stack([plan.accel_m_s2, p / P_SCALE_W, s])
        return x, u, plan

    def shifted_duals(self, shift: int) -> np.ndarray | None:
        """The last solve's constraint multipliers shifted by ``shift`` stages (the
        vacated stages repeat the last one), or None without a last solve."""
        if self._lam is None or shift >= self.L:
            return None
        lam, n, L = self._lam, self._rows_per_stage, self.L
        stages = lam[7:7 + n * L].reshape(L, n)
        stages = np.vstack([stages[shift:], np.repeat(stages[-1:], shift, axis=0)])
        return np.concatenate([lam[:7], stages.ravel(), lam[7 + n * L:]])

    def reset(self) -> None:
        self._lam = None

    def solve(self, state: MonitorState, forecast: TargetForecast, init_accel: np.ndarray,
              deadline_s: float | None = None, shift: int = 1) -> PlanResult:
        """The slot's plan from the warm start ``init_accel`` (L, 3). The returned plan is
        the solver's accelerations rolled out exactly from the state; it is returned only
        if it keeps every hard bound (``score_plan``) and is not worse than the warm start:
        otherwise the warm start itself (status FALLBACK when the solver failed)."""
        t0 = time.perf_counter()
        st, opti = self.settings, self._opti
        q0 = np.asarray(state.position_m, float)
        margin = band_margin_m(st, forecast)
        opti.set_value(self._par_v0, np.asarray(state.velocity_m_s, float))
        opti.set_value(self._par_z0, float(q0[2]))
        opti.set_value(self._par_e0, (state.battery_j - self.vehicle.battery.reserve_j) / K_E)
        opti.set_value(self._par_b, (np.asarray(forecast.position_m, float) - q0).T)
        opti.set_value(self._par_dmax, (st.d_max_m - margin - EDGE)[None, :])
        opti.set_value(self._par_dmin, (st.d_min_m + margin + EDGE)[None, :])
        x_init, u_init, warm = self.initial_guess(state, forecast, init_accel)
        opti.set_initial(opti.x, self.flat_primal(x_init, u_init))
        if self.options.solver == "ipopt":  # fatrop starts its multipliers itself
            # (CasADi's interface has no warm_start_init_point); setting them costs 13 ms
            lam = self.shifted_duals(shift) if self.options.warm_duals else None
            opti.set_initial(opti.lam_g, lam if lam is not None else np.zeros(self._ng))
        iterations, message, accel = 0, "", None
        try:
            sol = opti.solve()
            stats = sol.stats()
            accel = self._accel_of(np.asarray(sol.value(opti.x), float).ravel())
            converged = bool(stats.get("success", False))
            self._lam = np.array(sol.value(opti.lam_g)).ravel()
        except RuntimeError as exc:  # not converged: the last iterate is still readable
            stats = opti.stats()
            converged = False
            message = f"nlp: {stats.get('return_status', exc)}"
            try:
                accel = self._accel_of(np.asarray(opti.debug.value(opti.x), float).ravel())
            except RuntimeError:
                accel = None
        iterations = int(stats.get("iter_count", 0) or 0)
        solver_s = float(stats.get("t_wall_total", 0.0) or 0.0)
        warm_score = score_plan(warm, state, forecast, st, self.vehicle, self.mu)
        chosen, status, score = warm, PlanStatus.FALLBACK, warm_score
        if accel is not None and np.all(np.isfinite(accel)):
            plan = rollout(q0, np.asarray(state.velocity_m_s, float),
                           clip_accel(accel, self.a_max), st.slot_s)
            s = score_plan(plan, state, forecast, st, self.vehicle, self.mu)
            if s.feasible(1e-6) and (s.objective_j <= warm_score.objective_j
                                     or not warm_score.feasible(1e-6)):
                chosen, score = plan, s
                status = PlanStatus.CONVERGED if converged else PlanStatus.MAX_ITER
            elif not s.feasible(1e-6):
                message = message or f"nlp iterate infeasible (violation {s.violation:.2e})"
        if status is PlanStatus.FALLBACK and not message:
            message = "nlp iterate no better than the warm start"
        if deadline_s is not None and time.perf_counter() > deadline_s \
                and status is not PlanStatus.FALLBACK:
            status = PlanStatus.DEADLINE
        return PlanResult(status=status, plan=chosen, objective_j=score.objective_j,
                          energy_j=score.energy_j,
                          disguise_m2=disguise_m2(chosen, forecast.position_m, self.mu),
                          iterations=iterations, solve_time_s=time.perf_counter() - t0,
                          solver_time_s=solver_s, slack_dist_m=score.slack_dist_m,
                          slack_energy_j=score.slack_energy_j, message=message)
