"""The autopilot side of the MAVLink wire for the simulator (system 1, component 1).

The only sim module importing pymavlink. It decodes incoming messages into plain calls
on sim_bridge.autopilot.Autopilot, and encodes the plant state as telemetry. Frames are
converted here and only here: the plant's x east, y north, z up about home becomes
NED (x north, y east, z down) and geodetic coordinates about the configured home via
wire.geodesy (home altitude taken as AMSL).

Robustness: connections use pymavlink's robust parsing, every receive and handler is
guarded, only known message types are acted on (garbage decodes as BAD_DATA or
UNKNOWN_<id> and is dropped), and no NaN is ever sent. Telemetry rates are in wall
time (what clients see); ``time_boot_ms`` is sim time.
"""

from __future__ import annotations

import hashlib
import logging
import math
import struct
import time
from dataclasses import dataclass

from sim_bridge import autopilot as ap_mod
from sim_bridge.autopilot import Autopilot
from sim_bridge.plant import PlantState
from wire import mavlink2, mavlink_ids
from wire.geodesy import Home, to_geodetic, to_local

log = logging.getLogger(__name__)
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
HANDLED = ("COMMAND_LONG", "COMMAND_INT", "SET_MODE", "SET_POSITION_TARGET_GLOBAL_INT",
           "SET_POSITION_TARGET_LOCAL_NED", "SET_ATTITUDE_TARGET", "PARAM_REQUEST_LIST",
           "PARAM_REQUEST_READ", "PARAM_SET", "MISSION_REQUEST_LIST", "MISSION_ITEM_INT",
           "MISSION_ITEM", "REQUEST_DATA_STREAM", "FILE_TRANSFER_PROTOCOL")
SENSORS = (mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | mav.MAV_SYS_STATUS_SENSOR_3D_MAG | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | mav.MAV_SYS_STATUS_SENSOR_GPS | mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
GEOFENCE = mav.MAV_SYS_STATUS_GEOFENCE
# MAVLink FTP (https://mavlink.io/en/services/ftp.html): opcodes and NAK error codes.
FTP_TERMINATE, FTP_RESET, FTP_ACK, FTP_NAK = 1, 2, 128, 129
FTP_PATH_OPS = {3, 4, 6, 8, 9, 10, 11, 12, 13, 14, 16}  # take a path
FTP_ERR_UNKNOWN_COMMAND, FTP_ERR_FILE_NOT_FOUND = 7, 10
CELLS, V_FULL, V_EMPTY = 4, 4.2, 3.5
CAPABILITIES = (mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT)
AMSL_FRAMES = mavlink_ids.AMSL_FRAMES
# terrain is flat at home level in the sim: terrain-relative is home-relative
RELATIVE_FRAMES = mavlink_ids.RELATIVE_ALT_FRAMES | mavlink_ids.TERRAIN_ALT_FRAMES


def load_signing_key(path: str) -> bytes:
    """A 32-byte key from a file: raw 32 bytes, 64 hex digits, or a passphrase
    (SHA-256 of the stripped text, as MAVProxy's ``signing setup`` does)."""
    with open(path, "rb") as fh:
        data = fh.read()
    if len(data) == 32:
        return data
    text = data.decode("utf-8", "replace").strip()
    try:
        if len(text) == 64:
            return bytes.fromhex(text)
    except ValueError:
        pass
    if not text:
        raise ValueError(f"signing key file {path} is empty")
    return hashlib.sha256(text.encode()).digest()


def _finite(x: float, default: float = 0.0) -> float:
    return float(x) if math.isfinite(x) else default


def _i(x: float, lo: int, hi: int) -> int:
    return int(min(max(round(_finite(x)), lo), hi))


class _FaultyWriter:
    """Stands in for the connection as pymavlink's ``MAVLink.file``: every outgoing
    frame goes through the fault injector (cut, loss, corruption, garbage bursts)."""

    def __init__(self, conn, faults, clock) -> None:
        self._conn, self._faults, self._clock = conn, faults, clock

    def write(self, buf: bytes) -> None:
        t_s = self._clock()
        if self._faults.drop_frame(t_s, "out"):
            return
        junk = self._faults.garbage(t_s)
        if junk:
            self._conn.write(junk)
        self._conn.write(self._faults.corrupt_frame(t_s, bytes(buf)))


@dataclass
class _Link:
    url: str
    conn: object


class MavlinkEndpoint:
    """MAVLink links for one simulated autopilot; call ``poll`` and ``send_due`` often."""

    def __init__(self, urls: list[str], autopilot: Autopilot,
                 home: Home | tuple[float, float, float], signing_key: bytes | None = None,
                 wall_clock=time.monotonic, faults=None) -> None:
        self.ap = autopilot
        self.faults = faults  # sim_bridge.faults.FaultInjector, or None
        self._t_s = 0.0  # sim time of the last poll (the fault hooks' clock)
        self._home = Home.of(home)
        self.home = self._home.as_tuple()
        self.wall = wall_clock
        self.links: list[_Link] = []
        self.defaults = DEFAULT_INTERVAL_S[autopilot.flavor]
        self.intervals = dict(self.defaults)
        self._explicit: set[str] = set()  # SET_MESSAGE_INTERVAL wins over stream groups
        self._next_send: dict[str, float] = {}
        self._last_state: PlantState | None = None
        self._rates = (0.0, 0.0, 0.0)
        self.stats = {"received": 0, "dropped": 0, "errors": 0}
        for url in urls:
            conn = mavlink2.connect(url, source_system=1, source_component=1,
                                    robust_parsing=True)
            if signing_key is not None:
                conn.setup_signing(signing_key, sign_outgoing=True,
                                   allow_unsigned_callback=lambda _m, _id: False)
            if faults is not None:
                conn.mav.file = _FaultyWriter(conn, faults, lambda: self._t_s)
            self.links.append(_Link(url, conn))

    def close(self) -> None:
        for link in self.links:
            try:
                link.conn.close()
            except Exception:  # noqa: BLE001 - closing must not raise
                log.debug("closing %s failed", link.url, exc_info=True)
        self.links = []

    # -- geodesy --------------------------------------------------------------------
    def to_geodetic(self, e: float, n: float, u: float) -> tuple[float, float, float]:
        return to_geodetic(self._home, e, n, u)

    def to_local(self, lat: float, lon: float, alt_amsl: float) -> tuple[float, float, float]:
        return to_local(self._home, lat, lon, alt_amsl)

    def _global_position(self, frame: int, lat: float, lon: float,
                         alt: float) -> tuple[float, float, float] | None:
        """(east, north, up) of a global-frame point; None for a non-global frame."""
        if frame in AMSL_FRAMES:
            up = alt - self.home[2]
        elif frame in RELATIVE_FRAMES:
            up = alt
        else:
            return None
        if not (math.isfinite(lat) and math.isfinite(lon)) or (lat == 0 and lon == 0):
            return (math.nan, math.nan, up)
        if abs(lat) > 90 or abs(lon) > 180:
            return (math.nan, math.nan, up)
        e, n, _ = self.to_local(lat, lon, self.home[2])
        return (e, n, up)

    # -- receive --------------------------------------------------------------------
    def poll(self, t_s: float, max_per_link: int = 200) -> None:
        self._t_s = t_s
        for link in self.links:
            for _ in range(max_per_link):
                try:
                    msg = link.conn.recv_msg()
                except Exception:  # noqa: BLE001 - garbage must never stop the sim
                    self.stats["errors"] += 1
                    log.debug("receive error on %s", link.url, exc_info=True)
                    break
                if msg is None:
                    break
                if self.faults is not None and self.faults.drop_frame(t_s, "in"):
                    continue
                mtype = msg.get_type()
                if mtype not in HANDLED:
                    self.stats["dropped"] += 1
                    continue
                self.stats["received"] += 1
                try:
                    getattr(self, "_on_" + mtype.lower())(link, msg, t_s)
                except Exception:  # noqa: BLE001
                    self.stats["errors"] += 1
                    log.warning("handling %s failed", mtype, exc_info=True)

    @staticmethod
    def _for_us(msg) -> bool:
        return (getattr(msg, "target_system", 1) in (0, 1)
                and getattr(msg, "target_component", 1) in (0, 1))

    def _ack(self, link: _Link, msg, command: int, result: int) -> None:
        link.conn.mav.command_ack_send(command, result, 0, 0, msg.get_srcSystem(),
                                       msg.get_srcComponent())

    def _on_command_long(self, link: _Link, msg, t_s: float) -> None:
        if not self._for_us(msg):
            return
        c = msg.command
        p = (msg.param1, msg.param2, msg.param3, msg.param4)
        position, frame = None, None
        if c in (ap_mod.CMD_DO_REPOSITION, ap_mod.CMD_GUIDED_CHANGE_ALTITUDE):
            frame = ap_mod.FRAME_GLOBAL_REL  # COMMAND_LONG is converted with relative alt
            position = self._global_position(frame, msg.param5, msg.param6, msg.param7)
        elif c == ap_mod.CMD_DO_ORBIT:  # PX4: param5/6 lat/lon in degrees, param7 AMSL
            frame = ap_mod.FRAME_GLOBAL
            position = self._global_position(frame, msg.param5, msg.param6, msg.param7)
        elif c == ap_mod.CMD_NAV_TAKEOFF and math.isfinite(msg.param7):
            position = (math.nan, math.nan, msg.param7 - self.home[2])
        if self._special_command(link, msg, c, p, t_s):
            return
        self._ack(link, msg, c, self.ap.command(t_s, c, p, position, frame))

    def _on_command_int(self, link: _Link, msg, t_s: float) -> None:
        if not self._for_us(msg):
            return
        c = msg.command
        p = (msg.param1, msg.param2, msg.param3, msg.param4)
        position = self._global_position(msg.frame, msg.x * 1e-7, msg.y * 1e-7, msg.z)
        if self._special_command(link, msg, c, p, t_s):
            return
        self._ack(link, msg, c, self.ap.command(t_s, c, p, position, msg.frame))

    def _special_command(self, link: _Link, msg, c: int, p, t_s: float) -> bool:
        """Commands served by the endpoint itself (message streams, versions)."""
        if c == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = next((k for k, v in ID.items() if v == int(_finite(p[0], -1))), None)
            if name is None or name == "AUTOPILOT_VERSION":
                self._ack(link, msg, c, ap_mod.UNSUPPORTED)
                return True
            us = _finite(p[1], 0.0)
            self.intervals[name] = (self.defaults.get(name, 1.0) if us == 0
                                    else (math.inf if us < 0 else max(us * 1e-6, 0.01)))
            if us == 0:
                self._explicit.discard(name)
            else:
                self._explicit.add(name)
            self._next_send.pop(name, None)
            self._ack(link, msg, c, ap_mod.ACCEPTED)
            return True
        if c in (mav.MAV_CMD_REQUEST_MESSAGE, mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                 mav.MAV_CMD_GET_HOME_POSITION):
            msg_id = {mav.MAV_CMD_REQUEST_MESSAGE: int(_finite(p[0], -1)),
                      mav.MAV_CMD_GET_HOME_POSITION: ID["HOME_POSITION"]}.get(
                          c, ID["AUTOPILOT_VERSION"])
            name = next((k for k, v in ID.items() if v == msg_id), None)
            if name is None or self._last_state is None:
                self._ack(link, msg, c, ap_mod.UNSUPPORTED)
                return True
            self._ack(link, msg, c, ap_mod.ACCEPTED)
            self._send(link, name, t_s, self._last_state)
            return True
        return False

    def _on_request_data_stream(self, link: _Link, msg, t_s: float) -> None:
        """ArduPilot's stream groups (GCS_Common.cpp handle_request_data_stream): a rate
        of 0 Hz with start_stop = 1 is ignored, start_stop = 0 stops the group. PX4 does
        not implement this message."""
        if self.ap.flavor != "ardupilot" or not self._for_us(msg):
            return
        if msg.start_stop == 0:
            hz = 0.0
        elif msg.req_message_rate > 0:
            hz = min(float(msg.req_message_rate), MAX_STREAM_HZ)
        else:
            return
        groups = DATA_STREAMS.values() if msg.req_stream_id == 0 else \
            [DATA_STREAMS.get(msg.req_stream_id, ())]
        for names in groups:
            for name in names:
                if name not in self._explicit:
                    self.intervals[name] = 1.0 / hz if hz > 0 else math.inf
                    self._next_send.pop(name, None)

    def _on_mission_item_int(self, link: _Link, msg, t_s: float) -> None:
        self._mission_item(link, msg, t_s, msg.x * 1e-7, msg.y * 1e-7)

    def _on_mission_item(self, link: _Link, msg, t_s: float) -> None:
        self._mission_item(link, msg, t_s, float(msg.x), float(msg.y))

    def _mission_item(self, link: _Link, msg, t_s: float, lat: float, lon: float) -> None:
        """current = 2: a guided waypoint, current = 3: an altitude change (ArduPilot's
        GCS_Common.cpp handle_mission_item); anything else is a mission upload, which the
        sim does not take (it has no mission): MAV_MISSION_ERROR, as out of a transfer."""
        if not self._for_us(msg):
            return
        mission_type = getattr(msg, "mission_type", 0)
        result = mav.MAV_MISSION_ERROR
        if self.ap.flavor == "ardupilot" and mission_type == 0 and msg.current in (2, 3):
            pos = self._global_position(msg.frame, lat, lon, msg.z)
            if pos is None:
                result = mav.MAV_MISSION_UNSUPPORTED_FRAME
            elif msg.current == 2:
                ok = self.ap.guided_waypoint(t_s, pos)
                result = mav.MAV_MISSION_ACCEPTED if ok else mav.MAV_MISSION_ERROR
            else:
                self.ap.change_altitude(t_s, pos[2])
                result = mav.MAV_MISSION_ACCEPTED
        link.conn.mav.mission_ack_send(msg.get_srcSystem(), msg.get_srcComponent(), result,
                                       mission_type)

    def _on_file_transfer_protocol(self, link: _Link, msg, t_s: float) -> None:
        """MAVLink FTP is not implemented: every request gets a NAK at once (FileNotFound
        for the path operations, UnknownCommand for the rest; TerminateSession and
        ResetSessions an ACK), so a client falls back to the classic parameter protocol
        without waiting for its FTP timeouts (MAVProxy: param module)."""
        if msg.target_system not in (0, 1) or msg.target_component not in (0, 1):
            return
        data = bytes(msg.payload)
        if len(data) < 12:
            return
        seq, session, opcode = struct.unpack_from("<HBB", data)
        if opcode in (FTP_TERMINATE, FTP_RESET):
            reply, size, body = FTP_ACK, 0, b""
        else:
            err = FTP_ERR_FILE_NOT_FOUND if opcode in FTP_PATH_OPS else FTP_ERR_UNKNOWN_COMMAND
            reply, size, body = FTP_NAK, 1, bytes([err])
        payload = struct.pack("<HBBBBBBI", (seq + 1) % 65536, session, reply, size, opcode,
                              0, 0, 0) + body
        payload += bytes(251 - len(payload))
        link.conn.mav.file_transfer_protocol_send(0, msg.get_srcSystem(),
                                                  msg.get_srcComponent(), list(payload))

    def _on_set_mode(self, link: _Link, msg, t_s: float) -> None:
        if msg.target_system not in (0, 1):
            return
        result = self.ap.set_mode(t_s, int(msg.custom_mode))
        self._ack(link, msg, mav.MAVLINK_MSG_ID_SET_MODE, result)

    def _on_set_position_target_global_int(self, link: _Link, msg, t_s: float) -> None:
        if not self._for_us(msg):
            return
        pos = self._global_position(msg.coordinate_frame, msg.lat_int * 1e-7,
                                    msg.lon_int * 1e-7, msg.alt)
        if pos is None:
            pos = (math.nan, math.nan, math.nan)
        self.ap.on_position_target_global(t_s, msg.coordinate_frame, msg.type_mask, pos,
                                          (msg.vx, msg.vy, msg.vz))

    def _on_set_position_target_local_ned(self, link: _Link, msg, t_s: float) -> None:
        if self._for_us(msg):
            self.ap.on_position_target_local(t_s, msg.coordinate_frame, msg.type_mask,
                                             msg.x, msg.y, msg.z, (msg.vx, msg.vy, msg.vz))

    def _on_set_attitude_target(self, link: _Link, msg, t_s: float) -> None:
        if not self._for_us(msg):
            return
        w, x, y, z = (float(c) for c in msg.q)
        roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
        self.ap.on_attitude_target(t_s, msg.type_mask, roll, pitch, float(msg.thrust))

    # -- parameters -----------------------------------------------------------------
    def _encode_param(self, value: float, kind: str) -> tuple[float, int]:
        if kind == "int":
            if self.ap.flavor == "px4":  # PX4 sends int32 bytes in the float field
                raw = struct.unpack("<f", struct.pack("<i", int(value)))[0]
                return raw, mav.MAV_PARAM_TYPE_INT32
            return float(value), mav.MAV_PARAM_TYPE_INT32
        return float(value), mav.MAV_PARAM_TYPE_REAL32

    def _send_param(self, link: _Link, name: str) -> None:
        names = list(self.ap.params)
        param = self.ap.params[name]
        value, ptype = self._encode_param(param.value, param.kind)
        link.conn.mav.param_value_send(name.encode(), value, ptype, len(names),
                                       names.index(name))

    def _on_param_request_list(self, link: _Link, msg, t_s: float) -> None:
        if self._for_us(msg):
            for name in self.ap.params:
                self._send_param(link, name)

    def _on_param_request_read(self, link: _Link, msg, t_s: float) -> None:
        if not self._for_us(msg):
            return
        names = list(self.ap.params)
        name = msg.param_id if msg.param_index < 0 else (
            names[msg.param_index] if msg.param_index < len(names) else None)
        if name in self.ap.params:
            self._send_param(link, name)

    def _on_param_set(self, link: _Link, msg, t_s: float) -> None:
        if not self._for_us(msg) or msg.param_id not in self.ap.params:
            return
        value = float(msg.param_value)
        if (self.ap.flavor == "px4" and msg.param_type in (mav.MAV_PARAM_TYPE_INT32,
                                                           mav.MAV_PARAM_TYPE_UINT32)):
            value = float(struct.unpack("<i", struct.pack("<f", value))[0])
        if self.ap.set_param(msg.param_id, value) is not None:
            for out in self.links:
                self._send_param(out, msg.param_id)

    def _on_mission_request_list(self, link: _Link, msg, t_s: float) -> None:
        if self._for_us(msg):
            mission_type = getattr(msg, "mission_type", 0)
            link.conn.mav.mission_count_send(msg.get_srcSystem(), msg.get_srcComponent(), 0,
                                             mission_type)

    # -- send -----------------------------------------------------------------------
    def send_due(self, t_s: float, state: PlantState) -> None:
        """Send every stream that is due (wall time) and the queued STATUSTEXTs."""
        if self._last_state is not None and state.t_s > self._last_state.t_s:
            dt = state.t_s - self._last_state.t_s
            prev = self._last_state
            dyaw = (state.yaw_rad - prev.yaw_rad + math.pi) % (2 * math.pi) - math.pi
            self._rates = ((state.roll_rad - prev.roll_rad) / dt,
                           (state.pitch_rad - prev.pitch_rad) / dt, dyaw / dt)
        self._last_state = state
        now = self.wall()
        while self.ap.statustexts:
            severity, text = self.ap.statustexts.popleft()
            for link in self.links:
                self._guarded(link.conn.mav.statustext_send, severity, text.encode()[:50])
        for name, interval in self.intervals.items():
            if not math.isfinite(interval):
                continue
            due = self._next_send.get(name, now)
            if now >= due:
                self._next_send[name] = max(due + interval, now)
                for link in self.links:
                    self._send(link, name, t_s, state)

    def _guarded(self, fn, *args) -> None:
        try:
            fn(*args)
        except OSError:  # a peer not there yet (udpout refused, tcp gone): keep going
            self.stats["errors"] += 1

    def _send(self, link: _Link, name: str, t_s: float, s: PlantState) -> None:
        self._guarded(getattr(self, "_msg_" + name.lower()), link.conn.mav, t_s, s)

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
        lat, lon, alt = self.to_geodetic(s.gps_east_m, s.gps_north_m, s.gps_up_m)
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
        _, _, alt = self.to_geodetic(s.east_m, s.north_m, s.up_m)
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
