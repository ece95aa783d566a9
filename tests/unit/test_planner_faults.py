"""The test-only [planner_faults] wrapper: which solves carry which fault, and what the
faulty solve in the worker returns (without a worker process)."""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import replace

import numpy as np

from planner.sca import rollout
from planner.types import PlanResult, PlanStatus
from service.daemon import planner_faults, planner_worker
from service.daemon.config import DaemonConfig, PlannerFaultsConfig
from service.daemon.control_loop import ControlLoop
from service.daemon.planner_worker import PlanReply, PlanRequest

FAULTS = PlannerFaultsConfig(fail_after_s=5.0, fail_for_s=3.0, nan_after_s=12.0, nan_for_s=2.0,
                             overrun_after_s=18.0, overrun_for_s=5.0, overrun_s=4.0)


class _Worker:
    """Records what the wrapper hands on."""

    def __init__(self) -> None:
        self.plain: list[PlanRequest] = []
        self.calls: list[tuple] = []

    def submit(self, req):
        self.plain.append(req)
        return "plain"

    def submit_call(self, fn, *args):
        self.calls.append((fn, *args))
        return "faulty"


def _request(seq: int = 1) -> PlanRequest:
    return PlanRequest(seq=seq, t0_s=10.0, position_m=np.zeros(3), velocity_m_s=np.zeros(3),
                       battery_j=1e5, forecast=None, shift=1)


def test_without_a_window_the_loop_keeps_its_own_worker(tmp_path):
    worker = _Worker()
    assert planner_faults.with_faults(worker, PlannerFaultsConfig(), lambda: 0.0,
                                      Counter()) is worker
    loop = ControlLoop(DaemonConfig(), mav=None, zen=None, worker=worker,
                       marker=tmp_path / "m")
    assert loop.worker is worker
    faulty = ControlLoop(replace(DaemonConfig(), planner_faults=FAULTS), mav=None, zen=None,
                         worker=worker, marker=tmp_path / "m")
    assert isinstance(faulty.worker, planner_faults.FaultyWorker)
    assert faulty.worker.counts is faulty.stats.faults_injected


def test_each_solve_in_a_window_carries_its_fault_and_is_counted():
    worker, engaged, counts = _Worker(), [0.0], Counter()
    wrapped = planner_faults.with_faults(worker, FAULTS, lambda: engaged[0], counts)
    seen = []
    for t in (0.0, 5.0, 7.9, 8.0, 12.5, 14.0, 18.0, 22.9, 23.0):
        engaged[0] = t
        seen.append(wrapped.submit(_request()))
    assert seen == ["plain", "faulty", "faulty", "plain", "faulty", "plain", "faulty",
                    "faulty", "plain"]
    assert [c[2:] for c in worker.calls] == [("fail", 0.0), ("fail", 0.0), ("nan", 0.0),
                                              ("overrun", 4.0), ("overrun", 4.0)]
    assert all(isinstance(c[1], PlanRequest) for c in worker.calls)
    assert counts == Counter(fail=2, nan=1, overrun=2)
    assert len(worker.plain) == 4


def test_the_faulty_solve_fails_poisons_or_delays_the_workers_own(monkeypatch):
    plan = rollout(np.zeros(3), np.array([14.0, 0.0, 0.0]), np.zeros((5, 3)), 0.2)
    good = PlanResult(status=PlanStatus.CONVERGED, plan=plan, objective_j=1.0, energy_j=1.0,
                      disguise_m2=1.0, iterations=1, solve_time_s=0.01, solver_time_s=0.01,
                      slack_dist_m=0.0, slack_energy_j=0.0)
    solved = []

    def solve(req):
        solved.append(req.seq)
        return PlanReply(req.seq, req.t0_s, good, "", 0.001)

    monkeypatch.setattr(planner_worker, "_solve", solve)
    failed = planner_faults._solve_with_fault(_request(1), "fail", 0.0)
    assert failed.result is None and "injected solver failure" in failed.error
    assert solved == []  # a failure never reaches the planner
    poisoned = planner_faults._solve_with_fault(_request(2), "nan", 0.0)
    assert np.isnan(poisoned.result.plan.position_m).all()
    np.testing.assert_array_equal(poisoned.result.plan.velocity_m_s, plan.velocity_m_s)
    late = planner_faults._solve_with_fault(_request(3), "overrun", 0.05)
    assert late.result is good and late.compute_s >= 0.05
    assert solved == [2, 3] and math.isfinite(late.compute_s)
