"""The simulated autopilot's telemetry streams: which message is due when (each
firmware's default rates, SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM, REQUEST_MESSAGE)
and each message encoded from the plant state; the MAVLink endpoint sends them.
No NaN is ever encoded.
"""

from __future__ import annotations

import math

from sim_bridge import autopilot as ap_mod
from sim_bridge.autopilot import Autopilot
from sim_bridge.plant import PlantState
from wire import mavlink2
from wire.geodesy import Home, to_geodetic

mav = mavlink2.mavlink  # the v20 dialect module (wire/mavlink2.py: no MAVLINK20 switch)

ID = {name: getattr(mav, f"MAVLINK_MSG_ID_{name}") for name in (
    "HEARTBEAT", "SYS_STATUS", "BATTERY_STATUS", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED",
    "ATTITUDE", "VFR_HUD", "HOME_POSITION", "EXTENDED_SYS_STATE", "GPS_RAW_INT",
    "AUTOPILOT_VERSION")}
# Default stream intervals, s (math.inf: not streamed, sent on request).
# ArduPlane: every SRx_ stream group defaults to 1 Hz
# (libraries/GCS_MAVLink/GCS_MAVLink_Parameters.cpp, AP_MAV_DEFAULT_STREAM_RATE_* for
# ArduPlane; SITL's plane.parm does not change them); a GCS raises them with
# REQUEST_DATA_STREAM (MAVProxy asks for 4 Hz) or SET_MESSAGE_INTERVAL. HOME_POSITION is
# not in a stream group (sent on request).
# PX4: the MAVLINK_MODE_ONBOARD list of src/modules/mavlink/mavlink_main.cpp (the mode of
# the offboard-API link, UDP 14540 in SITL); GPS_RAW_INT is "unlimited" there (every
# fix), sent here at 10 Hz as a GPS would; HEARTBEAT is always 1 Hz.
DEFAULT_INTERVAL_S = {
    "ardupilot": {"HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "GPS_RAW_INT": 1.0,  # EXT_STAT
                  "GLOBAL_POSITION_INT": 1.0, "LOCAL_POSITION_NED": 1.0,  # POSITION
                  "ATTITUDE": 1.0,  # EXTRA1
                  "VFR_HUD": 1.0,  # EXTRA2
                  "BATTERY_STATUS": 1.0,  # EXTRA3
                  "HOME_POSITION": math.inf, "EXTENDED_SYS_STATE": math.inf},
    "px4": {"HEARTBEAT": 1.0, "SYS_STATUS": 1 / 5, "BATTERY_STATUS": 1 / 0.5,
            "GLOBAL_POSITION_INT": 1 / 50, "LOCAL_POSITION_NED": 1 / 30,
            "ATTITUDE": 1 / 100, "VFR_HUD": 1 / 10, "HOME_POSITION": 1 / 0.5,
            "EXTENDED_SYS_STATE": 1 / 5, "GPS_RAW_INT": 1 / 10},
}
# REQUEST_DATA_STREAM groups (MAV_DATA_STREAM ids) as ArduPilot fills them (same file).
DATA_STREAMS = {2: ("SYS_STATUS", "GPS_RAW_INT"),  # EXTENDED_STATUS
                6: ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"),  # POSITION
                10: ("ATTITUDE",), 11: ("VFR_HUD",), 12: ("BATTERY_STATUS",)}  # EXTRA1-3
MAX_STREAM_HZ = 50.0  # SRx_ range 0..50
SENSORS = (mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | mav.MAV_SYS_STATUS_SENSOR_3D_MAG | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | mav.MAV_SYS_STATUS_SENSOR_GPS | mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
GEOFENCE = mav.MAV_SYS_STATUS_GEOFENCE
CELLS, V_FULL, V_EMPTY = 4, 4.2, 3.5
CAPABILITIES = (mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT)


def _finite(x: float, default: float = 0.0) -> float:
    return float(x) if math.isfinite(x) else default


def _i(x: float, lo: int, hi: int) -> int:
    return int(min(max(round(_finite(x)), lo), hi))


class TelemetryStreams:
    """The streams of one simulated autopilot: ``observe`` each plant state, ``due`` says
    which messages to send now (wall time), ``encode`` writes one on a connection."""

    def __init__(self, autopilot: Autopilot, home: Home) -> None:
        self.ap = autopilot
        self._home = home
        self.home = home.as_tuple()
        self.defaults = DEFAULT_INTERVAL_S[autopilot.flavor]
        self.intervals = dict(self.defaults)
        self._explicit: set[str] = set()  # SET_MESSAGE_INTERVAL wins over stream groups
        self._next_send: dict[str, float] = {}
        self.last_state: PlantState | None = None
        self._rates = (0.0, 0.0, 0.0)

    # -- rates and requests ---------------------------------------------------------
    def command(self, c: int, p) -> tuple[int, str | None] | None:
        """A stream command ``c`` with params ``p``: (its ACK result, the message to send
        at once or None); None for any other command."""
        if c == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = next((k for k, v in ID.items() if v == int(_finite(p[0], -1))), None)
            if name is None or name == "AUTOPILOT_VERSION":
                return ap_mod.UNSUPPORTED, None
            us = _finite(p[1], 0.0)
            self.intervals[name] = (self.defaults.get(name, 1.0) if us == 0
                                    else (math.inf if us < 0 else max(us * 1e-6, 0.01)))
            if us == 0:
                self._explicit.discard(name)
            else:
                self._explicit.add(name)
            self._next_send.pop(name, None)
            return ap_mod.ACCEPTED, None
        if c in (mav.MAV_CMD_REQUEST_MESSAGE, mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                 mav.MAV_CMD_GET_HOME_POSITION):
            msg_id = {mav.MAV_CMD_REQUEST_MESSAGE: int(_finite(p[0], -1)),
                      mav.MAV_CMD_GET_HOME_POSITION: ID["HOME_POSITION"]}.get(
                          c, ID["AUTOPILOT_VERSION"])
            name = next((k for k, v in ID.items() if v == msg_id), None)
            if name is None or self.last_state is None:
                return ap_mod.UNSUPPORTED, None
            return ap_mod.ACCEPTED, name
        return None

    def request_data_stream(self, stream_id: int, start_stop: int, rate_hz: float) -> None:
        """ArduPilot's stream groups (GCS_Common.cpp handle_request_data_stream): a rate
        of 0 Hz with start_stop = 1 is ignored, start_stop = 0 stops the group."""
        if start_stop == 0:
            hz = 0.0
        elif rate_hz > 0:
            hz = min(float(rate_hz), MAX_STREAM_HZ)
        else:
            return
        groups = DATA_STREAMS.values() if stream_id == 0 else [DATA_STREAMS.get(stream_id, ())]
        for names in groups:
            for name in names:
                if name not in self._explicit:
                    self.intervals[name] = 1.0 / hz if hz > 0 else math.inf
                    self._next_send.pop(name, None)

    def observe(self, state: PlantState) -> None:
        """The latest plant state (ATTITUDE's body rates come from successive ones)."""
        if self.last_state is not None and state.t_s > self.last_state.t_s:
            dt = state.t_s - self.last_state.t_s
            prev = self.last_state
            dyaw = (state.yaw_rad - prev.yaw_rad + math.pi) % (2 * math.pi) - math.pi
            self._rates = ((state.roll_rad - prev.roll_rad) / dt,
                           (state.pitch_rad - prev.pitch_rad) / dt, dyaw / dt)
        self.last_state = state

    def due(self, now: float) -> list[str]:
        """The messages due at wall time ``now``; each is then scheduled a period on."""
        names = []
        for name, interval in self.intervals.items():
            if not math.isfinite(interval):
                continue
            due = self._next_send.get(name, now)
            if now >= due:
                self._next_send[name] = max(due + interval, now)
                names.append(name)
        return names

    # -- encoding -------------------------------------------------------------------
    def encode(self, m, name: str, t_s: float, s: PlantState) -> None:
        """Send message ``name`` of plant state ``s`` at sim time ``t_s`` through ``m``
        (a connection's MAVLink object)."""
        getattr(self, "_msg_" + name.lower())(m, t_s, s)

    def _msg_heartbeat(self, m, t_s: float, s: PlantState) -> None:
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.ap.armed:
            base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
        if self.ap.mode_name not in ("MANUAL",):
            base |= mav.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.ap.mode_name in ("AUTO", "RTL", "LOITER", "GUIDED", "TAKEOFF", "OFFBOARD") \
                or self.ap.mode_name.startswith("AUTO."):
            base |= mav.MAV_MODE_FLAG_GUIDED_ENABLED
        autopilot = (mav.MAV_AUTOPILOT_ARDUPILOTMEGA if self.ap.flavor == "ardupilot"
                     else mav.MAV_AUTOPILOT_PX4)
        status = mav.MAV_STATE_ACTIVE if self.ap.armed else mav.MAV_STATE_STANDBY
        m.heartbeat_send(mav.MAV_TYPE_FIXED_WING, autopilot, base, self.ap.custom_mode, status)

    def _battery_numbers(self, s: PlantState) -> tuple[int, int, int, int]:
        """(voltage mV, current cA, remaining %, energy consumed hJ)."""
        cap = self.ap.battery.capacity_j
        soc = min(max(s.battery_j / cap, 0.0), 1.0) if cap > 0 else 0.0
        volts = CELLS * (V_EMPTY + (V_FULL - V_EMPTY) * soc)
        amps = s.propulsion_power_w / volts
        consumed = max(cap - s.battery_j, 0.0)
        return (_i(volts * 1000, 0, 65534), _i(amps * 100, 0, 32767),
                _i(soc * 100, 0, 100), _i(consumed / 100.0, 0, 2**31 - 1))

    def _msg_sys_status(self, m, t_s: float, s: PlantState) -> None:
        mv, ca, pct, _ = self._battery_numbers(s)
        # ArduPlane reports its geofence present (FENCE_TYPE set), not enabled
        # (FENCE_ENABLE 0) and healthy (not breached): AC_Fence sys_status_*. Without the
        # health bit MAVProxy's fence module announces a breach.
        fence = GEOFENCE if self.ap.flavor == "ardupilot" else 0
        m.sys_status_send(SENSORS | fence, SENSORS, SENSORS | fence, 200, mv, ca, pct, 0, 0,
                          0, 0, 0, 0)

    def _msg_battery_status(self, m, t_s: float, s: PlantState) -> None:
        mv, ca, pct, hj = self._battery_numbers(s)
        cells = [min(mv // CELLS, 65534)] * CELLS + [65535] * 6
        mah = _i(hj * 100 / (CELLS * 3.7) / 3.6, 0, 2**31 - 1)
        m.battery_status_send(0, mav.MAV_BATTERY_FUNCTION_ALL, mav.MAV_BATTERY_TYPE_LIPO,
                              32767, cells, ca, mah, hj, pct)

    def _geo(self, s: PlantState) -> tuple[int, int, int]:
        lat, lon, alt = to_geodetic(self._home, s.gps_east_m, s.gps_north_m, s.gps_up_m)
        return (_i(lat * 1e7, -900000000, 900000000), _i(lon * 1e7, -1800000000, 1800000000),
                _i(alt * 1000, -2**31, 2**31 - 1))

    def _msg_global_position_int(self, m, t_s: float, s: PlantState) -> None:
        lat, lon, alt = self._geo(s)
        hdg = _i(math.degrees(s.yaw_rad) * 100, 0, 35999)
        m.global_position_int_send(_i(t_s * 1000, 0, 2**32 - 1), lat, lon, alt,
                                   _i(s.gps_up_m * 1000, -2**31, 2**31 - 1),
                                   _i(s.ground_vel_north_m_s * 100, -32767, 32767),
                                   _i(s.ground_vel_east_m_s * 100, -32767, 32767),
                                   _i(-s.ground_vel_up_m_s * 100, -32767, 32767), hdg)

    def _msg_local_position_ned(self, m, t_s: float, s: PlantState) -> None:
        m.local_position_ned_send(_i(t_s * 1000, 0, 2**32 - 1), s.gps_north_m, s.gps_east_m,
                                  -s.gps_up_m, s.ground_vel_north_m_s, s.ground_vel_east_m_s,
                                  -s.ground_vel_up_m_s)

    def _msg_attitude(self, m, t_s: float, s: PlantState) -> None:
        yaw = (s.yaw_rad + math.pi) % (2 * math.pi) - math.pi
        rates = tuple(_finite(r) for r in self._rates)
        m.attitude_send(_i(t_s * 1000, 0, 2**32 - 1), s.roll_rad, s.pitch_rad, yaw, *rates)

    def _msg_vfr_hud(self, m, t_s: float, s: PlantState) -> None:
        ground = math.hypot(s.ground_vel_east_m_s, s.ground_vel_north_m_s)
        _, _, alt = to_geodetic(self._home, s.east_m, s.north_m, s.up_m)
        throttle = _i(100 * s.propulsion_power_w / 400.0, 0, 100)
        airspeed = self.ap.guidance.airspeed_estimate_m_s  # what the autopilot reads
        if not math.isfinite(airspeed):
            airspeed = s.pitot_airspeed_m_s if math.isfinite(s.pitot_airspeed_m_s) else \
                s.airspeed_m_s
        m.vfr_hud_send(airspeed, ground, _i(math.degrees(s.yaw_rad), 0, 359), throttle,
                       alt, s.ground_vel_up_m_s)

    def _msg_home_position(self, m, t_s: float, s: PlantState) -> None:
        lat, lon, alt = self.home
        m.home_position_send(_i(lat * 1e7, -900000000, 900000000),
                             _i(lon * 1e7, -1800000000, 1800000000), _i(alt * 1000, -2**31,
                                                                        2**31 - 1),
                             0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)

    def _msg_extended_sys_state(self, m, t_s: float, s: PlantState) -> None:
        landed = mav.MAV_LANDED_STATE_ON_GROUND if s.on_ground else mav.MAV_LANDED_STATE_IN_AIR
        m.extended_sys_state_send(mav.MAV_VTOL_STATE_UNDEFINED, landed)

    def _msg_gps_raw_int(self, m, t_s: float, s: PlantState) -> None:
        lat, lon, alt = self._geo(s)
        ground = math.hypot(s.ground_vel_east_m_s, s.ground_vel_north_m_s)
        cog = math.degrees(math.atan2(s.ground_vel_east_m_s, s.ground_vel_north_m_s)) % 360
        m.gps_raw_int_send(_i(t_s * 1e6, 0, 2**63 - 1), mav.GPS_FIX_TYPE_3D_FIX, lat, lon, alt,
                           80, 120, _i(ground * 100, 0, 65534), _i(cog * 100, 0, 35999), 14)

    def _msg_autopilot_version(self, m, t_s: float, s: PlantState) -> None:
        caps = CAPABILITIES | (mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                               if self.ap.flavor == "px4"
                               else mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST)
        version = (4 << 24) | (6 << 16) | (0 << 8) | 255 if self.ap.flavor == "ardupilot" \
            else (1 << 24) | (15 << 16) | (0 << 8) | 255
        m.autopilot_version_send(caps, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                                 0x5348414457494E47)
