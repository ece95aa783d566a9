"""MpcPlanner's warm starts, the feasibility guard on every returned plan, and the NLP
planner against the SCA on one slot's exact problem."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from planner.mpc import MpcPlanner
from planner.sca import rollout
from planner.settings import PlannerSettings, VehicleModel
from planner.slotscore import score_plan
from planner.types import MonitorState, PlanResult, PlanStatus, TargetForecast
from planner.warmstart import REFLY_SLOTS, tracking_warm_start

L = 30
DT = 0.2


def _forecast(q0: np.ndarray, speed: float = 10.0) -> TargetForecast:
    """A target 12 m ahead horizontally, 2 m below the floor, flying east at ``speed``."""
    t = DT * np.arange(1, L + 1)
    pos = np.column_stack([q0[0] + 12.0 + speed * t, np.full(L, q0[1]), np.full(L, 99.0)])
    return TargetForecast(t, pos, np.full(L, 0.5))


def _diving_plan(q0: np.ndarray, v0: np.ndarray) -> np.ndarray:
    """Level flight, then the last 5 slots pitching down onto the floor."""
    accel = np.zeros((L, 3))
    accel[-5:, 2] = -3.0
    return accel


def test_tracking_tail_keeps_the_floor_where_the_shifted_plan_breaks_it():
    st, vehicle = PlannerSettings(horizon=L), VehicleModel()
    q0, v0 = np.array([0.0, 0.0, 103.0]), np.array([10.0, 0.0, 0.0])
    previous = rollout(q0, v0, _diving_plan(q0, v0), DT)
    forecast0 = _forecast(q0)
    assert score_plan(previous, MonitorState(0, q0, v0, 4000.0), forecast0, st,
                      vehicle).feasible()
    # the next slot, on the previous plan
    q1, v1 = previous.position_m[1], previous.velocity_m_s[1]
    forecast1 = TargetForecast(forecast0.t_s, forecast0.position_m + [2.0, 0, 0],
                               forecast0.sigma_m)
    state1 = MonitorState(DT, q1, v1, 4000.0)
    shifted = np.vstack([previous.accel_m_s2[1:], np.zeros((1, 3))])
    s_shift = score_plan(rollout(q1, v1, shifted, DT), state1, forecast1, st, vehicle)
    assert s_shift.violation > 0.1  # the straight tail goes through the floor
    track = tracking_warm_start(previous, 1, q1, v1, forecast1, st, vehicle)
    s_track = score_plan(rollout(q1, v1, track, DT), state1, forecast1, st, vehicle)
    assert s_track.feasible()
    # the part copied from the previous plan is the previous plan
    np.testing.assert_allclose(track[:L - 1 - REFLY_SLOTS],
                               previous.accel_m_s2[1:L - REFLY_SLOTS])


def test_tracking_pulls_a_drifted_state_back_onto_the_previous_plan():
    st, vehicle = PlannerSettings(horizon=L), VehicleModel()
    q0, v0 = np.array([0.0, 0.0, 110.0]), np.array([10.0, 0.0, 0.0])
    previous = rollout(q0, v0, np.zeros((L, 3)), DT)
    q1 = previous.position_m[1] + np.array([0.0, 3.0, 0.0])  # 3 m off to the side
    v1 = previous.velocity_m_s[1] + np.array([0.0, 0.5, 0.0])
    track = tracking_warm_start(previous, 1, q1, v1, _forecast(q0), st, vehicle)
    flown = rollout(q1, v1, track, DT)
    plain = rollout(q1, v1, np.zeros((L, 3)), DT)  # the shifted plan, extrapolated
    k = L - REFLY_SLOTS - 1  # still on the copied part of the reference
    err_track = np.linalg.norm(flown.position_m[k] - previous.position_m[k + 1])
    err_plain = np.linalg.norm(plain.position_m[k] - previous.position_m[k + 1])
    assert err_plain > 4.0 and err_track < 0.5 * err_plain  # plain: 3 m + 0.5 m/s t


def test_planner_never_returns_a_plan_that_breaks_a_hard_bound(monkeypatch):
    st = PlannerSettings(horizon=L, time_budget_s=None)
    vehicle = VehicleModel()
    planner = MpcPlanner(st, vehicle, warm_start_kind="track")
    q0, v0 = np.array([0.0, 0.0, 103.0]), np.array([10.0, 0.0, 0.0])
    state = MonitorState(0.0, q0, v0, 4000.0)
    first = planner.step(state, _forecast(q0))
    assert first.ok and score_plan(first.plan, state, _forecast(q0), st, vehicle).feasible()

    def broken(state, forecast, init, **_):  # a "solved" plan that dives through the floor
        plan = rollout(np.asarray(state.position_m), np.asarray(state.velocity_m_s),
                       np.tile([0.0, 0.0, -3.9], (L, 1)), DT)
        return PlanResult(PlanStatus.MAX_ITER, plan, 0.0, 0.0, 0.0, 1, 0.0, 0.0, 0.0, 0.0)

    monkeypatch.setattr(planner.sca, "solve", broken)
    q1, v1 = first.plan.position_m[1], first.plan.velocity_m_s[1]
    state1 = MonitorState(DT, q1, v1, 4000.0)
    result = planner.step(state1, _forecast(q1))
    assert result.status is PlanStatus.FALLBACK and "hard bound" in result.message
    assert score_plan(result.plan, state1, _forecast(q1), st, vehicle).feasible()
    np.testing.assert_allclose(result.plan.position_m[0], q1)


def test_bad_method_and_warm_start_are_refused():
    st = PlannerSettings(horizon=L)
    with pytest.raises(ValueError, match="method"):
        MpcPlanner(st, VehicleModel(), method="newton")
    with pytest.raises(ValueError, match="warm start"):
        MpcPlanner(st, VehicleModel(), warm_start_kind="zero")


def test_nlp_reaches_the_converged_sca_objective_on_one_slot():
    pytest.importorskip("casadi")
    st = PlannerSettings(horizon=L, time_budget_s=None)
    vehicle = VehicleModel()
    q0, v0 = np.array([0.0, 0.0, 103.0]), np.array([10.0, 0.0, 0.0])
    state, forecast = MonitorState(0.0, q0, v0, 4000.0), _forecast(q0)
    sca = MpcPlanner(st, vehicle)
    converged = sca.sca.solve(state, forecast, np.zeros((L, 3)), max_iter=500, tol=1e-7)
    nlp = MpcPlanner(dataclasses.replace(st), vehicle, method="nlp")
    result = nlp.step(state, forecast)
    ref = score_plan(converged.plan, state, forecast, st, vehicle)
    got = score_plan(result.plan, state, forecast, st, vehicle)
    assert result.status is PlanStatus.CONVERGED, result.message
    assert got.feasible()
    # the exact problem's local optimum: the SCA's, or a better one
    assert got.objective_j <= ref.objective_j + 0.01 * abs(ref.objective_j)


def _stuck_slot():
    """A slot of manoeuvre-stop-go (seed 1, t = 26 s, no deadline) captured with the
    planner's memory (tests/data/stuck_slot.npz): the target has set off west at 10 m/s
    and the previous plan flies the monitor away from it."""
    from pathlib import Path

    from planner.types import MonitorState, Plan, TargetForecast
    from service.scenario_files import load_scenario

    d = np.load(Path(__file__).resolve().parents[1] / "data" / "stuck_slot.npz")
    sc = load_scenario("manoeuvre-stop-go")
    st = dataclasses.replace(sc.planner, time_budget_s=None)
    state = MonitorState(t_s=float(d["t"]), position_m=d["q"], velocity_m_s=d["v"],
                         battery_j=float(d["e"]))
    forecast = TargetForecast(t_s=d["fc_t"], position_m=d["fc_p"], sigma_m=d["fc_s"])

    def planner():
        p = MpcPlanner(st, sc.vehicle, horizon=st.horizon)
        p._previous = d["prev"].copy()
        p._previous_plan = Plan(position_m=d["pp_q"], velocity_m_s=d["pp_v"],
                                accel_m_s2=d["pp_a"])
        br = p.sub.branches
        br._ref_accel, br._last_moving_v = d["br_ref"].copy(), d["br_last_v"].copy()
        br._cruise_m_s = float(d["br_cruise"])
        p.detector._v, p.detector._hold = d["det_v"].copy(), int(d["det_hold"])
        return p
    return sc, st, state, forecast, planner


def test_a_plan_that_leaves_the_band_is_solved_again_from_a_fresh_start(monkeypatch):
    """On the captured slot one SCA iteration from the shifted warm start leaves the
    band by tens of metres (the second start off). With it, the slot is solved again
    from the fresh tracking warm start, and that plan is kept: it is better on the slot's
    exact problem, stays nearer the band and keeps every hard bound."""
    from planner import mpc
    from planner.slotscore import score_plan

    sc, st, state, forecast, planner_at = _stuck_slot()
    monkeypatch.setattr(mpc, "SECOND_START_SLACK_M", float("inf"))
    alone = planner_at().step(state, forecast, shift=1)
    monkeypatch.setattr(mpc, "SECOND_START_SLACK_M", 5.0)
    planner = planner_at()
    both = planner.step(state, forecast, shift=1)
    assert alone.slack_dist_m > 10.0, alone
    assert planner.second_starts_taken == 1 and "second start" in both.message
    assert both.slack_dist_m < 0.5 * alone.slack_dist_m
    a = score_plan(alone.plan, state, forecast, st, sc.vehicle, planner.mu)
    b = score_plan(both.plan, state, forecast, st, sc.vehicle, planner.mu)
    assert b.feasible(1e-6) and b.objective_j < 0.5 * a.objective_j
