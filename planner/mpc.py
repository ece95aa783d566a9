"""Receding-horizon planner (Algorithm 1, slot by slot): warm start from the shifted
previous plan, fallback when a slot's solve fails. ``MpcPlanner.step`` is the
planner's one contract: (state, forecast) -> PlanResult."""

from __future__ import annotations

import dataclasses
import time
from typing import TYPE_CHECKING

import numpy as np

from planner.contingency import MANOEUVRE_SCA_ITER, ManoeuvreDetector
from planner.grid import shed_grids
from planner.problem import SubProblem, grid_supported
from planner.rejoin import RejoinGate, RejoinTuning, rejoin_plan
from planner.sca import ScaSolver, rollout_in_envelope
from planner.settings import PlannerSettings, RotaryWingSettings, VehicleModel
from planner.shedding import LoadShedder
from planner.slotscore import band_margin_m, score_plan
from planner.types import MonitorState, Plan, PlanResult, PlanStatus, TargetForecast
from planner.warmstart import tracking_warm_start

if TYPE_CHECKING:
    from planner.nlp import NlpOptions

METHODS = ("sca", "nlp")
WARM_STARTS = ("shift", "track")

COLD_START_MAX_ITER = 200
COLD_START_TOL = 1e-6
# a returned plan may break a hard bound of (12) by at most this much (m, m/s, m/s^2):
# the program's bounds sit EDGE = 1e-3 inside, so only a failed solve gets near it
FEASIBILITY_TOL = 1e-6
# A warm slot whose plan leaves the band by more than this (m) is solved again from a
# fresh tracking warm start and the better plan kept: a previous plan that has turned
# away can hold every later linearisation there (docs/manoeuvres.md, *Why a second start*).
SECOND_START_SLACK_M = 5.0


class MpcPlanner:
    """Without a previous plan (first slot, after ``reset``) the slot's time budget does
    not apply, and with ``converge_cold_start`` the SCA runs towards convergence
    (COLD_START_TOL, COLD_START_MAX_ITER). ``step(cold_budget_s=...)`` bounds that cold
    start in wall time instead (anytime: the last iterate when the budget is spent):
    the daemon does, because its cold start is planned for a state predicted ahead by
    that budget, and a flight cannot wait seconds for it (docs/daemon.md). An explicit
    ``max_iter`` passed to ``step`` is always obeyed."""

    def __init__(self, settings: PlannerSettings, vehicle: VehicleModel,
                 airframe: str = "fixed-wing", rotary: RotaryWingSettings | None = None,
                 horizon: int | None = None, mu: tuple[float, float] | None = None,
                 method: str | None = None, warm_start_kind: str | None = None,
                 nlp_options: NlpOptions | None = None) -> None:
        self.settings = settings
        self.vehicle = vehicle
        self.horizon = int(horizon or settings.horizon)
        self.method = str(method or getattr(settings, "method", "sca"))
        self.warm_start_kind = str(warm_start_kind or getattr(settings, "warm_start", "shift"))
        if self.method not in METHODS:
            raise ValueError(f"planner method must be one of {METHODS}, got {self.method!r}")
        if self.warm_start_kind not in WARM_STARTS:
            raise ValueError(f"warm start must be one of {WARM_STARTS}, "
                             f"got {self.warm_start_kind!r}")
        # one compiled subproblem per grid level: the grid in force, then the coarser
        # ones load shedding moves to (planner/shedding.py); all compiled now, as the
        # first slot (or the first shed slot) must not pay for it
        uniform = settings.grid == "uniform" or not grid_supported(settings, airframe)
        levels = settings.shed_levels if (self.method == "sca"
                                          and grid_supported(settings, airframe)) else 0
        self.grids = shed_grids(self.horizon, settings.slot_s, settings.grid_fine_slots,
                                settings.grid_coarse_slots, uniform, levels)
        self.subs = [SubProblem(settings, vehicle, airframe=airframe, rotary=rotary,
                                horizon=self.horizon, mu=mu, grid=g) for g in self.grids]
        self.sub = self.subs[0]
        self.scas = [ScaSolver(sub) for sub in self.subs]
        for sub in self.subs:
            sub.prepare()
        self.shedder = LoadShedder(tuple(g.stages for g in self.grids), settings)
        self.nlp = None
        if self.method == "nlp":
            if airframe != "fixed-wing":
                raise ValueError("planner method 'nlp' models the fixed-wing airframe only")
            from planner.nlp import NlpOptions, NlpPlanner  # optional dependency (casadi)

            if nlp_options is None:  # settings may carry them (service/bench/missions.py)
                nlp_options = getattr(settings, "nlp_options", None) or NlpOptions(
                    time_limit_s=settings.time_budget_s)
            self.nlp = NlpPlanner(settings, vehicle, self.horizon, mu=self.sub.mu,
                                  options=nlp_options)
        self._previous: np.ndarray | None = None  # accelerations of the last plan
        self._previous_plan: Plan | None = None  # the last plan (feasible: see step)
        self.second_starts_taken = 0  # slots whose plan came from SECOND_START_SLACK_M
        self.converge_cold_start = True
        # far outside the band: the rejoin guidance instead of the SCA (planner/rejoin.py)
        self.rejoin = None
        if settings.rejoin_enter_m > 0 and airframe == "fixed-wing":
            self.rejoin = RejoinGate(settings, RejoinTuning(
                enter_m=settings.rejoin_enter_m, brake_m_s2=settings.rejoin_brake_m_s2,
                closing_max_m_s=settings.rejoin_closing_max_m_s))
        # robust_band = "contingency": more SCA iterations right after a manoeuvre
        self.detector = (ManoeuvreDetector(settings.slot_s)
                         if self.sub.branches is not None else None)

    @property
    def mu(self) -> tuple[float, float]:
        return self.sub.mu

    @property
    def sca(self) -> ScaSolver:
        """The SCA on the grid of the current load-shedding level."""
        return self.scas[self.shedder.level]

    def warm_start(self, shift: int = 1, state: MonitorState | None = None,
                   forecast: TargetForecast | None = None) -> np.ndarray:
        """The previous plan shifted by ``shift`` slots. ``warm_start_kind = "shift"``:
        the vacated tail held at zero acceleration; ``"track"`` (needs ``state`` and
        ``forecast``): planner/warmstart.py's tracking warm start, whose tail follows the
        target inside the band and the altitude range. A daemon whose plan arrives late
        shifts by the slots elapsed."""
        if self.warm_start_kind == "track" and state is not None and forecast is not None:
            previous = None if shift >= self.horizon else self._previous_plan
            return tracking_warm_start(previous, shift, np.asarray(state.position_m, float),
                                       np.asarray(state.velocity_m_s, float), forecast,
                                       self.settings, self.vehicle)
        if self._previous is None or shift >= self.horizon:
            return np.zeros((self.horizon, 3))  # constant velocity: feasible dynamics
        shift = max(0, int(shift))
        return np.vstack([self._previous[shift:], np.zeros((shift, 3))])

    def reset(self) -> None:
        self._previous = None
        self._previous_plan = None
        if self.rejoin is not None:
            self.rejoin.reset()
        if self.sub.branches is not None:
            self.sub.branches.reset()
            self.detector.reset()
        if self.nlp is not None:
            self.nlp.reset()

    def step(self, state: MonitorState, forecast: TargetForecast,
             max_iter: int | None = None, tol: float | None = None,
             shift: int = 1, cold_budget_s: float | None = None) -> PlanResult:
        """One slot. ``shift``: slots elapsed since the previous plan's start (1 in a
        closed loop that plans every slot); a shift of the whole horizon or more is a
        cold start. ``cold_budget_s``: a wall-time budget for a cold start (None: no
        budget, the iteration cap alone); ignored once there is a previous plan."""
        st = self.settings
        if shift >= self.horizon:
            self._previous = None
        if forecast.position_m.shape != (self.horizon, 3):
            raise ValueError(f"forecast must have shape ({self.horizon}, 3), "
                             f"got {forecast.position_m.shape}")
        t_start = time.perf_counter()
        if self.rejoin is not None and self.rejoin.update(state.position_m, state.velocity_m_s,
                                                          forecast):
            rejoined = self._rejoin_step(state, forecast, t_start)
            if rejoined is not None:
                return rejoined
        if self.detector is not None and self.detector.update(forecast.position_m) \
                and max_iter is None:
            max_iter = max(st.sca_max_iter, MANOEUVRE_SCA_ITER)  # within the budget
        init = self.warm_start(shift, state, forecast)
        level = self.shedder.level  # this slot's grid (the shedder may change it below)
        deadline = None
        cold = self._previous is None
        if cold:  # cold start: the slot's budget does not apply (nothing to fall back on)
            if self.converge_cold_start and max_iter is None:
                max_iter = max(COLD_START_MAX_ITER, st.sca_max_iter)
                tol = min(COLD_START_TOL, st.sca_tol if tol is None else tol)
            if cold_budget_s is not None:
                if not (cold_budget_s > 0 and np.isfinite(cold_budget_s)):
                    raise ValueError(f"cold_budget_s must be > 0, got {cold_budget_s!r}")
                deadline = t_start + float(cold_budget_s)
        elif st.time_budget_s is not None:
            deadline = t_start + st.time_budget_s
        if self.nlp is not None and cold and self.nlp.options.cold_start == "nlp":
            # the NLP from the constant-velocity start (planner/nlp.py cold_solve)
            result = self.nlp.cold_solve(state, forecast, init)
            result = dataclasses.replace(result, solve_time_s=time.perf_counter() - t_start)
        elif self.nlp is not None and cold:
            # the cold start: the SCA converged, then the NLP from its plan (the
            # interior point, started with a small barrier parameter, needs a good start)
            first = self.sca.solve(state, forecast, init, max_iter=max_iter, tol=tol,
                                   deadline_s=deadline)
            result = self.nlp.solve(state, forecast, first.plan.accel_m_s2, shift=shift)
            if result.status is PlanStatus.FALLBACK or not result.objective_j <= score_plan(
                    first.plan, state, forecast, st, self.vehicle, self.sub.mu).objective_j:
                result = first
            result = dataclasses.replace(result, solve_time_s=time.perf_counter() - t_start)
        elif self.nlp is not None:
            result = self.nlp.solve(state, forecast, init, deadline_s=deadline, shift=shift)
        else:
            result = self.sca.solve(state, forecast, init, max_iter=max_iter, tol=tol,
                                    deadline_s=deadline)
            if (not cold and result.ok and result.slack_dist_m > SECOND_START_SLACK_M
                    and level == 0):  # a shedding planner does not solve twice
                result = self._second_start(state, forecast, shift, result, max_iter, tol,
                                            deadline)
        if result.status is PlanStatus.FALLBACK:
            # The shifted previous plan, rolled out from the actual state: feasible for
            # the dynamics and the acceleration bound by construction.
            plan = rollout_in_envelope(np.asarray(state.position_m, float),
                                       np.asarray(state.velocity_m_s, float), init,
                                       st.slot_s, self.sub.envelope, self.sca.a_max)
            result = PlanResult(status=PlanStatus.FALLBACK, plan=plan,
                                objective_j=float("nan"), energy_j=float("nan"),
                                disguise_m2=float("nan"), iterations=result.iterations,
                                solve_time_s=result.solve_time_s,
                                solver_time_s=result.solver_time_s, slack_dist_m=0.0,
                                slack_energy_j=0.0, message=result.message)
        score = score_plan(result.plan, state, forecast, st, self.vehicle, self.sub.mu)
        if not score.feasible(FEASIBILITY_TOL) and self.sub.airframe == "fixed-wing":
            # never hand out a plan that breaks a hard bound: the last feasible plan,
            # shifted, its tail and any drift flown by the bound-keeping tracking law
            previous = None if shift >= self.horizon else self._previous_plan
            accel = tracking_warm_start(previous, shift, np.asarray(state.position_m, float),
                                        np.asarray(state.velocity_m_s, float), forecast,
                                        st, self.vehicle)
            plan = rollout_in_envelope(np.asarray(state.position_m, float),
                                       np.asarray(state.velocity_m_s, float), accel,
                                       st.slot_s, self.sub.envelope, self.sca.a_max)
            result = dataclasses.replace(
                result, status=PlanStatus.FALLBACK, plan=plan, objective_j=float("nan"),
                solve_time_s=time.perf_counter() - t_start,
                message=(result.message + "; " if result.message else "")
                + f"plan broke a hard bound by {score.violation:.2e}: last feasible plan")
        self._previous = result.plan.accel_m_s2.copy()
        self._previous_plan = result.plan
        if not cold and self.method == "sca":
            overran = (result.status is PlanStatus.DEADLINE
                       or (result.status is PlanStatus.FALLBACK
                           and "time budget" in result.message))
            self.shedder.update(time.perf_counter() - t_start, overran, st.time_budget_s)
        note = self.shedder.reason if level > 0 or self.shedder.level > 0 else ""
        return dataclasses.replace(
            result, grid_stages=self.grids[level].stages, shed_level=level,
            message="; ".join(m for m in (result.message, note) if m))

    def _second_start(self, state: MonitorState, forecast: TargetForecast, shift: int,
                      first: PlanResult, max_iter: int | None, tol: float | None,
                      deadline: float | None) -> PlanResult:
        """The slot solved again from the fresh tracking warm start (SECOND_START_SLACK_M);
        the plan with the lower exact objective, ``first`` if the second solve fails."""
        st = self.settings
        q0 = np.asarray(state.position_m, float)
        v0 = np.asarray(state.velocity_m_s, float)
        branches = self.sub.branches
        kept_refs = None if branches is None else branches.reference()
        alt = tracking_warm_start(None, shift, q0, v0, forecast, st, self.vehicle)
        second = self.sca.solve(state, forecast, alt, max_iter=max_iter, tol=tol,
                                deadline_s=deadline)
        if second.ok:
            a = score_plan(first.plan, state, forecast, st, self.vehicle, self.sub.mu)
            b = score_plan(second.plan, state, forecast, st, self.vehicle, self.sub.mu)
            if b.feasible(FEASIBILITY_TOL) and (b.objective_j < a.objective_j
                                                or not a.feasible(FEASIBILITY_TOL)):
                self.second_starts_taken += 1
                return dataclasses.replace(
                    second, iterations=first.iterations + second.iterations,
                    message=(second.message + "; " if second.message else "")
                    + f"second start: band slack {first.slack_dist_m:.1f} -> "
                      f"{second.slack_dist_m:.1f} m")
        if branches is not None:  # the kept plan's branches stay the next reference
            branches.store(kept_refs)
        return dataclasses.replace(first, iterations=first.iterations + second.iterations)

    def _rejoin_step(self, state: MonitorState, forecast: TargetForecast,
                     t_start: float) -> PlanResult | None:
        """The rejoin guidance plan as the slot's plan (None if it broke a hard bound:
        the SCA then plans the slot)."""
        st = self.settings
        margin = float(np.max(band_margin_m(st, forecast)))
        plan = rejoin_plan(np.asarray(state.position_m, float),
                           np.asarray(state.velocity_m_s, float), forecast, st,
                           self.vehicle, self.rejoin.tuning, margin_m=margin)
        score = score_plan(plan, state, forecast, st, self.vehicle, self.sub.mu)
        if not score.feasible(FEASIBILITY_TOL):
            return None
        self._previous = plan.accel_m_s2.copy()
        self._previous_plan = plan
        return PlanResult(status=PlanStatus.REJOIN, plan=plan, objective_j=score.objective_j,
                          energy_j=score.energy_j, disguise_m2=score.disguise_m2, iterations=0,
                          solve_time_s=time.perf_counter() - t_start, solver_time_s=0.0,
                          slack_dist_m=score.slack_dist_max_m,
                          slack_energy_j=score.slack_energy_j,
                          message=f"rejoining the band: {self.rejoin.distance_m:.0f} m from "
                                  f"the target")
