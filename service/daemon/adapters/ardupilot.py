"""ArduPlane GUIDED strategies: attitude, heading, far-carrot and carrot, built from
what ArduPlane really executes from a companion (docs/daemon.md, *What each autopilot
is sent*)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from service.daemon.adapters.base import (
    Adapter,
    LateralTuning,
    Reference,
    Resend,
    SpeedLaw,
    SpeedTuning,
    bank_command_rad,
    course_deg,
    ground_course_rad,
    lateral_limit_m_s2,
    path_frame,
    tuned,
    wrap_pi,
)
from service.daemon.commands import (
    AttitudeTarget,
    ChangeAltitude,
    ChangeHeading,
    ChangeSpeed,
    Command,
    GlobalAltitudeTarget,
    Reposition,
)
from service.daemon.vehicle import Envelope, VehicleState


@dataclass(frozen=True)
class GuidedTuning:
    """Speed and altitude channels of every GUIDED strategy (ACKed: rate limited)."""

    ack_min_interval_s: float = 0.5  # at most 2 Hz per ACKed command
    speed_delta_m_s: float = 0.3  # resend the airspeed when it moved more than this
    speed_refresh_s: float = 1.0  # ... or after this long anyway
    alt_delta_m: float = 1.0
    alt_refresh_s: float = 2.0
    alt_lead_s: float = 1.0  # the reference altitude is taken this far ahead
    min_up_m: float = 5.0  # never command an altitude below this (z = 0 is DENIED)
    # GUIDED_CHANGE_ALTITUDE rate: ArduPlane moves its height target at most rate x 0.1 s
    # from the current height each 10 Hz update (mode_guided.cpp), and TECS slews that at
    # TECS_CLMB_MAX / TECS_SINK_MAX; a lower rate caps the height error TECS can correct.
    climb_rate_m_s: float = 50.0
    altitude_via_global_target: bool = False  # SET_POSITION_TARGET_GLOBAL_INT instead
    # The along-track law's reference speed and direction this far ahead (overrides
    # SpeedTuning's 0.5 s): TECS follows an airspeed demand with a lag of seconds.
    speed_lead_s: float = 2.5
    position_window: bool = True  # demand the mean speed to where the plan will be


class _Guided(Adapter):
    """Speed and altitude channels shared by the GUIDED strategies."""

    flavor = "ardupilot"
    commands_need_mode = True
    course_forecast = True
    sends_altitude = True  # False when the strategy's DO_REPOSITION carries the altitude

    def __init__(self, tune) -> None:
        super().__init__()
        self.tune = tune
        self.speed = SpeedLaw(SpeedTuning(**{k: getattr(tune, k) for k in
                                             SpeedTuning.__dataclass_fields__}))
        self._speed_resend = Resend(tune.speed_delta_m_s, tune.ack_min_interval_s,
                                    tune.speed_refresh_s)
        self._alt_resend = Resend(tune.alt_delta_m, tune.ack_min_interval_s,
                                  tune.alt_refresh_s)

    def _reset(self) -> None:
        self.speed.reset()
        self._speed_resend.reset()
        self._alt_resend.reset()

    def _channels(self, now_s: float, state: VehicleState, ref: Reference,
                  env: Envelope) -> list[Command]:
        out: list[Command] = []
        airspeed = round(self.speed.airspeed(now_s, state, ref, env), 2)
        airspeed = min(max(airspeed, env.airspeed_min_m_s), env.airspeed_max_m_s)
        if self._speed_resend.due(now_s, airspeed):
            out.append(ChangeSpeed(airspeed))
            self._speed_resend.sent(now_s, airspeed)
        if self.sends_altitude:
            t = self.tune
            r = ref(now_s + t.alt_lead_s)
            up = env.clamp_up_m(round(max(r.up_m, t.min_up_m), 2))
            if self._alt_resend.due(now_s, up):
                out.append(GlobalAltitudeTarget(r.east_m, r.north_m, up)
                           if t.altitude_via_global_target
                           else ChangeAltitude(up, t.climb_rate_m_s))
                self._alt_resend.sent(now_s, up)
        return out

    def _loiter_here(self) -> list[Command]:
        s = self.last_state
        if s is None:
            return []
        return [Reposition(s.east_m, s.north_m, max(s.up_m, self.tune.min_up_m))]


# -- attitude ---------------------------------------------------------------------------
@dataclass(frozen=True)
class AttitudeTuning(GuidedTuning, SpeedTuning, LateralTuning):
    pass


class ArduPilotAttitude(_Guided):
    """SET_ATTITUDE_TARGET roll at every call (well inside the 3 s lapse); pitch and
    throttle stay with the autopilot (TECS), which flies GUIDED_CHANGE_SPEED/_ALTITUDE.
    stop(): nothing; the override lapses after 3 s and the plane loiters."""

    name, strategy = "ardupilot-attitude", "attitude"

    def __init__(self, **tuning) -> None:
        super().__init__(tuned(AttitudeTuning, **tuning))
        self.lateral = LateralTuning(**{k: getattr(self.tune, k) for k in
                                        LateralTuning.__dataclass_fields__})

    def _step(self, now_s, state, ref, envelope):
        roll = bank_command_rad(now_s, state, ref, envelope, self.lateral)
        return [AttitudeTarget(roll)] + self._channels(now_s, state, ref, envelope)


# -- heading ----------------------------------------------------------------------------
@dataclass(frozen=True)
class HeadingTuning(GuidedTuning, SpeedTuning):
    lookahead_m: float = 80.0  # aim this far ahead of the cross-track foot
    # The reference course is taken this far ahead: ArduPlane's heading loop is
    # proportional (about 0.87 deg of bank per deg of course error), a first-order lag
    # of V / (0.87 g) = 2.1 s at 18 m/s, plus the roll lag.
    course_lead_s: float = 2.0
    cross_damping_s: float = 4.0  # cross-track error + this * its rate
    heading_delta_deg: float = 1.0
    heading_refresh_s: float = 1.0
    accel_share: float = 1.0  # param3: this share of g tan(bank_max); 0: autopilot's


class ArduPilotHeading(_Guided):
    """GUIDED_CHANGE_HEADING course pursuit. stop(): DO_REPOSITION to where the plane is
    (the heading hold would otherwise last forever; the reposition cancels it)."""

    name, strategy = "ardupilot-heading", "heading"

    def __init__(self, **tuning) -> None:
        super().__init__(tuned(HeadingTuning, **tuning))
        self._heading_resend = Resend(self.tune.heading_delta_deg,
                                      self.tune.ack_min_interval_s,
                                      self.tune.heading_refresh_s, circular=True)

    def _reset(self) -> None:
        super()._reset()
        self._heading_resend.reset()

    def desired_course_rad(self, now_s: float, state: VehicleState, ref: Reference) -> float:
        t = self.tune
        frame = path_frame(state, ref(now_s))
        lead = ref(now_s + t.course_lead_s)
        if math.hypot(lead.vel_east_m_s, lead.vel_north_m_s) > 0.5:
            ref_course = math.atan2(lead.vel_east_m_s, lead.vel_north_m_s)
        else:
            ref_course = math.atan2(frame.tangent[0], frame.tangent[1])
        cross = frame.cross_m + t.cross_damping_s * frame.cross_rate_m_s
        if frame.along_m < -t.lookahead_m:  # far ahead of the reference: turn back to it
            r = ref(now_s)
            return math.atan2(r.east_m - state.east_m, r.north_m - state.north_m)
        return ref_course + math.atan2(cross, t.lookahead_m)

    def _step(self, now_s, state, ref, envelope):
        if not math.isfinite(ground_course_rad(state)):
            return []
        course = course_deg(wrap_pi(self.desired_course_rad(now_s, state, ref)))
        out: list[Command] = []
        if self._heading_resend.due(now_s, course):
            accel = round(self.tune.accel_share * lateral_limit_m_s2(envelope), 2)
            out.append(ChangeHeading(course, accel))
            self._heading_resend.sent(now_s, course)
        return out + self._channels(now_s, state, ref, envelope)

    def _stop(self, now_s):
        return self._loiter_here()


# -- carrots ----------------------------------------------------------------------------
@dataclass(frozen=True)
class FarCarrotTuning(GuidedTuning, SpeedTuning):
    carrot_distance_m: float = 300.0  # ahead along the reference velocity
    refresh_s: float = 0.5  # DO_REPOSITION period (2 Hz)


class ArduPilotFarCarrot(_Guided):
    """DO_REPOSITION 300 m ahead along the reference velocity, never reached. The
    reposition carries the reference altitude. stop(): DO_REPOSITION where the plane is."""

    name, strategy = "ardupilot-far-carrot", "far-carrot"
    sends_altitude = False

    def __init__(self, **tuning) -> None:
        super().__init__(tuned(FarCarrotTuning, **tuning))
        self._last_carrot_t: float | None = None

    def _reset(self) -> None:
        super()._reset()
        self._last_carrot_t = None

    def _carrot(self, now_s: float, state: VehicleState, ref: Reference) -> np.ndarray:
        r = ref(now_s)
        frame = path_frame(state, r)
        return np.array([r.east_m, r.north_m]) + self.tune.carrot_distance_m * frame.tangent

    def _step(self, now_s, state, ref, envelope):
        out: list[Command] = []
        if self._last_carrot_t is None or now_s - self._last_carrot_t >= self.tune.refresh_s - 1e-6:
            e, n = self._carrot(now_s, state, ref)
            up = max(ref(now_s + self.tune.alt_lead_s).up_m, self.tune.min_up_m)
            out.append(Reposition(float(e), float(n), float(up)))
            self._last_carrot_t = now_s
        return out + self._channels(now_s, state, ref, envelope)

    def _stop(self, now_s):
        return self._loiter_here()


@dataclass(frozen=True)
class CarrotTuning(GuidedTuning, SpeedTuning):
    carrot_ahead_s: float = 3.0  # the reference this far ahead
    refresh_s: float = 0.2  # DO_REPOSITION period, as measured on the SITL (5 Hz)
    radius_m: float = 0.0  # param3; 0: WP_LOITER_RAD


class ArduPilotCarrot(ArduPilotFarCarrot):
    """The naive baseline: DO_REPOSITION to the reference ``carrot_ahead_s`` ahead.
    stop(): nothing (the plane keeps circling the last carrot)."""

    name, strategy = "ardupilot-carrot", "carrot"

    def __init__(self, **tuning) -> None:
        _Guided.__init__(self, tuned(CarrotTuning, **tuning))
        self._last_carrot_t = None

    def _step(self, now_s, state, ref, envelope):
        out: list[Command] = []
        if self._last_carrot_t is None or now_s - self._last_carrot_t >= self.tune.refresh_s - 1e-6:
            r = ref(now_s + self.tune.carrot_ahead_s)
            out.append(Reposition(r.east_m, r.north_m, max(r.up_m, self.tune.min_up_m),
                                  radius_m=self.tune.radius_m))
            self._last_carrot_t = now_s
        return out + self._channels(now_s, state, ref, envelope)

    def _stop(self, now_s):
        return []
