"""The SCA-MPC planner: DPP structure, sound bounds, SCA descent, exact constraints on
planned and executed slots, fallback, and a closed-loop regression."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from planner.mission import run_mission
from planner.mpc import MpcPlanner
from planner.power import propulsion_power_w, surrogate_thrust_power_w, thrust_power_w
from planner.problem import Linearisation, SolveOutput, SolveStatus, SubProblem
from planner.sca import rollout
from planner.scenarios import Scenario
from planner.settings import PlannerSettings, VehicleModel
from planner.slotscore import score_plan
from planner.summary import summarize
from planner.targets import TargetTrajectory
from planner.taylor import cube_tangent, distance_tangent, evaluate, norm_tangent
from planner.types import MonitorState, PlanStatus, TargetForecast

DATA = Path(__file__).resolve().parents[1] / "data"
vec = st.lists(st.floats(-40.0, 40.0), min_size=3, max_size=3).map(np.array)


def paper_case(L: int, scenario: Scenario | None = None):
    sc = scenario or Scenario()
    trajectory = TargetTrajectory(sc.target, 60.0)
    t = sc.planner.slot_s * np.arange(1, L + 1)
    forecast = TargetForecast(t, trajectory.position_m(t), np.zeros(L))
    s = sc.start
    state = MonitorState(0.0, np.array([s.x_m, s.y_m, s.z_m]),
                         np.array([s.vx_m_s, s.vy_m_s, s.vz_m_s]), sc.vehicle.battery.capacity_j)
    return sc, state, forecast


@pytest.mark.parametrize("bound", ["projection", "paper"])
def test_fixed_wing_problem_is_dpp(bound):
    sub = SubProblem(PlannerSettings(horizon=10, load_factor_bound=bound), VehicleModel())
    assert sub.problem.is_dcp(dpp=True)


def test_rotary_wing_problem_is_dpp():
    sub = SubProblem(PlannerSettings(horizon=10), VehicleModel(), airframe="rotary-wing")
    assert sub.problem.is_dcp(dpp=True)


@settings(max_examples=300, deadline=None)
@given(vec, vec, vec)
def test_taylor_bounds_are_lower_bounds(x, ref, b):
    assert evaluate(norm_tangent(ref), x) <= np.linalg.norm(x) + 1e-9  # (15a)
    assert evaluate(cube_tangent(ref), x) <= np.linalg.norm(x) ** 3 * (1 + 1e-12) + 1e-6  # (15b)
    if np.linalg.norm(ref - b) > 1e-6:
        assert evaluate(distance_tangent(ref, b), x) <= np.linalg.norm(x - b) + 1e-9  # (15c)
        assert evaluate(distance_tangent(ref, b), ref) == pytest.approx(np.linalg.norm(ref - b))


def test_printed_15c_gradient_is_not_a_bound():
    """model-notes item 1: q_ref/|q_ref - b| instead of (q_ref - b)/|q_ref - b|."""
    q_ref, b = np.array([100.0, 0.0, 102.0]), np.array([97.0, 0.0, 100.0])
    d_ref = np.linalg.norm(q_ref - b)
    q = 1.01 * q_ref  # a point 1.4 m further along q_ref; true distance ~5 m
    printed = d_ref + (q_ref / d_ref) @ (q - q_ref)
    true = np.linalg.norm(q - b)
    assert printed > true + 10.0  # the printed "lower bound" overshoots by tens of metres
    assert evaluate(distance_tangent(q_ref, b), q) <= true + 1e-12


def test_sca_objective_is_non_increasing_and_plans_respect_exact_constraints():
    sc, state, forecast = paper_case(30)
    mpc = MpcPlanner(sc.planner, sc.vehicle, horizon=30)
    result = mpc.step(state, forecast, max_iter=25, tol=1e-9)
    assert result.ok and result.iterations >= 5
    history = np.array(result.objective_history)
    assert np.all(np.diff(history) <= 1e-4 * np.abs(history[1:]) + 1e-3)
    assert history[-1] < history[0] - 1.0  # and it really descends
    check_plan_exact(result.plan, forecast, sc)
    assert result.slack_dist_m < 1e-5


def check_plan_exact(plan, forecast, sc, tol=1e-5):
    af, pl = sc.vehicle.airframe, sc.planner
    v = plan.velocity_m_s[1:]
    speed = np.linalg.norm(v, axis=1)
    assert np.all(speed <= af.v_max_m_s + tol) and np.all(speed >= af.v_min_m_s - tol)
    assert np.all(np.linalg.norm(plan.accel_m_s2, axis=1) <= af.a_max_m_s2 + tol)
    assert np.all(v[:, 2] <= af.sin_climb_max * speed + tol)
    assert np.all(-v[:, 2] <= af.sin_dive_max * speed + tol)
    dist = np.linalg.norm(plan.position_m[1:] - forecast.position_m, axis=1)
    assert np.all(dist >= pl.d_min_m - tol) and np.all(dist <= pl.d_max_m + tol)
    assert np.all(plan.position_m[1:, 2] >= pl.z_min_m - tol)


def test_planned_surrogate_energy_bounds_the_exact_energy():
    """On the uniform grid (a graded grid's coarse stages take their power at the mean
    velocity, an estimate, not a bound: tests/test_grid.py)."""
    sc, state, forecast = paper_case(25)
    mpc = MpcPlanner(replace(sc.planner, grid="uniform"), sc.vehicle, horizon=25)
    result = mpc.step(state, forecast, max_iter=10)
    plan = result.plan
    exact = propulsion_power_w(plan.velocity_m_s[:-1], plan.accel_m_s2, sc.vehicle.airframe)
    exact_j = float(np.sum(exact) * sc.planner.slot_s)
    assert result.energy_j >= exact_j - 1e-3
    # the bound is not vacuous: within a few percent of the exact energy
    assert result.energy_j <= 1.05 * exact_j
    tight = np.maximum(surrogate_thrust_power_w(plan.velocity_m_s[:-1], plan.accel_m_s2,
                                                sc.vehicle.airframe), 0.0)
    assert np.all(tight >= exact - 1e-9)


@pytest.mark.parametrize("mode", ["abs", "signed"])
def test_program_energy_bounds_the_exact_energy_in_every_power_mode(mode):
    sc, state, forecast = paper_case(25)
    sc = replace(sc, planner=replace(sc.planner, power_mode=mode, grid="uniform"))
    mpc = MpcPlanner(sc.planner, sc.vehicle, horizon=25)
    assert mpc.sub.problem.is_dcp(dpp=True)
    result = mpc.step(state, forecast, max_iter=8)
    plan = result.plan
    exact = propulsion_power_w(plan.velocity_m_s[:-1], plan.accel_m_s2, sc.vehicle.airframe,
                               mode)
    assert result.ok
    assert result.energy_j >= float(np.sum(exact) * sc.planner.slot_s) - 1e-3


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000))
def test_program_power_bounds_hold_per_slot_on_random_trajectories(seed):
    """P_hat_k >= F V and the abs-mode bound >= -F V at every slot, for trajectories
    away from the linearisation point (the soundness the energy constraint relies on)."""
    rng = np.random.default_rng(seed)
    L, dt = 8, 0.2
    sc = Scenario()
    sub = SubProblem(replace(sc.planner, horizon=L, power_mode="abs"), sc.vehicle)
    af = sc.vehicle.airframe

    def random_traj():
        v0 = rng.uniform(6, 20) * np.array([1.0, 0.0, 0.0]) + rng.normal(0, 2, 3)
        a = rng.normal(0, 1.5, (L, 3))
        return rollout(np.array([0.0, 0.0, 150.0]), v0, a, dt)

    ref, act = random_traj(), random_traj()
    act = rollout(ref.position_m[0], ref.velocity_m_s[0], act.accel_m_s2, dt)  # same v0
    lin = Linearisation(q0=ref.position_m[0], v0=ref.velocity_m_s[0],
                        battery_above_reserve_j=1000.0, target_m=ref.position_m[1:] + 5.0,
                        margin_m=np.zeros(L), ref_position_m=ref.position_m,
                        ref_velocity_m_s=ref.velocity_m_s, ref_accel_m_s2=ref.accel_m_s2,
                        solar_slope_w_m=0.0, solar_intercept_w=0.0)
    sub.set_linearisation(lin)
    sub.A.value, sub.V.value = act.accel_m_s2, act.velocity_m_s[1:]
    sub.Q.value = act.position_m[1:] - act.position_m[0]
    # the epigraph variables at their best feasible values for this trajectory
    epi = sub.epigraph
    gamma1 = epi["gamma1"].value
    zeta = np.concatenate([[np.linalg.norm(lin.v0)], gamma1[:-1]])
    assume(np.all(zeta >= af.v_min_m_s))  # else outside the subproblem's feasible set
    epi["zeta"].value = zeta
    epi["r"].value = np.linalg.norm(act.velocity_m_s[1:-1], axis=1)
    epi["gg"].value = np.sum(epi["u"].value ** 2, axis=1) / zeta
    signed = thrust_power_w(act.velocity_m_s[:-1], act.accel_m_s2, af)
    assert np.all(sub.power_bound_expr.value >= signed - 1e-6)
    assert np.all(sub.negative_power_bound_expr.value >= -signed - 1e-6)
    # and P_hat is tight at the linearisation point (checks the telescoped bookkeeping)
    sub.A.value, sub.V.value = ref.accel_m_s2, ref.velocity_m_s[1:]
    zeta = np.concatenate([[np.linalg.norm(lin.v0)], epi["gamma1"].value[:-1]])
    epi["zeta"].value = zeta
    epi["r"].value = np.linalg.norm(ref.velocity_m_s[1:-1], axis=1)
    epi["gg"].value = np.sum(epi["u"].value ** 2, axis=1) / zeta
    np.testing.assert_allclose(sub.power_bound_expr.value,
                               thrust_power_w(ref.velocity_m_s[:-1], ref.accel_m_s2, af),
                               atol=1e-6)


def test_fallback_is_the_shifted_plan_and_never_nan(monkeypatch):
    sc, state, forecast = paper_case(15)
    mpc = MpcPlanner(sc.planner, sc.vehicle, horizon=15)
    first = mpc.step(state, forecast, max_iter=3)
    assert first.ok

    def broken(self, lin):
        return SolveOutput(False, SolveStatus.NUMERICAL_ERROR, None, math.nan, math.nan, 0.0,
                           0.0, 0.0, 0.0)

    monkeypatch.setattr(SubProblem, "solve", broken)
    nxt = MonitorState(0.2, first.plan.position_m[1], first.plan.velocity_m_s[1], state.battery_j)
    fb = mpc.step(nxt, forecast)
    assert fb.status is PlanStatus.FALLBACK and not fb.ok
    assert np.all(np.isfinite(fb.plan.position_m)) and np.all(np.isfinite(fb.plan.accel_m_s2))
    # the fallback is the shifted previous plan when that keeps every hard bound, else
    # the feasibility guard's bound-keeping replacement: never an infeasible plan
    shifted = rollout(nxt.position_m, nxt.velocity_m_s,
                      np.vstack([first.plan.accel_m_s2[1:], np.zeros((1, 3))]), 0.2)
    shifted_ok = score_plan(shifted, nxt, forecast, sc.planner, sc.vehicle).feasible(1e-6)
    assert score_plan(fb.plan, nxt, forecast, sc.planner, sc.vehicle).feasible(1e-6)
    if shifted_ok:
        np.testing.assert_allclose(fb.plan.accel_m_s2[:-1], first.plan.accel_m_s2[1:],
                                   atol=1e-12)
        np.testing.assert_allclose(fb.plan.position_m[1:-1], first.plan.position_m[2:],
                                   atol=1e-9)
    else:
        assert "last feasible plan" in fb.message


def test_numerical_failure_after_an_iterate_is_not_reported_as_normal(monkeypatch):
    """The first subproblem solves, the second fails numerically: the best iterate is
    returned with its own status (SOLVER_FAILED), not MAX_ITER."""
    sc, state, forecast = paper_case(15)
    mpc = MpcPlanner(sc.planner, sc.vehicle, horizon=15)
    calls = []
    solve = SubProblem.solve

    def second_fails(self, lin, time_limit_s=None):
        calls.append(lin)
        if len(calls) == 2:
            return SolveOutput(False, SolveStatus.NUMERICAL_ERROR, None, math.nan, math.nan,
                               0.0, 0.0, 0.0, 0.0, "InsufficientProgress")
        return solve(self, lin, time_limit_s)

    monkeypatch.setattr(SubProblem, "solve", second_fails)
    result = mpc.step(state, forecast, max_iter=5)
    assert result.status is PlanStatus.SOLVER_FAILED
    assert result.ok and result.iterations == 1 and np.isfinite(result.objective_j)
    assert "numerical_error" in result.message and "InsufficientProgress" in result.message


def test_wire_solve_statuses_are_the_planner_statuses():
    from wire import telemetry

    assert set(telemetry.SOLVE_STATUSES) == {s.value for s in PlanStatus}
    assert set(telemetry.schema("plan")["properties"]["status"]["enum"]) == {
        s.value for s in PlanStatus}


def short_mission_scenario() -> Scenario:
    """3 s at L = 20 with NO time budget: the iterations (max_iter, tol) alone decide
    every plan, so a loaded machine cannot change the result."""
    sc = Scenario()
    return replace(sc, duration_s=3.0, planner=replace(sc.planner, horizon=20,
                                                       time_budget_s=None))


def test_closed_loop_short_mission_has_no_exact_violations():
    sc = short_mission_scenario()
    log = run_mission(sc, max_iter=6)
    summary = summarize(log, sc, "fixed-wing")
    assert summary["slots"] == 15
    for key, excess in summary["violations"].items():
        assert excess <= 1e-5, key
    assert summary["fallback_slots"] == 0
    # battery bookkeeping: start - energy + harvest
    assert summary["battery_final_J"] == pytest.approx(
        4000.0 - summary["energy_used_J"] + summary["harvested_J"])


def regression_run():
    """The stored run is the paper's uniform grid (the graded one: tests/test_grid.py)."""
    sc = short_mission_scenario()
    sc = replace(sc, planner=replace(sc.planner, grid="uniform"))
    return run_mission(sc, max_iter=6, tol=1e-4)


def test_closed_loop_regression_against_stored_run():
    stored = json.loads((DATA / "regression_short.json").read_text())
    log = regression_run()
    np.testing.assert_allclose(log.position_m, np.array(stored["position_m"]), atol=0.05)
    np.testing.assert_allclose(log.velocity_m_s, np.array(stored["velocity_m_s"]), atol=0.05)
    assert float(np.sum(log.power_w) * log.slot_s) == pytest.approx(stored["energy_J"], rel=5e-3)


def test_closed_loop_regression_does_not_depend_on_the_clock(monkeypatch):
    """A clock that runs 1 s per reading (a machine loaded far beyond any budget) must
    not change the regression run: only iterations decide it."""
    import time as real_time

    import planner.mpc
    import planner.sca

    class Slow:
        def __init__(self):
            self.now = 0.0

        def perf_counter(self):
            self.now += 1.0
            return self.now

        def __getattr__(self, name):
            return getattr(real_time, name)

    slow = Slow()
    monkeypatch.setattr(planner.sca, "time", slow)
    monkeypatch.setattr(planner.mpc, "time", slow)
    log = regression_run()
    stored = json.loads((DATA / "regression_short.json").read_text())
    np.testing.assert_allclose(log.position_m, np.array(stored["position_m"]), atol=0.05)
    assert all(r.status is not PlanStatus.DEADLINE for r in log.results)


@pytest.mark.parametrize("home_alt_m", [0.0, 1500.0])
def test_planner_and_mission_book_harvest_above_sea_level(monkeypatch, home_alt_m):
    """Two homes of different elevation: the SCA's solar line and the mission's booked
    harvest are (5) at height + home altitude."""
    from planner.power import solar_power_amsl_w

    sc = short_mission_scenario()
    sc = replace(sc, vehicle=replace(sc.vehicle, home_alt_m=home_alt_m),
                 planner=replace(sc.planner, horizon=10))
    seen = []
    solve = SubProblem.solve

    def spy(self, lin, time_limit_s=None):
        seen.append(lin)
        return solve(self, lin, time_limit_s)

    monkeypatch.setattr(SubProblem, "solve", spy)
    log = run_mission(sc, slots=3, max_iter=2)
    np.testing.assert_allclose(log.harvest_w,
                               solar_power_amsl_w(log.position_m[:-1, 2] + home_alt_m,
                                                  sc.vehicle.solar))
    z0 = float(seen[0].q0[2])
    line = seen[0].solar_slope_w_m * z0 + seen[0].solar_intercept_w
    assert line == pytest.approx(float(solar_power_amsl_w(z0 + home_alt_m, sc.vehicle.solar)),
                                 abs=0.05)
    summary = summarize(log, sc)
    assert summary["harvested_J"] == pytest.approx(float(np.sum(log.harvest_w)) * log.slot_s)


# regenerate the stored run: PYTHONPATH=tests python tests/unit/test_planner.py
if __name__ == "__main__":
    log = regression_run()
    DATA.mkdir(exist_ok=True)
    (DATA / "regression_short.json").write_text(json.dumps({
        "position_m": log.position_m.round(6).tolist(),
        "velocity_m_s": log.velocity_m_s.round(6).tolist(),
        "energy_J": float(np.sum(log.power_w) * log.slot_s)}, indent=1))
