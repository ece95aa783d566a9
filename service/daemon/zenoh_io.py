"""The daemon's Zenoh edge: tracks and operator commands in, status and plan out,
config answered. The only daemon module that imports zenoh; its callbacks only hand
over (docs/daemon.md, *The Zenoh edge*)."""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from typing import Any

import zenoh

from service.daemon.track_gate import TrackGate, TrackGateSettings, Verdict
from wire.telemetry import (
    TelemetryError,
    cmd_key,
    config_key,
    decode_command,
    encode_config,
    encode_status,
    plan_key,
    status_key,
    validate_id,
)
from wire.tracks import Track, track_key

log = logging.getLogger(__name__)

Clock = Callable[[], float]


class ZenohIOError(RuntimeError):
    """The Zenoh side cannot be used as asked (not started, already started, closed)."""


class ZenohIO:
    """One Zenoh session for the daemon.

    ``config`` is a ``zenoh.Config`` (``wire.zenoh_config.make_config``). ``gate`` is a
    ``TrackGate`` for ``target_id``, or its settings (a gate is built), or None
    (default settings). ``wall_clock`` (Unix seconds, the clock track stamps use; default
    the monotonic clock shifted to Unix time at construction) and
    ``monotonic_clock`` are injectable; ``config_provider`` returns the running config
    for the ``config`` queryable (None: the queryable answers an error).
    """

    def __init__(self, config: zenoh.Config, vehicle_id: str, target_id: str,
                 gate: TrackGate | TrackGateSettings | None = None, *,
                 config_provider: Callable[[], Mapping[str, Any]] | None = None,
                 wall_clock: Clock | None = None, monotonic_clock: Clock = time.monotonic,
                 command_queue_size: int = 16) -> None:
        self.vehicle_id = validate_id(vehicle_id, "vehicle_id")
        self.target_id = validate_id(target_id, "target_id")
        if isinstance(gate, TrackGate):
            if gate.target_id != target_id:
                raise ValueError(f"gate is for target {gate.target_id!r}, not {target_id!r}")
            self._gate = gate
        else:
            self._gate = TrackGate(target_id, gate or TrackGateSettings())
        if command_queue_size < 1:
            raise ValueError(f"command_queue_size must be >= 1, got {command_queue_size!r}")
        self._config = config
        self._config_provider = config_provider
        # Unix time read off the monotonic clock (shifted once, as the control loop's
        # clock is): a step of the system clock mid-flight (several seconds at once on a
        # test VM) would otherwise make every track too old.
        if wall_clock is None:
            offset = time.time() - time.monotonic()
            wall_clock = lambda: time.monotonic() + offset  # noqa: E731
        self._wall = wall_clock
        self._mono = monotonic_clock
        self.track_key = track_key(target_id)
        self.cmd_key = cmd_key(vehicle_id)
        self.status_key = status_key(vehicle_id)
        self.plan_key = plan_key(vehicle_id)
        self.config_key = config_key(vehicle_id)

        self._lock = threading.Lock()
        self._latest: tuple[Track, float] | None = None
        self._last_reject: Verdict | None = None
        self._commands: deque[str] = deque(maxlen=command_queue_size)
        self.commands_received = 0
        self.commands_rejected = 0
        self.commands_dropped = 0
        self.config_queries = 0
        self.callback_errors = 0
        self.publish_errors = 0
        self.status_published = 0
        self.plans_published = 0

        self._state_lock = threading.Lock()  # start/stop
        self._started = False
        self._session: zenoh.Session | None = None
        self._entities: list[Any] = []
        self._status_pub: zenoh.Publisher | None = None
        self._plan_pub: zenoh.Publisher | None = None

    # -- lifecycle -----------------------------------------------------------------
    def start(self) -> None:
        """Open the session and declare everything; raises ``zenoh.ZError`` on failure
        (nothing is left open then). One start per instance."""
        with self._state_lock:
            if self._started:
                raise ZenohIOError("ZenohIO already started (one start per instance)")
            self._started = True
            session = zenoh.open(self._config)
            self._session = session
            try:
                self._entities.append(session.declare_subscriber(self.track_key, self._on_track))
                self._entities.append(session.declare_subscriber(self.cmd_key, self._on_cmd))
                self._entities.append(session.declare_queryable(self.config_key,
                                                                self._on_config_query))
                self._status_pub = session.declare_publisher(
                    self.status_key, encoding=zenoh.Encoding.APPLICATION_JSON,
                    congestion_control=zenoh.CongestionControl.DROP)
                self._plan_pub = session.declare_publisher(
                    self.plan_key, encoding=zenoh.Encoding.APPLICATION_JSON,
                    congestion_control=zenoh.CongestionControl.DROP)
            except Exception:
                self._close_locked()
                raise
            log.info("zenoh: tracks on %s, commands on %s, status/plan/config under %s",
                     self.track_key, self.cmd_key, self.status_key.rsplit("/", 1)[0])

    def stop(self) -> None:
        """Undeclare everything and close the session. Idempotent."""
        with self._state_lock:
            self._close_locked()

    def _close_locked(self) -> None:
        pubs = [p for p in (self._status_pub, self._plan_pub) if p is not None]
        entities, self._entities = self._entities + pubs, []
        self._status_pub = self._plan_pub = None
        session, self._session = self._session, None
        for entity in entities:
            try:
                entity.undeclare()
            except Exception as exc:  # shutdown must go on
                log.warning("zenoh: undeclare failed: %s", exc)
        if session is not None:
            try:
                session.close()
            except Exception as exc:
                log.warning("zenoh: session close failed: %s", exc)

    @property
    def running(self) -> bool:
        return self._session is not None

    def __enter__(self) -> ZenohIO:
        self.start()
        return self

    def __exit__(self, *_exc: object) -> None:
        self.stop()

    # -- Zenoh callbacks (Zenoh threads: hand over only) ----------------------------
    def _on_track(self, sample: zenoh.Sample) -> None:
        try:
            payload = sample.payload.to_bytes()
            received_wall = self._wall()
            received_mono = self._mono()
            with self._lock:
                track, verdict = self._gate.admit(payload, received_wall)
                if verdict.accepted:
                    self._latest = (track, received_mono)
                else:
                    self._last_reject = verdict
        except Exception as exc:  # never raise into Zenoh
            with self._lock:
                self.callback_errors += 1
            log.debug("zenoh: track callback error: %s", exc)

    def _on_cmd(self, sample: zenoh.Sample) -> None:
        try:
            payload = sample.payload.to_bytes()
            try:
                message = decode_command(payload)
            except TelemetryError as exc:
                with self._lock:
                    self.commands_rejected += 1
                log.debug("zenoh: rejected command: %s", exc)
                return
            with self._lock:
                self.commands_received += 1
                if len(self._commands) == self._commands.maxlen:
                    self.commands_dropped += 1
                self._commands.append(message.command)
            # who may send it is the router's access control (mutual TLS identity,
            # examples/zenoh-tls-router.json5); the claimed source is logged as given
            log.info("zenoh: %s command received (source %r, stamp %s)", message.command,
                     message.source, message.stamp_s)
        except Exception as exc:
            with self._lock:
                self.callback_errors += 1
            log.debug("zenoh: command callback error: %s", exc)

    def _on_config_query(self, query: zenoh.Query) -> None:
        try:
            with self._lock:
                self.config_queries += 1
            if self._config_provider is None:
                query.reply_err(b"no config provider")
                return
            try:
                payload = encode_config(self._config_provider())
            except Exception as exc:
                query.reply_err(f"config unavailable: {exc}".encode())
                return
            query.reply(self.config_key, payload, encoding=zenoh.Encoding.APPLICATION_JSON)
        except Exception as exc:
            with self._lock:
                self.callback_errors += 1
            log.debug("zenoh: config query error: %s", exc)

    # -- loop-facing API (non-blocking) -------------------------------------------
    def latest_track(self) -> tuple[Track, float] | None:
        """The latest accepted track and its receive time on the monotonic clock."""
        with self._lock:
            return self._latest

    @property
    def tracks_received(self) -> int:
        """Samples received on the track key (accepted and rejected)."""
        with self._lock:
            return self._gate.received

    @property
    def tracks_accepted(self) -> int:
        with self._lock:
            return self._gate.accepted

    def tracks_rejected(self) -> dict[str, int]:
        """Rejected samples by reason (every reason present, zeros included)."""
        with self._lock:
            return dict(self._gate.rejected)

    def last_reject(self) -> Verdict | None:
        """The most recent reject (reason and detail), for the log."""
        with self._lock:
            return self._last_reject

    def drain_commands(self) -> list[str]:
        """The commands received since the last call, oldest first."""
        with self._lock:
            out = list(self._commands)
            self._commands.clear()
        return out

    def publish_status(self, status: bytes | Mapping[str, Any]) -> bool:
        """Publish a status (bytes from ``encode_status`` or a mapping it encodes).

        Raises ``TelemetryError`` for an invalid mapping (a bug in the caller) and
        ``ZenohIOError`` if not running; returns False if Zenoh refused the put.
        """
        payload = status if isinstance(status, bytes) else encode_status(status)
        ok = self._put(self._status_pub, payload)
        if ok:
            self.status_published += 1
        return ok

    def publish_plan(self, plan: bytes) -> bool:
        """Publish a plan encoded by ``wire.telemetry.encode_plan``; see publish_status."""
        if not isinstance(plan, bytes):
            raise TypeError("publish_plan takes the bytes of wire.telemetry.encode_plan")
        ok = self._put(self._plan_pub, plan)
        if ok:
            self.plans_published += 1
        return ok

    def _put(self, publisher: zenoh.Publisher | None, payload: bytes) -> bool:
        if publisher is None:
            raise ZenohIOError("ZenohIO is not running (start() it first)")
        try:
            publisher.put(payload)
        except zenoh.ZError as exc:
            self.publish_errors += 1
            log.warning("zenoh: put failed: %s", exc)
            return False
        return True

    def counters(self) -> dict[str, Any]:
        """All counters at once (for the status and the flight summary)."""
        with self._lock:
            return {"tracks_received": self._gate.received,
                    "tracks_accepted": self._gate.accepted,
                    "tracks_rejected": dict(self._gate.rejected),
                    "commands_received": self.commands_received,
                    "commands_rejected": self.commands_rejected,
                    "commands_dropped": self.commands_dropped,
                    "config_queries": self.config_queries,
                    "callback_errors": self.callback_errors,
                    "publish_errors": self.publish_errors,
                    "status_published": self.status_published,
                    "plans_published": self.plans_published}
