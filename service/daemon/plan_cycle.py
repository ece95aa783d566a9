"""The control loop's plans against the planner worker: each slot's request (where the
plan starts, the forecast, a cold start's budget) submitted without waiting, and the
reply collected at a later slot: counted, checked, and kept as the plan in force.
"""

from __future__ import annotations

import asyncio
import logging
import math

import numpy as np

from planner.setpoint import SetpointError, reference_at
from planner.types import PlanResult, PlanStatus
from service.daemon.engagement import State
from service.daemon.limits import start_state_in_bounds
from service.daemon.plan_start import start_from_plan
from service.daemon.planner_worker import PlanReply, PlanRequest

log = logging.getLogger("shadowwing.loop")

# a cold start is planned this much beyond its budget ahead of now: the request's trip
# to the worker, the forecast and the reply's trip back
COLD_LEAD_MARGIN_S = 0.4
REJOIN_TOLERANCE_FACTOR = 4.0  # the replan tolerances while the plan is a rejoin plan


class PlanCycle:
    """ControlLoop's part that plans through the worker (mixed into ControlLoop): reads
    the loop's cfg, worker, predictor, vehicle, state, stats, telemetry and home, and
    the set-up's ``_configured`` and ``_planning_airframe``."""

    def _init_plans(self) -> None:
        self.plan: PlanResult | None = None
        self.plan_t0_s = math.nan
        self.plan_arrived_s = math.nan
        self.forecast = None
        self._pending: asyncio.Future | None = None
        self._pending_boundaries = 0
        self._submitted_s = math.nan
        self._start_from = "measured"
        self._start_held = False  # logged once: the plan's start was held inside the bounds
        self._seq = 0
        self._consecutive_failures = 0

    def _want_plans(self) -> bool:
        return self.state in (State.PLANNING, State.ENGAGED, State.FALLBACK)

    def _submit(self, now: float) -> None:
        v = self.vehicle
        if (v is None or not v.finite or not self.predictor.ready or not self._configured
                or self._pending is not None):
            return
        cold = self.plan is None
        cold_budget = float(self.cfg.engagement.cold_start_budget_s)
        t0 = now + (cold_budget + COLD_LEAD_MARGIN_S if cold else 0.0)
        dt = t0 - v.t_s
        pos = v.position_m + v.velocity_m_s * dt  # the measured state carried to t0
        vel = v.velocity_m_s
        self._start_from = "measured"
        if not cold and self.plan.status is not PlanStatus.FALLBACK:
            pos, vel = self._anchor_on_plan(t0, pos, vel)
        af = self._planning_airframe
        if af is not None:
            p = self.cfg.planner
            held_pos, held = start_state_in_bounds(pos, vel, af, p.z_min_m, p.z_max_m)
            if not (np.allclose(held, vel) and np.allclose(held_pos, pos)):
                if not self._start_held:
                    log.info("plan starts at %.1f m, %.2f m/s (vertical %.2f) instead of the "
                             "measured %.1f m, %.2f m/s (%.2f): the planner's bounds",
                             held_pos[2], float(np.linalg.norm(held)), held[2], pos[2],
                             float(np.linalg.norm(vel)), vel[2])
                self._start_held = True
                pos, vel = held_pos, held
        if cold:
            shift = self.horizon
        else:
            # 0 while a cold start's plan has not begun yet (it starts ahead of now)
            shift = max(0, int(round((t0 - self.plan_t0_s) / self.slot_s)))
        try:
            forecast = self.predictor.forecast(t0, self.slot_s, self.horizon)
        except Exception as exc:  # noqa: BLE001 - no forecast, no plan this slot
            log.warning("forecast failed: %s", exc)
            return
        battery = v.battery_j if math.isfinite(v.battery_j) else \
            self.cfg.vehicle.battery.capacity_j
        self._seq += 1
        req = PlanRequest(seq=self._seq, t0_s=t0, position_m=pos, velocity_m_s=vel,
                          battery_j=battery, forecast=forecast, shift=shift,
                          cold_budget_s=cold_budget if cold else None)
        self._pending = self.worker.submit(req)
        self._pending_boundaries = 0
        self._submitted_s = now
        self.forecast = forecast

    def _anchor_on_plan(self, t0: float, pos: np.ndarray, vel: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray]:
        """The slot's start from the previous plan where the aircraft is close to it."""
        a = self.cfg.adapter
        widen = REJOIN_TOLERANCE_FACTOR if self.plan.status is PlanStatus.REJOIN else 1.0
        try:
            prev = reference_at(self.plan.plan, self.plan_t0_s, self.slot_s, t0)
        except SetpointError:
            return pos, vel
        pos, vel, self._start_from = start_from_plan(
            prev, pos, vel, horizontal_m=widen * a.replan_tolerance_m,
            horizontal_m_s=widen * a.replan_tolerance_m_s,
            vertical_m=widen * a.replan_tolerance_up_m,
            vertical_m_s=widen * a.replan_tolerance_vz_m_s)
        return pos, vel

    def _collect(self, now: float) -> None:
        fut = self._pending
        if fut is None:
            return
        if not fut.done():
            if self._pending_boundaries >= 1 and self.state in (State.ENGAGED, State.FALLBACK):
                self.stats.deadline_misses += 1
            self._pending_boundaries += 1
            return
        self._pending = None
        try:
            reply: PlanReply = fut.result()
        except Exception as exc:  # noqa: BLE001 - the worker died: count and go on
            log.error("planner worker failed: %s", exc)
            self._consecutive_failures += 1
            self.stats.plan_failures += 1
            return
        latency_ms = (now - self._submitted_s) * 1e3
        self.stats.last_latency_ms = reply.compute_s * 1e3
        self.stats.latency_ms.add(reply.compute_s * 1e3)
        self.stats.plan_cpu_ms.add(reply.compute_cpu_s * 1e3)
        res = reply.result
        if res is None:
            log.warning("plan failed: %s", reply.error)
            self._consecutive_failures += 1
            self.stats.plan_failures += 1
            return
        self.stats.solve_status[res.status.value] += 1
        if self.plan is None and now > reply.t0_s:
            log.warning("cold start plan arrived %.2f s after its start (budget %.2f s): "
                        "the next slot replans from the measured state", now - reply.t0_s,
                        self.cfg.engagement.cold_start_budget_s)
        if not all(np.all(np.isfinite(a)) for a in (res.plan.position_m, res.plan.velocity_m_s,
                                                     res.plan.accel_m_s2)):
            # never fly a non-finite plan: the previous one goes on (evaluated at the time)
            self._consecutive_failures += 1
            self.stats.plan_failures += 1
            self.stats.plans_nonfinite += 1
            log.warning("plan %d refused: not finite", reply.seq)
            return
        if res.status is PlanStatus.FALLBACK:
            self._consecutive_failures += 1
            self.stats.plan_failures += 1
            if self._consecutive_failures in (1, 3) or self._consecutive_failures % 50 == 0:
                log.warning("plan %d: fallback (%d in a row): %s", reply.seq,
                            self._consecutive_failures, res.message or "no message")
            if self.plan is None:
                return
        else:
            self._consecutive_failures = 0
        self.plan = res
        self.plan_t0_s = reply.t0_s
        self.plan_arrived_s = now
        self.stats.plans += 1
        log.debug("plan %d: %s in %.0f ms (loop latency %.0f ms)", reply.seq, res.status.value,
                  reply.compute_s * 1e3, latency_ms)
        if self.telemetry is not None and self.home is not None:
            self.telemetry.publish_plan(self, res, reply.t0_s)
