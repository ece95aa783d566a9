"""The link to one autopilot: the pymavlink connection and its reopening, the reader and
the 1 Hz heartbeat threads, link supervision, and the stream / parameter / home requests
that every new link session starts with."""

from __future__ import annotations

import logging
import math
import struct
import threading
import time
from collections.abc import Callable

from service.daemon.mavlink.decode import ACCEPTED, ENVELOPE_PARAMS, Decoder, command_name
from service.daemon.mavlink.encode import CommandInt, CommandLong, Frame, Setpoint
from wire import mavlink2

mav = mavlink2.mavlink
log = logging.getLogger(__name__)

FAST_STREAMS = ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "ATTITUDE", "VFR_HUD")
SLOW_STREAMS = {"BATTERY_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0, "SYS_STATUS": 1.0,
                "HOME_POSITION": 0.2}
UDP_PREFIXES = ("udpin:", "udpout:", "udp:", "udpbcast:")
NETWORK_PREFIXES = UDP_PREFIXES + ("tcp:", "tcpin:")

HEARTBEAT_TIMEOUT_FACTOR = 2.0  # no HEARTBEAT for this x link_timeout_s: link lost
HEALTHY_WINDOW_S = 1.5  # a report_healthy() older than this stops our heartbeat
HEARTBEAT_PERIOD_S = 1.0
STREAM_RETRY_S, STREAM_RETRIES = 2.0, 5
# a parameter the autopilot does not answer is asked again, every 10 s after 10 tries
PARAM_RETRY_S, PARAM_FAST_RETRIES, PARAM_SLOW_RETRY_S = 1.0, 10, 10.0
HOME_RETRY_S = 1.0
REOPEN_BACKOFF_S = (0.5, 1.0, 2.0, 4.0, 5.0)


class MavlinkIOError(RuntimeError):
    """The MAVLink link could not be configured or opened (bad URL, port in use)."""


class Link:
    """One connection to ``target_system``/``target_component``, kept alive; what it
    receives goes through ``decoder``. The ids and settings are checked by MavlinkIO.

    MAVLink 2, dialect ardupilotmega, robust parsing; the device as MAVProxy spells it
    (see io.split_url). One lock (``lock``) guards the connection (reads and writes) and
    the decoder, and is never held while waiting for data.
    """

    def __init__(self, url: str, device: str, baud: int, *, source_system: int,
                 source_component: int, target_system: int, target_component: int,
                 signing_key: bytes | None, link_timeout_s: float, telemetry_rate_hz: float,
                 clock: Callable[[], float], decoder: Decoder, stats: dict) -> None:
        self.url, self.device, self.baud = url, device, baud
        self.source_system, self.source_component = source_system, source_component
        self.target_system, self.target_component = target_system, target_component
        self.link_timeout_s = link_timeout_s
        self.telemetry_rate_hz = telemetry_rate_hz
        self.clock = clock
        self.decoder = decoder
        self.stats = stats
        self.lock = threading.RLock()
        self._signing_key = signing_key
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._started = False
        self._conn = None
        self._reopen_at = 0.0
        self._reopen_tries = 0
        self._t0 = clock()
        self._healthy_t: float | None = None
        self._last_hb: float | None = None
        self._last_rx: float | None = None  # the last accepted frame from the autopilot
        self._link_up = False
        self._session_t = 0.0
        self._seen: dict[str, float] = {}  # message type -> last time, this session
        self._stream_tries: dict[str, tuple[int, float]] = {}
        self._home_req_t = -math.inf
        self._param_tries: dict[str, tuple[int, float]] = {}
        self._param_answered: set[str] = set()  # this link session

    # -- lifecycle ------------------------------------------------------------------
    def start(self) -> None:
        """Open the connection and start the threads. A UDP bind failure (port in use)
        raises MavlinkIOError; tcp and serial links that cannot open yet are retried in
        the background with backoff."""
        with self.lock:
            if self._started:
                return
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

    def stop(self) -> None:
        """Stop both threads (joined within 1 s) and close the connection; idempotent."""
        self._stop.set()
        end = time.monotonic() + 1.0
        for thread in self._threads:
            thread.join(max(0.0, end - time.monotonic()))
            if thread.is_alive():
                log.warning("%s did not stop within 1 s", thread.name)
        self._threads = []
        with self.lock:
            self._close()
            self._link_up = False

    def report_healthy(self) -> None:
        with self.lock:
            self._healthy_t = self.clock()

    def alive(self, now: float) -> bool:
        """Up since the autopilot's first HEARTBEAT, and neither ``link_timeout_s`` without
        any accepted frame nor HEARTBEAT_TIMEOUT_FACTOR x ``link_timeout_s`` without a
        HEARTBEAT (the mode is then unknown).

        Telemetry keeps the link alive because a noisy radio loses heartbeats: with the
        simulator's ``mavlink-corrupt`` fault (10 % of frames flipped, random bytes at
        20 Hz) pymavlink's own parser lost 30 % of the heartbeats and wire.mavlink2's
        rescanning one 9 %, so a heartbeat-only 3 s timeout dropped a link whose position,
        attitude and airspeed streams were still arriving (a 1-minute soak, seed 12).
        """
        return (self._link_up and self._last_hb is not None and self._last_rx is not None
                and now - self._last_rx < self.link_timeout_s
                and now - self._last_hb < HEARTBEAT_TIMEOUT_FACTOR * self.link_timeout_s)

    def time_boot_ms(self) -> int:
        return int(max(0.0, self.clock() - self._t0) * 1000) & 0xFFFFFFFF

    # -- sending --------------------------------------------------------------------
    def send(self, frame: Frame) -> bool:
        """Write one encoded frame with our ids and clock; False if the link could not
        take it."""
        match frame:
            case CommandLong():
                return self.command_long(frame.command, *frame.params)
            case CommandInt():
                return self.command_int(*frame)
            case Setpoint():
                return self._write(frame.name, self.time_boot_ms(), self.target_system,
                                   self.target_component, *frame.fields)
        raise TypeError(f"not a MAVLink frame: {frame!r}")

    def command_long(self, command: int, *params: float) -> bool:
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        ok = self._write("command_long", self.target_system, self.target_component, command,
                         0, *p)
        if ok:
            self._count_command(command)
        return ok

    def command_int(self, command: int, frame: int, p1: float, p2: float, p3: float,
                    p4: float, x: int, y: int, z: float) -> bool:
        ok = self._write("command_int", self.target_system, self.target_component, frame,
                         command, 0, 0, p1, p2, p3, p4, x, y, z)
        if ok:
            self._count_command(command)
        return ok

    def _count_command(self, command: int) -> None:
        name = command_name(command)
        self.stats["commands"][name] = self.stats["commands"].get(name, 0) + 1

    def _write(self, fn_name: str, *args) -> bool:
        """Call ``conn.mav.<fn_name>_send(*args)`` under the lock; never raises."""
        with self.lock:
            conn = self._conn
            if conn is None:
                self.stats["send_errors"] += 1
                return False
            try:
                getattr(conn.mav, fn_name + "_send")(*args)
            except (OSError, struct.error, ValueError) as exc:
                self.stats["send_errors"] += 1
                log.debug("sending %s failed: %s", fn_name, exc)
                return False
            self.stats["sent"] += 1
            return True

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
        with self.lock:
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
        self.stats["reopens"] += 1
        try:
            self._open()
            log.info("reopened %s", self.url)
        except (OSError, ValueError) as exc:
            log.debug("reopen %s failed: %s", self.url, exc)
            with self.lock:
                self._schedule_reopen()

    # -- threads --------------------------------------------------------------------
    def _heartbeat_loop(self) -> None:
        while not self._stop.wait(HEARTBEAT_PERIOD_S):
            with self.lock:
                healthy = (self._healthy_t is not None
                           and self.clock() - self._healthy_t < HEALTHY_WINDOW_S)
                if not healthy:
                    self.stats["heartbeats_withheld"] += 1
                    continue
            if self._write("heartbeat", mav.MAV_TYPE_ONBOARD_CONTROLLER,
                           mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE):
                with self.lock:
                    self.stats["heartbeats_sent"] += 1

    def _reader(self) -> None:
        while not self._stop.is_set():
            conn = self._conn
            if conn is None:
                self._try_reopen()
                continue
            for _ in range(500):
                with self.lock:
                    if self._conn is not conn:
                        break
                    try:
                        msg = conn.recv_msg()
                    except Exception as exc:  # noqa: BLE001 - a bad link never kills us
                        self.stats["errors"] += 1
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
                        self.stats["errors"] += 1
                        log.warning("handling %s failed", msg.get_type(), exc_info=True)
            try:
                self._housekeeping()
            except Exception:  # noqa: BLE001
                self.stats["errors"] += 1
                log.warning("MAVLink housekeeping failed", exc_info=True)
            conn = self._conn
            if conn is not None:
                try:
                    conn.select(0.02)
                except Exception:  # noqa: BLE001 - closed under us: next loop reopens
                    self._stop.wait(0.02)

    # -- receive --------------------------------------------------------------------
    def _dispatch(self, msg) -> None:
        """Garbage, types we do not use and other systems (a ground station's own
        heartbeat, another aircraft) are counted and dropped; the rest is decoded."""
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            self.stats["bad_data"] += 1
            return
        if mtype not in ACCEPTED:
            self.stats["ignored"] += 1
            kinds = self.stats["ignored_types"]
            if mtype in kinds or len(kinds) < 64:
                kinds[mtype] = kinds.get(mtype, 0) + 1
            return
        if (msg.get_srcSystem() != self.target_system
                or msg.get_srcComponent() != self.target_component):
            self.stats["other_system"] += 1
            return
        self.stats["received"] += 1
        now = self.clock()
        self._last_rx = now
        if self.decoder.decode(msg, now) is False:
            self.stats["rejected"] += 1
            return
        if mtype == "HEARTBEAT":
            self._last_hb = now
            if not self._link_up:
                self._on_link_up(now)
        elif mtype == "PARAM_VALUE" and self.decoder.answers(msg) is not None:
            self._param_answered.add(msg.param_id)
        self._seen[mtype] = now

    # -- supervision ----------------------------------------------------------------
    def _housekeeping(self) -> None:
        with self.lock:
            now = self.clock()
            if self._link_up and not self.alive(now):
                self._link_up = False
                self.stats["link_losses"] += 1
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
        self.stats["link_ups"] += 1
        if self.stats["link_ups"] > 1:
            self.stats["reconnects"] += 1
        self._session_t = now
        self._seen = {}
        self._stream_tries = {}
        self._param_tries = {}
        self._param_answered = set()
        self._home_req_t = -math.inf
        log.info("MAVLink link up with system %d (%s)", self.target_system,
                 self.decoder.flavor)
        self._request_streams(now)
        self._request_home(now)
        self._request_params(now)

    # -- what every link session asks for -------------------------------------------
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
            if self.command_long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz):
                self.stats["stream_requests"] += 1

    def _request_home(self, now: float) -> None:
        if "HOME_POSITION" in self._seen or now - self._home_req_t < HOME_RETRY_S:
            return
        self._home_req_t = now
        if self.command_long(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_HOME_POSITION):
            self.stats["home_requests"] += 1

    def _request_params(self, now: float) -> None:
        flavor = self.decoder.flavor
        if flavor is None:
            return
        for name in ENVELOPE_PARAMS[flavor]:
            if name in self._param_answered:
                continue
            tries, last = self._param_tries.get(name, (0, -math.inf))
            wait = PARAM_RETRY_S if tries < PARAM_FAST_RETRIES else PARAM_SLOW_RETRY_S
            if now - last < wait:
                continue
            self._param_tries[name] = (tries + 1, now)
            if self._write("param_request_read", self.target_system, self.target_component,
                           name.encode(), -1):
                self.stats["param_requests"] += 1
