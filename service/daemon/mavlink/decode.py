"""MAVLink frames from the autopilot -> what the daemon knows of it: a ``VehicleState``
in the planner's frame, the flavour, the homes, the envelope parameters and the acks;
values that are not finite or not physically plausible are dropped."""

from __future__ import annotations

import logging
import math
import struct
from dataclasses import dataclass, replace

from service.daemon.vehicle import VehicleState
from wire import mavlink2
from wire.geodesy import GeodesyError, Home, ned_to_enu, to_local
from wire.modes import Flavor, mode_name

mav = mavlink2.mavlink  # the v20 dialect module (wire/mavlink2.py: no MAVLINK20 switch)
log = logging.getLogger(__name__)

ACCEPTED = frozenset({
    "HEARTBEAT", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "ATTITUDE", "BATTERY_STATUS",
    "VFR_HUD", "HOME_POSITION", "EXTENDED_SYS_STATE", "SYS_STATUS", "PARAM_VALUE",
    "COMMAND_ACK", "STATUSTEXT"})
# Current names (ArduPlane 4.5+; older firmware spelled them ARSPD_FBW_MIN, LIM_ROLL_CD,
# LIM_PITCH_MAX in centidegrees and does not answer these): the link asks in this order.
ENVELOPE_PARAMS = {
    "ardupilot": ("AIRSPEED_MIN", "AIRSPEED_MAX", "AIRSPEED_CRUISE", "ROLL_LIMIT_DEG",
                  "PTCH_LIM_MAX_DEG", "PTCH_LIM_MIN_DEG", "WP_LOITER_RAD"),
    "px4": ("FW_AIRSPD_MIN", "FW_AIRSPD_MAX", "FW_AIRSPD_TRIM", "FW_R_LIM", "FW_P_LIM_MAX",
            "FW_P_LIM_MIN", "NAV_LOITER_RAD"),
}
STALL_PARAM = {"ardupilot": "AIRSPEED_MIN", "px4": "FW_AIRSPD_MIN"}
AUTOPILOT_FLAVOR = {mav.MAV_AUTOPILOT_ARDUPILOTMEGA: "ardupilot", mav.MAV_AUTOPILOT_PX4: "px4"}

VELOCITY_FRESH_S = 1.0  # LOCAL_POSITION_NED velocity is used while younger than this
LANDED_FRESH_S = 3.0  # EXTENDED_SYS_STATE older than this: airborne from the fallback
FALLBACK_STALL_M_S = 8.0  # when the autopilot's minimum airspeed is not known yet
AIRBORNE_MIN_UP_M = 5.0
MAX_DISTANCE_M = 500_000.0  # farther than this from home is not plausible telemetry
MAX_SPEED_M_S = 150.0
ALT_RANGE_M = (-1_000.0, 20_000.0)
INT_PARAM_TYPES = {mav.MAV_PARAM_TYPE_UINT8: "<B", mav.MAV_PARAM_TYPE_INT8: "<b",
                   mav.MAV_PARAM_TYPE_UINT16: "<H", mav.MAV_PARAM_TYPE_INT16: "<h",
                   mav.MAV_PARAM_TYPE_UINT32: "<I", mav.MAV_PARAM_TYPE_INT32: "<i"}


@dataclass(frozen=True)
class Ack:
    """A COMMAND_ACK from the autopilot, stamped with our clock."""

    command: int
    result: int
    result_name: str
    t_s: float


def decode_param_value(value: float, param_type: int, bytewise: bool) -> float:
    """The number a PARAM_VALUE carries. ArduPilot casts every parameter to float
    (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST); PX4 puts the integer's own bytes in
    the float field for integer types (PARAM_ENCODE_BYTEWISE), so its INT32 1 arrives
    as the float 1.4e-45. See mavlink.io/en/services/parameter.html (parameter encoding).
    """
    fmt = INT_PARAM_TYPES.get(param_type)
    if not bytewise or fmt is None:
        return float(value)
    raw = struct.pack("<f", value)
    size = struct.calcsize(fmt)
    return float(struct.unpack(fmt, raw[:size])[0])


def command_name(command: int) -> str:
    enum = mav.enums["MAV_CMD"]
    return enum[command].name if command in enum else str(command)


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


class Decoder:
    """The autopilot as its accepted frames describe it. ``decode`` takes one frame
    (already filtered by type and sender) and returns False when it is rejected. Not
    thread-safe: the link calls it under its lock.

    Frames: x east, y north, z up, metres about ``home`` (wire.geodesy). Position comes
    from GLOBAL_POSITION_INT (lat/lon, altitude AMSL), velocity from LOCAL_POSITION_NED
    when it is fresh (else GLOBAL_POSITION_INT vx/vy/vz, NED cm/s), both turned ENU. The
    home is fixed for the life of the object: the constructor's, or the first
    HOME_POSITION. Later HOME_POSITIONs only update ``autopilot_home``, which
    relative-altitude commands are measured from (ArduPilot and PX4 take
    GLOBAL_RELATIVE_ALT about their own home), and the autopilot's local NED origin
    (HOME_POSITION x/y/z is home in its local frame).
    """

    def __init__(self, *, forced_flavor: Flavor | None, home: Home | None,
                 source_system: int, battery_capacity_j: float, stats: dict) -> None:
        self.forced_flavor = forced_flavor
        self.flavor: str | None = forced_flavor
        self.home = home
        self.autopilot_home: Home | None = None
        self.autopilot_home_local_ned = (0.0, 0.0, 0.0)
        self.params: dict[str, float] = {}
        self.acks: dict[int, Ack] = {}
        self.attitude: tuple[float, float, float] | None = None
        self.state: VehicleState | None = None
        self._source_system = source_system
        self._battery_capacity_j = battery_capacity_j
        self._stats = stats
        self._hb: dict[str, int] = {}
        self._airspeed = math.nan
        self._battery = (math.nan, math.nan)  # energy left J, remaining %
        self._landed: tuple[int, float] | None = None
        self._local_vel: tuple[float, float, float, float] | None = None  # e, n, u, t
        self._raw_position: tuple | None = None
        self._handlers = {
            "HEARTBEAT": self._heartbeat, "GLOBAL_POSITION_INT": self._global_position_int,
            "LOCAL_POSITION_NED": self._local_position_ned, "ATTITUDE": self._attitude,
            "VFR_HUD": self._vfr_hud, "BATTERY_STATUS": self._battery_status,
            "SYS_STATUS": self._sys_status, "EXTENDED_SYS_STATE": self._extended_sys_state,
            "HOME_POSITION": self._home_position, "PARAM_VALUE": self._param_value,
            "COMMAND_ACK": self._command_ack, "STATUSTEXT": self._statustext}

    def decode(self, msg, now: float) -> bool:
        return self._handlers[msg.get_type()](msg, now)

    def answers(self, msg) -> str | None:
        """The envelope parameter an accepted PARAM_VALUE answers, if it is one."""
        names = ENVELOPE_PARAMS.get(self.flavor or "", ())
        return msg.param_id if msg.param_id in names else None

    # -- one handler per accepted type ------------------------------------------------
    def _heartbeat(self, msg, now: float) -> bool:
        if msg.autopilot == mav.MAV_AUTOPILOT_INVALID:
            return False  # a companion or a GCS that reused the autopilot's ids
        detected = AUTOPILOT_FLAVOR.get(msg.autopilot)
        if self.forced_flavor is not None:
            if detected is not None and detected != self.forced_flavor:
                if self._stats["flavor_mismatch"] == 0:
                    log.warning("flavor forced to %s but the autopilot says %s",
                                self.forced_flavor, detected)
                self._stats["flavor_mismatch"] += 1
        elif detected is not None:
            self.flavor = Flavor(detected)
        self._hb = {"base_mode": int(msg.base_mode), "custom_mode": int(msg.custom_mode),
                    "system_status": int(msg.system_status)}
        self._refresh_state(now)
        return True

    def _global_position_int(self, msg, now: float) -> bool:
        lat, lon, alt = msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3
        vel = ned_to_enu(msg.vx * 0.01, msg.vy * 0.01, msg.vz * 0.01)
        if (lat == 0 and lon == 0) or abs(lat) > 90 or abs(lon) > 180:
            return False  # no fix yet, or garbage
        if not ALT_RANGE_M[0] <= alt <= ALT_RANGE_M[1]:
            return False
        if math.sqrt(sum(v * v for v in vel)) > MAX_SPEED_M_S:
            return False
        self._raw_position = (lat, lon, alt, vel, now)
        return self._convert_position()

    def _convert_position(self) -> bool:
        if self._raw_position is None or self.home is None:
            return True
        lat, lon, alt, vel, t = self._raw_position
        try:
            east, north, up = to_local(self.home, lat, lon, alt)
        except GeodesyError:
            return False
        if not _finite(east, north, up) or math.hypot(east, north) > MAX_DISTANCE_M:
            return False
        if self._local_vel is not None and t - self._local_vel[3] < VELOCITY_FRESH_S:
            vel = self._local_vel[:3]
        self.state = VehicleState(t, east, north, up, *vel)
        self._refresh_state(t)
        return True

    def _local_position_ned(self, msg, now: float) -> bool:
        vel = ned_to_enu(msg.vx, msg.vy, msg.vz)
        if not _finite(*vel) or math.sqrt(sum(v * v for v in vel)) > MAX_SPEED_M_S:
            return False
        self._local_vel = (*vel, now)
        return True

    def _attitude(self, msg, now: float) -> bool:
        roll, pitch, yaw = float(msg.roll), float(msg.pitch), float(msg.yaw)
        if not _finite(roll, pitch, yaw) or max(abs(roll), abs(pitch), abs(yaw)) > 2 * math.pi:
            return False
        self.attitude = (roll, pitch, yaw % (2 * math.pi))
        self._refresh_state(now)
        return True

    def _vfr_hud(self, msg, now: float) -> bool:
        airspeed = float(msg.airspeed)
        if not (math.isfinite(airspeed) and 0 <= airspeed <= MAX_SPEED_M_S):
            return False
        self._airspeed = airspeed
        self._refresh_state(now)
        return True

    def _battery_status(self, msg, now: float) -> bool:
        """energy_consumed is hJ (-1 unknown), battery_remaining % (-1 unknown). Energy
        left = capacity - consumed when both are known, else remaining % x capacity;
        NaN without a configured battery capacity."""
        if not -1 <= msg.battery_remaining <= 100 or msg.energy_consumed < -1:
            return False
        pct = float(msg.battery_remaining) if msg.battery_remaining >= 0 else math.nan
        cap = self._battery_capacity_j
        energy = math.nan
        if math.isfinite(cap):
            if msg.energy_consumed >= 0:
                energy = max(cap - msg.energy_consumed * 100.0, 0.0)
            elif math.isfinite(pct):
                energy = cap * pct / 100.0
        self._battery = (energy, pct)
        self._refresh_state(now)
        return True

    def _sys_status(self, msg, now: float) -> bool:
        return True  # requested for ground stations on the same link; nothing we use

    def _extended_sys_state(self, msg, now: float) -> bool:
        self._landed = (int(msg.landed_state), now)
        self._refresh_state(now)
        return True

    def _home_position(self, msg, now: float) -> bool:
        try:
            home = Home(msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
        except GeodesyError:
            return False
        if (home.lat_deg == 0 and home.lon_deg == 0) or not (
                ALT_RANGE_M[0] <= home.alt_m <= ALT_RANGE_M[1]):
            return False
        if not _finite(msg.x, msg.y, msg.z):
            return False
        self.autopilot_home = home
        self.autopilot_home_local_ned = (float(msg.x), float(msg.y), float(msg.z))
        if self.home is None:
            self.home = home
            log.info("home from HOME_POSITION: %.7f, %.7f, %.1f m", *home.as_tuple())
            self._convert_position()
        return True

    def _param_value(self, msg, now: float) -> bool:
        name = self.answers(msg)
        if name is None:
            return True  # someone else's parameter traffic (a ground station's fetch)
        value = decode_param_value(float(msg.param_value), int(msg.param_type),
                                   bytewise=self.flavor == "px4")
        if not math.isfinite(value):
            return False
        self.params[name] = value
        return True

    def _command_ack(self, msg, now: float) -> bool:
        target = getattr(msg, "target_system", 0)
        if target not in (0, self._source_system):
            return True  # an ack for a ground station on the same link
        result = int(msg.result)
        enum = mav.enums["MAV_RESULT"]
        name = enum[result].name.replace("MAV_RESULT_", "") if result in enum else str(result)
        command = int(msg.command)
        self.acks[command] = Ack(command, result, name, now)
        per = self._stats["acks"].setdefault(command_name(command), {})
        per[name] = per.get(name, 0) + 1
        return True

    def _statustext(self, msg, now: float) -> bool:
        log.info("autopilot: %s", msg.text)
        return True

    # -- the state assembled ----------------------------------------------------------
    def _refresh_state(self, now: float) -> None:
        s = self.state
        if s is None:
            return
        flavor = self.flavor or ""
        custom = self._hb.get("custom_mode", -1)
        name = mode_name(flavor, custom) if flavor and custom >= 0 else ""
        roll, pitch, yaw = self.attitude if self.attitude is not None else (math.nan,) * 3
        energy, pct = self._battery
        self.state = replace(
            s, roll_rad=roll, pitch_rad=pitch, yaw_rad=yaw, airspeed_m_s=self._airspeed,
            battery_j=energy, battery_remaining_pct=pct,
            armed=bool(self._hb.get("base_mode", 0) & mav.MAV_MODE_FLAG_SAFETY_ARMED),
            airborne=self._airborne(s, now), custom_mode=custom, mode_name=name, flavor=flavor)

    def _airborne(self, s: VehicleState, now: float) -> bool:
        """EXTENDED_SYS_STATE landed_state when fresh and defined; else higher than 5 m
        above home and faster than the stall speed (the autopilot's minimum airspeed)."""
        if self._landed is not None and now - self._landed[1] < LANDED_FRESH_S:
            state = self._landed[0]
            if state == mav.MAV_LANDED_STATE_ON_GROUND:
                return False
            if state in (mav.MAV_LANDED_STATE_IN_AIR, mav.MAV_LANDED_STATE_TAKEOFF,
                         mav.MAV_LANDED_STATE_LANDING):
                return True
        stall = self.params.get(STALL_PARAM.get(self.flavor or "", ""), FALLBACK_STALL_M_S)
        speed = self._airspeed if math.isfinite(self._airspeed) else s.groundspeed_m_s
        return s.up_m > AIRBORNE_MIN_UP_M and speed > stall
