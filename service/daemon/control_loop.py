"""The control loop: one tick per 0.2 s slot on a monotonic clock, in asyncio.

Per slot: take the latest valid track (handed over by zenoh_io) into the predictor,
read the vehicle state (mavlink_io), step the engagement machine, and submit the
slot's SCA-MPC solve to the worker process (planner_worker) without waiting for it.
A reply that arrives after the next slot boundary counts as a deadline miss; the last
valid plan keeps being executed meanwhile. A second task sends the adapter's commands
at ``adapter.command_rate_hz`` from the current plan (planner.setpoint), a third
publishes the status at ``zenoh.status_rate_hz``.

Clock: ``now()`` is the monotonic clock shifted to Unix time once at start, so track
stamps (Unix seconds) and the loop's times compare directly while the loop's
schedule never jumps with the wall clock.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from planner.predictor import FilterTuning, make_predictor
from planner.setpoint import SetpointError, reference_at
from planner.settings import PlannerSettings
from planner.types import PlanResult, PlanStatus, TargetObservation
from service.daemon.adapters import make_adapter
from service.daemon.commands import Command, CommandError, SetMode
from service.daemon.engagement import Decision, EngagementMachine, Inputs, State
from service.daemon.limits import (
    envelope_from,
    limits_summary,
    planning_airframe,
    start_state_in_bounds,
)
from service.daemon.loop_stats import LoopStats, unix_monotonic
from service.daemon.plan_start import start_from_plan
from service.daemon.planner_worker import PlannerWorker, PlanReply, PlanRequest
from service.daemon.record import slot_line
from service.daemon.vehicle import Envelope, VehicleState
from wire.geodesy import GeodesyError, Home, to_local
from wire.modes import COMMAND_MODE, FLAVORS, LOITER_MODE, RTL_MODE, Flavor

log = logging.getLogger("shadowwing.loop")

PARAMS_WAIT_S = 10.0  # plan with the configured model alone if the autopilot stays silent
# a cold start is planned this much beyond its budget ahead of now: the request's trip
# to the worker, the forecast and the reply's trip back
COLD_LEAD_MARGIN_S = 0.4
REJOIN_TOLERANCE_FACTOR = 4.0  # the replan tolerances while the plan is a rejoin plan
ALT_GATE_TOLERANCE_M = 0.01  # the gate admits heights this far outside [z_min_m, z_max_m]


def planning_settings(settings: PlannerSettings, band_margin_m: float) -> PlannerSettings:
    """The mission's planner settings with the distance band tightened by the tracking
    margin (never past the band's middle)."""
    half = 0.5 * (settings.d_max_m - settings.d_min_m)
    m = min(max(band_margin_m, 0.0), 0.8 * half)
    return replace(settings, d_min_m=settings.d_min_m + m, d_max_m=settings.d_max_m - m)


class ControlLoop:
    def __init__(self, cfg: Any, mav: Any, zen: Any, worker: PlannerWorker,
                 record: Any | None = None, clock: Callable[[], float] | None = None,
                 watchdog: Callable[[], None] | None = None,
                 telemetry: Any | None = None, marker: str | Path | None = None) -> None:
        self.cfg = cfg
        self.mav = mav
        self.zen = zen
        self.worker = worker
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
        self.predictor = make_predictor(cfg.predictor.kind, FilterTuning(
            max_age_s=max(cfg.tracks.max_age_s, 0.1) + 1.0,
            max_outliers=cfg.predictor.max_outliers,
            confirm_outliers=cfg.predictor.confirm_outliers))
        self.stats = LoopStats()
        self.flavor: str | None = None
        self.home: Home | None = None
        self.envelope: Envelope | None = None
        self._start_held = False  # logged once: the plan's start was held inside the bounds
        self._planning_airframe = None  # the airframe the planner was configured with
        self.adapter = None
        self.decision = Decision(State.IDLE, command=False, reason="starting")
        self.vehicle: VehicleState | None = None
        self.plan: PlanResult | None = None
        self.plan_t0_s = math.nan
        self.plan_arrived_s = math.nan
        self.forecast = None
        self._configuring: asyncio.Task | None = None
        self._configured = False
        self._pending: asyncio.Future | None = None
        self._pending_boundaries = 0
        self._submitted_s = math.nan
        self._start_from = "measured"
        self._seq = 0
        self._consecutive_failures = 0
        self._last_track_stamp = -math.inf
        self._last_track_local: np.ndarray | None = None
        self._mode_request_pending = False
        self._up_floor_m = math.nan  # the target's predicted height + target_clearance_m
        self._commanding = False
        self._reserve_done = False
        self._params_wait_from: float | None = None
        self._slot_commands: list[dict] = []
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

    # -- set-up that waits for the autopilot ------------------------------------------
    def _update_identity(self, now: float) -> None:
        if self.flavor is None:
            forced = self.cfg.mavlink.flavor
            detected = forced if forced in FLAVORS else self.mav.flavor
            self.flavor = Flavor.parse(detected) if detected else None
            if self.flavor:
                self.adapter = make_adapter(self.flavor, self._strategy())
                log.info("autopilot flavour %s, strategy %s", self.flavor, self.adapter.name)
        if self.home is None:
            h = self.cfg.home
            if h.source == "config":
                self.home = Home(h.lat_deg, h.lon_deg, h.alt_m)
            else:
                self.home = self.mav.home
            if self.home is not None:
                log.info("home %.7f, %.7f, %.1f m AMSL", *self.home.as_tuple())
        if self.flavor and self.envelope is None and self.mav.link_ok:
            if self._params_wait_from is None:
                self._params_wait_from = now
            complete = self.mav.params_complete()
            if complete or now - self._params_wait_from > PARAMS_WAIT_S:
                params = self.mav.params()
                p = self.cfg.planner
                self.envelope = replace(envelope_from(self.flavor, params,
                                                      self.cfg.vehicle.airframe),
                                        up_min_m=p.z_min_m, up_max_m=p.z_max_m)
                if not complete:
                    log.warning("autopilot parameters incomplete after %.0f s: %s",
                                PARAMS_WAIT_S, sorted(params))
                log.info("envelope in force: %s", limits_summary(self.envelope))
                if hasattr(self.mav, "set_envelope"):  # the last gate before the wire
                    self.mav.set_envelope(self.envelope,
                                          up_min_m=p.z_min_m - ALT_GATE_TOLERANCE_M,
                                          up_max_m=p.z_max_m + ALT_GATE_TOLERANCE_M)
        if self.envelope is not None and self.home is not None and self._configuring is None:
            self._planning_airframe = airframe = planning_airframe(self.cfg.vehicle.airframe,
                                                                   self.envelope)
            # the harvest model (5) wants the altitude above sea level: z + home AMSL
            vehicle = replace(self.cfg.vehicle, airframe=airframe, home_alt_m=self.home.alt_m)
            self._configuring = asyncio.ensure_future(
                self.worker.configure(planning_settings(self.cfg.planner,
                                                        self.cfg.adapter.band_margin_m),
                                      vehicle))

    def _strategy(self) -> str:
        a = self.cfg.adapter
        return a.ardupilot_strategy if self.flavor == "ardupilot" else a.px4_strategy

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

    # -- planning -------------------------------------------------------------------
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
        inject, delay = self.cfg.planner_faults.active(self.stats.engaged_s)  # TEST ONLY
        if inject:
            self.stats.faults_injected[inject] += 1
        req = PlanRequest(seq=self._seq, t0_s=t0, position_m=pos, velocity_m_s=vel,
                          battery_j=battery, forecast=forecast, shift=shift, inject=inject,
                          inject_delay_s=delay, cold_budget_s=cold_budget if cold else None)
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
        if self._configuring is not None and self._configuring.done() and not self._configured:
            try:
                build_s = self._configuring.result()
                self._configured = True
                log.info("planner built in the worker in %.1f s", build_s)
            except Exception as exc:  # noqa: BLE001
                log.error("planner build failed: %s", exc)
                self.message = f"planner build failed: {exc}"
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

    # -- commands -------------------------------------------------------------------
    def _send(self, cmd: Command) -> bool:
        try:
            self.mav.send(cmd)  # the edge's gate refuses what must not fly
        except CommandError as exc:
            self.stats.commands_refused += 1
            log.error("command refused: %s", exc)
            return False
        self._slot_commands.append({"type": type(cmd).__name__, **cmd.__dict__})
        return True

    def command_step(self) -> None:
        now = self.now()
        v = self.mav.state()
        commanding = self.decision.command and self.adapter is not None
        if commanding and self.machine._mode_seen and not self.in_command_mode(v):
            commanding = False  # the pilot took over: not one more setpoint
        if not commanding:
            # Leave the autopilot sane on a disengage the daemon chose, but after a pilot
            # or autopilot mode change send nothing at all: the aircraft is not ours.
            if self._commanding and self.adapter is not None and self.in_command_mode(v):
                for cmd in self.adapter.stop(now):
                    self._send(cmd)
            self._commanding = False
            return
        if v is None or not v.finite or self.envelope is None or self.plan is None:
            return
        if self._mode_request_pending and not self.adapter.stream_before_mode_request:
            self._send(SetMode(self.command_mode()))  # before any command the mode gates
            self._mode_request_pending = False
        if self.adapter.commands_need_mode and not self.in_command_mode(v):
            self._commanding = False  # ArduPlane answers FAILED outside GUIDED: wait for it
            return
        envelope = self._command_envelope()
        if not self._commanding:  # start() resets the resends: all is sent again at once
            for cmd in self.adapter.start(now, v, envelope):
                self._send(cmd)
            self._commanding = True
        if self.decision.standoff:
            cmds = self._standoff_commands(now)
        else:
            plan, t0 = self.plan.plan, self.plan_t0_s
            latency = self.cfg.adapter.latency_s

            def ref(t: float):
                return reference_at(plan, t0, self.slot_s, t + latency)

            try:
                cmds = self.adapter.step(now, v, ref, envelope)
            except SetpointError as exc:
                log.error("no setpoint from the plan: %s", exc)
                cmds = []
        for cmd in cmds:
            if self._send(cmd):
                self.stats.setpoints_sent += 1
        if self._mode_request_pending and self.stats.setpoints_sent > 0:
            self._send(SetMode(self.command_mode()))  # PX4: after the first setpoints
            self._mode_request_pending = False

    def _command_envelope(self) -> Envelope:
        """The envelope with the altitude floor raised to clear the target's predicted
        height (computed once a slot in ``tick``)."""
        floor = self._up_floor_m
        if not math.isfinite(floor) or floor <= self.envelope.up_min_m:
            return self.envelope
        return replace(self.envelope, up_min_m=min(floor, self.envelope.up_max_m))

    def _update_up_floor(self, now: float) -> None:
        target = self.target_now(now) if self.predictor.ready else None
        self._up_floor_m = (float(target[2]) + self.cfg.adapter.target_clearance_m
                            if target is not None else math.nan)

    def _standoff_commands(self, now: float) -> list[Command]:
        """Loiter about the last prediction at the standoff radius, 10 m above the
        higher of the target and the planner's floor (the adapter says how)."""
        target = self.target_now(now)
        if target is None:
            return []
        up = min(max(float(target[2]), self.cfg.planner.z_min_m) + 10.0,
                 self.cfg.planner.z_max_m)
        return self.adapter.standoff(now, float(target[0]), float(target[1]), up,
                                     self.cfg.engagement.standoff_radius_m)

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
