"""The direct Clarabel path (planner/fastsolve.py) against the cvxpy path, and the
anytime (deadline-aware) SCA. No timed assertions on speed: that is the bench's job."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

from planner import mpc as planner_mpc
from planner import problem as problem_module
from planner import sca as planner_sca
from planner.fastsolve import ClarabelOptions
from planner.mission import run_mission
from planner.mpc import MpcPlanner
from planner.problem import SolveStatus, SubProblem
from planner.types import MonitorState, PlanStatus
from service.scenario_files import load_scenario

L = 20


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("paper-linear")


@pytest.fixture(scope="module")
def instances(scenario):
    """Real SCA linearisations: the first iterations of a short closed-loop mission."""
    captured = []
    original = SubProblem.solve

    def capture(self, lin, time_limit_s=None):
        captured.append(lin)
        return original(self, lin, time_limit_s)

    problem_module.SubProblem.solve = capture
    try:
        run_mission(scenario, horizon=L, slots=3, max_iter=2)
    finally:
        problem_module.SubProblem.solve = original
    return captured[:: max(1, len(captured) // 4)]


def _pair(scenario, options: ClarabelOptions | None):
    fast = SubProblem(scenario.planner, scenario.vehicle, horizon=L)
    fast.clarabel_options = options
    slow = SubProblem(scenario.planner, scenario.vehicle, horizon=L)
    slow.backend = "cvxpy"
    return fast, slow


def test_same_settings_same_solution(scenario, instances):
    """Same program, same Clarabel settings: the paths agree within the solver
    tolerance, not to rounding (the cvxpy path drops explicit zeros from A, the
    direct path keeps them for in-place updates, so the KKT ordering differs). The
    objective inherits tol_feas times the duals of the elastic penalties (large by
    design), hence 1e-4 relative for a 1e-6 solver tolerance."""
    tol = scenario.planner.solver_tol
    fast, slow = _pair(scenario, ClarabelOptions(tol=tol, refinement_reltol=1e-13,
                                                 refinement_abstol=1e-12))
    assert len(instances) >= 3
    for lin in instances:
        a, b = slow.solve(lin), fast.solve(lin)
        assert a.status is b.status is SolveStatus.OPTIMAL
        assert b.objective_j == pytest.approx(a.objective_j, rel=100 * tol)
        assert b.energy_j == pytest.approx(a.energy_j, rel=100 * tol)
        np.testing.assert_allclose(b.accel_m_s2, a.accel_m_s2, atol=1e-2)
        assert b.slack_dist_m == pytest.approx(a.slack_dist_m, abs=1e-3)
        assert b.slack_energy_j == pytest.approx(a.slack_energy_j, rel=1e-4, abs=1e-3)


def test_default_fast_settings_within_solver_tolerance(scenario, instances):
    """Looser refinement (the default of the fast path) changes the answer only at
    the level of the solver tolerance."""
    fast, slow = _pair(scenario, None)
    for lin in instances:
        a, b = slow.solve(lin), fast.solve(lin)
        assert a.status is b.status
        assert b.objective_j == pytest.approx(a.objective_j, rel=1e-4)
        assert b.energy_j == pytest.approx(a.energy_j, rel=1e-4)
        assert fast._direct.last_iterations >= 1
        assert fast._direct.solver_time_s > 0 and fast._direct.modelling_time_s > 0


def test_in_place_update_matches_fresh_solver(scenario, instances):
    reuse, _ = _pair(scenario, ClarabelOptions(reuse=True))
    fresh, _ = _pair(scenario, ClarabelOptions(reuse=False))
    for lin in instances:
        a, b = reuse.solve(lin), fresh.solve(lin)
        assert a.status is b.status is SolveStatus.OPTIMAL
        assert a.objective_j == pytest.approx(b.objective_j, rel=1e-5)


def test_cut_short_solve_is_a_failed_status_not_an_exception(scenario, instances):
    fast, _ = _pair(scenario, ClarabelOptions(max_iter=2))
    out = fast.solve(instances[0])
    assert not out.ok
    assert out.accel_m_s2 is None
    assert out.status is SolveStatus.MAX_ITERATIONS and not out.status.ok
    # the same solver object recovers on the next, uncapped solve
    fast._direct.options = ClarabelOptions()
    assert fast.solve(instances[0]).ok


def test_options_are_validated():
    with pytest.raises(ValueError, match="max_iter"):
        ClarabelOptions(max_iter=0)
    with pytest.raises(ValueError, match="tolerances"):
        ClarabelOptions(tol=0.0)


def _first_state_and_forecast(scenario):
    from planner.predictor import TargetForecaster
    from planner.targets import TargetTrajectory

    st = scenario.start
    state = MonitorState(0.0, np.array([st.x_m, st.y_m, st.z_m]),
                         np.array([st.vx_m_s, st.vy_m_s, st.vz_m_s]),
                         scenario.vehicle.battery.capacity_j)
    trajectory = TargetTrajectory(scenario.target, scenario.duration_s + 60.0)
    forecast = TargetForecaster(scenario.forecast, trajectory, 0).forecast(0.0, 0.2, L)
    return state, forecast


class FakeClock:
    """perf_counter for planner.sca: time moves only when a subproblem is solved."""

    def __init__(self, per_solve_s: float) -> None:
        self.now = 100.0
        self.per_solve_s = per_solve_s

    def perf_counter(self) -> float:
        return self.now

    def __getattr__(self, name):
        return getattr(time, name)


def test_anytime_stops_within_one_iteration_of_the_budget(scenario, monkeypatch):
    """The anytime rule on a clock the test controls (every solve costs 10 ms): with a
    25 ms budget, two iterations fit and a third would not; no wall-time assertion."""
    state, forecast = _first_state_and_forecast(scenario)
    clock = FakeClock(per_solve_s=0.010)
    original = SubProblem.solve

    def solve(self, lin, time_limit_s=None):
        self.time_limit_s = None  # the real solver runs uncapped; the fake clock decides
        out = original(self, lin, None)
        clock.now += clock.per_solve_s
        return out

    settings = dataclasses.replace(scenario.planner, time_budget_s=0.025)
    planner = MpcPlanner(settings, scenario.vehicle, horizon=L)
    monkeypatch.setattr(SubProblem, "solve", solve)
    monkeypatch.setattr(planner_sca, "time", clock)
    monkeypatch.setattr(planner_mpc, "time", clock)
    cold = planner.step(state, forecast)  # the cold start converges, ignoring the budget
    assert cold.status is PlanStatus.CONVERGED and cold.iterations > 1
    result = planner.step(state, forecast, max_iter=500, tol=1e-12)
    assert result.status is PlanStatus.DEADLINE
    assert result.iterations == 2
    assert result.solve_time_s == pytest.approx(0.020)
    assert np.isfinite(result.objective_j)
    assert result.objective_j <= result.objective_history[0] + 1e-6 * abs(result.objective_j)


def test_budget_spent_before_a_first_iterate_is_a_fallback(scenario):
    state, forecast = _first_state_and_forecast(scenario)
    planner = MpcPlanner(scenario.planner, scenario.vehicle, horizon=L)
    planner.step(state, forecast, max_iter=1)  # compiled and warmed
    deadline = time.perf_counter() + 1e-5
    result = planner.sca.solve(state, forecast, planner.warm_start(), max_iter=50,
                               deadline_s=deadline)
    assert result.status is PlanStatus.FALLBACK
    assert "budget" in result.message
    assert np.all(np.isfinite(result.plan.position_m))
    assert result.iterations == 0


def test_reused_solver_time_limit_does_not_erode_over_a_long_flight(scenario, instances,
                                                                    monkeypatch):
    """Clarabel 0.11 counts time left over from earlier updates into a reused solver's
    solve_time and MaxTime check (planner/fastsolve.py). The direct path measures that
    overhead after every solve, widens the next time limit by it, and rebuilds the
    solver once it passes the threshold (lowered here so a short run reaches it): over
    many solves with a time limit no solve is cut before its wall time reaches the limit
    (a busy machine may still stretch one past it) and the overhead stays bounded."""
    import planner.fastsolve as fastsolve

    monkeypatch.setattr(fastsolve, "PHANTOM_REBUILD_S", 2e-3)
    sub = SubProblem(scenario.planner, scenario.vehicle, horizon=L)
    assert sub.solve(instances[0]).ok
    direct = sub._direct
    first_phantom = direct.phantom_s
    limit_s = 0.25
    walls, phantoms, cut_walls = [], [], []
    for k in range(400):
        t = time.perf_counter()
        out = sub.solve(instances[k % len(instances)], time_limit_s=limit_s)
        walls.append(time.perf_counter() - t)
        phantoms.append(direct.phantom_s)
        if out.status is SolveStatus.TIME_LIMIT:
            cut_walls.append(walls[-1])
    # an eroded limit cuts a solve early by the overhead; the overhead may grow by up to
    # the rebuild threshold between the measurement and the next solve
    early = [w for w in cut_walls if w < limit_s - fastsolve.PHANTOM_REBUILD_S]
    assert early == [], f"solves cut before their time limit: {early}"
    assert all(np.isfinite(phantoms)) and min(phantoms) >= 0.0
    # rebuilt exactly when the overhead left by the previous solve passed 2 ms (with
    # Clarabel 0.11.1 it is a few ms on this problem and grows with the updates)
    assert direct.rebuilds == sum(p > 2e-3 for p in [first_phantom] + phantoms[:-1])


def test_solver_soak_report_counts_every_slot():
    """service/research/solver_soak.py (the long-flight measurement of docs/reliability.md),
    short."""
    from service.research.solver_soak import solver_soak

    r = solver_soak("demo", 12, guard=True, window=5)
    assert [w["slots"] for w in r["windows"]] == [5, 10, 12]
    assert sum(sum(w["statuses"].values()) for w in r["windows"]) == 12
    assert all(0.0 <= w["leftover_ms_median"] <= w["leftover_ms_max"] < 1e3
               for w in r["windows"])


def _conic_program(path):
    """A conic program saved as Clarabel's data (P = 0): q, A (CSC), b and the cones."""
    import re
    from pathlib import Path

    import clarabel
    import scipy.sparse as sp

    data = np.load(Path(__file__).resolve().parents[1] / "data" / path)
    m, n = (int(x) for x in data["shape"])
    a = sp.csc_matrix((data["a_vals"], data["a_indices"], data["a_indptr"]), shape=(m, n))
    cones = []
    for spec in data["cones"]:
        name, dim = re.fullmatch(r"(\w+)\((\d+)\)", str(spec)).groups()
        cones.append(getattr(clarabel, name)(int(dim)))
    return sp.csc_matrix((n, n)), data["q"], a, data["b"], cones


def test_a_subproblem_that_stalls_at_the_tight_gap_solves_on_the_retry():
    """A subproblem captured on manoeuvre-stop-go (seed 1, 3 SCA iterations per slot,
    slot 31): with the fast path's settings Clarabel 0.11 stalls on it, and so it does
    with strict refinement at the same tolerance; the retry's relaxed relative gap
    solves it, and the solution keeps every cone to the feasibility tolerance."""
    import clarabel

    P, q, A, b, cones = _conic_program("stalled_subproblem.npz")

    def solve(options):
        return clarabel.DefaultSolver(P, q, A, b, cones, options.settings()).solve()

    first = ClarabelOptions()
    assert str(solve(first).status).endswith(("InsufficientProgress", "NumericalError"))
    strict = ClarabelOptions(refinement_reltol=1e-13, refinement_abstol=1e-12)
    assert str(solve(strict).status).endswith(("InsufficientProgress", "NumericalError"))
    retry = first.retry()
    assert retry.gap_rel_tol == pytest.approx(1e-5) and retry.tol == first.tol
    sol = solve(retry)
    assert str(sol.status).split(".")[-1] == "Solved"
    x, s = np.asarray(sol.x), np.asarray(sol.s)
    assert np.all(np.isfinite(x))
    scale = 1.0 + np.abs(b).max()
    assert np.abs(A @ x + s - b).max() <= 1e-5 * scale
    row = 0
    for cone in cones:
        part = s[row:row + cone.dim]
        if isinstance(cone, clarabel.ZeroConeT):
            assert np.abs(part).max() <= 1e-5 * scale
        elif isinstance(cone, clarabel.NonnegativeConeT):
            assert part.min() >= -1e-5 * scale
        else:  # second-order cone: t >= ||u||
            assert part[0] >= np.linalg.norm(part[1:]) - 1e-5 * scale
        row += cone.dim
    assert row == A.shape[0]
