"""The fixed-wing acceleration envelope (planner/envelope.py): the exact check, the
program's linear rows about the reference direction, SCA plans checked on the exact model,
the isotropic model unchanged for the paper's scenarios, and the orbit verdict."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from planner.envelope import (
    components,
    envelope_excess,
    envelope_of,
    lateral_limit_m_s2,
    orbit_check,
    orbit_check_for,
    path_frame,
    project,
)
from planner.mpc import MpcPlanner
from planner.problem import SubProblem
from planner.sca import rollout, rollout_in_envelope
from planner.settings import FixedWingSettings, PlannerSettings, SettingsError, VehicleModel
from planner.slotscore import score_plan
from planner.types import MonitorState, TargetForecast
from service.scenario_files import load_scenario


def _fixed_wing(**kw) -> FixedWingSettings:
    base = dict(accel_model="fixed-wing", a_max_m_s2=15.0, v_min_m_s=11.0)
    base.update(kw)
    return dataclasses.replace(FixedWingSettings(), **base)


def test_path_frame_is_orthonormal_and_h_is_horizontal():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(200, 3)) * [10, 10, 3]
    t, h, n = path_frame(v)
    for x in (t, h, n):
        assert np.allclose(np.linalg.norm(x, axis=1), 1.0)
    assert np.allclose(np.sum(t * h, 1), 0) and np.allclose(np.sum(t * n, 1), 0)
    assert np.allclose(np.sum(h * n, 1), 0) and np.allclose(h[:, 2], 0)
    assert np.all(n[:, 2] > 0)  # the normal points up


def test_lateral_limit_is_the_bank_and_the_stall_margin():
    af = _fixed_wing()
    assert lateral_limit_m_s2(af) == pytest.approx(af.gravity_m_s2 * math.tan(math.radians(55)))
    stalled = _fixed_wing(stall_speed_m_s=10.0, bank_max_deg=80.0)
    n = (11.0 / 10.0) ** 2
    assert lateral_limit_m_s2(stalled) == pytest.approx(9.8 * math.sqrt(n * n - 1))
    # faster, the wing lifts more: the program's constant (at v_min) is inside the exact set
    assert np.all(np.diff(lateral_limit_m_s2(stalled, np.linspace(11, 30, 20))) >= 0)
    with pytest.raises(SettingsError, match="stall_speed_m_s"):
        _fixed_wing(stall_speed_m_s=12.0)


def test_linear_rows_about_the_reference_are_the_exact_set_there():
    """About the reference direction the program's box is the exact envelope: a point
    is inside one iff inside the other (the rows are the exact components there)."""
    af = _fixed_wing()
    env = envelope_of(af)
    rng = np.random.default_rng(1)
    v = rng.normal(size=(500, 3)) * [12, 12, 2] + [5, 0, 0]
    v *= np.maximum(11.5 / np.linalg.norm(v, axis=1), 1.0)[:, None]  # above v_min
    a = rng.normal(size=(500, 3)) * [2, 10, 2]
    t, h, n = path_frame(v)
    rows = np.stack([np.sum(a * t, 1) - env.along_max, -np.sum(a * t, 1) - env.brake_max,
                     np.abs(np.sum(a * h, 1)) - env.lateral_max,
                     np.abs(np.sum(a * n, 1)) - env.normal_max], 1).max(1)
    inside_program = rows <= 0
    inside_exact = envelope_excess(v, a, af) <= 0
    assert np.array_equal(inside_program, inside_exact)
    assert 50 < inside_exact.sum() < 450  # both kinds of point are drawn


def test_linear_rows_are_conservative_with_the_stall_margin():
    af = _fixed_wing(stall_speed_m_s=9.0, bank_max_deg=80.0)
    env = envelope_of(af)
    rng = np.random.default_rng(2)
    v = rng.normal(size=(400, 3)) * [10, 10, 1]
    v *= (rng.uniform(11, 25, 400) / np.linalg.norm(v, axis=1))[:, None]
    a = project(v, rng.normal(size=(400, 3)) * [3, 20, 3], env)  # inside the program's box
    assert np.max(envelope_excess(v, a, af)) <= 1e-9


def test_project_is_the_nearest_point_of_the_box():
    env = envelope_of(_fixed_wing())
    v = np.array([14.0, 3.0, 1.0])
    t, h, n = path_frame(v)
    p = project(v, 5.0 * t - 30.0 * h + 4.0 * n, env)
    along, lat, nrm = components(v, p)
    assert along == pytest.approx(env.along_max, rel=1e-6)
    assert lat == pytest.approx(-env.lateral_max, rel=1e-6)
    assert nrm == pytest.approx(env.normal_max, rel=1e-6)
    inside = np.array([0.5, 1.0, -0.5])
    assert np.allclose(project(v, inside, env), inside)


def _state_and_forecast(slots: int, turn: bool):
    """A target at 14 m/s east that turns north at 90 degrees after 2 s (or goes on)."""
    dt = 0.2
    t = dt * np.arange(1, slots + 1)
    pos = np.zeros((slots, 3))
    pos[:, 2] = 100.0
    straight = 14.0 * t
    if turn:
        corner = 2.0
        pos[:, 0] = np.where(t < corner, straight, 14.0 * corner)
        pos[:, 1] = np.where(t < corner, 0.0, 14.0 * (t - corner))
    else:
        pos[:, 0] = straight
    state = MonitorState(0.0, np.array([-10.0, 0.0, 102.0]), np.array([14.0, 0.0, 0.0]),
                         4000.0)
    return state, TargetForecast(t_s=t, position_m=pos, sigma_m=np.zeros(slots))


@pytest.mark.parametrize("grid", ["uniform", "graded"])
def test_sca_plan_keeps_the_exact_envelope(grid):
    """A plan from the SCA with the fixed-wing model, rolled out on the exact dynamics,
    keeps the envelope in each slot's own frame: exactly on the slot flown now, and
    within tolerance on the slots the program resolves one by one once converged."""
    L = 40
    st = dataclasses.replace(PlannerSettings(), horizon=L, grid=grid, d_min_m=3.0,
                             d_max_m=20.0, time_budget_s=None)
    vehicle = VehicleModel(airframe=_fixed_wing())
    planner = MpcPlanner(st, vehicle)
    state, forecast = _state_and_forecast(L, turn=True)
    result = planner.step(state, forecast, max_iter=40)
    assert result.ok
    plan = result.plan
    again = rollout(state.position_m, state.velocity_m_s, plan.accel_m_s2, st.slot_s)
    assert np.allclose(again.position_m, plan.position_m)
    excess = envelope_excess(plan.velocity_m_s[:-1], plan.accel_m_s2, vehicle.airframe)
    assert excess[0] <= 1e-6
    fine = L if grid == "uniform" else st.grid_fine_slots
    assert np.max(excess[:fine]) <= 0.05, np.max(excess[:fine])
    # the corner is turned by banking: more lateral acceleration than the old ball of 2
    _, lat, _ = components(plan.velocity_m_s[:-1], plan.accel_m_s2)
    assert np.max(np.abs(lat)) > 3.0
    score = score_plan(plan, state, forecast, st, vehicle)
    assert score.feasible(1e-6)
    assert score.envelope_excess_m_s2 == pytest.approx(float(np.max(excess)))


def test_scorer_flags_an_executed_slot_outside_the_envelope():
    L = 20
    st = dataclasses.replace(PlannerSettings(), horizon=L)
    vehicle = VehicleModel(airframe=_fixed_wing())
    state, forecast = _state_and_forecast(L, turn=False)
    accel = np.zeros((L, 3))
    accel[0] = [3.0, 0.0, 0.0]  # 3 m/s^2 of thrust along the path: over 2.0
    plan = rollout(state.position_m, state.velocity_m_s, accel, st.slot_s)
    score = score_plan(plan, state, forecast, st, vehicle)
    assert score.violation == pytest.approx(1.0)
    kept = rollout_in_envelope(state.position_m, state.velocity_m_s, accel, st.slot_s,
                               envelope_of(vehicle.airframe), vehicle.airframe.a_max_m_s2)
    assert np.max(envelope_excess(kept.velocity_m_s[:-1], kept.accel_m_s2,
                                  vehicle.airframe)) <= 1e-9
    # the isotropic model does not know the envelope: 3 m/s^2 is inside its ball of 4
    iso = VehicleModel(airframe=dataclasses.replace(_fixed_wing(), accel_model="isotropic",
                                                    a_max_m_s2=4.0))
    assert score_plan(plan, state, forecast, st, iso).violation == 0.0


@pytest.mark.parametrize("name", ["paper-linear", "paper-linear-90s", "paper-sinusoid",
                                  "paper-random"])
def test_paper_scenarios_keep_the_isotropic_ball(name):
    sc = load_scenario(name)
    assert sc.vehicle.airframe.accel_model == "isotropic"
    assert envelope_of(sc.vehicle.airframe) is None
    sub = SubProblem(sc.planner, sc.vehicle)
    assert sub.envelope is None and not hasattr(sub, "Et")
    # the ball is a cone per stage, as before the envelope existed
    socs = [c for c in sub.problem.constraints if type(c).__name__ == "SOC"]
    norms = [c for c in sub.problem.constraints
             if "norm" in str(c.args[0]).lower() and c.args[0].shape == (sub.L,)]
    assert socs and len(norms) >= 2  # |a| <= a_max and |v| <= v_max


def test_fixed_wing_program_drops_the_redundant_ball():
    st = PlannerSettings()
    wide = SubProblem(st, VehicleModel(airframe=_fixed_wing(a_max_m_s2=15.0)))
    tight = SubProblem(st, VehicleModel(airframe=_fixed_wing(a_max_m_s2=5.0)))
    cones = [sum(1 for c in s.problem.constraints if "norm" in str(c.args[0]).lower()
                 and c.args[0].shape == (s.L,)) for s in (wide, tight)]
    assert cones[1] == cones[0] + 1


def test_orbit_check():
    # 11 m/s at 14 m/s^2: the tightest turn is 8.6 m, inside a 20 m band
    ok = orbit_check(11.0, 9.8 * math.tan(math.radians(55)), 3.0, 20.0)
    assert ok.admitted and ok.radius_min_m == pytest.approx(121 / 13.9958, rel=1e-4)
    assert ok.height_max_m == pytest.approx(math.sqrt(400 - ok.radius_min_m**2))
    assert "can be orbited" in ok.message
    # the same aircraft 19 m above the target: sqrt(8.6^2 + 19^2) > 20
    assert not orbit_check(11.0, 13.9958, 3.0, 20.0, height_offset_m=19.0).admitted
    # the isotropic 2 m/s^2: the tightest turn at 11 m/s is 60.5 m
    no = orbit_check(11.0, 2.0, 3.0, 20.0)
    assert not no.admitted and math.isnan(no.height_max_m) and "cannot" in no.message
    assert orbit_check_for(_fixed_wing(), 3.0, 20.0).admitted
    with pytest.raises(ValueError):
        orbit_check(0.0, 2.0, 3.0, 20.0)


def test_daemon_caps_the_planners_bank_at_the_autopilots():
    from service.daemon.limits import envelope_from, orbit_note, planning_airframe

    af = _fixed_wing(bank_max_deg=55.0)
    env = envelope_from("ardupilot", {"ROLL_LIMIT_DEG": 35.0, "AIRSPEED_MIN": 10.0}, af)
    planned = planning_airframe(af, env)
    assert planned.bank_max_deg == 35.0
    assert envelope_of(planned).lateral_max == pytest.approx(9.8 * math.tan(math.radians(35)))
    # the ball stays outside the envelope's box (no cap of the turn by a_max)
    assert planned.a_max_m_s2 == pytest.approx(envelope_of(planned).magnitude_max)
    # a looser autopilot does not widen the configured bank
    loose = planning_airframe(af, envelope_from("ardupilot", {"ROLL_LIMIT_DEG": 65.0}, af))
    assert loose.bank_max_deg == 55.0
    # the isotropic model keeps its ball, capped by the bank's level turn as before
    iso = dataclasses.replace(af, accel_model="isotropic", a_max_m_s2=20.0)
    assert planning_airframe(iso, env).a_max_m_s2 == pytest.approx(
        9.8 * math.tan(math.radians(35)))
    # at 35 degrees and v_min 12 m/s the tightest turn is 21 m: no orbit in a 20 m band
    assert "cannot" in orbit_note(planned, 3.0, 20.0) and "21.0 m" in orbit_note(planned, 3, 20)
    assert "can be orbited" in orbit_note(loose, 3.0, 20.0)
