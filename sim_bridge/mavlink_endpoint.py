"""The simulator's autopilot side of the MAVLink wire (system 1, component 1): its links,
and each message a client sends decoded into a plain call on the Autopilot; what goes
back as telemetry is mavlink_streams'.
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
from sim_bridge.mavlink_streams import TelemetryStreams
from sim_bridge.plant import PlantState
from wire import mavlink2, mavlink_ids
from wire.geodesy import Home, to_geodetic, to_local

log = logging.getLogger(__name__)
mav = mavlink2.mavlink  # the v20 dialect module (wire/mavlink2.py: no MAVLINK20 switch)

HANDLED = ("COMMAND_LONG", "COMMAND_INT", "SET_MODE", "SET_POSITION_TARGET_GLOBAL_INT",
           "SET_POSITION_TARGET_LOCAL_NED", "SET_ATTITUDE_TARGET", "PARAM_REQUEST_LIST",
           "PARAM_REQUEST_READ", "PARAM_SET", "MISSION_REQUEST_LIST", "MISSION_ITEM_INT",
           "MISSION_ITEM", "REQUEST_DATA_STREAM", "FILE_TRANSFER_PROTOCOL")
# MAVLink FTP (https://mavlink.io/en/services/ftp.html): opcodes and NAK error codes.
FTP_TERMINATE, FTP_RESET, FTP_ACK, FTP_NAK = 1, 2, 128, 129
FTP_PATH_OPS = {3, 4, 6, 8, 9, 10, 11, 12, 13, 14, 16}  # take a path
FTP_ERR_UNKNOWN_COMMAND, FTP_ERR_FILE_NOT_FOUND = 7, 10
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
    """MAVLink links for one simulated autopilot; call ``poll`` and ``send_due`` often.

    The only sim code speaking MAVLink (through wire.mavlink2, with mavlink_streams), and
    the only place frames are converted: the plant's x east, y north, z up about home
    becomes NED (x north, y east, z down) and geodetic coordinates about the configured
    home via wire.geodesy (home altitude taken as AMSL).

    Robustness: connections use pymavlink's robust parsing, every receive and handler is
    guarded, only known message types are acted on (garbage decodes as BAD_DATA or
    UNKNOWN_<id> and is dropped), and no NaN is ever sent. Telemetry rates are in wall
    time (what clients see); ``time_boot_ms`` is sim time.
    """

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
        self.streams = TelemetryStreams(autopilot, self._home)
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

    @property
    def intervals(self) -> dict[str, float]:
        """Each message's stream interval in force, s (math.inf: on request only)."""
        return self.streams.intervals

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
        answer = self.streams.command(c, p)
        if answer is None:
            return False
        result, name = answer
        self._ack(link, msg, c, result)
        if name is not None:
            self._send(link, name, t_s, self.streams.last_state)
        return True

    def _on_request_data_stream(self, link: _Link, msg, t_s: float) -> None:
        """ArduPilot's stream groups; PX4 does not implement this message."""
        if self.ap.flavor == "ardupilot" and self._for_us(msg):
            self.streams.request_data_stream(msg.req_stream_id, msg.start_stop,
                                             msg.req_message_rate)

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
        self.streams.observe(state)
        now = self.wall()
        while self.ap.statustexts:
            severity, text = self.ap.statustexts.popleft()
            for link in self.links:
                self._guarded(link.conn.mav.statustext_send, severity, text.encode()[:50])
        for name in self.streams.due(now):
            for link in self.links:
                self._send(link, name, t_s, state)

    def _guarded(self, fn, *args) -> None:
        try:
            fn(*args)
        except OSError:  # a peer not there yet (udpout refused, tcp gone): keep going
            self.stats["errors"] += 1

    def _send(self, link: _Link, name: str, t_s: float, s: PlantState) -> None:
        self._guarded(self.streams.encode, link.conn.mav, name, t_s, s)
