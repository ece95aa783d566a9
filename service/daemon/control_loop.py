"""The control loop: the slot every 0.2 s on a monotonic clock (track in, vehicle state,
engagement step, the slot's plan request) and the asyncio tasks that run the slots, the
commands and the status; its other parts are loop_setup, plan_cycle and loop_commands.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from planner.mean_course import MeanCoursePredictor, MeanCourseTuning, monitor_lateral_m_s2
from planner.predictor import FilterTuning, make_predictor
from planner.types import TargetObservation
from service.daemon.commands import SetMode
from service.daemon.engagement import Decision, EngagementMachine, Inputs, State
from service.daemon.loop_commands import CommandStream
from service.daemon.loop_setup import AutopilotSetup
from service.daemon.loop_stats import LoopStats, unix_monotonic
from service.daemon.plan_cycle import PlanCycle
from service.daemon.planner_faults import with_faults
from service.daemon.planner_worker import PlannerWorker
from service.daemon.record import slot_line
from service.daemon.vehicle import VehicleState
from wire.geodesy import GeodesyError, to_local
from wire.modes import COMMAND_MODE, LOITER_MODE, RTL_MODE

log = logging.getLogger("shadowwing.loop")


class ControlLoop(AutopilotSetup, PlanCycle, CommandStream):
    """Per slot: take the latest valid track (handed over by zenoh_io) into the predictor,
    read the vehicle state (mavlink_io), step the engagement machine, and submit the
    slot's SCA-MPC solve to the worker process (plan_cycle) without waiting for it. A
    reply that arrives after the next slot boundary counts as a deadline miss; the last
    valid plan keeps being executed meanwhile. A second task sends the adapter's commands
    at ``adapter.command_rate_hz`` from the current plan (loop_commands), a third
    publishes the status at ``zenoh.status_rate_hz``.

    Clock: ``now()`` is the monotonic clock shifted to Unix time once at start, so track
    stamps (Unix seconds) and the loop's times compare directly while the loop's
    schedule never jumps with the wall clock.
    """

    def __init__(self, cfg: Any, mav: Any, zen: Any, worker: PlannerWorker,
                 record: Any | None = None, clock: Callable[[], float] | None = None,
                 watchdog: Callable[[], None] | None = None,
                 telemetry: Any | None = None, marker: str | Path | None = None) -> None:
        self.cfg = cfg
        self.mav = mav
        self.zen = zen
        self.record = record
        self.now = clock or unix_monotonic()
        self.watchdog = watchdog or (lambda: None)
        self.telemetry = telemetry
        st = cfg.planner
        self.slot_s = float(st.slot_s)
        self.horizon = int(st.horizon)
        e = cfg.engagement
        self.marker = Path(marker) if marker else None
        self.restarted_while_engaged = bool(self.marker is not None and self.marker.exists())
        auto = e.auto_engage and not self.restarted_while_engaged
        if self.restarted_while_engaged:
            log.warning("%s exists: the last run stopped while engaged; auto_engage is off "
                        "until an engage command", self.marker)
        self.machine = EngagementMachine(auto_engage=auto, request_mode=e.request_mode,
                                         fallback_hold_s=e.fallback_hold_s,
                                         reserve_action=e.reserve_action,
                                         planning_timeout_s=e.cold_start_timeout_s)
        pc = cfg.predictor
        self.predictor = MeanCoursePredictor(make_predictor(pc.kind, FilterTuning(
            max_age_s=max(cfg.tracks.max_age_s, 0.1) + 1.0,
            max_outliers=pc.max_outliers,
            confirm_outliers=pc.confirm_outliers, forecast_spread=False)),
            MeanCourseTuning(reversion_s=pc.course_reversion_s, mean_tau_s=pc.course_mean_tau_s,
                             monitor_accel_m_s2=monitor_lateral_m_s2(cfg.vehicle.airframe)))
        self.stats = LoopStats()
        # TEST ONLY: the worker behind the [planner_faults] schedule when one is configured
        self.worker = with_faults(worker, cfg.planner_faults, lambda: self.stats.engaged_s,
                                  self.stats.faults_injected)
        self._init_setup()
        self._init_plans()
        self._init_commands()
        self.decision = Decision(State.IDLE, command=False, reason="starting")
        self.vehicle: VehicleState | None = None
        self._last_track_stamp = -math.inf
        self._last_track_local: np.ndarray | None = None
        self._reserve_done = False
        self.message = ""  # a fault the engagement reason does not carry (status message)

    # -- helpers --------------------------------------------------------------------
    @property
    def state(self) -> State:
        return self.decision.state

    def command_mode(self) -> str | None:
        return COMMAND_MODE.get(self.flavor or "")

    def in_command_mode(self, v: VehicleState | None) -> bool:
        return v is not None and bool(self.flavor) and v.mode_name == self.command_mode()

    def track_age_s(self, now: float) -> float:
        return now - self._last_track_stamp if math.isfinite(self._last_track_stamp) else math.nan

    def target_now(self, now: float) -> np.ndarray | None:
        """The target position now: the forecast if there is one, else the last track."""
        if self.predictor.ready:
            try:
                fc = self.predictor.forecast(now - self.slot_s, self.slot_s, 1)
                return fc.position_m[0]
            except Exception:  # noqa: BLE001 - fall back to the raw track
                pass
        return self._last_track_local

    def dist3d_m(self, now: float) -> float:
        target = self.target_now(now)
        v = self.vehicle
        if target is None or v is None or not v.finite:
            return math.nan
        return float(np.linalg.norm(v.position_m - target))

    # -- tracks ---------------------------------------------------------------------
    def _ingest_track(self, now: float) -> None:
        latest = self.zen.latest_track()
        if latest is None or self.home is None:
            return
        track, _received = latest
        if track.stamp_s <= self._last_track_stamp:
            return
        try:
            pos = np.array(to_local(self.home, track.lat_deg, track.lon_deg, track.alt_m))
        except GeodesyError as exc:
            log.warning("track dropped: %s", exc)
            return
        vel = None
        if track.has_velocity:
            vel = np.array([track.ve_m_s, track.vn_m_s, -track.vd_m_s], dtype=float)
        sigma = track.pos_sigma_m if track.pos_sigma_m is not None else \
            self.cfg.predictor.measurement_sigma_m
        obs = TargetObservation(t_s=track.stamp_s, position_m=pos, sigma_m=max(sigma, 0.05),
                                velocity_m_s=vel)
        result = self.predictor.update(obs, now_s=now)
        self._last_track_stamp = track.stamp_s
        self._last_track_local = pos
        if not result.used:
            log.debug("track not used by the predictor: %s %s", result.status.value,
                      result.reason)

    # -- the slot -------------------------------------------------------------------
    def _inputs(self, now: float, commands: list[str]) -> Inputs:
        v = self.vehicle
        age = self.track_age_s(now)
        plan_ok = self.plan is not None and self._consecutive_failures < 3
        hold = self.cfg.engagement.fallback_hold_s
        if self.plan is not None and now - self.plan_arrived_s > hold:
            plan_ok = False  # the worker has not delivered for too long
        reserve = False
        if self.plan is not None and self.plan.ok:
            reserve = self.plan.slack_energy_j > 1.0
        return Inputs(now_s=now, link_ok=bool(self.mav.link_ok),
                      track_fresh=math.isfinite(age) and age <= self.cfg.tracks.stale_s,
                      airborne=bool(v is not None and v.airborne),
                      in_command_mode=self.in_command_mode(v),
                      plan_ready=self.plan is not None, plan_ok=plan_ok,
                      reserve_breach_projected=reserve,
                      engage_requested="engage" in commands,
                      disengage_requested="disengage" in commands)

    async def tick(self) -> None:
        now = self.now()
        self.stats.slots += 1
        self._update_identity(now)
        self._check_configured()
        self.vehicle = self.mav.state()
        self._ingest_track(now)
        self._update_up_floor(now)
        self._collect(now)
        commands = self.zen.drain_commands()
        previous = self.state
        self.decision = self.machine.step(self._inputs(now, commands))
        if self.decision.state is not previous:
            log.info("state %s -> %s: %s", previous.value, self.decision.state.value,
                     self.decision.reason)
            self._update_marker()
        if self.state is State.PLANNING and previous is not State.PLANNING:
            self.plan = None  # a fresh cold start for every engagement
        if self.decision.request_mode:
            self._mode_request_pending = True
        if self.decision.reserve_action and not self._reserve_done:
            self._reserve_done = True
            mode = RTL_MODE if self.decision.reserve_action == "rtl" else LOITER_MODE
            self._send(SetMode(mode[self.flavor or "ardupilot"]))
        if self._want_plans():
            self._submit(now)
        dt = self.slot_s
        self.stats.state_s[self.state.value] += dt
        if self.state in (State.ENGAGED, State.FALLBACK):
            self.stats.engaged_s += dt
        self._write_record(now)
        self.mav.report_healthy()
        self.watchdog()

    def _update_marker(self) -> None:
        """The marker exists from engaging until a disengage the daemon saw (a stop while
        engaged leaves it, so the next start does not engage on its own)."""
        if self.marker is None:
            return
        try:
            if self.state in (State.ENGAGED, State.FALLBACK):
                self.marker.write_text(f"engaged since {time.time():.3f}\n")
            elif self.state is State.DISENGAGED and self.marker.exists():
                self.marker.unlink()
        except OSError as exc:
            log.warning("engagement marker %s: %s", self.marker, exc)

    # -- record ---------------------------------------------------------------------
    def _write_record(self, now: float) -> None:
        if self.record is not None:
            self.record.write("slot", slot_line(self, now))
        self._slot_commands = []

    # -- the tasks ------------------------------------------------------------------
    async def run(self, stop: asyncio.Event) -> None:
        tasks = [asyncio.create_task(self._every(self.slot_s, self.tick, stop), name="slot"),
                 asyncio.create_task(self._every(1.0 / self.cfg.adapter.command_rate_hz,
                                                 self._async_command, stop), name="command")]
        if self.telemetry is not None:
            tasks.append(asyncio.create_task(
                self._every(1.0 / self.cfg.zenoh.status_rate_hz, self._async_status, stop),
                name="status"))
        try:
            await stop.wait()
        finally:
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)

    async def _async_command(self) -> None:
        self.command_step()

    async def _async_status(self) -> None:
        self.telemetry.publish_status(self)

    async def _every(self, period_s: float, fn, stop: asyncio.Event) -> None:
        loop = asyncio.get_running_loop()
        next_t = loop.time()
        while not stop.is_set():
            try:
                await fn()
            except asyncio.CancelledError:
                raise
            except Exception:  # noqa: BLE001 - one bad tick must not stop the loop
                log.exception("%s failed", getattr(fn, "__name__", fn))
            next_t += period_s
            delay = next_t - loop.time()
            if delay < -period_s:  # fell behind by more than a period: do not burst
                next_t = loop.time()
                delay = 0.0
            await asyncio.sleep(max(delay, 0.0))
