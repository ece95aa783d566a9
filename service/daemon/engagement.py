"""The engagement state machine: when the daemon may command the aircraft. Pure.

``EngagementMachine.step(inputs)`` returns a ``Decision``: the new state, whether to
command now, whether to request the command mode, the reserve action, and why. The
states and their transitions: docs/daemon.md, *Engagement*.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass


class State(enum.Enum):
    IDLE = "idle"
    READY = "ready"
    PLANNING = "planning"
    ENGAGED = "engaged"
    FALLBACK = "fallback"
    DISENGAGED = "disengaged"


RESERVE_ACTIONS = ("rtl", "loiter", "none")


@dataclass(frozen=True)
class Inputs:
    """What the loop knows at one tick (all plain values)."""

    now_s: float
    link_ok: bool
    track_fresh: bool  # a valid track younger than tracks.stale_s
    airborne: bool
    in_command_mode: bool  # the autopilot is in GUIDED (ArduPlane) / OFFBOARD (PX4)
    plan_ready: bool  # the cold start has delivered (a valid plan exists)
    plan_ok: bool  # the latest plan is usable (not a run of solver failures)
    reserve_breach_projected: bool = False
    engage_requested: bool = False  # an engage command arrived this tick
    disengage_requested: bool = False  # a disengage command arrived this tick


@dataclass(frozen=True)
class Decision:
    state: State
    command: bool  # send setpoints from the plan now
    standoff: bool = False  # fallback past the hold: loiter about the last prediction
    request_mode: bool = False  # ask the autopilot for GUIDED / OFFBOARD now
    reserve_action: str | None = None  # "rtl" | "loiter" once, when the reserve trips
    reason: str = ""


class EngagementMachine:
    def __init__(self, auto_engage: bool = False, request_mode: bool = False,
                 fallback_hold_s: float = 3.0, reserve_action: str = "rtl",
                 mode_timeout_s: float = 5.0, planning_timeout_s: float = 60.0) -> None:
        if reserve_action not in RESERVE_ACTIONS:
            raise ValueError(f"reserve_action must be one of {RESERVE_ACTIONS}")
        self.request_mode_allowed = request_mode
        self.fallback_hold_s = float(fallback_hold_s)
        self.reserve_action = reserve_action
        self.mode_timeout_s = float(mode_timeout_s)
        self.planning_timeout_s = float(planning_timeout_s)
        self.state = State.IDLE
        self.enabled = bool(auto_engage)
        self.reason = "starting"
        self.transitions: list[tuple[float, str, str, str]] = []  # (t, from, to, why)
        self._entered_s = 0.0
        self._fallback_since: float | None = None
        self._mode_seen = False  # the command mode was confirmed while engaged
        self._mode_requested_s: float | None = None

    # -- helpers --------------------------------------------------------------------
    def _go(self, now_s: float, state: State, why: str) -> None:
        if state is not self.state:
            self.transitions.append((now_s, self.state.value, state.value, why))
            self.state = state
            self._entered_s = now_s
        self.reason = why

    def _disengage(self, now_s: float, why: str) -> Decision:
        self.enabled = False
        self._fallback_since = None
        self._mode_seen = False
        self._mode_requested_s = None
        self._go(now_s, State.DISENGAGED, why)
        return Decision(State.DISENGAGED, command=False, reason=why)

    def time_in_state_s(self, now_s: float) -> float:
        return now_s - self._entered_s

    # -- the step -------------------------------------------------------------------
    def step(self, i: Inputs) -> Decision:
        now = i.now_s
        if i.engage_requested:
            self.enabled = True
            if self.state is State.DISENGAGED:
                self._go(now, State.IDLE, "engage command")
        active = self.state in (State.PLANNING, State.ENGAGED, State.FALLBACK)
        if i.disengage_requested and (active or self.state is State.READY):
            return self._disengage(now, "disengage command")
        if self.state is State.DISENGAGED:
            return Decision(State.DISENGAGED, command=False, reason=self.reason)

        commanding = self.state in (State.ENGAGED, State.FALLBACK)
        if commanding:
            if not i.link_ok:
                return self._disengage(now, "MAVLink link lost")
            if i.in_command_mode:
                self._mode_seen = True
                self._mode_requested_s = None
            elif self._mode_seen:
                return self._disengage(now, "pilot or autopilot left the command mode")
            elif (self._mode_requested_s is not None
                  and now - self._mode_requested_s > self.mode_timeout_s):
                return self._disengage(now, "autopilot did not enter the command mode")
            if i.reserve_breach_projected and self.reserve_action != "none":
                d = self._disengage(now, f"battery reserve breach projected: "
                                         f"{self.reserve_action}")
                return Decision(d.state, command=False, reserve_action=self.reserve_action,
                                reason=d.reason)

        prerequisites = i.link_ok and i.airborne and (
            i.in_command_mode or self.request_mode_allowed)
        if self.state in (State.IDLE, State.READY):
            if not (prerequisites and i.track_fresh):
                missing = [name for name, ok in (("link", i.link_ok), ("track", i.track_fresh),
                                                 ("airborne", i.airborne),
                                                 ("command mode", i.in_command_mode
                                                  or self.request_mode_allowed)) if not ok]
                self._go(now, State.IDLE, "waiting for " + ", ".join(missing))
                return Decision(self.state, command=False, reason=self.reason)
            if not self.enabled:
                self._go(now, State.READY, "ready; not enabled (auto_engage or engage command)")
                return Decision(self.state, command=False, reason=self.reason)
            self._go(now, State.PLANNING, "planning the cold start")
            return Decision(self.state, command=False, reason=self.reason)  # a fresh plan first

        if self.state is State.PLANNING:
            if not (i.link_ok and i.airborne):
                self._go(now, State.IDLE, "lost link or not airborne while planning")
                return Decision(self.state, command=False, reason=self.reason)
            if not (i.plan_ready and i.plan_ok and i.track_fresh):
                if now - self._entered_s > self.planning_timeout_s:
                    return self._disengage(now, f"no usable cold start plan within "
                                                f"{self.planning_timeout_s:g} s")
                return Decision(self.state, command=False, reason=self.reason)
            self._go(now, State.ENGAGED, "cold start planned: engaged")
            self._mode_seen = i.in_command_mode

        # ENGAGED or FALLBACK from here on
        request = False
        if not i.in_command_mode and not self._mode_seen:
            if self._mode_requested_s is None and self.request_mode_allowed:
                self._mode_requested_s = now
                request = True
        healthy = i.track_fresh and i.plan_ok
        if self.state is State.ENGAGED and not healthy:
            self._fallback_since = now
            why = "track stale" if not i.track_fresh else "solver failing"
            self._go(now, State.FALLBACK, f"fallback: {why}")
        elif self.state is State.FALLBACK and healthy:
            self._fallback_since = None
            self._go(now, State.ENGAGED, "recovered: engaged")
        if self.state is State.FALLBACK:
            since = self._fallback_since if self._fallback_since is not None else now
            standoff = now - since > self.fallback_hold_s
            return Decision(State.FALLBACK, command=True, standoff=standoff,
                            request_mode=request, reason=self.reason)
        return Decision(State.ENGAGED, command=True, request_mode=request, reason=self.reason)
