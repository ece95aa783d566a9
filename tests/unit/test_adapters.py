"""The autopilot adapters (service.daemon.adapters): sign conventions, envelope clipping,
NaN handling, angle wrapping and ACK rate limits as pure unit tests, then each strategy
flown in closed loop against the simulator's pure classes (sim_bridge.autopilot.Autopilot
and sim_bridge.plant.FixedWingPlant), stepped in-process with a fixed dt, following a
synthetic reference point (straight line and a +-30 deg / 20 s weave at 18 m/s).

Each Command is translated into the Autopilot call that sim_bridge.mavlink_endpoint makes
for the MAVLink message service.daemon.mavlink_io sends for it (COMMAND_INT params,
SET_ATTITUDE_TARGET type_mask with ArduPlane's reading of the bits, local NED)."""

from __future__ import annotations

import inspect
import math
from dataclasses import dataclass, field, replace

import numpy as np
import pytest

from planner.setpoint import Setpoint, SetpointError
from service.daemon.adapters import STRATEGIES, AdapterError, make_adapter
from service.daemon.adapters.base import course_deg
from service.daemon.commands import (
    AttitudeTarget,
    ChangeAltitude,
    ChangeHeading,
    ChangeSpeed,
    GlobalAltitudeTarget,
    PositionTarget,
    Reposition,
    check_finite,
)
from service.daemon.vehicle import Envelope, VehicleState
from sim_bridge import autopilot as ap_mod
from sim_bridge.autopilot import Autopilot
from sim_bridge.plant import FixedWingPlant, PlantSettings

ENV = Envelope(airspeed_min_m_s=10.0, airspeed_max_m_s=30.0, airspeed_cruise_m_s=22.0,
               bank_max_deg=65.0, pitch_max_deg=25.0, pitch_min_deg=-20.0,
               loiter_radius_m=80.0)
ALL = [(f, s) for f, ss in STRATEGIES.items() for s in ss]


def straight_ref(speed=18.0, course_deg_=0.0, origin=(0.0, 0.0, 100.0)):
    c = math.radians(course_deg_)
    v = np.array([speed * math.sin(c), speed * math.cos(c), 0.0])
    o = np.array(origin)

    def ref(t: float) -> Setpoint:
        p = o + v * t
        return Setpoint(t, *p, *v, 0.0, 0.0, 0.0)
    return ref


def state_at(e=0.0, n=0.0, up=100.0, ve=0.0, vn=18.0, airspeed=18.0, t=0.0) -> VehicleState:
    return VehicleState(t, e, n, up, ve, vn, 0.0, 0.0, 0.0, math.atan2(ve, vn) % (2 * math.pi),
                        airspeed, armed=True, airborne=True)


def first(cmds, kind):
    return next((c for c in cmds if isinstance(c, kind)), None)


# -- construction -----------------------------------------------------------------------
def test_make_adapter_names_and_errors():
    for flavor, strategy in ALL:
        a = make_adapter(flavor, strategy)
        assert a.name == f"{flavor}-{strategy}"
    assert make_adapter("ardupilot").name == "ardupilot-attitude"
    assert make_adapter("px4").name == "px4-position"  # docs/daemon.md: the demo flight
    with pytest.raises(ValueError, match="heading"):  # names the allowed strategies
        make_adapter("ardupilot", "velocity")
    with pytest.raises(ValueError, match="ardupilot, px4"):
        make_adapter("inav", "attitude")
    with pytest.raises(AdapterError, match="cross_kp_1_s2"):
        make_adapter("ardupilot", "attitude", no_such_gain=1.0)
    with pytest.raises(AdapterError, match="finite"):
        make_adapter("ardupilot", "attitude", turn_lead_s=math.nan)


# -- sign conventions -------------------------------------------------------------------
@pytest.mark.parametrize("side", [1.0, -1.0])
def test_reference_to_the_right_gives_right_roll(side):
    a = make_adapter("ardupilot", "attitude")
    ref = straight_ref(origin=(side * 30.0, 0.0, 100.0))
    roll = first(a.step(0.0, state_at(), ref, ENV), AttitudeTarget).roll_rad
    assert side * roll > math.radians(5)
    px4 = make_adapter("px4", "attitude")
    roll = first(px4.step(0.0, state_at(), ref, ENV), AttitudeTarget).roll_rad
    assert side * roll > math.radians(5)


def circle_ref(radius_m: float, speed: float = 18.0):
    """A circle through the origin heading north: radius > 0 turns right (clockwise
    about (radius, 0)), < 0 left."""
    R, V = abs(radius_m), speed
    w, sgn = V / R, math.copysign(1.0, radius_m)

    def ref(t):
        a = w * t
        return Setpoint(t, sgn * (R - R * math.cos(a)), R * math.sin(a), 100.0,
                        sgn * V * math.sin(a), V * math.cos(a), 0.0,
                        sgn * V * w * math.cos(a), -V * w * math.sin(a), 0.0)
    return ref


@pytest.mark.parametrize("radius", [60.0, -60.0])
def test_turning_reference_gives_feed_forward_bank(radius):
    """A reference on a turn of radius 60 m at 18 m/s: tan(bank) = V^2 / (R g)."""
    a = make_adapter("ardupilot", "attitude", turn_lead_s=0.0)
    roll = first(a.step(0.0, state_at(), circle_ref(radius), ENV), AttitudeTarget).roll_rad
    assert roll == pytest.approx(math.atan(18.0**2 / (radius * 9.80665)), abs=1e-6)


def test_heading_points_toward_a_reference_on_the_right():
    a = make_adapter("ardupilot", "heading")
    cmd = first(a.step(0.0, state_at(), straight_ref(origin=(40.0, 0.0, 100.0)), ENV),
                ChangeHeading)
    assert 5.0 < cmd.course_deg < 90.0
    a = make_adapter("ardupilot", "heading")
    cmd = first(a.step(0.0, state_at(), straight_ref(origin=(-40.0, 0.0, 100.0)), ENV),
                ChangeHeading)
    assert 270.0 < cmd.course_deg < 355.0


def test_reference_ahead_gives_more_airspeed():
    speeds = {}
    for ahead in (-30.0, 0.0, 30.0):
        a = make_adapter("ardupilot", "attitude")
        cmds = a.step(0.0, state_at(), straight_ref(origin=(0.0, ahead, 100.0)), ENV)
        speeds[ahead] = first(cmds, ChangeSpeed).airspeed_m_s
    assert speeds[-30.0] < speeds[0.0] < speeds[30.0]
    assert speeds[0.0] == pytest.approx(18.0)


@pytest.mark.parametrize("flavor,strategy", [("ardupilot", "attitude"), ("px4", "attitude")])
def test_a_state_received_earlier_is_carried_to_the_command_time(flavor, strategy):
    """An aircraft flying exactly on the reference, whose state arrived 0.2 s before
    the command: the laws see it on the reference (no along-track error, so the plan's
    own speed and no roll), not 3.6 m behind."""
    ref = straight_ref()
    now = 10.0
    late = state_at(n=18.0 * (now - 0.2), t=now - 0.2)
    fresh = state_at(n=18.0 * now, t=now)
    out = {}
    for name, state in (("late", late), ("fresh", fresh)):
        a = make_adapter(flavor, strategy)
        out[name] = a.step(now, state, ref, ENV)
    for kind in (ChangeSpeed, AttitudeTarget):
        got, want = first(out["late"], kind), first(out["fresh"], kind)
        if want is not None:
            assert got == want, (kind.__name__, got, want)
    # carried at most STATE_CARRY_MAX_S: a 3 s old sample is a gap, not a latency
    from service.daemon.adapters.base import STATE_CARRY_MAX_S
    old = state_at(n=0.0, t=now - 3.0).carried_to(now, STATE_CARRY_MAX_S)
    assert old.north_m == pytest.approx(18.0 * STATE_CARRY_MAX_S)
    assert state_at(t=now + 1.0).carried_to(now, STATE_CARRY_MAX_S).north_m == 0.0


def test_airspeed_scaled_by_measured_ratio_and_nan_airspeed_uses_groundspeed():
    ref = straight_ref()
    a = make_adapter("ardupilot", "attitude")
    fast_ground = first(a.step(0.0, state_at(airspeed=18.0 / 1.07), ref, ENV), ChangeSpeed)
    assert fast_ground.airspeed_m_s == pytest.approx(18.0 / 1.07, abs=0.01)
    a = make_adapter("ardupilot", "attitude")
    cmds = a.step(0.0, state_at(airspeed=math.nan), ref, ENV)
    assert first(cmds, ChangeSpeed).airspeed_m_s == pytest.approx(18.0)
    assert first(cmds, AttitudeTarget) is not None


# -- envelope ---------------------------------------------------------------------------
def test_clipping_at_the_envelope():
    far_right = straight_ref(speed=40.0, origin=(120.0, 400.0, 100.0))
    tight = replace(ENV, bank_max_deg=20.0, airspeed_max_m_s=25.0)
    for flavor, strategy in ALL:
        a = make_adapter(flavor, strategy, **({"speed_commands": True}
                                                if strategy == "position" else {}))
        for k in range(5):
            for c in a.step(0.1 * k, state_at(t=0.1 * k), far_right, tight):
                if isinstance(c, AttitudeTarget):
                    assert abs(c.roll_rad) <= math.radians(20.0) + 1e-12
                    assert math.radians(-20.0) <= c.pitch_rad <= math.radians(25.0)
                    assert 0.0 <= c.thrust <= 1.0
                if isinstance(c, ChangeSpeed):
                    assert c.airspeed_m_s == 25.0
    behind = straight_ref(speed=5.0, origin=(0.0, -300.0, 100.0))
    a = make_adapter("ardupilot", "attitude")
    assert first(a.step(0.0, state_at(), behind, ENV), ChangeSpeed).airspeed_m_s == 10.0
    for side in (1.0, -1.0):  # a 20 m turn at 18 m/s needs 58 deg of bank: clipped at 20
        roll = first(make_adapter("ardupilot", "attitude").step(
            0.0, state_at(), circle_ref(side * 20.0), tight), AttitudeTarget).roll_rad
        assert roll == pytest.approx(side * math.radians(20.0))


def test_pitch_within_envelope_for_big_altitude_errors():
    for dz in (-500.0, 500.0):
        a = make_adapter("px4", "attitude")
        c = first(a.step(0.0, state_at(), straight_ref(origin=(0, 0, 100 + dz)), ENV),
                  AttitudeTarget)
        assert math.radians(-20.0) <= c.pitch_rad <= math.radians(25.0)
        assert (c.pitch_rad > 0) == (dz > 0)
        alt = first(make_adapter("ardupilot", "attitude").step(
            0.0, state_at(), straight_ref(origin=(0, 0, 100 + dz)), ENV), ChangeAltitude)
        assert alt.up_m == max(100 + dz, 5.0)  # never 0 or below (ArduPlane DENIES z = 0)


# -- non-finite in, nothing out ---------------------------------------------------------
@pytest.mark.parametrize("flavor,strategy", ALL)
def test_nan_in_nothing_out(flavor, strategy):
    a = make_adapter(flavor, strategy)
    good = straight_ref()
    assert a.step(0.0, state_at(e=math.nan), good, ENV) == []
    assert a.step(0.0, state_at(vn=math.inf), good, ENV) == []
    assert a.step(math.nan, state_at(), good, ENV) == []
    assert a.step(0.0, state_at(), good, replace(ENV, bank_max_deg=math.nan)) == []
    assert a.step(0.0, state_at(), good, replace(ENV, airspeed_min_m_s=40.0)) == []

    def nan_ref(t):
        return Setpoint(t, math.nan, 0.0, 100.0, 0.0, 18.0, 0.0, 0.0, 0.0, 0.0)

    def raising_ref(t):
        raise SetpointError("the plan holds non-finite values")
    assert a.step(0.0, state_at(), nan_ref, ENV) == []
    assert a.step(0.0, state_at(), raising_ref, ENV) == []
    assert a.start(0.0, state_at(e=math.nan), ENV) == []
    cmds = a.step(0.0, state_at(), good, ENV)
    assert cmds, "a good state and reference must give commands"
    for c in cmds:
        check_finite(c)


def test_course_wraps_and_is_never_360():
    assert course_deg(2 * math.pi) == 0.0
    assert course_deg(-1e-12) == 0.0
    assert course_deg(math.radians(359.999)) == 0.0
    assert course_deg(math.radians(-90)) == 270.0
    assert course_deg(math.radians(450)) == 90.0
    # a reference straight north, slightly to the left: the course is just below 360
    a = make_adapter("ardupilot", "heading", heading_delta_deg=0.0)
    seen = []
    for k in range(200):
        t = 0.5 * k
        off = -0.05 * math.sin(k)
        cmds = a.step(t, state_at(t=t, n=18.0 * t), straight_ref(origin=(off, 0, 100)), ENV)
        seen += [c.course_deg for c in cmds if isinstance(c, ChangeHeading)]
    assert seen and all(0.0 <= c < 360.0 for c in seen)
    assert any(c > 359.0 for c in seen) and any(c < 1.0 for c in seen)


# -- rate limits ------------------------------------------------------------------------
ACKED = (ChangeSpeed, ChangeAltitude, ChangeHeading, Reposition)


@pytest.mark.parametrize("flavor,strategy", ALL)
def test_acked_commands_do_not_flood(flavor, strategy):
    """Over 60 s at 10 Hz with a reference whose speed and height change at every call,
    no ACKed command type is sent faster than 2 Hz (the carrot baseline: 5 Hz, as on the
    SITL); the streamed messages go out at every call."""
    a = make_adapter(flavor, strategy, **({"speed_commands": True}
                                            if strategy == "position" else {}))

    def jumpy(t):
        k = round(t * 10)
        return Setpoint(t, 0.0, 18.0 * t + 20.0 * (k % 2), 100.0 + 10.0 * (k % 2),
                        0.0, 18.0 + 4.0 * (k % 2), 0.0, 0.0, 0.0, 0.0)
    times: dict[type, list[float]] = {}
    streamed = 0
    for k in range(600):
        t = 0.1 * k
        cmds = a.step(t, state_at(t=t, n=18.0 * t), jumpy, ENV)
        for c in cmds:
            times.setdefault(type(c), []).append(t)
        streamed += any(isinstance(c, (AttitudeTarget, PositionTarget)) for c in cmds)
    for kind, ts in times.items():
        if kind in ACKED:
            gaps = np.diff(ts)
            limit = 0.2 if strategy == "carrot" and kind is Reposition else 0.5
            assert gaps.min() >= limit - 1e-6, (kind.__name__, gaps.min())
            assert gaps.max() <= 2.0 + 1e-6  # and refreshed
    if strategy in ("attitude", "position"):
        assert streamed == 600


def test_stop_leaves_a_sane_state():
    ref = straight_ref()
    for flavor, strategy in ALL:
        a = make_adapter(flavor, strategy)
        a.start(0.0, state_at(), ENV)
        a.step(0.1, state_at(e=5.0, n=1.8, t=0.1), ref, ENV)
        out = a.stop(0.2)
        if strategy in ("heading", "far-carrot"):  # loiter where the plane is
            assert out == [Reposition(5.0, 1.8, 100.0)]
        else:
            assert out == []
    p = make_adapter("px4", "position").start(0.0, state_at(), ENV)
    assert p == [PositionTarget(0.0, 300.0, 100.0, 0.0, 18.0, 0.0)]


def test_deterministic():
    ref = straight_ref(origin=(20.0, -10.0, 110.0))
    runs = []
    for _ in range(2):
        a = make_adapter("ardupilot", "attitude")
        runs.append([a.step(0.1 * k, state_at(t=0.1 * k), ref, ENV) for k in range(30)])
    assert runs[0] == runs[1]


# -- closed loop against the simulator --------------------------------------------------
def weave_ref(speed=18.0, amp_deg=30.0, period_s=20.0, duration_s=120.0, up_m=100.0):
    """A point on a course weaving +-amp about north (course = amp sin(2 pi t / period)),
    integrated finely; velocity and acceleration are exact."""
    w = 2 * math.pi / period_s
    amp = math.radians(amp_deg)
    dt = 0.005
    ts = np.arange(0.0, duration_s + dt, dt)
    course = amp * np.sin(w * ts)
    ve, vn = speed * np.sin(course), speed * np.cos(course)
    east = np.concatenate([[0.0], np.cumsum(0.5 * (ve[1:] + ve[:-1]) * dt)])
    north = np.concatenate([[0.0], np.cumsum(0.5 * (vn[1:] + vn[:-1]) * dt)])

    def ref(t: float) -> Setpoint:
        c = amp * math.sin(w * t)
        rate = amp * w * math.cos(w * t)
        v_e, v_n = speed * math.sin(c), speed * math.cos(c)
        return Setpoint(t, float(np.interp(t, ts, east)), float(np.interp(t, ts, north)),
                        up_m, v_e, v_n, 0.0, rate * v_n, -rate * v_e, 0.0)
    return ref


def envelope_of(ap: Autopilot) -> Envelope:
    """The envelope the daemon would read from the autopilot's parameters."""
    def p(name, default):
        return ap.p(name) if name in ap.params else default
    if ap.flavor == "ardupilot":
        return Envelope(p("AIRSPEED_MIN", 10.0), p("AIRSPEED_MAX", 30.0),
                        p("AIRSPEED_CRUISE", 22.0), p("ROLL_LIMIT_DEG", 65.0),
                        p("PTCH_LIM_MAX_DEG", 20.0), p("PTCH_LIM_MIN_DEG", -25.0),
                        p("WP_LOITER_RAD", 80.0))
    return Envelope(p("FW_AIRSPD_MIN", 10.0), p("FW_AIRSPD_MAX", 20.0),
                    p("FW_AIRSPD_TRIM", 15.0), p("FW_R_LIM", 50.0), p("FW_P_LIM_MAX", 30.0),
                    p("FW_P_LIM_MIN", -30.0), p("NAV_LOITER_RAD", 80.0))


def attitude_mask(flavor: str, c: AttitudeTarget) -> int:
    """As service.daemon.mavlink_io sends it: ArduPlane reads the rate bits as 'use this
    angle' with the attitude bit set (roll only 198, roll + pitch 196, thrust bit 64);
    PX4 uses the quaternion whole (rate bits set, attitude bit clear)."""
    thr = 0 if c.use_thrust else 64
    if flavor == "ardupilot":
        return 128 | (0 if c.use_pitch else 2) | 4 | thr
    return 1 | 2 | 4 | thr


@dataclass
class Flight:
    dist_m: np.ndarray  # 3D distance to the reference after the settle
    errors_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))  # t, along,
    # cross, up: the reference ahead, right of and above the aircraft (whole flight)
    results: list[int] = field(default_factory=list)  # every ACK result
    counts: dict[str, int] = field(default_factory=dict)
    max_roll_deg: float = 0.0
    min_airspeed_m_s: float = math.inf

    @property
    def median(self) -> float:
        return float(np.median(self.dist_m))

    @property
    def p95(self) -> float:
        return float(np.percentile(self.dist_m, 95))


def fly(flavor: str, strategy: str, ref, duration_s: float = 75.0, settle_s: float = 30.0,
        dt_s: float = 0.05, start_offset=(-30.0, -50.0, -5.0), airspeed_known: bool = True,
        autopilot_cls=Autopilot, plant_settings: PlantSettings | None = None,
        start_course_deg: float | None = None, **tuning) -> Flight:
    """Fly one adapter against the simulator's autopilot and plant for ``duration_s``."""
    settings = plant_settings or PlantSettings()
    r0 = ref(0.0)
    pos = (r0.east_m + start_offset[0], r0.north_m + start_offset[1],
           r0.up_m + start_offset[2])
    v0 = (r0.vel_east_m_s, r0.vel_north_m_s, 0.0)
    if start_course_deg is not None:  # start on this course instead of the reference's
        c = math.radians(start_course_deg)
        v0 = (r0.speed_m_s * math.sin(c), r0.speed_m_s * math.cos(c), 0.0)
    plant = FixedWingPlant(settings, pos, v0, on_ground=False)
    ap = autopilot_cls(flavor, settings.airframe, settings.battery)
    ap.armed = True
    ap.tick(0.0, plant.state)
    env = envelope_of(ap)
    adapter = make_adapter(flavor, strategy, **tuning)
    flight = Flight(np.zeros(0))
    takes_velocity = "velocity_ned" in inspect.signature(ap.on_position_target_local).parameters

    def vstate(t):
        s = plant.state
        return VehicleState(t, s.east_m, s.north_m, s.up_m, s.ground_vel_east_m_s,
                            s.ground_vel_north_m_s, s.ground_vel_up_m_s, s.roll_rad,
                            s.pitch_rad, s.yaw_rad,
                            s.airspeed_m_s if airspeed_known else math.nan, armed=True,
                            airborne=True, custom_mode=ap.custom_mode, flavor=flavor)

    def send(t, c):
        flight.counts[type(c).__name__] = flight.counts.get(type(c).__name__, 0) + 1
        res = None
        if isinstance(c, Reposition):
            res = ap.command(t, ap_mod.CMD_DO_REPOSITION,
                             (-1.0, 1.0 if c.change_mode else 0.0, c.radius_m,
                              1.0 if c.counter_clockwise else 0.0),
                             (c.east_m, c.north_m, c.up_m), ap_mod.FRAME_GLOBAL_REL_INT)
        elif isinstance(c, ChangeSpeed):
            if flavor == "ardupilot":
                res = ap.command(t, ap_mod.CMD_GUIDED_CHANGE_SPEED, (0.0, c.airspeed_m_s, 0.0,
                                                                      0.0), None, 0)
            else:
                res = ap.command(t, ap_mod.CMD_DO_CHANGE_SPEED, (0.0, c.airspeed_m_s, -1.0))
        elif isinstance(c, ChangeAltitude):
            res = ap.command(t, ap_mod.CMD_GUIDED_CHANGE_ALTITUDE, (0.0, 0.0, c.rate_m_s, 0.0),
                             (math.nan, math.nan, c.up_m), ap_mod.FRAME_GLOBAL_REL)
        elif isinstance(c, ChangeHeading):
            res = ap.command(t, ap_mod.CMD_GUIDED_CHANGE_HEADING,
                             (0.0, c.course_deg, c.accel_limit_m_s2, 0.0), None, 0)
        elif isinstance(c, AttitudeTarget):
            pitch = c.pitch_rad if c.use_pitch else plant.state.pitch_rad
            ap.on_attitude_target(t, attitude_mask(flavor, c), c.roll_rad, pitch, c.thrust)
        elif isinstance(c, PositionTarget):
            mask = 64 | 128 | 256 | 1024 | 2048 | (0 if c.use_velocity else 8 | 16 | 32)
            kwargs = ({"velocity_ned": (c.vel_north_m_s, c.vel_east_m_s, -c.vel_up_m_s)}
                      if takes_velocity and c.use_velocity else {})
            ap.on_position_target_local(t, ap_mod.FRAME_LOCAL_NED, mask, c.north_m, c.east_m,
                                        -c.up_m, **kwargs)
        elif isinstance(c, GlobalAltitudeTarget):
            ap.on_position_target_global(t, ap_mod.FRAME_GLOBAL_REL_INT, 0xFF8,
                                         (c.east_m, c.north_m, c.up_m))
        else:
            raise AssertionError(f"unexpected command {c!r}")
        if res is not None:
            flight.results.append(res)

    n_steps = round(duration_s / dt_s)
    every = round(0.1 / dt_s)  # the adapter runs at 10 Hz
    dist, errors = [], []
    t = 0.0
    if flavor == "ardupilot":
        assert ap.set_mode(t, ap.modes["GUIDED"]) == ap_mod.ACCEPTED
    engaged = False
    for k in range(n_steps):
        t = k * dt_s
        if k % every == 0:
            v = vstate(t)
            cmds = adapter.step(t, v, ref, env) if engaged else adapter.start(t, v, env)
            engaged = True
            for c in cmds:
                check_finite(c)
                send(t, c)
            if flavor == "px4" and t >= 0.5 and ap.mode_name != "OFFBOARD":
                assert ap.set_mode(t, ap.modes["OFFBOARD"]) == ap_mod.ACCEPTED
        plant.step(ap.tick(t, plant.state), dt_s)
        s = plant.state
        flight.max_roll_deg = max(flight.max_roll_deg, abs(math.degrees(s.roll_rad)))
        flight.min_airspeed_m_s = min(flight.min_airspeed_m_s, s.airspeed_m_s)
        r = ref(t + dt_s)
        d = r.position_m - s.position_m
        u = r.velocity_m_s[:2] / max(float(np.linalg.norm(r.velocity_m_s[:2])), 1e-9)
        errors.append((t + dt_s, d[0] * u[0] + d[1] * u[1], d[0] * u[1] - d[1] * u[0], d[2]))
        if t + dt_s >= settle_s:
            dist.append(float(np.linalg.norm(d)))
    flight.dist_m = np.array(dist)
    flight.errors_m = np.array(errors)
    return flight


STRAIGHT = straight_ref()
WEAVE = weave_ref()


def _report(name, f: Flight) -> str:
    return f"{name}: median {f.median:.1f} m, p95 {f.p95:.1f} m, counts {f.counts}"


def _clean(f: Flight) -> None:
    assert set(f.results) <= {ap_mod.ACCEPTED}, f.results  # every ACKed command accepted


@pytest.mark.parametrize("target", ["straight", "weave"])
def test_closed_loop_attitude_holds_metres(target):
    ref = STRAIGHT if target == "straight" else WEAVE
    f = fly("ardupilot", "attitude", ref)
    print(_report(f"ardupilot-attitude {target}", f))
    _clean(f)
    assert f.median < 2.0 and f.p95 < 4.0
    assert f.counts["AttitudeTarget"] >= 10 * 75 - 1  # refreshed every call


@pytest.mark.parametrize("target", ["straight", "weave"])
def test_closed_loop_heading_holds_metres(target):
    ref = STRAIGHT if target == "straight" else WEAVE
    f = fly("ardupilot", "heading", ref)
    print(_report(f"ardupilot-heading {target}", f))
    _clean(f)
    assert f.median < 3.0 and f.p95 < 5.0


def test_closed_loop_attitude_in_crosswind_and_from_far_away():
    """5 m/s of crosswind on the weave (the airspeed needed swings +-2.4 m/s with the
    course); and a start 390 m off, flying the opposite way."""
    f = fly("ardupilot", "attitude", WEAVE, plant_settings=PlantSettings(wind_east_m_s=5.0))
    _clean(f)
    # TECS trades height for those speed swings and the SITL plane's drag (22 % throttle
    # at 15 m/s) takes thrust to win them back: metres more than the old sim's 4
    assert f.median < 5.0 and f.p95 < 7.0
    f = fly("ardupilot", "attitude", STRAIGHT, start_offset=(250.0, 300.0, -30.0),
            start_course_deg=180.0, settle_s=45.0)
    _clean(f)
    assert f.median < 2.0 and f.p95 < 5.0


def test_closed_loop_without_airspeed_in_a_headwind():
    """No airspeed reported (NaN) and 6 m/s of headwind: the airspeed that gives the
    groundspeed is learnt from the commanded airspeed and the groundspeed it gave."""
    f = fly("ardupilot", "attitude", STRAIGHT, duration_s=90.0, settle_s=60.0,
            airspeed_known=False, plant_settings=PlantSettings(wind_north_m_s=-6.0))
    _clean(f)
    assert f.median < 2.0 and f.p95 < 4.0


def test_closed_loop_far_carrot_straight_good_weave_lags():
    s = fly("ardupilot", "far-carrot", STRAIGHT)
    w = fly("ardupilot", "far-carrot", WEAVE)
    print(_report("far-carrot straight", s), _report("far-carrot weave", w))
    _clean(s)
    _clean(w)
    assert s.median < 3.0
    assert w.median > 5.0 * fly("ardupilot", "attitude", WEAVE).median


def test_closed_loop_carrot_settles_near_loiter_radius():
    f = fly("ardupilot", "carrot", STRAIGHT)
    print(_report("carrot straight", f))
    _clean(f)
    assert f.median > 40.0  # circling the moving carrot, far outside a 20 m band


@pytest.mark.parametrize("target", ["straight", "weave"])
def test_closed_loop_px4_attitude_holds_metres(target):
    ref = STRAIGHT if target == "straight" else WEAVE
    f = fly("px4", "attitude", ref)
    print(_report(f"px4-attitude {target}", f))
    assert f.median < 2.0 and f.p95 < 4.0


def test_closed_loop_px4_position_tracks_the_path_not_the_point():
    """PX4 flies a position + velocity setpoint as a path through the point along the
    velocity, at its trim airspeed (cruising speed ignored in offboard): the cross-track
    error closes, the along-track gap does not. Reference at trim (15 m/s): the initial
    50 m gap stays; at 18 m/s it grows by about 3 m/s."""
    trim = fly("px4", "position", straight_ref(speed=15.0))
    fast = fly("px4", "position", STRAIGHT)
    for f in (trim, fast):
        late = f.errors_m[f.errors_m[:, 0] > 30.0]
        assert np.median(np.abs(late[:, 2])) < 2.0  # on the path laterally
    late = trim.errors_m[trim.errors_m[:, 0] > 30.0]
    assert 30.0 < np.median(late[:, 1]) < 70.0  # the 50 m gap is not closed
    e = fast.errors_m
    growth = (e[-1, 1] - e[e[:, 0] > 30.0][0, 1]) / (e[-1, 0] - 30.0)
    assert 2.0 < growth < 4.0


def test_standoff_is_what_each_autopilot_honours():
    """ArduPlane: DO_REPOSITION circles the point, resent every 2 s (ACKed). PX4: a
    position setpoint at every call, which also keeps the OFFBOARD stream alive; and
    OFFBOARD is requested only once a setpoint stream runs."""
    ap = make_adapter("ardupilot", "attitude")
    first = ap.standoff(10.0, 5.0, 6.0, 110.0, 80.0)
    assert [type(c).__name__ for c in first] == ["Reposition"]
    assert (first[0].east_m, first[0].north_m, first[0].up_m, first[0].radius_m) == \
        (5.0, 6.0, 110.0, 80.0)
    assert ap.standoff(11.0, 5.0, 6.0, 110.0, 80.0) == []
    assert len(ap.standoff(12.1, 5.0, 6.0, 110.0, 80.0)) == 1
    assert ap.standoff(20.0, math.nan, 6.0, 110.0, 80.0) == []
    assert not ap.stream_before_mode_request
    for strategy in ("position", "attitude"):
        px = make_adapter("px4", strategy)
        assert px.stream_before_mode_request
        for t in (10.0, 10.1, 10.2):
            (cmd,) = px.standoff(t, 5.0, 6.0, 110.0, 80.0)
            assert type(cmd).__name__ == "PositionTarget" and not cmd.use_velocity
