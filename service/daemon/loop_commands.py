"""The control loop's commands to the autopilot: the adapter's setpoints from the plan in
force (or the standoff loiter) at the command rate, the mode requests, and the command
envelope whose altitude floor clears the target's predicted height.
"""

from __future__ import annotations

import logging
import math
from dataclasses import replace

from planner.setpoint import SetpointError, reference_at
from service.daemon.commands import Command, CommandError, SetMode
from service.daemon.vehicle import Envelope

log = logging.getLogger("shadowwing.loop")


class CommandStream:
    """ControlLoop's part that commands the autopilot (mixed into ControlLoop): reads the
    loop's cfg, mav, decision, machine, stats, predictor and target_now, the set-up's
    adapter and envelope, and the plan in force."""

    def _init_commands(self) -> None:
        self._mode_request_pending = False
        self._up_floor_m = math.nan  # the target's predicted height + target_clearance_m
        self._commanding = False
        self._slot_commands: list[dict] = []  # this slot's commands, for the flight record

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
