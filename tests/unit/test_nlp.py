"""planner/nlp.py: the staged NLP (fatrop) against the exact constraints, its warm start
and the IPOPT reference on small horizons."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("casadi")

from planner.nlp import NlpOptions, NlpPlanner  # noqa: E402
from planner.sca import clip_accel, rollout  # noqa: E402
from planner.settings import PlannerSettings, VehicleModel  # noqa: E402
from planner.slotscore import score_plan  # noqa: E402
from planner.types import MonitorState, PlanStatus, TargetForecast  # noqa: E402

L = 20
DT = 0.2


def _slot(turn: float = 0.0, speed: float = 10.0) -> tuple[MonitorState, TargetForecast]:
    """A slot 12 m behind and 4 m above a target flying east at ``speed`` (``turn``:
    the target's northward acceleration, m/s^2: it curves north, or south if < 0)."""
    q0, v0 = np.array([0.0, 0.0, 104.0]), np.array([11.0, 0.0, 0.0])
    t = DT * np.arange(1, L + 1)
    pos = np.column_stack([12.0 + speed * t, 0.5 * turn * t**2, np.full(L, 99.0)])
    return MonitorState(0.0, q0, v0, 4000.0), TargetForecast(t, pos, np.full(L, 0.5))


def _planner(solver: str = "fatrop", **kw) -> tuple[NlpPlanner, PlannerSettings, VehicleModel]:
    st, vehicle = PlannerSettings(horizon=L, time_budget_s=None), VehicleModel()
    return NlpPlanner(st, vehicle, L, options=NlpOptions(solver=solver, **kw)), st, vehicle


def _exact_violation(plan, st: PlannerSettings, vehicle: VehicleModel) -> float:
    """Worst violation of the hard bounds of (12), computed here from the plan's arrays
    (not through slotscore): acceleration ball, speed range, climb and dive, altitude."""
    af = vehicle.airframe
    v, a, q = plan.velocity_m_s[1:], plan.accel_m_s2, plan.position_m[1:]
    speed = np.linalg.norm(v, axis=1)
    return float(max(0.0, *(np.linalg.norm(a, axis=1) - af.a_max_m_s2),
                     *(speed - af.v_max_m_s), *(af.v_min_m_s - speed),
                     *(v[:, 2] - af.sin_climb_max * speed),
                     *(-v[:, 2] - af.sin_dive_max * speed),
                     *(st.z_min_m - q[:, 2]), *(q[:, 2] - st.z_max_m)))


def test_primal_vector_follows_the_declared_stage_order():
    """The flat primal vector (set and read in one call) holds x_k, u_k where Opti
    declared them: the warm start set through it reads back per stage."""
    nlp, _, _ = _planner()
    state, forecast = _slot()
    x, u, _ = nlp.initial_guess(state, forecast, 0.1 * np.ones((L, 3)))
    opti = nlp._opti
    opti.set_initial(opti.x, nlp.flat_primal(x, u))
    for k in (0, 7, L - 1):
        np.testing.assert_allclose(np.ravel(opti.value(nlp._xs[k], opti.initial())), x[k])
        np.testing.assert_allclose(np.ravel(opti.value(nlp._us[k], opti.initial())), u[k])
    np.testing.assert_allclose(nlp._accel_of(nlp.flat_primal(x, u)), u[:, 0:3])


@pytest.mark.parametrize("turn", [0.0, 0.8])
def test_fatrop_finds_the_stages_and_its_plan_keeps_the_exact_constraints(turn):
    nlp, st, vehicle = _planner()
    state, forecast = _slot(turn)
    result = nlp.cold_solve(state, forecast, np.zeros((L, 3)))
    # structure detection saw L + 1 stages (a constraint coupling stages would break it)
    assert nlp._opti.stats()["N"] == L + 1
    assert result.status is PlanStatus.CONVERGED, result.message
    plan = result.plan
    # the executed plan is the exact rollout of its accelerations from the state
    again = rollout(np.asarray(state.position_m), np.asarray(state.velocity_m_s),
                    plan.accel_m_s2, st.slot_s)
    np.testing.assert_allclose(again.position_m, plan.position_m, atol=1e-9)
    assert _exact_violation(plan, st, vehicle) <= 1e-6
    assert result.slack_energy_j == 0.0  # 4 kJ is plenty for 4 s
    # a converged plan beats constant velocity on the slot's objective by a wide margin
    straight = score_plan(rollout(np.asarray(state.position_m), np.asarray(state.velocity_m_s),
                                  np.zeros((L, 3)), st.slot_s), state, forecast, st, vehicle)
    assert result.objective_j < straight.objective_j - 100.0


def test_plan_is_no_worse_than_its_warm_start():
    """The returned plan is the solver's iterate only if it keeps every hard bound and
    is no worse than the warm start, else the warm start itself. From a feasible warm
    start (the converged plan, its accelerations scaled by 0.8) the returned objective
    never exceeds the warm start's, converged or stopped after 2 iterations. From the
    converged plan shifted by one slot onto the next slot (its zero tail dives through
    the floor: infeasible), the result keeps every bound or is the warm start with
    status fallback."""
    nlp, st, vehicle = _planner()
    state, forecast = _slot(turn=0.8)
    first = nlp.cold_solve(state, forecast, np.zeros((L, 3)))

    def score(s, f, accel):
        plan = rollout(s.position_m, s.velocity_m_s,
                       clip_accel(accel, vehicle.airframe.a_max_m_s2), st.slot_s)
        return score_plan(plan, s, f, st, vehicle)

    scaled = 0.8 * first.plan.accel_m_s2
    warm_score = score(state, forecast, scaled)
    assert warm_score.feasible() and warm_score.objective_j > first.objective_j + 1.0
    for options in (NlpOptions(), NlpOptions(max_iter=2)):
        result = NlpPlanner(st, vehicle, L, options=options).solve(state, forecast, scaled)
        assert result.objective_j <= warm_score.objective_j + 1e-9, options
        assert _exact_violation(result.plan, st, vehicle) <= 1e-6

    shifted = np.vstack([first.plan.accel_m_s2[1:], np.zeros((1, 3))])
    nxt = MonitorState(DT, first.plan.position_m[1], first.plan.velocity_m_s[1], 3900.0)
    fc = TargetForecast(forecast.t_s + DT, forecast.position_m + [2.0, 0.0, 0.0],
                        forecast.sigma_m)
    assert not score(nxt, fc, shifted).feasible()
    for options in (NlpOptions(), NlpOptions(max_iter=2)):
        result = NlpPlanner(st, vehicle, L, options=options).solve(nxt, fc, shifted)
        if result.status is PlanStatus.FALLBACK:
            np.testing.assert_allclose(result.plan.accel_m_s2, shifted)
        else:
            assert _exact_violation(result.plan, st, vehicle) <= 1e-6, options


@pytest.mark.parametrize(("turn", "speed"), [(0.8, 10.0), (-0.6, 9.0)])
def test_staged_fatrop_reaches_the_ipopt_optimum_on_a_small_horizon(turn, speed):
    """The same problem solved by fatrop (scaled objective, tol 1e-6 on it) and by IPOPT
    (tol 1e-8) from the same start lands on the same optimum. Tolerance: fatrop's
    stopping test bounds the scaled dual infeasibility by 1e-6, i.e. 1e-3 J per unit
    change of a variable in the unscaled objective; over 20 stages of O(1) changes that
    is well under 0.1 J, so 0.5 J on the objective (here -60 to -140 J) and 0.05 m on
    the positions leave room for round-off only, not for another local optimum or a
    stalled solve. (On the straight slot of the test above both solvers need 800+
    iterations and agree to 0.3 J but not on the accelerations: the optimum switches
    between two acceleration directions within one slot and is flat in the switch.)"""
    state, forecast = _slot(turn, speed)
    fat, _, _ = _planner("fatrop", tol=1e-6)
    ipo, _, _ = _planner("ipopt", tol=1e-8, warm_duals=False)
    a = fat.cold_solve(state, forecast, np.zeros((L, 3)))
    b = ipo.cold_solve(state, forecast, np.zeros((L, 3)))
    assert a.status is PlanStatus.CONVERGED and b.status is PlanStatus.CONVERGED
    assert abs(a.objective_j - b.objective_j) <= 0.5, (a.objective_j, b.objective_j)
    assert np.max(np.abs(a.plan.position_m - b.plan.position_m)) <= 0.05


def test_options_are_checked():
    with pytest.raises(ValueError, match="solver"):
        NlpOptions(solver="snopt")
    with pytest.raises(ValueError, match="objective_scale"):
        NlpOptions(objective_scale=0.0)
    with pytest.raises(ValueError):
        NlpOptions(max_iter=0)
    with pytest.raises(ValueError, match="cold start"):
        NlpOptions(cold_start="zeros")


def test_mission_gate_flies_the_chosen_method_and_the_ipopt_reference():
    """service/bench/missions.py's mission gate: the planner's settings carry the method and the
    NLP options to MpcPlanner, and over 2 seeds x 60 slots at L = 10 the fatrop missions
    land within 5 % of the IPOPT-converged ones (both converge every slot; per slot they
    differ by under 5 % at p95, docs/bench.md, so a larger mission gap would mean a
    different planner was flown)."""
    from planner.mpc import MpcPlanner
    from service.bench import missions
    from service.scenario_files import load_scenario

    scenario = load_scenario("paper-linear")
    options = NlpOptions(max_iter=250)  # the reference's cold start (SCA converged)
    flown = missions.with_method(scenario, "nlp", options)
    planner = MpcPlanner(flown.planner, flown.vehicle, horizon=10)
    assert planner.method == "nlp" and planner.nlp.options == options
    row = missions.mission_spread(scenario, horizon=10, seeds=2, method="nlp",
                               nlp_options=options, slots=60)
    assert len(row["planner"]["per_seed"]) == 2 == len(row["reference"]["per_seed"])
    assert all(r["fallbacks"] == 0 for r in row["planner"]["per_seed"])
    assert all(abs(g) < 0.05 for g in row["gap_per_seed"]["objective_J"]), row["gap_per_seed"]
    assert row["reference"]["objective_J"]["std"] >= 0.0


def test_the_daemon_config_key_selects_the_nlp_planner_in_the_worker():
    """`[planner] method = "nlp"` in a daemon config reaches the planning worker: it builds
    the NLP planner and a request comes back as an NLP plan that keeps the exact bounds."""
    from service.daemon import planner_worker as pw
    from service.daemon.config import ConfigError, config_from_mapping

    cfg = config_from_mapping({"planner": {"method": "nlp", "horizon": L}})
    assert cfg.planner.method == "nlp"
    pw._configure(cfg.planner, cfg.vehicle)
    assert pw._PLANNER is not None and pw._PLANNER.nlp is not None
    state, fc = _slot()
    first = pw._solve(pw.PlanRequest(seq=1, t0_s=0.0, position_m=state.position_m,
                                     velocity_m_s=state.velocity_m_s,
                                     battery_j=state.battery_j, forecast=fc, shift=L,
                                     cold_budget_s=5.0))
    assert first.result is not None, first.error
    warm = pw._solve(pw.PlanRequest(seq=2, t0_s=DT, position_m=first.result.plan.position_m[1],
                                    velocity_m_s=first.result.plan.velocity_m_s[1],
                                    battery_j=state.battery_j, forecast=fc, shift=1))
    assert warm.result is not None and warm.result.status is not PlanStatus.FALLBACK, warm
    assert _exact_violation(warm.result.plan, cfg.planner, cfg.vehicle) <= 1e-6
    pw._PLANNER = None
    with pytest.raises(ConfigError, match="method"):
        config_from_mapping({"planner": {"method": "ipopt"}})
