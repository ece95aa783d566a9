"""The daemon's MAVLink edge: the only daemon module that imports pymavlink.

``MavlinkIO`` owns one pymavlink connection (connection strings as MAVProxy spells them:
``udpin:HOST:PORT``, ``udpout:HOST:PORT``, ``tcp:HOST:PORT``, ``tcpin:HOST:PORT``, a serial
device path, optionally ``DEVICE,BAUD``), MAVLink 2, dialect ardupilotmega, robust parsing.

Threads (pymavlink is blocking): one reader thread (receive, decode, link supervision,
stream / parameter / home requests, reconnects) and one 1 Hz heartbeat thread. Every
public method is non-blocking and thread-safe; one lock guards the connection (reads and
writes) and the decoded state, and is never held while waiting for data.

What comes in is filtered: only the message types listed in ``ACCEPTED`` and only from
``target_system``/``target_component`` are used; garbage (BAD_DATA), unknown ids
(UNKNOWN_<id>, which pymavlink passes without a CRC check) and other systems (a ground
station's own heartbeat, another aircraft) are counted and dropped. Values that are not
finite or not physically plausible are counted (``rejected``) and dropped; a
``VehicleState`` never has a NaN position or velocity.

Frames: everything is converted once, here, into the planner's frame (x east, y north,
z up, metres about ``home``) with wire.geodesy. Position comes from GLOBAL_POSITION_INT
(lat/lon, altitude AMSL), velocity from LOCAL_POSITION_NED when it is fresh (else
GLOBAL_POSITION_INT vx/vy/vz, NED cm/s), both turned ENU. The home is fixed for the
life of the object: the constructor's, or the first HOME_POSITION (requested with
MAV_CMD_REQUEST_MESSAGE). Later HOME_POSITIONs only update ``autopilot_home``, which is
what relative-altitude commands are measured from (ArduPilot and PX4 take
GLOBAL_RELATIVE_ALT about their own home), and the local NED origin used for
SET_POSITION_TARGET_LOCAL_NED (HOME_POSITION x/y/z is home in the autopilot's local
frame; until one arrives the local origin is taken to be ``home``).

Outgoing commands (service.daemon.commands) are checked with ``check_finite`` first: a
non-finite command raises CommandError and nothing is sent. Commands are fire-and-forget;
COMMAND_ACKs are matched by command id and recorded (``last_ack``, ``stats()['acks']``).
What each command becomes, and why, is documented at ``MavlinkIO.send`` (sources:
ArduPlane/GCS_MAVLink_Plane.cpp, PX4 mavlink_receiver.cpp, the MAVLink common.xml).

Envelope parameters use the current names (ArduPlane 4.5+: AIRSPEED_MIN, ROLL_LIMIT_DEG,
PTCH_LIM_MAX_DEG ...; older firmware called them ARSPD_FBW_MIN, LIM_ROLL_CD,
LIM_PITCH_MAX in centidegrees and does not answer the new names): a parameter the
autopilot does not answer stays in ``params_missing()`` and is asked again every 10 s.

Link supervision: the link comes up on the autopilot's first HEARTBEAT and counts as
lost after ``link_timeout_s`` without any accepted frame from the autopilot, or after
``HEARTBEAT_TIMEOUT_FACTOR`` x ``link_timeout_s`` without a HEARTBEAT (the mode is then
unknown). The parser resynchronises inside a rejected frame (wire.mavlink2's
``RescanningMAVLink``). Both matter on a noisy radio: with the simulator's
``mavlink-corrupt`` fault (10 % of frames flipped, random bytes at 20 Hz) pymavlink's own
parser lost 30 % of the heartbeats and the rescanning one 9 %, so a heartbeat-only 3 s
timeout dropped a link whose position, attitude and airspeed streams were still
arriving (the 1-minute soak, seed 12, 2026-12-17).
"""

from __future__ import annotations

import logging
import math
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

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
    check_finite,
)
from service.daemon.vehicle import FLAVORS, Envelope, VehicleState
from wire import mavlink2, mavlink_ids
from wire.geodesy import (
    GeodesyError,
    Home,
    enu_to_ned,
    ned_to_enu,
    to_geodetic,
    to_local,
)
from wire.modes import Flavor, mode_name, set_mode_params

mav = mavlink2.mavlink  # the v20 dialect module (wire/mavlink2.py: no MAVLINK20 switch)
log = logging.getLogger(__name__)

ACCEPTED = frozenset({
    "HEARTBEAT", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "ATTITUDE", "BATTERY_STATUS",
    "VFR_HUD", "HOME_POSITION", "EXTENDED_SYS_STATE", "SYS_STATUS", "PARAM_VALUE",
    "COMMAND_ACK", "STATUSTEXT"})
FAST_STREAMS = ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "ATTITUDE", "VFR_HUD")
SLOW_STREAMS = {"BATTERY_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0, "SYS_STATUS": 1.0,
                "HOME_POSITION": 0.2}
ENVELOPE_PARAMS = {
    "ardupilot": ("AIRSPEED_MIN", "AIRSPEED_MAX", "AIRSPEED_CRUISE", "ROLL_LIMIT_DEG",
                  "PTCH_LIM_MAX_DEG", "PTCH_LIM_MIN_DEG", "WP_LOITER_RAD"),
    "px4": ("FW_AIRSPD_MIN", "FW_AIRSPD_MAX", "FW_AIRSPD_TRIM", "FW_R_LIM", "FW_P_LIM_MAX",
            "FW_P_LIM_MIN", "NAV_LOITER_RAD"),
}
STALL_PARAM = {"ardupilot": "AIRSPEED_MIN", "px4": "FW_AIRSPD_MIN"}
ROLL_PARAM = {"ardupilot": "ROLL_LIMIT_DEG", "px4": "FW_R_LIM"}
AUTOPILOT_FLAVOR = {mav.MAV_AUTOPILOT_ARDUPILOTMEGA: "ardupilot", mav.MAV_AUTOPILOT_PX4: "px4"}
UDP_PREFIXES = ("udpin:", "udpout:", "udp:", "udpbcast:")
NETWORK_PREFIXES = UDP_PREFIXES + ("tcp:", "tcpin:")

HEARTBEAT_TIMEOUT_FACTOR = 2.0  # no HEARTBEAT for this x link_timeout_s: link lost
HEALTHY_WINDOW_S = 1.5  # a report_healthy() older than this stops our heartbeat
HEARTBEAT_PERIOD_S = 1.0
VELOCITY_FRESH_S = 1.0  # LOCAL_POSITION_NED velocity is used while younger than this
LANDED_FRESH_S = 3.0  # EXTENDED_SYS_STATE older than this: airborne from the fallback
FALLBACK_STALL_M_S = 8.0  # when the autopilot's minimum airspeed is not known yet
AIRBORNE_MIN_UP_M = 5.0
STREAM_RETRY_S, STREAM_RETRIES = 2.0, 5
PARAM_RETRY_S, PARAM_FAST_RETRIES, PARAM_SLOW_RETRY_S = 1.0, 10, 10.0
HOME_RETRY_S = 1.0
REOPEN_BACKOFF_S = (0.5, 1.0, 2.0, 4.0, 5.0)
MAX_DISTANCE_M = 500_000.0  # farther than this from home is not plausible telemetry
MAX_SPEED_M_S = 150.0
WIND_ALLOWANCE_M_S = 20.0  # a velocity feed-forward may exceed the airspeed limit by this
ALT_RANGE_M = (-1_000.0, 20_000.0)
MAX_LATERAL_ACCEL_M_S2 = 50.0  # ChangeHeading accel 0 with the roll limit unknown

# SET_ATTITUDE_TARGET / SET_POSITION_TARGET_* type_mask bits (wire/mavlink_ids.py).
ATT_ROLL_RATE_IGNORE = mavlink_ids.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
ATT_PITCH_RATE_IGNORE = mavlink_ids.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
ATT_YAW_RATE_IGNORE = mavlink_ids.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
ATT_THROTTLE_IGNORE = mavlink_ids.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
ATT_ATTITUDE_IGNORE = mavlink_ids.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
POS_VEL_IGNORE = mavlink_ids.POSITION_TARGET_VELOCITY_IGNORE
POS_ACC_IGNORE = mavlink_ids.POSITION_TARGET_ACCELERATION_IGNORE
POS_YAW_IGNORE = mavlink_ids.POSITION_TARGET_YAW_IGNORE
INT_PARAM_TYPES = {mav.MAV_PARAM_TYPE_UINT8: "<B", mav.MAV_PARAM_TYPE_INT8: "<b",
                   mav.MAV_PARAM_TYPE_UINT16: "<H", mav.MAV_PARAM_TYPE_INT16: "<h",
                   mav.MAV_PARAM_TYPE_UINT32: "<I", mav.MAV_PARAM_TYPE_INT32: "<i"}


class MavlinkIOError(RuntimeError):
    """The MAVLink link could not be configured or opened (bad URL, port in use)."""


@dataclass(frozen=True)
class Ack:
    """A COMMAND_ACK from the autopilot, stamped with our clock."""

    command: int
    result: int
    result_name: str
    t_s: float


# -- pure helpers (unit-tested) -------------------------------------------------------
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


def split_url(url: str, baud: int) -> tuple[str, int]:
    """(device, baud): MAVProxy's ``DEVICE,BAUD`` serial spelling is accepted."""
    if not isinstance(url, str) or not url.strip():
        raise MavlinkIOError(f"MAVLink url must be a non-empty string, got {url!r}")
    url = url.strip()
    if url.startswith(NETWORK_PREFIXES):
        host_port = url.split(":", 1)[1]
        host, _, port = host_port.rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise MavlinkIOError(f"MAVLink url {url!r}: expected PREFIX:HOST:PORT")
        return url, baud
    if "," in url:
        device, _, b = url.rpartition(",")
        if not b.isdigit():
            raise MavlinkIOError(f"MAVLink url {url!r}: baud after ',' must be an integer")
        return device, int(b)
    if ":" in url.split("/")[0] and not url.startswith(("/", "COM")):
        raise MavlinkIOError(f"MAVLink url {url!r}: unknown prefix (udpin:, udpout:, tcp:, "
                             "tcpin: or a serial device path)")
    return url, baud


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


class MavlinkIO:
    """One autopilot over one MAVLink connection. See the module docstring.

    Typical use::

        io = MavlinkIO("udpin:127.0.0.1:14550")
        io.start()
        ...  # every slot: io.report_healthy(); s = io.state(); io.send(cmd)
        io.stop()
    """

    def __init__(self, url: str, baud: int = 57600, *, source_system: int = 1,
                 source_component: int = mav.MAV_COMP_ID_ONBOARD_COMPUTER,
                 target_system: int = 1, target_component: int = 1, flavor: str = "auto",
                 home: Home | None = None, signing_key: bytes | None = None,
                 link_timeout_s: float = 3.0, telemetry_rate_hz: float = 10.0,
                 battery_capacity_j: float | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.device, self.baud = split_url(url, int(baud))
        self.url = url
        for name, value, lo, hi in (("source_system", source_system, 1, 255),
                                    ("source_component", source_component, 0, 255),
                                    ("target_system", target_system, 1, 255),
                                    ("target_component", target_component, 0, 255)):
            if not isinstance(value, int) or not lo <= value <= hi:
                raise MavlinkIOError(f"{name} must be an integer in [{lo}, {hi}], "
                                     f"got {value!r}")
        if flavor not in ("auto",) + FLAVORS:
            raise MavlinkIOError(f"flavor must be auto, ardupilot or px4, got {flavor!r}")
        if signing_key is not None and (not isinstance(signing_key, bytes)
                                        or len(signing_key) != 32):
            raise MavlinkIOError("signing_key must be 32 bytes")
        if not (math.isfinite(link_timeout_s) and 0 < link_timeout_s <= 60):
            raise MavlinkIOError(f"link_timeout_s must be in (0, 60], got {link_timeout_s!r}")
        if link_timeout_s < 1.5:
            log.warning("link_timeout_s %.2f s is shorter than 1.5 autopilot heartbeat "
                        "periods (1 Hz): the link will flap", link_timeout_s)
        if not (math.isfinite(telemetry_rate_hz) and 0 < telemetry_rate_hz <= 50):
            raise MavlinkIOError("telemetry_rate_hz must be in (0, 50], "
                                 f"got {telemetry_rate_hz!r}")
        if battery_capacity_j is not None and not (math.isfinite(battery_capacity_j)
                                                   and battery_capacity_j > 0):
            raise MavlinkIOError(f"battery_capacity_j must be > 0, got {battery_capacity_j!r}")
        self.source_system, self.source_component = source_system, source_component
        self.target_system, self.target_component = target_system, target_component
        self._forced_flavor = None if flavor == "auto" else Flavor.parse(flavor)
        self._home = home
        self._signing_key = signing_key
        self.link_timeout_s = float(link_timeout_s)
        self.telemetry_rate_hz = float(telemetry_rate_hz)
        self.battery_capacity_j = (math.nan if battery_capacity_j is None
                                   else float(battery_capacity_j))
        self.clock = clock

        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._started = False
        self._conn = None
        self._reopen_at = 0.0
        self._reopen_tries = 0
        self._t0 = clock()
        self._healthy_t: float | None = None
        # link
        self._last_hb: float | None = None
        self._last_rx: float | None = None  # the last accepted frame from the autopilot
        self._link_up = False
        self._session_t = 0.0
        self._flavor: str | None = self._forced_flavor
        self._seen: dict[str, float] = {}  # message type -> last time, this session
        self._stream_tries: dict[str, tuple[int, float]] = {}
        self._home_req_t = -math.inf
        self._ap_home: Home | None = None
        self._ap_home_local_ned = (0.0, 0.0, 0.0)
        # parameters
        self._params: dict[str, float] = {}
        self._param_tries: dict[str, tuple[int, float]] = {}
        self._param_answered: set[str] = set()  # this link session
        # decoded telemetry
        self._hb: dict[str, int] = {}
        self._att: tuple[float, float, float] | None = None
        self._airspeed = math.nan
        self._battery = (math.nan, math.nan)  # energy left J, remaining %
        self._landed: tuple[int, float] | None = None
        self._local_vel: tuple[float, float, float, float] | None = None  # e, n, u, t
        self._raw_position: tuple | None = None
        self._state: VehicleState | None = None
        self._acks: dict[int, Ack] = {}
        self._envelope: Envelope | None = None  # set_envelope: the last gate
        self._up_window = (-math.inf, math.inf)
        self._stats: dict = {
            "received": 0, "bad_data": 0, "ignored": 0, "other_system": 0, "rejected": 0,
            "errors": 0, "reconnects": 0, "link_ups": 0, "link_losses": 0, "reopens": 0,
            "sent": 0, "send_errors": 0, "refused_nonfinite": 0, "refused_other": 0,
            "heartbeats_sent": 0, "heartbeats_withheld": 0, "stream_requests": 0,
            "param_requests": 0, "home_requests": 0, "flavor_mismatch": 0, "acks": {},
            "refused_envelope": 0, "refused_reasons": {},
            "commands": {}, "ignored_types": {}}

    # -- lifecycle ------------------------------------------------------------------
    def start(self) -> MavlinkIO:
        """Open the connection and start the threads. A UDP bind failure (port in use)
        raises MavlinkIOError; tcp and serial links that cannot open yet are retried in
        the background with backoff."""
        with self._lock:
            if self._started:
                return self
            self._started = True
            self._t0 = self.clock()
        try:
            self._open()
        except (OSError, ValueError) as exc:
            if self.device.startswith(UDP_PREFIXES):
                self._started = False
                raise MavlinkIOError(f"cannot open {self.url}: {exc}") from exc
            log.warning("cannot open %s yet (%s); retrying", self.url, exc)
            self._schedule_reopen()
        for target, name in ((self._reader, "mavlink-reader"),
                             (self._heartbeat_loop, "mavlink-heartbeat")):
            thread = threading.Thread(target=target, name=name, daemon=True)
            self._threads.append(thread)
            thread.start()
        return self

    def stop(self) -> None:
        """Stop both threads (joined within 1 s) and close the connection; idempotent."""
        self._stop.set()
        end = time.monotonic() + 1.0
        for thread in self._threads:
            thread.join(max(0.0, end - time.monotonic()))
            if thread.is_alive():
                log.warning("%s did not stop within 1 s", thread.name)
        self._threads = []
        with self._lock:
            self._close()
            self._link_up = False

    def __enter__(self) -> MavlinkIO:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def report_healthy(self) -> None:
        """Called by the control loop every slot; our HEARTBEAT is sent only while the
        last call is younger than 1.5 s, so a hung loop goes silent on the link."""
        with self._lock:
            self._healthy_t = self.clock()

    # -- accessors ------------------------------------------------------------------
    @property
    def link_ok(self) -> bool:
        with self._lock:
            return self._link_alive(self.clock())

    @property
    def flavor(self) -> str | None:
        with self._lock:
            return self._flavor

    @property
    def home(self) -> Home | None:
        with self._lock:
            return self._home

    @property
    def autopilot_home(self) -> Home | None:
        with self._lock:
            return self._ap_home

    def state(self) -> VehicleState | None:
        """The latest vehicle state (None until a position and the home are known)."""
        with self._lock:
            return self._state

    def params(self) -> dict[str, float]:
        with self._lock:
            return dict(self._params)

    def params_complete(self) -> bool:
        """All envelope parameters of the flavour have been read."""
        with self._lock:
            if self._flavor is None:
                return False
            return all(name in self._params for name in ENVELOPE_PARAMS[self._flavor])

    def params_missing(self) -> list[str]:
        """Envelope parameters not answered (still retried, every 10 s after 10 tries)."""
        with self._lock:
            if self._flavor is None:
                return []
            return [n for n in ENVELOPE_PARAMS[self._flavor] if n not in self._params]

    def last_ack(self, command_id: int) -> Ack | None:
        with self._lock:
            return self._acks.get(int(command_id))

    def stats(self) -> dict:
        with self._lock:
            out = dict(self._stats)
            out["acks"] = {k: dict(v) for k, v in self._stats["acks"].items()}
            out["commands"] = dict(self._stats["commands"])
            out["ignored_types"] = dict(self._stats["ignored_types"])
            out["refused_reasons"] = dict(self._stats["refused_reasons"])
            out["link_ok"] = self._link_alive(self.clock())
            return out

    def time_boot_ms(self) -> int:
        return int(max(0.0, self.clock() - self._t0) * 1000) & 0xFFFFFFFF

    # -- connection -----------------------------------------------------------------
    def _open(self) -> None:
        kwargs = {"source_system": self.source_system, "source_component": self.source_component,
                  "robust_parsing": True}
        if self.device.startswith("tcp:"):
            kwargs["retries"] = 0  # one attempt; our own backoff does the rest
        if not self.device.startswith(NETWORK_PREFIXES):
            kwargs["baud"] = self.baud
        conn = mavlink2.connect(self.device, rescan=True, **kwargs)
        if self._signing_key is not None:
            conn.setup_signing(self._signing_key, sign_outgoing=True,
                               allow_unsigned_callback=lambda _mav, _msg_id: False)
        with self._lock:
            self._conn = conn
            self._reopen_tries = 0

    def _close(self) -> None:
        conn, self._conn = self._conn, None
        if conn is not None:
            try:
                conn.close()
            except Exception:  # noqa: BLE001 - closing must never raise
                log.debug("closing %s failed", self.url, exc_info=True)

    def _reopenable(self) -> bool:
        return not self.device.startswith(UDP_PREFIXES)

    def _schedule_reopen(self) -> None:
        delay = REOPEN_BACKOFF_S[min(self._reopen_tries, len(REOPEN_BACKOFF_S) - 1)]
        self._reopen_tries += 1
        self._reopen_at = self.clock() + delay

    def _try_reopen(self) -> None:
        if self.clock() < self._reopen_at:
            self._stop.wait(0.05)
            return
        self._stats["reopens"] += 1
        try:
            self._open()
            log.info("reopened %s", self.url)
        except (OSError, ValueError) as exc:
            log.debug("reopen %s failed: %s", self.url, exc)
            with self._lock:
                self._schedule_reopen()

    def _write(self, fn_name: str, *args) -> bool:
        """Call ``conn.mav.<fn_name>_send(*args)`` under the lock; never raises."""
        with self._lock:
            conn = self._conn
            if conn is None:
                self._stats["send_errors"] += 1
                return False
            try:
                getattr(conn.mav, fn_name + "_send")(*args)
            except (OSError, struct.error, ValueError) as exc:
                self._stats["send_errors"] += 1
                log.debug("sending %s failed: %s", fn_name, exc)
                return False
            self._stats["sent"] += 1
            return True

    # -- threads --------------------------------------------------------------------
    def _heartbeat_loop(self) -> None:
        while not self._stop.wait(HEARTBEAT_PERIOD_S):
            with self._lock:
                healthy = (self._healthy_t is not None
                           and self.clock() - self._healthy_t < HEALTHY_WINDOW_S)
                if not healthy:
                    self._stats["heartbeats_withheld"] += 1
                    continue
            if self._write("heartbeat", mav.MAV_TYPE_ONBOARD_CONTROLLER,
                           mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE):
                with self._lock:
                    self._stats["heartbeats_sent"] += 1

    def _reader(self) -> None:
        while not self._stop.is_set():
            conn = self._conn
            if conn is None:
                self._try_reopen()
                continue
            for _ in range(500):
                with self._lock:
                    if self._conn is not conn:
                        break
                    try:
                        msg = conn.recv_msg()
                    except Exception as exc:  # noqa: BLE001 - a bad link never kills us
                        self._stats["errors"] += 1
                        log.debug("receive error on %s: %s", self.url, exc)
                        if self._reopenable():
                            self._close()
                            self._schedule_reopen()
                        break
                    if msg is None:
                        break
                    try:
                        self._dispatch(msg)
                    except Exception:  # noqa: BLE001
                        self._stats["errors"] += 1
                        log.warning("handling %s failed", msg.get_type(), exc_info=True)
            try:
                self._housekeeping()
            except Exception:  # noqa: BLE001
                self._stats["errors"] += 1
                log.warning("MAVLink housekeeping failed", exc_info=True)
            conn = self._conn
            if conn is not None:
                try:
                    conn.select(0.02)
                except Exception:  # noqa: BLE001 - closed under us: next loop reopens
                    self._stop.wait(0.02)

    # -- supervision ----------------------------------------------------------------
    def _link_alive(self, now: float) -> bool:
        return (self._link_up and self._last_hb is not None and self._last_rx is not None
                and now - self._last_rx < self.link_timeout_s
                and now - self._last_hb < HEARTBEAT_TIMEOUT_FACTOR * self.link_timeout_s)

    def _housekeeping(self) -> None:
        with self._lock:
            now = self.clock()
            if self._link_up and not self._link_alive(now):
                self._link_up = False
                self._stats["link_losses"] += 1
                if now - self._last_rx >= self.link_timeout_s:
                    log.warning("MAVLink link lost (nothing from the autopilot for %.1f s)",
                                self.link_timeout_s)
                else:
                    log.warning("MAVLink link lost (no heartbeat for %.1f s)",
                                HEARTBEAT_TIMEOUT_FACTOR * self.link_timeout_s)
                if self._reopenable() and self._conn is not None:
                    self._close()
                    self._reopen_tries = 0
                    self._schedule_reopen()
            if not self._link_up:
                return
            self._request_streams(now)
            self._request_home(now)
            self._request_params(now)

    def _on_link_up(self, now: float) -> None:
        self._link_up = True
        self._stats["link_ups"] += 1
        if self._stats["link_ups"] > 1:
            self._stats["reconnects"] += 1
        self._session_t = now
        self._seen = {}
        self._stream_tries = {}
        self._param_tries = {}
        self._param_answered = set()
        self._home_req_t = -math.inf
        log.info("MAVLink link up with system %d (%s)", self.target_system, self._flavor)
        self._request_streams(now)
        self._request_home(now)
        self._request_params(now)

    def _command_long(self, command: int, *params: float) -> bool:
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        ok = self._write("command_long", self.target_system, self.target_component, command,
                         0, *p)
        if ok:
            self._count_command(command)
        return ok

    def _command_int(self, command: int, frame: int, p1: float, p2: float, p3: float,
                     p4: float, x: int, y: int, z: float) -> bool:
        ok = self._write("command_int", self.target_system, self.target_component, frame,
                         command, 0, 0, p1, p2, p3, p4, x, y, z)
        if ok:
            self._count_command(command)
        return ok

    def _count_command(self, command: int) -> None:
        name = _cmd_name(command)
        self._stats["commands"][name] = self._stats["commands"].get(name, 0) + 1

    def _request_streams(self, now: float) -> None:
        rates = {name: self.telemetry_rate_hz for name in FAST_STREAMS}
        rates.update(SLOW_STREAMS)
        for name, hz in rates.items():
            if name in self._seen and self._seen[name] >= self._session_t:
                continue
            tries, last = self._stream_tries.get(name, (0, -math.inf))
            if tries >= STREAM_RETRIES or now - last < STREAM_RETRY_S:
                continue
            self._stream_tries[name] = (tries + 1, now)
            msg_id = getattr(mav, f"MAVLINK_MSG_ID_{name}")
            if self._command_long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz):
                self._stats["stream_requests"] += 1

    def _request_home(self, now: float) -> None:
        if "HOME_POSITION" in self._seen or now - self._home_req_t < HOME_RETRY_S:
            return
        self._home_req_t = now
        if self._command_long(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_HOME_POSITION):
            self._stats["home_requests"] += 1

    def _request_params(self, now: float) -> None:
        if self._flavor is None:
            return
        for name in ENVELOPE_PARAMS[self._flavor]:
            if name in self._param_answered:
                continue
            tries, last = self._param_tries.get(name, (0, -math.inf))
            wait = PARAM_RETRY_S if tries < PARAM_FAST_RETRIES else PARAM_SLOW_RETRY_S
            if now - last < wait:
                continue
            self._param_tries[name] = (tries + 1, now)
            if self._write("param_request_read", self.target_system, self.target_component,
                           name.encode(), -1):
                self._stats["param_requests"] += 1

    # -- receive --------------------------------------------------------------------
    def _dispatch(self, msg) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            self._stats["bad_data"] += 1
            return
        if mtype not in ACCEPTED:
            self._stats["ignored"] += 1
            kinds = self._stats["ignored_types"]
            if mtype in kinds or len(kinds) < 64:
                kinds[mtype] = kinds.get(mtype, 0) + 1
            return
        if (msg.get_srcSystem() != self.target_system
                or msg.get_srcComponent() != self.target_component):
            self._stats["other_system"] += 1
            return
        self._stats["received"] += 1
        now = self.clock()
        self._last_rx = now
        if getattr(self, "_on_" + mtype.lower())(msg, now) is False:
            self._stats["rejected"] += 1
            return
        self._seen[mtype] = now

    def _on_heartbeat(self, msg, now: float) -> bool:
        if msg.autopilot == mav.MAV_AUTOPILOT_INVALID:
            return False  # a companion or a GCS that reused the autopilot's ids
        detected = AUTOPILOT_FLAVOR.get(msg.autopilot)
        if self._forced_flavor is not None:
            if detected is not None and detected != self._forced_flavor:
                if self._stats["flavor_mismatch"] == 0:
                    log.warning("flavor forced to %s but the autopilot says %s",
                                self._forced_flavor, detected)
                self._stats["flavor_mismatch"] += 1
        elif detected is not None:
            self._flavor = Flavor(detected)
        self._hb = {"base_mode": int(msg.base_mode), "custom_mode": int(msg.custom_mode),
                    "system_status": int(msg.system_status)}
        self._last_hb = now
        if not self._link_up:
            self._on_link_up(now)
        self._refresh_state(now)
        return True

    def _on_global_position_int(self, msg, now: float) -> bool:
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
        if self._raw_position is None or self._home is None:
            return True
        lat, lon, alt, vel, t = self._raw_position
        try:
            east, north, up = to_local(self._home, lat, lon, alt)
        except GeodesyError:
            return False
        if not _finite(east, north, up) or math.hypot(east, north) > MAX_DISTANCE_M:
            return False
        if self._local_vel is not None and t - self._local_vel[3] < VELOCITY_FRESH_S:
            vel = self._local_vel[:3]
        self._state = VehicleState(t, east, north, up, *vel)
        self._refresh_state(t)
        return True

    def _on_local_position_ned(self, msg, now: float) -> bool:
        vel = ned_to_enu(msg.vx, msg.vy, msg.vz)
        if not _finite(*vel) or math.sqrt(sum(v * v for v in vel)) > MAX_SPEED_M_S:
            return False
        self._local_vel = (*vel, now)
        return True

    def _on_attitude(self, msg, now: float) -> bool:
        roll, pitch, yaw = float(msg.roll), float(msg.pitch), float(msg.yaw)
        if not _finite(roll, pitch, yaw) or max(abs(roll), abs(pitch), abs(yaw)) > 2 * math.pi:
            return False
        self._att = (roll, pitch, yaw % (2 * math.pi))
        self._refresh_state(now)
        return True

    def _on_vfr_hud(self, msg, now: float) -> bool:
        airspeed = float(msg.airspeed)
        if not (math.isfinite(airspeed) and 0 <= airspeed <= MAX_SPEED_M_S):
            return False
        self._airspeed = airspeed
        self._refresh_state(now)
        return True

    def _on_battery_status(self, msg, now: float) -> bool:
        """energy_consumed is hJ (-1 unknown), battery_remaining % (-1 unknown). Energy
        left = capacity - consumed when both are known, else remaining % x capacity;
        NaN without a configured ``battery_capacity_j``."""
        if not -1 <= msg.battery_remaining <= 100 or msg.energy_consumed < -1:
            return False
        pct = float(msg.battery_remaining) if msg.battery_remaining >= 0 else math.nan
        cap = self.battery_capacity_j
        energy = math.nan
        if math.isfinite(cap):
            if msg.energy_consumed >= 0:
                energy = max(cap - msg.energy_consumed * 100.0, 0.0)
            elif math.isfinite(pct):
                energy = cap * pct / 100.0
        self._battery = (energy, pct)
        self._refresh_state(now)
        return True

    def _on_sys_status(self, msg, now: float) -> bool:
        return True  # requested for ground stations on the same link; nothing we use

    def _on_extended_sys_state(self, msg, now: float) -> bool:
        self._landed = (int(msg.landed_state), now)
        self._refresh_state(now)
        return True

    def _on_home_position(self, msg, now: float) -> bool:
        try:
            home = Home(msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
        except GeodesyError:
            return False
        if (home.lat_deg == 0 and home.lon_deg == 0) or not (
                ALT_RANGE_M[0] <= home.alt_m <= ALT_RANGE_M[1]):
            return False
        if not _finite(msg.x, msg.y, msg.z):
            return False
        self._ap_home = home
        self._ap_home_local_ned = (float(msg.x), float(msg.y), float(msg.z))
        if self._home is None:
            self._home = home
            log.info("home from HOME_POSITION: %.7f, %.7f, %.1f m", *home.as_tuple())
            self._convert_position()
        return True

    def _on_param_value(self, msg, now: float) -> bool:
        name = msg.param_id
        if self._flavor is None or name not in ENVELOPE_PARAMS[self._flavor]:
            return True  # someone else's parameter traffic (a ground station's fetch)
        value = decode_param_value(float(msg.param_value), int(msg.param_type),
                                   bytewise=self._flavor == "px4")
        if not math.isfinite(value):
            return False
        self._params[name] = value
        self._param_answered.add(name)
        return True

    def _on_command_ack(self, msg, now: float) -> bool:
        target = getattr(msg, "target_system", 0)
        if target not in (0, self.source_system):
            return True  # an ack for a ground station on the same link
        result = int(msg.result)
        enum = mav.enums["MAV_RESULT"]
        name = enum[result].name.replace("MAV_RESULT_", "") if result in enum else str(result)
        command = int(msg.command)
        self._acks[command] = Ack(command, result, name, now)
        per = self._stats["acks"].setdefault(_cmd_name(command), {})
        per[name] = per.get(name, 0) + 1
        return True

    def _on_statustext(self, msg, now: float) -> bool:
        log.info("autopilot: %s", msg.text)
        return True

    def _refresh_state(self, now: float) -> None:
        s = self._state
        if s is None:
            return
        flavor = self._flavor or ""
        custom = self._hb.get("custom_mode", -1)
        name = mode_name(flavor, custom) if flavor and custom >= 0 else ""
        roll, pitch, yaw = self._att if self._att is not None else (math.nan,) * 3
        energy, pct = self._battery
        self._state = replace(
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
        stall = self._params.get(STALL_PARAM.get(self._flavor or "", ""), FALLBACK_STALL_M_S)
        speed = self._airspeed if math.isfinite(self._airspeed) else s.groundspeed_m_s
        return s.up_m > AIRBORNE_MIN_UP_M and speed > stall

    # -- send -----------------------------------------------------------------------
    def send(self, cmd) -> bool:
        """Send one command of service.daemon.commands; returns False if the link could
        not take it (no connection), raises CommandError if the command is refused
        (non-finite field, flavour or home unknown, unsupported by the flavour).

        - Reposition: COMMAND_INT MAV_CMD_DO_REPOSITION, frame GLOBAL_RELATIVE_ALT_INT,
          x/y lat/lon * 1e7, z metres above the autopilot's home; param1 -1 (default
          speed), param2 1 if change_mode (MAV_DO_REPOSITION_FLAGS_CHANGE_MODE), param3
          radius (ArduPlane: > 0 sets the loiter radius), param4 1 if counter-clockwise.
        - ChangeSpeed: ArduPlane COMMAND_INT MAV_CMD_GUIDED_CHANGE_SPEED (param1 0
          airspeed, param2 m/s, param3 0); PX4 COMMAND_LONG MAV_CMD_DO_CHANGE_SPEED
          (param1 0 airspeed, param2 m/s, param3 -1 throttle unchanged).
        - ChangeAltitude (ArduPlane): COMMAND_INT MAV_CMD_GUIDED_CHANGE_ALTITUDE, frame
          MAV_FRAME_GLOBAL_RELATIVE_ALT (ArduPlane maps every global frame, _INT or not,
          through mavlink_coordinate_frame_to_location_alt_frame; the non-_INT name is
          the one MAVLink keeps), z relative to the autopilot's home, param3 the climb
          rate (0: as fast as it can). ArduPlane denies z == 0 and z == -1.
        - ChangeHeading (ArduPlane): COMMAND_INT MAV_CMD_GUIDED_CHANGE_HEADING, param1 0
          (course over ground), param2 degrees in [0, 360), param3 the lateral
          acceleration limit. ArduPlane uses max(param3, 0.05) as the limit (a bank of
          atan(a / g)), so accel 0 is sent as g * tan(roll limit) (the autopilot's
          ROLL_LIMIT_DEG when read, else 50 m/s^2, which the roll limit then clips).
        - AttitudeTarget: SET_ATTITUDE_TARGET with the quaternion of (roll, pitch, the
          current yaw); the type_mask is documented at attitude_type_mask.
        - PositionTarget: SET_POSITION_TARGET_LOCAL_NED, MAV_FRAME_LOCAL_NED about the
          autopilot's local origin (from HOME_POSITION x/y/z), accelerations and yaw
          ignored, velocity per use_velocity.
        - GlobalAltitudeTarget: SET_POSITION_TARGET_GLOBAL_INT, GLOBAL_RELATIVE_ALT_INT,
          velocity / acceleration / yaw ignored; lat/lon filled (ArduPlane uses only alt).
        - SetMode: COMMAND_LONG MAV_CMD_DO_SET_MODE with wire.modes.set_mode_params.
        """
        try:
            check_finite(cmd)
        except CommandError:
            with self._lock:
                self._stats["refused_nonfinite"] += 1
            raise
        problem = self.envelope_violation(cmd)
        if problem is not None:
            with self._lock:
                self._stats["refused_envelope"] += 1
                per = self._stats["refused_reasons"]
                per[problem[0]] = per.get(problem[0], 0) + 1
            raise CommandError(f"{type(cmd).__name__} outside the envelope: {problem[1]}")
        try:
            return self._send(cmd)
        except CommandError:
            with self._lock:
                self._stats["refused_other"] += 1
            raise

    def set_envelope(self, envelope: Envelope | None, up_min_m: float = -math.inf,
                     up_max_m: float = math.inf) -> None:
        """The last gate before the wire: from now on every command is checked against
        this envelope (airspeed, bank, pitch) and height window (metres above our home)
        and refused (CommandError, counted in ``refused_envelope`` by reason) outside it."""
        with self._lock:
            self._envelope = envelope
            self._up_window = (float(up_min_m), float(up_max_m))

    def envelope_violation(self, cmd) -> tuple[str, str] | None:
        """(reason, detail) if ``cmd`` leaves the envelope set by ``set_envelope``."""
        with self._lock:
            env, (lo, hi) = self._envelope, self._up_window
        eps = 1e-6
        if isinstance(cmd, ChangeSpeed) and env is not None and not (
                env.airspeed_min_m_s - eps <= cmd.airspeed_m_s <= env.airspeed_max_m_s + eps):
            return "airspeed", (f"{cmd.airspeed_m_s:.2f} m/s outside [{env.airspeed_min_m_s:g}, "
                                f"{env.airspeed_max_m_s:g}]")
        if isinstance(cmd, AttitudeTarget) and env is not None:
            if abs(math.degrees(cmd.roll_rad)) > env.bank_max_deg + eps:
                return "bank", (f"roll {math.degrees(cmd.roll_rad):.1f} deg beyond "
                                f"{env.bank_max_deg:g}")
            if cmd.use_pitch and not (env.pitch_min_deg - eps <= math.degrees(cmd.pitch_rad)
                                      <= env.pitch_max_deg + eps):
                return "pitch", (f"pitch {math.degrees(cmd.pitch_rad):.1f} deg outside "
                                 f"[{env.pitch_min_deg:g}, {env.pitch_max_deg:g}]")
        up = getattr(cmd, "up_m", None)
        if up is not None and not lo <= up <= hi:
            return "altitude", f"{up:.1f} m above home outside [{lo:g}, {hi:g}]"
        east, north = getattr(cmd, "east_m", None), getattr(cmd, "north_m", None)
        if east is not None and north is not None and math.hypot(east, north) > MAX_DISTANCE_M:
            return "distance", f"{math.hypot(east, north):.0f} m from home"
        if isinstance(cmd, PositionTarget) and cmd.use_velocity and env is not None:
            speed = math.hypot(cmd.vel_east_m_s, cmd.vel_north_m_s, cmd.vel_up_m_s)
            if speed > env.airspeed_max_m_s + WIND_ALLOWANCE_M_S:
                return "speed", (f"velocity {speed:.1f} m/s beyond airspeed max "
                                 f"{env.airspeed_max_m_s:g} + {WIND_ALLOWANCE_M_S:g} (wind)")
        return None

    def _need_flavor(self) -> str:
        flavor = self.flavor
        if flavor is None:
            raise CommandError("autopilot flavour not known yet (no HEARTBEAT)")
        return flavor

    def _need_home(self) -> Home:
        home = self.home
        if home is None:
            raise CommandError("home not known yet (no HOME_POSITION)")
        return home

    def _relative_alt(self, home: Home, up_m: float) -> float:
        """Metres above the autopilot's home of a point ``up_m`` above our home."""
        ap = self.autopilot_home
        return up_m + (home.alt_m - ap.alt_m if ap is not None else 0.0)

    def _geo_int(self, home: Home, east_m: float, north_m: float) -> tuple[int, int]:
        lat, lon, _ = to_geodetic(home, east_m, north_m, 0.0)
        if not (_finite(lat, lon) and abs(lat) <= 90 and abs(lon) <= 180):
            raise CommandError(f"point ({east_m}, {north_m}) is not a valid position")
        return round(lat * 1e7), round(lon * 1e7)

    def _send(self, cmd) -> bool:
        if isinstance(cmd, SetMode):
            flavor = self._need_flavor()
            try:
                p1, p2, p3 = set_mode_params(flavor, cmd.mode)
            except ValueError as exc:
                raise CommandError(str(exc)) from exc
            return self._command_long(mav.MAV_CMD_DO_SET_MODE, p1, p2, p3)
        if isinstance(cmd, Reposition):
            home = self._need_home()
            if cmd.radius_m < 0:
                raise CommandError(f"Reposition.radius_m must be >= 0, got {cmd.radius_m}")
            x, y = self._geo_int(home, cmd.east_m, cmd.north_m)
            flags = float(mav.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE) if cmd.change_mode else 0.0
            return self._command_int(mav.MAV_CMD_DO_REPOSITION,
                                     mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, -1.0, flags,
                                     float(cmd.radius_m), 1.0 if cmd.counter_clockwise else 0.0,
                                     x, y, self._relative_alt(home, cmd.up_m))
        if isinstance(cmd, ChangeSpeed):
            if not 0 < cmd.airspeed_m_s <= MAX_SPEED_M_S:
                raise CommandError(f"ChangeSpeed.airspeed_m_s out of range: {cmd.airspeed_m_s}")
            if self._need_flavor() == "ardupilot":
                return self._command_int(mav.MAV_CMD_GUIDED_CHANGE_SPEED, mav.MAV_FRAME_GLOBAL,
                                         float(mav.SPEED_TYPE_AIRSPEED), cmd.airspeed_m_s, 0.0,
                                         0.0, 0, 0, 0.0)
            return self._command_long(mav.MAV_CMD_DO_CHANGE_SPEED,
                                      float(mav.SPEED_TYPE_AIRSPEED), cmd.airspeed_m_s, -1.0)
        if isinstance(cmd, ChangeAltitude):
            self._need_ardupilot(cmd)
            home = self._need_home()
            return self._command_int(mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE,
                                     mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, 0.0, 0.0,
                                     abs(cmd.rate_m_s), 0.0, 0, 0,
                                     self._relative_alt(home, cmd.up_m))
        if isinstance(cmd, ChangeHeading):
            self._need_ardupilot(cmd)
            course = cmd.course_deg % 360.0
            accel = cmd.accel_limit_m_s2
            if accel < 0:
                raise CommandError(f"ChangeHeading.accel_limit_m_s2 must be >= 0, got {accel}")
            if accel == 0:
                roll = self.params().get(ROLL_PARAM["ardupilot"])
                accel = (9.80665 * math.tan(math.radians(min(roll, 80.0))) if roll
                         else MAX_LATERAL_ACCEL_M_S2)
            return self._command_int(mav.MAV_CMD_GUIDED_CHANGE_HEADING, mav.MAV_FRAME_GLOBAL,
                                     float(mav.HEADING_TYPE_COURSE_OVER_GROUND), course,
                                     accel, 0.0, 0, 0, 0.0)
        if isinstance(cmd, AttitudeTarget):
            return self._send_attitude(cmd)
        if isinstance(cmd, PositionTarget):
            return self._send_local_position(cmd)
        if isinstance(cmd, GlobalAltitudeTarget):
            home = self._need_home()
            x, y = self._geo_int(home, cmd.east_m, cmd.north_m)
            mask = POS_VEL_IGNORE | POS_ACC_IGNORE | POS_YAW_IGNORE
            return self._write("set_position_target_global_int", self.time_boot_ms(),
                               self.target_system, self.target_component,
                               mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mask, x, y,
                               self._relative_alt(home, cmd.up_m), 0, 0, 0, 0, 0, 0, 0, 0)
        raise CommandError(f"not a command: {cmd!r}")

    def _need_ardupilot(self, cmd) -> None:
        if self._need_flavor() != "ardupilot":
            raise CommandError(f"{type(cmd).__name__} is an ArduPlane GUIDED command; "
                               f"{self.flavor} does not implement it")

    def _send_attitude(self, cmd: AttitudeTarget) -> bool:
        flavor = self._need_flavor()
        if abs(cmd.roll_rad) > math.radians(90) or abs(cmd.pitch_rad) > math.radians(90):
            raise CommandError(f"AttitudeTarget angles out of range: {cmd!r}")
        if not 0.0 <= cmd.thrust <= 1.0:
            raise CommandError(f"AttitudeTarget.thrust must be in [0, 1], got {cmd.thrust}")
        with self._lock:
            att = self._att
        if att is None:
            if flavor == "px4":
                raise CommandError("attitude not known yet: PX4 would fly the quaternion's yaw")
            att = (0.0, 0.0, 0.0)  # ArduPlane with the 198/196 masks ignores yaw
        pitch = cmd.pitch_rad if cmd.use_pitch else att[1]
        q = euler_to_quaternion(cmd.roll_rad, pitch, att[2])
        mask = attitude_type_mask(flavor, cmd.use_pitch, cmd.use_thrust)
        return self._write("set_attitude_target", self.time_boot_ms(), self.target_system,
                           self.target_component, mask, q, 0.0, 0.0, 0.0,
                           float(cmd.thrust))

    def _send_local_position(self, cmd: PositionTarget) -> bool:
        home = self._need_home()
        with self._lock:
            ap_home, ap_ned = self._ap_home, self._ap_home_local_ned
        # our frame -> autopilot local ENU: subtract where its local origin lies in ours
        if ap_home is not None:
            he, hn, hu = to_local(home, *ap_home.as_tuple())
            le, ln, lu = ned_to_enu(*ap_ned)
            origin = (he - le, hn - ln, hu - lu)
        else:
            origin = (0.0, 0.0, 0.0)
        n, e, d = enu_to_ned(cmd.east_m - origin[0], cmd.north_m - origin[1],
                             cmd.up_m - origin[2])
        vn, ve, vd = enu_to_ned(cmd.vel_east_m_s, cmd.vel_north_m_s, cmd.vel_up_m_s)
        mask = POS_ACC_IGNORE | POS_YAW_IGNORE | (0 if cmd.use_velocity else POS_VEL_IGNORE)
        return self._write("set_position_target_local_ned", self.time_boot_ms(),
                           self.target_system, self.target_component, mav.MAV_FRAME_LOCAL_NED,
                           mask, n, e, d, vn, ve, vd, 0.0, 0.0, 0.0, 0.0, 0.0)


def _cmd_name(command: int) -> str:
    enum = mav.enums["MAV_CMD"]
    return enum[command].name if command in enum else str(command)
