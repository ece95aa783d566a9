"""The graded time grid (planner/grid.py) against the physics: stage points are the
exact integration of the dynamics, the returned plan lives on the uniform slots and keeps
every hard bound of the exact model at every slot point, the program's energy matches
the exact energy of the plan it returns; and load shedding (planner/shedding.py) moves
to coarser grids under overload, says so, and comes back."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from planner.grid import Grid, graded_stage_slots, shed_grids, stage_point_pads
from planner.mission import run_mission
from planner.mpc import MpcPlanner
from planner.power import propulsion_power_w
from planner.sca import rollout
from planner.settings import PlannerSettings, SettingsError
from planner.shedding import LoadShedder
from planner.slotscore import score_plan
from planner.summary import summarize
from planner.types import MonitorState, PlanStatus, TargetForecast
from service.scenario_files import load_scenario

DT = 0.2


def test_graded_stages_lengthen_with_the_lead_and_cover_the_horizon():
    n = graded_stage_slots(100, 10, 5)
    assert n.sum() == 100 and n[0] == 1
    assert np.all(n[:10] == 1) and np.all(np.diff(n[:-1]) >= 0) and n.max() == 5
    start = np.cumsum(n) - n
    # a stage starting s slots ahead lasts min(5, 1 + s // 10) slots (the last one cut)
    np.testing.assert_array_equal(n[:-1], np.minimum(5, 1 + start[:-1] // 10))
    assert Grid.graded(100, DT, 10, 5).stages == n.size < 40
    with pytest.raises(ValueError):
        Grid(DT, np.array([2, 1, 1]))  # the executed slot must stay one slot


def test_stage_rollout_is_the_uniform_rollout_at_the_stage_points():
    rng = np.random.default_rng(3)
    grid = Grid.graded(60, DT, 4, 6)
    a = rng.normal(0.0, 1.0, (grid.stages, 3))
    q0, v0 = np.array([1.0, 2.0, 105.0]), np.array([9.0, 1.0, 0.5])
    pos, vel = grid.rollout(q0, v0, a)
    uni = rollout(q0, v0, grid.to_uniform(a), DT)
    ends = np.concatenate([[0], grid.end_slot])
    np.testing.assert_allclose(uni.position_m[ends], pos, atol=1e-9)
    np.testing.assert_allclose(uni.velocity_m_s[ends], vel, atol=1e-9)
    qf, vf = grid.expand(pos, vel, a)
    np.testing.assert_allclose(qf, uni.position_m, atol=1e-9)
    np.testing.assert_allclose(vf, uni.velocity_m_s, atol=1e-9)
    np.testing.assert_allclose(grid.to_stages(grid.to_uniform(a)), a)


def test_shed_grids_are_ever_coarser():
    grids = shed_grids(100, DT, 10, 5, uniform=False, levels=2)
    stages = [g.stages for g in grids]
    assert len(stages) == 3 and stages[0] > stages[1] > stages[2] >= 2
    assert all(g.horizon == 100 for g in grids)
    uniform = shed_grids(100, DT, 10, 5, uniform=True, levels=1)
    assert [g.stages for g in uniform] == [100, stages[0]]


def test_settings_reject_a_bad_grid():
    with pytest.raises(SettingsError, match="planner.grid"):
        PlannerSettings(grid="coarse")
    with pytest.raises(SettingsError, match="grid_fine_slots"):
        PlannerSettings(grid_fine_slots=0)
    with pytest.raises(SettingsError, match="recover_load_fraction"):
        PlannerSettings(shed_load_fraction=0.5, recover_load_fraction=0.6)


def _case(horizon: int = 40):
    sc = load_scenario("paper-sinusoid")
    st = dataclasses.replace(sc.planner, horizon=horizon, grid_fine_slots=4,
                             grid_coarse_slots=5, shed_levels=0)
    q0 = np.array([sc.start.x_m, sc.start.y_m, sc.start.z_m])
    v0 = np.array([sc.start.vx_m_s, sc.start.vy_m_s, sc.start.vz_m_s])
    t = DT * np.arange(1, horizon + 1)
    # a target climbing and turning: the graded stages must follow it between points
    b = np.column_stack([9.0 * t, 6.0 * np.sin(0.4 * t), 100.0 + 0.3 * t])
    return sc, st, MonitorState(0.0, q0, v0, 4000.0), TargetForecast(t, b, np.full(horizon,
                                                                                  0.3))


def test_graded_plan_is_on_the_slots_and_keeps_the_exact_bounds_at_every_slot():
    sc, st, state, forecast = _case()
    mpc = MpcPlanner(st, sc.vehicle)
    assert mpc.sub.coarse and mpc.sub.problem.is_dcp(dpp=True)
    result = mpc.step(state, forecast, max_iter=40)
    assert result.ok and result.grid_stages == mpc.grids[0].stages < 40
    plan = result.plan
    assert plan.horizon == 40 and plan.position_m.shape == (41, 3)
    # constant acceleration within each stage: the exact integration over its length
    for k, n in zip(mpc.grids[0].end_slot - mpc.grids[0].slots, mpc.grids[0].slots,
                    strict=True):
        np.testing.assert_allclose(plan.accel_m_s2[k:k + n], plan.accel_m_s2[k:k + 1]
                                   .repeat(n, axis=0))
    again = rollout(state.position_m, state.velocity_m_s, plan.accel_m_s2, DT)
    np.testing.assert_allclose(again.position_m, plan.position_m, atol=1e-9)
    # the hard bounds of the exact model at every slot point, inside coarse stages too
    score = score_plan(plan, state, forecast, st, sc.vehicle)
    assert score.violation <= 1e-6
    af = sc.vehicle.airframe
    speed = np.linalg.norm(plan.velocity_m_s[1:], axis=1)
    assert np.all(speed >= af.v_min_m_s - 1e-6) and np.all(speed <= af.v_max_m_s + 1e-6)
    assert np.all(plan.position_m[1:, 2] >= st.z_min_m - 1e-6)
    # the program's energy: the exact energy of the plan on the slots, to a few percent
    # (a coarse stage's power is taken at its slots' mean velocity)
    exact_j = float(np.sum(propulsion_power_w(plan.velocity_m_s[:-1], plan.accel_m_s2, af))
                    * DT)
    assert result.energy_j == pytest.approx(exact_j, rel=0.03)


def test_stage_point_pads_hold_the_bounds_inside_a_coarse_stage():
    """Random coarse stages (constant |a| <= a_max over h): wherever both ends keep the
    padded bounds, every slot point inside keeps the exact ones (altitude, speed floor,
    climb, dive on |v|); without the pads some stage breaks each of them in between."""
    af = load_scenario("demo").vehicle.airframe
    grid = Grid(DT, np.array([1, 5, 5]))
    pads = stage_point_pads(grid, af, af.a_max_m_s2)
    assert pads.altitude_m[0] > 0 and pads.altitude_m[0] == pads.altitude_m[1]
    rng = np.random.default_rng(7)
    h = 5 * DT
    tau = DT * np.arange(1, 5)  # the slot points inside the stage
    broke_padded, broke_bare = set(), set()
    for _ in range(4000):
        a = rng.normal(size=3)
        a *= af.a_max_m_s2 * rng.uniform(0.5, 1.0) / np.linalg.norm(a)
        v0 = rng.normal(size=3) * rng.uniform(af.v_min_m_s, 3 * af.v_min_m_s)
        z0 = rng.uniform(-0.3, 0.3)
        v = v0 + np.outer(np.append(tau, h), a)
        z = z0 + v0[2] * np.append(tau, h) + 0.5 * a[2] * np.append(tau, h) ** 2
        sp = np.linalg.norm(np.vstack([v0, v]), axis=1)
        vz = np.append(v0[2], v[:, 2])
        ends = [0, -1]
        for padded, broke in ((True, broke_padded), (False, broke_bare)):
            pz, pv, pc, pd = ((pads.altitude_m[1], pads.speed_m_s[1], pads.climb_m_s[1],
                               pads.dive_m_s[1]) if padded else (0.0, 0.0, 0.0, 0.0))
            zz = np.append(z0, z)
            if np.all(zz[ends] >= pz):
                broke.update({"floor"} if np.any(zz[1:-1] < -1e-12) else set())
            if np.all(sp[ends] >= af.v_min_m_s + pv):
                broke.update({"speed"} if np.any(sp[1:-1] < af.v_min_m_s - 1e-12) else set())
            if np.all(vz[ends] + pc <= af.sin_climb_max * sp[ends]):
                inside = vz[1:-1] - af.sin_climb_max * sp[1:-1]
                broke.update({"climb"} if np.any(inside > 1e-12) else set())
            if np.all(-vz[ends] + pd <= af.sin_dive_max * sp[ends]):
                inside = -vz[1:-1] - af.sin_dive_max * sp[1:-1]
                broke.update({"dive"} if np.any(inside > 1e-12) else set())
    assert broke_padded == set(), broke_padded
    assert "floor" in broke_bare, broke_bare
    # the speed pad is tight: a turn of the velocity by l = a_max h across the stage,
    # ends at v_min + pad, passes exactly v_min at the stage's middle (bare: below it)
    half = 0.5 * af.a_max_m_s2 * h
    for end_speed, middle in ((af.v_min_m_s + pads.speed_m_s[1], af.v_min_m_s),
                              (af.v_min_m_s, np.sqrt(af.v_min_m_s**2 - half**2))):
        v0 = np.array([np.sqrt(end_speed**2 - half**2), -half, 0.0])
        mid = v0 + 0.5 * h * np.array([0.0, 2 * half / h, 0.0])
        assert np.linalg.norm(mid) == pytest.approx(middle, abs=1e-9)


def test_graded_and_uniform_slot_plans_agree_on_the_first_slot():
    """Both grids converged on the same slot: the executed first slot (exact on both),
    the energy and the disguise on the slot's exact problem are close; the graded plan
    leaves the band a little between its coarse stage points (the band's upper edge is
    held at the stage points only), which the exact score charges at 200 J/m."""
    sc, st, state, forecast = _case()
    plans = {}
    for grid in ("uniform", "graded"):
        mpc = MpcPlanner(dataclasses.replace(st, grid=grid), sc.vehicle)
        r = mpc.step(state, forecast, max_iter=200, tol=1e-6)
        plans[grid] = (r.plan, score_plan(r.plan, state, forecast, st, sc.vehicle))
    (pu, su), (pg, sg) = plans["uniform"], plans["graded"]
    assert sg.feasible() and su.feasible()
    assert sg.energy_j == pytest.approx(su.energy_j, rel=0.03)
    assert sg.disguise_m2 == pytest.approx(su.disguise_m2, rel=0.03)
    assert sg.slack_dist_max_m < 0.5
    assert abs(sg.objective_j - su.objective_j) <= 0.15 * su.energy_j
    assert np.linalg.norm(pg.accel_m_s2[0] - pu.accel_m_s2[0]) < 0.5


def test_graded_closed_loop_has_no_exact_violations_and_books_energy():
    sc = load_scenario("paper-linear")
    sc = dataclasses.replace(sc, planner=dataclasses.replace(sc.planner, time_budget_s=None))
    log = run_mission(sc, slots=40)
    summary = summarize(log, sc, "fixed-wing")
    assert all(r.grid_stages < sc.planner.horizon for r in log.results)
    for key, excess in summary["violations"].items():
        assert excess <= 1e-5, key
    assert summary["fallback_slots"] == 0
    assert summary["battery_final_J"] == pytest.approx(
        log.battery_j[0] - summary["energy_used_J"] + summary["harvested_J"])


def test_uniform_setting_keeps_one_stage_per_slot():
    sc, st, state, forecast = _case(horizon=20)
    mpc = MpcPlanner(dataclasses.replace(st, grid="uniform"), sc.vehicle)
    assert not mpc.sub.coarse and mpc.sub.L == 20
    assert mpc.step(state, forecast, max_iter=3).grid_stages == 20


def test_shedder_levels_follow_the_load():
    st = PlannerSettings(shed_after_slots=2, recover_after_slots=3)
    shed = LoadShedder((33, 19, 11), st)
    for _ in range(2):
        shed.update(0.14, False, 0.15)
    assert shed.level == 1 and "19-stage" in shed.reason
    shed.update(0.01, True, 0.15)  # a slot that ran out of time counts as over
    shed.update(0.01, True, 0.15)
    assert shed.level == 2
    shed.update(0.05, True, 0.15)
    assert shed.level == 2  # no level beyond the coarsest
    for _ in range(3):  # 0.03 s at 11 stages is 0.052 s at 19: under half the budget
        shed.update(0.03, False, 0.15)
    assert shed.level == 1
    for _ in range(3):  # 0.05 s at 19 stages is 0.087 s at 33: over half, stay
        shed.update(0.05, False, 0.15)
    assert shed.level == 1
    for _ in range(3):
        shed.update(0.02, False, 0.15)
    assert shed.level == 0 and shed.reason == ""
    shed.update(1.0, True, None)  # no budget: nothing to shed against
    assert shed.level == 0


def test_planner_sheds_under_a_tiny_budget_reports_it_and_comes_back():
    sc, st, state, forecast = _case()
    st = dataclasses.replace(st, shed_levels=2, shed_after_slots=2, recover_after_slots=3)
    mpc = MpcPlanner(st, sc.vehicle)
    assert len(mpc.grids) == 3
    first = mpc.step(state, forecast)  # the cold start (its own budget)
    assert first.shed_level == 0

    def fly(n: int, budget_s: float) -> list:
        nonlocal state
        mpc.settings = dataclasses.replace(st, time_budget_s=budget_s)
        out = []
        for _ in range(n):
            state = MonitorState(state.t_s + DT, mpc._previous_plan.position_m[1],
                                 mpc._previous_plan.velocity_m_s[1], state.battery_j)
            out.append(mpc.step(state, forecast))
        return out

    starved = fly(6, 1e-5)  # no solve can finish: every slot falls back
    assert all(r.status is PlanStatus.FALLBACK for r in starved)
    levels = [r.shed_level for r in starved]
    assert levels[0] == 0 and levels[-1] == 2 and levels == sorted(levels)
    assert "load shed" in starved[-1].message
    assert starved[-1].grid_stages == mpc.grids[2].stages
    relieved = fly(12, 5.0)  # budget met again: back one level per 3 easy slots
    assert relieved[-1].shed_level == 0 and relieved[-1].ok
    assert "load shed" not in relieved[-1].message
    assert all(r.status is not PlanStatus.FALLBACK for r in relieved)
