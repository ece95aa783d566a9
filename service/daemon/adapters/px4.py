"""PX4 fixed-wing OFFBOARD strategies: position and attitude, built from what PX4
really executes from a companion (docs/daemon.md, *What each autopilot is sent*)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from service.daemon.adapters.base import (
    Adapter,
    LateralTuning,
    Resend,
    SpeedLaw,
    SpeedTuning,
    bank_command_rad,
    tuned,
)
from service.daemon.commands import AttitudeTarget, ChangeSpeed, Command, PositionTarget


def _sub(cls, tune):
    return cls(**{k: getattr(tune, k) for k in cls.__dataclass_fields__})


@dataclass(frozen=True)
class PositionTuning(SpeedTuning):
    lookahead_s: float = 2.0  # the setpoint is the reference this far ahead of now
    speed_commands: bool = False  # also DO_CHANGE_SPEED (ignored by real PX4 offboard)
    ack_min_interval_s: float = 0.5
    speed_delta_m_s: float = 0.3
    speed_refresh_s: float = 1.0
    start_ahead_m: float = 300.0  # start(): a point this far ahead on the current course


class _Offboard(Adapter):
    """What both PX4 strategies share: OFFBOARD is refused until a setpoint stream runs,
    and the standoff is a position setpoint streamed every call (PX4 fixed-wing flies
    to it and turns back over it), which also keeps the stream alive."""

    stream_before_mode_request = True

    def standoff(self, now_s: float, east_m: float, north_m: float, up_m: float,
                 radius_m: float) -> list[Command]:
        if not all(math.isfinite(x) for x in (now_s, east_m, north_m, up_m)):
            return []
        return [PositionTarget(east_m, north_m, up_m, use_velocity=False)]


class Px4Position(_Offboard):
    """Position + velocity feed-forward at every call. start(): one setpoint ahead on the
    current course (the pre-stream before OFFBOARD is requested: it holds the course).
    stop(): nothing; the loop decides the mode (PX4 runs COM_OBL_RC_ACT otherwise)."""

    name, flavor, strategy = "px4-position", "px4", "position"

    def __init__(self, **tuning) -> None:
        super().__init__()
        self.tune = tuned(PositionTuning, **tuning)
        self.speed = SpeedLaw(_sub(SpeedTuning, self.tune))
        self._speed_resend = Resend(self.tune.speed_delta_m_s, self.tune.ack_min_interval_s,
                                    self.tune.speed_refresh_s)

    def _reset(self) -> None:
        self.speed.reset()
        self._speed_resend.reset()

    def _start(self, now_s, state, envelope):
        self._reset()
        v = np.array([state.vel_east_m_s, state.vel_north_m_s])
        gs = float(np.hypot(*v))
        if gs > 1.0:
            d = v / gs
        elif math.isfinite(state.yaw_rad):
            d = np.array([math.sin(state.yaw_rad), math.cos(state.yaw_rad)])
        else:
            return []
        p = np.array([state.east_m, state.north_m]) + self.tune.start_ahead_m * d
        return [PositionTarget(float(p[0]), float(p[1]), state.up_m,
                               float(v[0]), float(v[1]), 0.0)]

    def _step(self, now_s, state, ref, envelope):
        r = ref(now_s + self.tune.lookahead_s)
        out: list[Command] = [PositionTarget(r.east_m, r.north_m, r.up_m, r.vel_east_m_s,
                                             r.vel_north_m_s, r.vel_up_m_s)]
        if self.tune.speed_commands:
            airspeed = round(self.speed.airspeed(now_s, state, ref, envelope), 2)
            if self._speed_resend.due(now_s, airspeed):
                out.append(ChangeSpeed(airspeed))
                self._speed_resend.sent(now_s, airspeed)
        return out


@dataclass(frozen=True)
class Px4AttitudeTuning(SpeedTuning, LateralTuning):
    thrust_trim: float = 0.5  # thrust for level flight at cruise (airframe-specific)
    thrust_kp_1_m_s: float = 0.08  # thrust per m/s of airspeed error
    thrust_ki_1_m: float = 0.02  # thrust per (m/s * s) of airspeed error
    thrust_integral_limit: float = 0.4
    height_kp_1_s: float = 0.25  # climb rate demand per metre of height error
    height_ki_1_s2: float = 0.002  # pitch trim (rad) per (m * s) of height error
    pitch_integral_limit_rad: float = 0.1
    climb_share: float = 0.8  # share of the pitch limits used by the climb demand
    alt_lead_s: float = 0.5


class Px4Attitude(_Offboard):
    """Roll, pitch and thrust at every call (PX4 FW offboard attitude). stop(): nothing;
    the loop decides the mode."""

    name, flavor, strategy = "px4-attitude", "px4", "attitude"

    def __init__(self, **tuning) -> None:
        super().__init__()
        self.tune = tuned(Px4AttitudeTuning, **tuning)
        self.lateral = _sub(LateralTuning, self.tune)
        self.speed = SpeedLaw(_sub(SpeedTuning, self.tune))
        self._reset()

    def _reset(self) -> None:
        self.speed.reset()
        self._thr_i = 0.0
        self._pitch_i = 0.0
        self._t: float | None = None

    def _step(self, now_s, state, ref, envelope):
        t = self.tune
        dt = 0.0 if self._t is None else float(np.clip(now_s - self._t, 0.0, 0.5))
        self._t = now_s
        roll = bank_command_rad(now_s, state, ref, envelope, self.lateral)
        airspeed = state.airspeed_m_s if math.isfinite(state.airspeed_m_s) else math.hypot(
            state.groundspeed_m_s, state.vel_up_m_s)
        v_dem = self.speed.airspeed(now_s, state, ref, envelope)
        ev = v_dem - airspeed
        raw = t.thrust_trim + t.thrust_kp_1_m_s * ev + self._thr_i
        thrust = float(np.clip(raw, 0.0, 1.0))
        if thrust == raw or (raw > 1.0) != (ev > 0):
            self._thr_i = float(np.clip(self._thr_i + t.thrust_ki_1_m * ev * dt,
                                        -t.thrust_integral_limit, t.thrust_integral_limit))
        r = ref(now_s + t.alt_lead_s)
        eh = r.up_m - state.up_m
        pmax, pmin = math.radians(envelope.pitch_max_deg), math.radians(envelope.pitch_min_deg)
        v = max(airspeed, 1.0)
        hdot = float(np.clip(r.vel_up_m_s + t.height_kp_1_s * eh,
                             v * math.sin(pmin) * t.climb_share,
                             v * math.sin(pmax) * t.climb_share))
        gamma = math.asin(float(np.clip(hdot / v, -1.0, 1.0)))
        raw_pitch = gamma + self._pitch_i
        pitch = float(np.clip(raw_pitch, pmin, pmax))
        if pitch == raw_pitch:
            self._pitch_i = float(np.clip(self._pitch_i + t.height_ki_1_s2 * eh * dt,
                                          -t.pitch_integral_limit_rad,
                                          t.pitch_integral_limit_rad))
        return [AttitudeTarget(roll, pitch, thrust, use_pitch=True, use_thrust=True)]

