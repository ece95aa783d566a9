"""Typed commands (service.daemon.commands) -> MAVLink frames, per autopilot flavour:
one encoder per (command type, flavour) in ``ENCODERS``, each documenting what its command
becomes (sources: ArduPlane/GCS_MAVLink_Plane.cpp, PX4 mavlink_receiver.cpp, the MAVLink
common.xml). Pure; what a flavour cannot carry (yet) is a CommandError."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

from service.daemon.commands import (
    AttitudeTarget,
    ChangeAltitude,
    ChangeHeading,
    ChangeSpeed,
    CommandError,
    GlobalAltitudeTarget,
    PositionTarget,
    Reposition,
    SetMode,
)
from wire import mavlink2, mavlink_ids
from wire.geodesy import Home, enu_to_ned, ned_to_enu, to_geodetic, to_local
from wire.modes import set_mode_params

mav = mavlink2.mavlink

MAX_SPEED_M_S = 150.0
MAX_LATERAL_ACCEL_M_S2 = 50.0  # ChangeHeading accel 0 with the roll limit unknown
GRAVITY_M_S2 = 9.80665
ARDUPILOT_ROLL_PARAM = "ROLL_LIMIT_DEG"

# SET_ATTITUDE_TARGET / SET_POSITION_TARGET_* type_mask bits (wire/mavlink_ids.py).
ATT_ROLL_RATE_IGNORE = mavlink_ids.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
ATT_PITCH_RATE_IGNORE = mavlink_ids.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
ATT_YAW_RATE_IGNORE = mavlink_ids.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
ATT_THROTTLE_IGNORE = mavlink_ids.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
ATT_ATTITUDE_IGNORE = mavlink_ids.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
POS_VEL_IGNORE = mavlink_ids.POSITION_TARGET_VELOCITY_IGNORE
POS_ACC_IGNORE = mavlink_ids.POSITION_TARGET_ACCELERATION_IGNORE
POS_YAW_IGNORE = mavlink_ids.POSITION_TARGET_YAW_IGNORE


# -- the frames an encoder returns (the link fills in ids and time) --------------------
class CommandLong(NamedTuple):
    command: int
    params: tuple[float, ...]  # param1.. in order; the rest are 0


class CommandInt(NamedTuple):
    command: int
    frame: int
    p1: float
    p2: float
    p3: float
    p4: float
    x: int
    y: int
    z: float


class Setpoint(NamedTuple):
    """A SET_* message: ``fields`` follow time_boot_ms, target_system, target_component."""

    name: str  # pymavlink's message name, e.g. "set_attitude_target"
    fields: tuple


Frame = CommandLong | CommandInt | Setpoint


@dataclass(frozen=True)
class Context:
    """What the encoders need to know of the autopilot, read once per command."""

    flavor: str | None
    home: Home | None  # our home: the origin of the command's east/north/up
    autopilot_home: Home | None
    autopilot_home_local_ned: tuple[float, float, float]
    attitude_rad: tuple[float, float, float] | None  # roll, pitch, yaw
    params: Mapping[str, float]


# -- pure helpers (unit-tested) -------------------------------------------------------
def euler_to_quaternion(roll: float, pitch: float, yaw: float) -> list[float]:
    """[w, x, y, z] of the aerospace (Z-Y-X, NED body) rotation, as SET_ATTITUDE_TARGET
    expects (common.xml: w, x, y, z order)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]


def attitude_type_mask(flavor: str, use_pitch: bool, use_thrust: bool) -> int:
    """SET_ATTITUDE_TARGET type_mask for a roll (+ pitch, + thrust) command.

    ArduPlane (GCS_MAVLink_Plane.cpp, handle_set_attitude_target) inverts the mask and
    reads the three *rate* bits as "use this Euler angle of the quaternion" when the
    attitude bit is set; with the attitude bit clear it forces roll, pitch *and* yaw
    (the yaw angle then drives the rudder). Rates themselves are never used. So roll only
    is ATTITUDE_IGNORE | PITCH_RATE_IGNORE | YAW_RATE_IGNORE (+ THROTTLE_IGNORE) = 198,
    roll and pitch 196, and clearing THROTTLE_IGNORE forces the throttle (thrust * 100 %).
    PX4 follows the common.xml meaning: the quaternion is used whole (attitude bit
    clear, all rate bits set); pitch not commanded is filled with the current pitch.
    """
    thrust_bit = 0 if use_thrust else ATT_THROTTLE_IGNORE
    if flavor == "ardupilot":
        pitch_bit = 0 if use_pitch else ATT_PITCH_RATE_IGNORE
        return ATT_ATTITUDE_IGNORE | pitch_bit | ATT_YAW_RATE_IGNORE | thrust_bit
    return ATT_ROLL_RATE_IGNORE | ATT_PITCH_RATE_IGNORE | ATT_YAW_RATE_IGNORE | thrust_bit


def _need_home(ctx: Context) -> Home:
    if ctx.home is None:
        raise CommandError("home not known yet (no HOME_POSITION)")
    return ctx.home


def _relative_alt(ctx: Context, home: Home, up_m: float) -> float:
    """Metres above the autopilot's home of a point ``up_m`` above our home."""
    ap = ctx.autopilot_home
    return up_m + (home.alt_m - ap.alt_m if ap is not None else 0.0)


def _geo_int(home: Home, east_m: float, north_m: float) -> tuple[int, int]:
    lat, lon, _ = to_geodetic(home, east_m, north_m, 0.0)
    if not (math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90 and abs(lon) <= 180):
        raise CommandError(f"point ({east_m}, {north_m}) is not a valid position")
    return round(lat * 1e7), round(lon * 1e7)


def _airspeed_in_range(cmd: ChangeSpeed) -> float:
    if not 0 < cmd.airspeed_m_s <= MAX_SPEED_M_S:
        raise CommandError(f"ChangeSpeed.airspeed_m_s out of range: {cmd.airspeed_m_s}")
    return cmd.airspeed_m_s


def _check_attitude(cmd: AttitudeTarget) -> None:
    if abs(cmd.roll_rad) > math.radians(90) or abs(cmd.pitch_rad) > math.radians(90):
        raise CommandError(f"AttitudeTarget angles out of range: {cmd!r}")
    if not 0.0 <= cmd.thrust <= 1.0:
        raise CommandError(f"AttitudeTarget.thrust must be in [0, 1], got {cmd.thrust}")


def _attitude_frame(cmd: AttitudeTarget, flavor: str,
                    attitude: tuple[float, float, float]) -> Setpoint:
    pitch = cmd.pitch_rad if cmd.use_pitch else attitude[1]
    q = euler_to_quaternion(cmd.roll_rad, pitch, attitude[2])
    mask = attitude_type_mask(flavor, cmd.use_pitch, cmd.use_thrust)
    return Setpoint("set_attitude_target", (mask, q, 0.0, 0.0, 0.0, float(cmd.thrust)))


# -- one encoder per (command type, flavour) --------------------------------------------
def _set_mode(cmd: SetMode, ctx: Context) -> Frame:
    """COMMAND_LONG MAV_CMD_DO_SET_MODE with wire.modes.set_mode_params."""
    try:
        p1, p2, p3 = set_mode_params(ctx.flavor, cmd.mode)
    except ValueError as exc:
        raise CommandError(str(exc)) from exc
    return CommandLong(mav.MAV_CMD_DO_SET_MODE, (p1, p2, p3))


def _reposition(cmd: Reposition, ctx: Context) -> Frame:
    """COMMAND_INT MAV_CMD_DO_REPOSITION, frame GLOBAL_RELATIVE_ALT_INT, x/y lat/lon * 1e7,
    z metres above the autopilot's home; param1 -1 (default speed), param2 1 if
    change_mode (MAV_DO_REPOSITION_FLAGS_CHANGE_MODE), param3 radius (ArduPlane: > 0 sets
    the loiter radius), param4 1 if counter-clockwise."""
    home = _need_home(ctx)
    if cmd.radius_m < 0:
        raise CommandError(f"Reposition.radius_m must be >= 0, got {cmd.radius_m}")
    x, y = _geo_int(home, cmd.east_m, cmd.north_m)
    flags = float(mav.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE) if cmd.change_mode else 0.0
    return CommandInt(mav.MAV_CMD_DO_REPOSITION, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, -1.0,
                      flags, float(cmd.radius_m), 1.0 if cmd.counter_clockwise else 0.0,
                      x, y, _relative_alt(ctx, home, cmd.up_m))


def _guided_change_speed(cmd: ChangeSpeed, ctx: Context) -> Frame:
    """ArduPlane: COMMAND_INT MAV_CMD_GUIDED_CHANGE_SPEED (param1 0 airspeed, param2 m/s,
    param3 0)."""
    return CommandInt(mav.MAV_CMD_GUIDED_CHANGE_SPEED, mav.MAV_FRAME_GLOBAL,
                      float(mav.SPEED_TYPE_AIRSPEED), _airspeed_in_range(cmd), 0.0, 0.0, 0, 0, 0.0)


def _do_change_speed(cmd: ChangeSpeed, ctx: Context) -> Frame:
    """PX4: COMMAND_LONG MAV_CMD_DO_CHANGE_SPEED (param1 0 airspeed, param2 m/s, param3 -1
    throttle unchanged)."""
    return CommandLong(mav.MAV_CMD_DO_CHANGE_SPEED,
                       (float(mav.SPEED_TYPE_AIRSPEED), _airspeed_in_range(cmd), -1.0))


def _guided_change_altitude(cmd: ChangeAltitude, ctx: Context) -> Frame:
    """ArduPlane: COMMAND_INT MAV_CMD_GUIDED_CHANGE_ALTITUDE, frame
    MAV_FRAME_GLOBAL_RELATIVE_ALT (ArduPlane maps every global frame, _INT or not, through
    mavlink_coordinate_frame_to_location_alt_frame; the non-_INT name is the one MAVLink
    keeps), z relative to the autopilot's home, param3 the climb rate (0: as fast as it
    can). ArduPlane denies z == 0 and z == -1."""
    home = _need_home(ctx)
    return CommandInt(mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                      0.0, 0.0, abs(cmd.rate_m_s), 0.0, 0, 0,
                      _relative_alt(ctx, home, cmd.up_m))


def _guided_change_heading(cmd: ChangeHeading, ctx: Context) -> Frame:
    """ArduPlane: COMMAND_INT MAV_CMD_GUIDED_CHANGE_HEADING, param1 0 (course over ground),
    param2 degrees in [0, 360), param3 the lateral acceleration limit. ArduPlane uses
    max(param3, 0.05) as the limit (a bank of atan(a / g)), so accel 0 is sent as
    g * tan(roll limit) (the autopilot's ROLL_LIMIT_DEG when read, else 50 m/s^2, which
    the roll limit then clips)."""
    course = cmd.course_deg % 360.0
    accel = cmd.accel_limit_m_s2
    if accel < 0:
        raise CommandError(f"ChangeHeading.accel_limit_m_s2 must be >= 0, got {accel}")
    if accel == 0:
        roll = ctx.params.get(ARDUPILOT_ROLL_PARAM)
        accel = (GRAVITY_M_S2 * math.tan(math.radians(min(roll, 80.0))) if roll
                 else MAX_LATERAL_ACCEL_M_S2)
    return CommandInt(mav.MAV_CMD_GUIDED_CHANGE_HEADING, mav.MAV_FRAME_GLOBAL,
                      float(mav.HEADING_TYPE_COURSE_OVER_GROUND), course, accel, 0.0, 0, 0, 0.0)


def _attitude_ardupilot(cmd: AttitudeTarget, ctx: Context) -> Frame:
    """SET_ATTITUDE_TARGET with the quaternion of (roll, pitch, the current yaw); the
    type_mask is documented at attitude_type_mask."""
    _check_attitude(cmd)
    # ArduPlane with the 198/196 masks ignores the quaternion's yaw
    return _attitude_frame(cmd, "ardupilot", ctx.attitude_rad or (0.0, 0.0, 0.0))


def _attitude_px4(cmd: AttitudeTarget, ctx: Context) -> Frame:
    """As _attitude_ardupilot; PX4 flies the quaternion's yaw, so the attitude must be
    known."""
    _check_attitude(cmd)
    if ctx.attitude_rad is None:
        raise CommandError("attitude not known yet: PX4 would fly the quaternion's yaw")
    return _attitude_frame(cmd, "px4", ctx.attitude_rad)


def _local_position(cmd: PositionTarget, ctx: Context) -> Frame:
    """SET_POSITION_TARGET_LOCAL_NED, MAV_FRAME_LOCAL_NED about the autopilot's local
    origin (from HOME_POSITION x/y/z), accelerations and yaw ignored, velocity per
    use_velocity."""
    home = _need_home(ctx)
    # our frame -> autopilot local ENU: subtract where its local origin lies in ours
    if ctx.autopilot_home is not None:
        he, hn, hu = to_local(home, *ctx.autopilot_home.as_tuple())
        le, ln, lu = ned_to_enu(*ctx.autopilot_home_local_ned)
        origin = (he - le, hn - ln, hu - lu)
    else:
        origin = (0.0, 0.0, 0.0)
    n, e, d = enu_to_ned(cmd.east_m - origin[0], cmd.north_m - origin[1],
                         cmd.up_m - origin[2])
    vn, ve, vd = enu_to_ned(cmd.vel_east_m_s, cmd.vel_north_m_s, cmd.vel_up_m_s)
    mask = POS_ACC_IGNORE | POS_YAW_IGNORE | (0 if cmd.use_velocity else POS_VEL_IGNORE)
    return Setpoint("set_position_target_local_ned",
                    (mav.MAV_FRAME_LOCAL_NED, mask, n, e, d, vn, ve, vd,
                     0.0, 0.0, 0.0, 0.0, 0.0))


def _global_altitude(cmd: GlobalAltitudeTarget, ctx: Context) -> Frame:
    """SET_POSITION_TARGET_GLOBAL_INT, GLOBAL_RELATIVE_ALT_INT, velocity / acceleration /
    yaw ignored; lat/lon filled (ArduPlane uses only alt)."""
    home = _need_home(ctx)
    x, y = _geo_int(home, cmd.east_m, cmd.north_m)
    mask = POS_VEL_IGNORE | POS_ACC_IGNORE | POS_YAW_IGNORE
    return Setpoint("set_position_target_global_int",
                    (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mask, x, y,
                     _relative_alt(ctx, home, cmd.up_m), 0, 0, 0, 0, 0, 0, 0, 0))


ANY = None  # an encoder that needs no flavour: it is used before the first HEARTBEAT too
Encoder = Callable[[Any, Context], Frame]
ENCODERS: dict[tuple[type, str | None], Encoder] = {
    (SetMode, "ardupilot"): _set_mode,
    (SetMode, "px4"): _set_mode,
    (Reposition, ANY): _reposition,
    (ChangeSpeed, "ardupilot"): _guided_change_speed,
    (ChangeSpeed, "px4"): _do_change_speed,
    (ChangeAltitude, "ardupilot"): _guided_change_altitude,
    (ChangeHeading, "ardupilot"): _guided_change_heading,
    (AttitudeTarget, "ardupilot"): _attitude_ardupilot,
    (AttitudeTarget, "px4"): _attitude_px4,
    (PositionTarget, ANY): _local_position,
    (GlobalAltitudeTarget, ANY): _global_altitude,
}
ONLY_ON = {"ardupilot": "an ArduPlane GUIDED command"}  # why a flavour lacks a command


def encode(cmd: object, ctx: Context) -> Frame:
    """The frame that carries ``cmd`` to the autopilot ``ctx`` describes."""
    kind = type(cmd)
    encoder = ENCODERS.get((kind, ANY))
    if encoder is not None:
        return encoder(cmd, ctx)
    flavors = [f for k, f in ENCODERS if k is kind]
    if not flavors:
        raise CommandError(f"not a command: {cmd!r}")
    if ctx.flavor is None:
        raise CommandError("autopilot flavour not known yet (no HEARTBEAT)")
    encoder = ENCODERS.get((kind, ctx.flavor))
    if encoder is None:
        raise CommandError(f"{kind.__name__} is {ONLY_ON[flavors[0]]}; {ctx.flavor} does "
                           "not implement it")
    return encoder(cmd, ctx)
