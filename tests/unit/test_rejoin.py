"""The rejoin guidance (planner/rejoin.py) and the bounded cold start (planner/mpc.py).

Checked on the exact models: the plans' hard bounds by ``score_plan`` (the non-convex
problem (12)), the closed loop by planner/mission.py's ``advance`` (the exact power and
dynamics), the braking along the flight path from the plan itself."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from planner.mission import advance
from planner.mpc import COLD_START_MAX_ITER, MpcPlanner
from planner.rejoin import RejoinGate, RejoinTuning, closing_speed_m_s, rejoin_plan
from planner.settings import PlannerSettings, SettingsError
from planner.slotscore import score_plan
from planner.types import MonitorState, PlanStatus, TargetForecast
from service.scenario_files import load_scenario

SC = load_scenario("demo")
ST, VEH = SC.planner, SC.vehicle
DT, L = ST.slot_s, ST.horizon
TARGET_V = np.array([14.0, 0.0, 0.0])


def _forecast(t_s: float) -> TargetForecast:
    """The demo's straight target (14 m/s east at 100 m) from time t_s on."""
    t = t_s + DT * np.arange(1, L + 1)
    return TargetForecast(t - t_s, np.array([0.0, 0.0, 100.0]) + np.outer(t, TARGET_V),
                          np.full(L, 0.5))


def _target(t_s: float) -> np.ndarray:
    return np.array([0.0, 0.0, 100.0]) + t_s * TARGET_V


def _along_decel(plan) -> float:
    v = plan.velocity_m_s[:-1]
    return float(-np.min(np.sum(plan.accel_m_s2 * v, axis=1) / np.linalg.norm(v, axis=1)))


@pytest.mark.parametrize("q0, v0", [
    ((-300.0, 0.0, 102.0), (14.0, 0.0, 0.0)),  # far behind, same heading
    ((-120.0, 60.0, 102.0), (-14.0, 0.0, 0.0)),  # behind and heading away
    ((-250.0, 5.0, 102.0), (28.0, 0.0, 0.0)),  # closing fast
])
def test_rejoin_plans_keep_the_hard_bounds_and_brake_within_the_tuning(q0, v0):
    tuning = RejoinTuning()
    state = MonitorState(0.0, np.array(q0), np.array(v0), VEH.battery.capacity_j)
    fc = _forecast(0.0)
    plan = rejoin_plan(state.position_m, state.velocity_m_s, fc, ST, VEH, tuning)
    assert np.allclose(plan.position_m[0], q0) and np.allclose(plan.velocity_m_s[0], v0)
    score = score_plan(plan, state, fc, ST, VEH)
    assert score.feasible(1e-6), score.violation
    assert _along_decel(plan) <= tuning.brake_m_s2 + 1e-6


def test_closing_speed_can_still_stop_after_the_lag():
    b, vmax = 0.3, 10.0
    for e in (0.5, 5.0, 50.0, 200.0, 2000.0):
        s = closing_speed_m_s(e, b, vmax)
        assert 0.0 <= s <= vmax
        # the distance covered in the lag at s plus the braking distance fits in e
        assert s * s / (2 * b) + s * 2.5 <= e + 1e-9
    assert closing_speed_m_s(0.0, b, vmax) == 0.0


def test_the_gate_has_hysteresis():
    gate = RejoinGate(ST, RejoinTuning(enter_m=30.0, exit_m=5.0, exit_speed_m_s=3.0))
    fc = _forecast(0.0)
    at = _target(0.0)
    assert not gate.update(at + [-40.0, 0, 2], TARGET_V, fc)  # 40 m: outside, not far
    assert gate.update(at + [-60.0, 0, 2], TARGET_V, fc)  # beyond d_max + 30
    assert gate.update(at + [-40.0, 0, 2], TARGET_V, fc)  # still rejoining
    assert gate.update(at + [-15.0, 0, 2], TARGET_V + [6.0, 0, 0], fc)  # too fast yet
    assert not gate.update(at + [-15.0, 0, 2], TARGET_V + [1.0, 0, 0], fc)  # handed back


def test_settings_refuse_a_gate_without_hysteresis():
    with pytest.raises(SettingsError, match="rejoin_enter_m"):
        PlannerSettings(rejoin_enter_m=4.0)
    with pytest.raises(SettingsError, match="rejoin_brake"):
        PlannerSettings(rejoin_brake_m_s2=0.0)
    assert PlannerSettings(rejoin_enter_m=0.0).rejoin_enter_m == 0.0  # off


def _fly(planner: MpcPlanner, q0, v0, slots: int):
    """The closed loop on the exact world: plan, fly the first acceleration."""
    q, v, e = np.array(q0, float), np.array(v0, float), VEH.battery.capacity_j
    dist, statuses = [], []
    for k in range(slots):
        r = planner.step(MonitorState(k * DT, q, v, e), _forecast(k * DT))
        statuses.append(r.status)
        q, v, e = advance(q, v, e, r.plan.accel_m_s2[0], SC, "fixed-wing")
        dist.append(float(np.linalg.norm(q - _target((k + 1) * DT))))
    return np.array(dist), statuses


def test_a_far_start_rejoins_then_the_sca_keeps_the_band():
    """300 m behind: the rejoin plan closes without passing the target, hands back to the
    SCA, and the band holds from then on."""
    p = MpcPlanner(ST, VEH)
    dist, statuses = _fly(p, (-300.0, 0.0, 102.0), (14.0, 0.0, 0.0), 360)
    assert statuses[0] is PlanStatus.REJOIN
    handed = next(k for k, s in enumerate(statuses) if s is not PlanStatus.REJOIN)
    assert all(s is not PlanStatus.REJOIN for s in statuses[handed:])
    assert dist[handed] <= ST.d_max_m + 5.0 + 1.0
    after = dist[handed + 25:]  # 5 s to settle into the tightened band
    assert len(after) > 100  # 20 s and more
    assert np.mean((after >= ST.d_min_m) & (after <= ST.d_max_m)) >= 0.98, after.max()
    assert dist.min() >= ST.d_min_m - 0.5  # never passed through the target


def test_without_the_rejoin_the_far_start_is_the_scas():
    p = MpcPlanner(dataclasses.replace(ST, rejoin_enter_m=0.0), VEH)
    assert p.rejoin is None
    r = p.step(MonitorState(0.0, np.array([-300.0, 0.0, 102.0]), TARGET_V,
                            VEH.battery.capacity_j), _forecast(0.0), max_iter=2)
    assert r.status is not PlanStatus.REJOIN


def test_a_cold_start_budget_stops_the_sca_early_with_a_usable_plan():
    st = dataclasses.replace(ST, grid="uniform")  # the grid whose cold start runs long
    state = MonitorState(0.0, np.array([-10.0, 0.0, 102.0]), TARGET_V, VEH.battery.capacity_j)
    free = MpcPlanner(st, VEH).step(state, _forecast(0.0))
    assert free.iterations >= 50  # the unbudgeted cold start runs long on this problem
    bounded = MpcPlanner(st, VEH).step(state, _forecast(0.0), cold_budget_s=0.3)
    assert bounded.status in (PlanStatus.DEADLINE, PlanStatus.CONVERGED)
    assert 1 <= bounded.iterations < min(free.iterations, COLD_START_MAX_ITER)
    assert score_plan(bounded.plan, state, _forecast(0.0), st, VEH).feasible(1e-6)
    with pytest.raises(ValueError, match="cold_budget_s"):
        MpcPlanner(st, VEH).step(state, _forecast(0.0), cold_budget_s=-1.0)
