"""The adapter contract and what every strategy shares: the path frame about the
reference, the lateral and along-track laws, the rate limiter for ACKed commands.
Pure: every time is an argument (conventions: docs/daemon.md, *Adapters*)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields, replace

import numpy as np

from planner.setpoint import Setpoint, SetpointError
from service.daemon.commands import (
    Command,
    CommandError,
    Reposition,
    check_finite,
)
from service.daemon.vehicle import Envelope, VehicleState

GRAVITY_M_S2 = 9.80665
Reference = Callable[[float], Setpoint]


class AdapterError(ValueError):
    """An unknown flavour, strategy or tuning key, or a tuning value out of range."""


# the longest a state sample is carried forward to the command time, s: a stream older
# than this is a telemetry gap, not a latency (the link supervision's business)
STATE_CARRY_MAX_S = 0.5


def wrap_pi(angle_rad: float) -> float:
    """An angle in [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def course_deg(course_rad: float) -> float:
    """A compass course in degrees in [0, 360), rounded to 0.01 deg; never 360 (ArduPlane
    DENIES a heading of 360, and a float32 on the wire would round 359.9999 up)."""
    deg = round(math.degrees(course_rad) % 360.0, 2)
    return 0.0 if deg >= 360.0 else deg


def envelope_ok(env: Envelope) -> bool:
    values = (env.airspeed_min_m_s, env.airspeed_max_m_s, env.bank_max_deg,
              env.pitch_max_deg, env.pitch_min_deg)
    return (all(math.isfinite(v) for v in values) and 0 < env.airspeed_min_m_s
            < env.airspeed_max_m_s and 0 < env.bank_max_deg < 90
            and env.pitch_min_deg < env.pitch_max_deg)


def lateral_limit_m_s2(env: Envelope) -> float:
    """The lateral acceleration the bank limit allows, g tan(bank_max)."""
    return GRAVITY_M_S2 * math.tan(math.radians(env.bank_max_deg))


def clip_airspeed(airspeed_m_s: float, env: Envelope) -> float:
    return float(np.clip(airspeed_m_s, env.airspeed_min_m_s, env.airspeed_max_m_s))


@dataclass(frozen=True)
class PathFrame:
    """The reference's horizontal path frame seen from the aircraft."""

    tangent: np.ndarray  # (2,) unit, along the reference velocity (east, north)
    right: np.ndarray  # (2,) unit, to the right of the tangent
    along_m: float  # reference ahead of the aircraft (+)
    cross_m: float  # reference right of the aircraft (+)
    along_rate_m_s: float  # d(along)/dt: reference velocity minus ground velocity, along
    cross_rate_m_s: float  # d(cross)/dt
    distance_m: float  # horizontal distance to the reference


def path_frame(state: VehicleState, ref: Setpoint) -> PathFrame:
    v_ref = np.array([ref.vel_east_m_s, ref.vel_north_m_s])
    speed = float(np.hypot(*v_ref))
    if speed > 0.5:
        tangent = v_ref / speed
    else:  # a hovering reference: use the aircraft's own course as the path direction
        v = np.array([state.vel_east_m_s, state.vel_north_m_s])
        n = float(np.hypot(*v))
        yaw = state.yaw_rad if math.isfinite(state.yaw_rad) else 0.0
        tangent = v / n if n > 0.5 else np.array([math.sin(yaw), math.cos(yaw)])
    right = np.array([tangent[1], -tangent[0]])
    err = np.array([ref.east_m - state.east_m, ref.north_m - state.north_m])
    derr = v_ref - np.array([state.vel_east_m_s, state.vel_north_m_s])
    return PathFrame(tangent, right, float(err @ tangent), float(err @ right),
                     float(derr @ tangent), float(derr @ right), float(np.hypot(*err)))


def turn_rate_right_rad_s(ref: Setpoint) -> float:
    """The reference's course rate, clockwise (a right turn) positive: -(v x a)_z / |v|^2."""
    ve, vn = ref.vel_east_m_s, ref.vel_north_m_s
    v2 = ve * ve + vn * vn
    if v2 < 1.0:
        return 0.0
    return -(ve * ref.accel_north_m_s2 - vn * ref.accel_east_m_s2) / v2


def ground_course_rad(state: VehicleState) -> float:
    if state.groundspeed_m_s > 1.0:
        return math.atan2(state.vel_east_m_s, state.vel_north_m_s)
    return state.yaw_rad  # NaN if unknown: the caller then sends nothing


@dataclass(frozen=True)
class LateralTuning:
    """The bank law shared by the ArduPlane and PX4 attitude strategies."""

    turn_lead_s: float = 0.6  # the turn feed-forward is taken this far ahead (roll lag)
    cross_kp_1_s2: float = 0.16  # lateral accel per metre of cross-track error
    cross_kd_1_s: float = 0.9  # lateral accel per m/s of cross-track rate
    cross_share: float = 0.6  # share of the lateral limit the feedback may use
    capture_distance_m: float = 150.0  # farther than this: pursue the reference
    capture_course_deg: float = 75.0  # course off the reference more than this: pursue
    pursuit_lookahead_m: float = 80.0  # pursuit aims this far ahead of the reference
    pursuit_gain_1_s: float = 0.6  # lateral accel per (rad of course error * m/s)


def bank_command_rad(now_s: float, state: VehicleState, ref: Reference, env: Envelope,
                     tune: LateralTuning) -> float:
    """Right-positive bank: tan(bank) = a_lat / g, with a_lat the reference's turn rate
    (taken ``turn_lead_s`` ahead) times the groundspeed, plus a PD on the cross-track
    error; far from the reference (or flying away from it) a course pursuit of a point
    ahead of it instead. Clipped to the envelope's bank limit."""
    r_now = ref(now_s)
    r_lead = ref(now_s + tune.turn_lead_s)
    frame = path_frame(state, r_now)
    gs = max(state.groundspeed_m_s, 1.0)
    lim = lateral_limit_m_s2(env)
    course = ground_course_rad(state)
    ref_course = math.atan2(frame.tangent[0], frame.tangent[1])
    off_course = abs(wrap_pi(ref_course - course))
    if (frame.distance_m > tune.capture_distance_m
            or off_course > math.radians(tune.capture_course_deg)):
        aim = np.array([r_now.east_m, r_now.north_m]) + tune.pursuit_lookahead_m * frame.tangent
        bearing = math.atan2(aim[0] - state.east_m, aim[1] - state.north_m)
        a_lat = tune.pursuit_gain_1_s * gs * wrap_pi(bearing - course)
    else:
        share = tune.cross_share * lim
        feedback = (float(np.clip(tune.cross_kp_1_s2 * frame.cross_m, -share, share))
                    + float(np.clip(tune.cross_kd_1_s * frame.cross_rate_m_s, -share, share)))
        a_lat = turn_rate_right_rad_s(r_lead) * gs + feedback
    a_lat = float(np.clip(a_lat, -lim, lim))
    bank = math.atan(a_lat / GRAVITY_M_S2)
    bmax = math.radians(env.bank_max_deg)
    return float(np.clip(bank, -bmax, bmax))


@dataclass(frozen=True)
class SpeedTuning:
    """Along-track law: a groundspeed demand (reference speed + PI on the along-track
    error) along the reference's direction, turned into the airspeed that gives it: with
    the wind estimated from the measured airspeed and heading, |v_ground - wind|; without
    airspeed, the ratio of the airspeed last commanded to the groundspeed it gave."""

    along_kp_1_s: float = 0.15  # m/s of speed per metre the reference is ahead
    along_ki_1_s2: float = 0.01
    integral_limit_m_s: float = 3.0  # the integral's share of the demand
    integral_band_m: float = 10.0  # integrate only this close (no windup on capture)
    wind_tau_s: float = 5.0  # low-pass of the wind estimate
    ratio_tau_s: float = 15.0  # low-pass of the commanded-airspeed/groundspeed ratio (a
    # faster one oscillates against the autopilot's speed lag)
    speed_lead_s: float = 0.5  # the reference speed and direction this far ahead
    # True: demand the distance to where the reference will be speed_lead_s ahead, over
    # speed_lead_s, so a lagging speed loop still follows a short planned slow-down that
    # a point sample would skip. False: the lead speed plus kp times the along-track error.
    position_window: bool = False
    window_catch_up_m_s: float = 2.0  # bound on the along-track error term of that law


def air_velocity_m_s(state: VehicleState) -> np.ndarray | None:
    """Horizontal air velocity from the airspeed and the heading (yaw), or None."""
    if not (math.isfinite(state.airspeed_m_s) and math.isfinite(state.yaw_rad)
            and state.airspeed_m_s > 1.0):
        return None
    horizontal = math.sqrt(max(state.airspeed_m_s**2 - state.vel_up_m_s**2, 0.0))
    return horizontal * np.array([math.sin(state.yaw_rad), math.cos(state.yaw_rad)])


class SpeedLaw:
    """The along-track PI with anti-windup (the integral runs only near the reference and
    stops while the demand is clipped at the envelope)."""

    def __init__(self, tune: SpeedTuning) -> None:
        self.tune = tune
        self.reset()

    def reset(self) -> None:
        self._integral = 0.0
        self._wind: np.ndarray | None = None
        self._ratio: float | None = None
        self._last_demand: float | None = None
        self._t: float | None = None

    @staticmethod
    def _lowpass(old, new, dt: float, tau: float):
        return new if old is None else old + (new - old) * min(1.0, dt / tau)

    def airspeed(self, now_s: float, state: VehicleState, ref: Reference,
                 env: Envelope) -> float:
        t = self.tune
        dt = 0.0 if self._t is None else float(np.clip(now_s - self._t, 0.0, 0.5))
        self._t = now_s
        v_ground = np.array([state.vel_east_m_s, state.vel_north_m_s])
        gs = float(np.hypot(*v_ground))
        v_air = air_velocity_m_s(state)
        if v_air is not None:
            self._wind = self._lowpass(self._wind, v_ground - v_air, dt, t.wind_tau_s)
        elif self._last_demand is not None and gs > 1.0:
            raw = float(np.clip(self._last_demand / gs, 0.5, 2.0))
            self._ratio = self._lowpass(self._ratio, raw, dt, t.ratio_tau_s)
        frame = path_frame(state, ref(now_s))
        lead = ref(now_s + t.speed_lead_s)
        # The window law needs the measured airspeed: against a learnt airspeed/groundspeed
        # ratio (no airspeed sensor) its stronger along-track gain beats with the slow
        # ratio filter, so that case keeps the classic law.
        if t.position_window and t.speed_lead_s > 0 and v_air is not None:
            here = ref(now_s)
            mean_speed = float((lead.position_m[:2] - here.position_m[:2]) @ frame.tangent
                               ) / t.speed_lead_s
            catch_up = float(np.clip(frame.along_m / t.speed_lead_s, -t.window_catch_up_m_s,
                                     t.window_catch_up_m_s))
            ground_demand = max(mean_speed + catch_up + self._integral, 0.0)
        else:
            ground_demand = max(lead.speed_m_s + t.along_kp_1_s * frame.along_m
                                + self._integral, 0.0)
        if self._wind is not None and v_air is not None:
            direction = path_frame(state, lead).tangent
            demand = float(np.hypot(*(ground_demand * direction - self._wind)))
        else:
            demand = (1.0 if self._ratio is None else self._ratio) * ground_demand
        clipped = clip_airspeed(demand, env)
        self._last_demand = clipped
        if abs(frame.along_m) < t.integral_band_m and (
                clipped == demand or (demand > clipped) != (frame.along_m > 0)):
            self._integral = float(np.clip(self._integral + t.along_ki_1_s2 * frame.along_m
                                           * dt, -t.integral_limit_m_s, t.integral_limit_m_s))
        return clipped


class Resend:
    """When to send an ACKed command again: its value moved by more than ``delta`` and
    ``min_interval_s`` passed (no flooding), or ``refresh_s`` passed anyway."""

    def __init__(self, delta: float, min_interval_s: float, refresh_s: float,
                 circular: bool = False) -> None:
        self.delta, self.min_interval_s, self.refresh_s = delta, min_interval_s, refresh_s
        self.circular = circular
        self.reset()

    def reset(self) -> None:
        self.last_t: float | None = None
        self.last_value: float | None = None

    def due(self, now_s: float, value: float) -> bool:
        if self.last_t is None or self.last_value is None:
            return True
        age = now_s - self.last_t
        if age < self.min_interval_s - 1e-6:
            return False
        change = value - self.last_value
        if self.circular:
            change = (change + 180.0) % 360.0 - 180.0
        return abs(change) > self.delta or age >= self.refresh_s - 1e-6

    def sent(self, now_s: float, value: float) -> None:
        self.last_t, self.last_value = now_s, value


def tuned(cls, **tuning):
    """An instance of the frozen tuning dataclass ``cls`` with ``tuning`` applied; an
    unknown key or a non-finite value is an AdapterError naming the allowed keys."""
    allowed = sorted(f.name for f in fields(cls))
    unknown = sorted(set(tuning) - set(allowed))
    if unknown:
        raise AdapterError(f"unknown tuning key(s) {unknown}; allowed: {', '.join(allowed)}")
    for key, value in tuning.items():
        if isinstance(value, float) and not math.isfinite(value):
            raise AdapterError(f"tuning {key} must be finite, got {value!r}")
    return replace(cls(), **tuning)


class Adapter:
    """The contract: ``start`` on engage, ``step`` every command period (10 Hz), ``stop``
    on disengage. Subclasses implement ``_start`` / ``_step`` / ``_stop``; this class
    holds the safety rules (nothing non-finite in or out, envelope respected)."""

    name: str = "adapter"
    flavor: str = ""
    strategy: str = ""
    # True where the autopilot refuses the command mode until a setpoint stream runs
    # (PX4 OFFBOARD): the loop then asks for the mode only after a first setpoint.
    stream_before_mode_request: bool = False
    # True where the commands are refused outside the command mode (ArduPlane GUIDED):
    # the loop sends none before the mode is confirmed, then starts the adapter afresh.
    commands_need_mode: bool = False
    # True where the mean-course forecast of a weave flies better (docs/manoeuvres.md):
    # ArduPlane's GUIDED channels; PX4's position setpoints hold the chase better.
    course_forecast: bool = False
    standoff_refresh_s: float = 2.0  # an ACKed standoff command is resent this often

    def __init__(self) -> None:
        self.last_state: VehicleState | None = None
        self.last_envelope: Envelope | None = None
        self._standoff_sent_s = -math.inf

    def standoff(self, now_s: float, east_m: float, north_m: float, up_m: float,
                 radius_m: float) -> list[Command]:
        """Loiter about a point (the fallback past its hold). The default is what
        ArduPlane honours: DO_REPOSITION circles the point, refreshed every
        ``standoff_refresh_s``."""
        if not all(math.isfinite(x) for x in (now_s, east_m, north_m, up_m, radius_m)):
            return []
        if now_s - self._standoff_sent_s <= self.standoff_refresh_s:
            return []
        self._standoff_sent_s = now_s
        return [Reposition(east_m, north_m, up_m, radius_m=radius_m)]

    def start(self, now_s: float, state: VehicleState, envelope: Envelope) -> list[Command]:
        self.last_state = state if state.finite else None
        if not (math.isfinite(now_s) and state.finite and envelope_ok(envelope)):
            self._reset()
            return []
        self.last_envelope = envelope
        return self._checked(lambda: self._start(now_s, state, envelope), envelope)

    def step(self, now_s: float, state: VehicleState, ref: Reference,
             envelope: Envelope) -> list[Command]:
        """Commands for ``now_s``. The laws compare the aircraft with the reference at
        the same instant: the state, received up to a telemetry period earlier, is
        carried along its velocity to ``now_s`` first (at most STATE_CARRY_MAX_S)."""
        if not (math.isfinite(now_s) and state.finite and envelope_ok(envelope)):
            return []
        self.last_state = state
        self.last_envelope = envelope
        here = state.carried_to(now_s, STATE_CARRY_MAX_S)
        return self._checked(lambda: self._step(now_s, here, ref, envelope), envelope)

    def stop(self, now_s: float) -> list[Command]:
        if not math.isfinite(now_s):
            return []
        out = self._checked(lambda: self._stop(now_s), None)
        self._reset()
        self._standoff_sent_s = -math.inf
        return out

    def _checked(self, make, envelope: Envelope | None) -> list[Command]:
        try:
            commands = make()
        except (SetpointError, CommandError, ValueError, ZeroDivisionError):
            return []  # a reference that cannot be evaluated gives no command at all
        window = envelope or self.last_envelope
        if window is not None:  # every height inside the altitude window, stop() included
            commands = [replace(c, up_m=window.clamp_up_m(c.up_m))
                        if getattr(c, "up_m", None) is not None else c for c in commands]
        # one non-finite command means the law broke: none of the step's commands go
        # (the gate before the wire would refuse that one alone)
        for cmd in commands:
            try:
                check_finite(cmd)
            except CommandError:
                return []
        return commands

    # -- what subclasses implement ----------------------------------------------------
    def _reset(self) -> None:
        pass

    def _start(self, now_s: float, state: VehicleState, envelope: Envelope) -> list[Command]:
        self._reset()
        return []

    def _step(self, now_s: float, state: VehicleState, ref: Reference,
              envelope: Envelope) -> list[Command]:
        raise NotImplementedError

    def _stop(self, now_s: float) -> list[Command]:
        return []
