"""The SCA iteration of Algorithm 1 for one slot: linearise at the current iterate,
solve (19), repeat until the objective stops improving, the cap, or the deadline."""

from __future__ import annotations

import time

import numpy as np

from planner.envelope import AccelEnvelope, project
from planner.power import program_solar_line
from planner.problem import Linearisation, SolveStatus, SubProblem
from planner.slotscore import band_margin_m
from planner.types import MonitorState, Plan, PlanResult, PlanStatus, TargetForecast


def rollout(q0: np.ndarray, v0: np.ndarray, accel: np.ndarray, slot_s: float) -> Plan:
    """Exact discrete dynamics (1a)-(1b) from (q0, v0) under ``accel`` (L, 3)."""
    a = np.array(accel, dtype=float)
    # running sums in slot order (the same additions as a slot-by-slot loop, vectorised)
    vel = np.cumsum(np.vstack([np.asarray(v0, float)[None], a * slot_s]), axis=0)
    step = vel[:-1] * slot_s + 0.5 * a * slot_s**2
    pos = np.cumsum(np.vstack([np.asarray(q0, float)[None], step]), axis=0)
    return Plan(position_m=pos, velocity_m_s=vel, accel_m_s2=a)


def clip_accel(accel: np.ndarray, a_max: float) -> np.ndarray:
    """Project accelerations onto the ball |a| <= a_max (solver tolerance overshoot)."""
    norm = np.linalg.norm(accel, axis=-1, keepdims=True)
    scale = np.minimum(1.0, a_max * (1.0 - 1e-9) / np.maximum(norm, 1e-12))
    return accel * scale


def clip_speed(velocity_m_s: np.ndarray, lo_m_s: float, hi_m_s: float) -> np.ndarray:
    """One velocity (3,) with its speed clipped to [lo_m_s, hi_m_s], direction kept. The
    array itself when its speed is inside, zero or not finite (no direction to keep)."""
    speed = float(np.linalg.norm(velocity_m_s))
    if not (np.isfinite(speed) and speed > 0.0) or lo_m_s <= speed <= hi_m_s:
        return velocity_m_s
    return velocity_m_s * (min(max(speed, lo_m_s), hi_m_s) / speed)


def disguise_m2(plan: Plan, target_m: np.ndarray, mu: tuple[float, float]) -> float:
    """Sum over the horizon of f_t, (3), against ``target_m`` (L, 3)."""
    q = plan.position_m
    horiz = np.sum((q[1:, :2] - target_m[:, :2]) ** 2, axis=1)
    vert = np.diff(q[:, 2]) ** 2
    return float(np.sum(mu[0] * horiz + mu[1] * vert))


class ScaSolver:
    """Runs Algorithm 1's inner loop on a compiled ``SubProblem``."""

    def __init__(self, subproblem: SubProblem) -> None:
        self.sub = subproblem
        st = subproblem.settings
        self.a_max = (subproblem.vehicle.airframe.a_max_m_s2 if subproblem.airframe == "fixed-wing"
                      else subproblem.rotary.a_max_m_s2)
        self.reserve_j = subproblem.vehicle.battery.reserve_j
        self.settings = st

    def _stage_reference(self, q0: np.ndarray, v0: np.ndarray, accel: np.ndarray,
                         stages: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The linearisation point on the program's stage points: (positions, velocities
        (N + 1, 3), accelerations (N, 3)) from slot accelerations (or stage ones)."""
        grid = self.sub.grid
        a = np.asarray(accel, dtype=float)
        if not stages and not grid.is_uniform:
            a = grid.to_stages(a)
        pos, vel = grid.rollout(q0, v0, a)
        return pos, vel, a

    def solve(self, state: MonitorState, forecast: TargetForecast, init_accel: np.ndarray,
              max_iter: int | None = None, tol: float | None = None,
              deadline_s: float | None = None) -> PlanResult:
        """SCA from the initial guess ``init_accel`` (L, 3).

        ``deadline_s`` is a ``time.perf_counter()`` instant (anytime mode): no
        iteration starts once the time left is below the last iteration's duration,
        and each subproblem's solve is capped at the time left (a solve cut short is
        discarded). The best iterate so far is then returned with status DEADLINE;
        if the first iterate could not be finished, the status is FALLBACK. A subproblem
        that fails otherwise (numerical error, infeasible) after a first iterate returns
        the best iterate with status SOLVER_FAILED; before one, FALLBACK."""
        st, sub = self.settings, self.sub
        t_start = time.perf_counter()
        max_iter = st.sca_max_iter if max_iter is None else max_iter
        tol = st.sca_tol if tol is None else tol
        q0 = np.asarray(state.position_m, dtype=float)
        v0 = np.asarray(state.velocity_m_s, dtype=float)
        grid = sub.grid
        ref = rollout(q0, v0, clip_accel(init_accel, self.a_max), st.slot_s)
        stage_ref = self._stage_reference(q0, v0, ref.accel_m_s2)
        slope, intercept = program_solar_line(float(q0[2]), st.z_min_m, st.z_max_m,
                                              sub.vehicle.solar, sub.vehicle.home_alt_m)
        margin = band_margin_m(st, forecast)  # the one band tightening (slotscore.py)
        history: list[float] = []
        best = None
        status = PlanStatus.MAX_ITER
        solver_time = 0.0
        message = ""
        last_iter_s = 0.0
        for _ in range(max_iter):
            t_iter = time.perf_counter()
            time_left = None
            if deadline_s is not None:
                time_left = deadline_s - t_iter
                if best is not None and time_left < max(last_iter_s, 0.0) + 1e-4:
                    status = PlanStatus.DEADLINE
                    break
            lin = Linearisation(
                q0=q0, v0=v0, battery_above_reserve_j=state.battery_j - self.reserve_j,
                target_m=forecast.position_m, margin_m=margin,
                ref_position_m=stage_ref[0], ref_velocity_m_s=stage_ref[1],
                ref_accel_m_s2=stage_ref[2], solar_slope_w_m=slope,
                solar_intercept_w=intercept)
            sub.time_limit_s = time_left  # read by the direct path; None = no cap
            out = sub.solve(lin)
            solver_time += out.solver_time_s
            last_iter_s = time.perf_counter() - t_iter
            if not out.ok:
                if out.status is SolveStatus.TIME_LIMIT:
                    status = PlanStatus.DEADLINE
                    message = "time budget spent" + ("" if best else " before a first iterate")
                else:
                    # a numerical failure is never reported as normal operation
                    status = PlanStatus.SOLVER_FAILED
                    message = f"subproblem failed: {out.status.value}" + (
                        f" ({out.detail})" if out.detail else "")
                break
            accel = clip_accel(out.accel_m_s2, self.a_max)
            ref = rollout(q0, v0, grid.to_uniform(accel), st.slot_s)
            stage_ref = self._stage_reference(q0, v0, accel, stages=True)
            best = out
            history.append(out.objective_j)
            if len(history) >= 2 and abs(history[-2] - history[-1]) <= tol * max(
                    1.0, abs(history[-1])):
                status = PlanStatus.CONVERGED
                break
        sub.time_limit_s = None
        elapsed = time.perf_counter() - t_start
        if best is None:
            return PlanResult(status=PlanStatus.FALLBACK, plan=ref, objective_j=float("nan"),
                              energy_j=float("nan"), disguise_m2=float("nan"), iterations=0,
                              solve_time_s=elapsed, solver_time_s=solver_time,
                              slack_dist_m=0.0, slack_energy_j=0.0,
                              objective_history=tuple(history), message=message)
        return PlanResult(status=status, plan=ref, objective_j=best.objective_j,
                          energy_j=best.energy_j,
                          disguise_m2=disguise_m2(ref, forecast.position_m, sub.mu),
                          iterations=len(history), solve_time_s=elapsed,
                          solver_time_s=solver_time, slack_dist_m=best.slack_dist_m,
                          slack_energy_j=best.slack_energy_j,
                          objective_history=tuple(history), message=message)


def rollout_in_envelope(q0: np.ndarray, v0: np.ndarray, accel: np.ndarray, slot_s: float,
                        env: AccelEnvelope | None, a_max: float) -> Plan:
    """``rollout`` with each slot's acceleration first clipped to the ball |a| <= a_max,
    then (``env`` not None) projected onto the fixed-wing envelope in the path frame of
    that slot's own start velocity: every slot keeps the exact envelope (a fallback plan
    flown as it is)."""
    a = clip_accel(np.asarray(accel, dtype=float), a_max)
    if env is None:
        return rollout(q0, v0, a, slot_s)
    out = np.empty_like(a)
    v = np.asarray(v0, dtype=float)
    for k in range(a.shape[0]):  # sequential: each frame is the state the last slot left
        out[k] = project(v, a[k], env)
        v = v + slot_s * out[k]
    return rollout(q0, v0, out, slot_s)
