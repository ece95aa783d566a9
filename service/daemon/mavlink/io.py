"""``MavlinkIO``: the daemon's one handle on the autopilot. It checks its settings, then
joins the link (link.py), the decoder (decode.py), the encoders (encode.py) and the gate
before the wire (service.daemon.command_gate). Every public method is non-blocking and
thread-safe."""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable

from service.daemon import command_gate
from service.daemon.commands import CommandError
from service.daemon.mavlink.decode import ENVELOPE_PARAMS, Ack, Decoder
from service.daemon.mavlink.encode import Context, Frame, encode
from service.daemon.mavlink.link import NETWORK_PREFIXES, Link, MavlinkIOError
from service.daemon.vehicle import FLAVORS, Envelope, VehicleState
from wire import mavlink2
from wire.geodesy import Home
from wire.modes import Flavor

mav = mavlink2.mavlink
log = logging.getLogger(__name__)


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


class MavlinkIO:
    """One autopilot over one MAVLink connection.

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
        self.link_timeout_s = float(link_timeout_s)
        self.telemetry_rate_hz = float(telemetry_rate_hz)
        self.battery_capacity_j = (math.nan if battery_capacity_j is None
                                   else float(battery_capacity_j))
        self.clock = clock
        # one dict, counted into by the link, the decoder and send()
        self._stats: dict = {
            "received": 0, "bad_data": 0, "ignored": 0, "other_system": 0, "rejected": 0,
            "errors": 0, "reconnects": 0, "link_ups": 0, "link_losses": 0, "reopens": 0,
            "sent": 0, "send_errors": 0, "refused_nonfinite": 0, "refused_other": 0,
            "heartbeats_sent": 0, "heartbeats_withheld": 0, "stream_requests": 0,
            "param_requests": 0, "home_requests": 0, "flavor_mismatch": 0, "acks": {},
            "refused_envelope": 0, "refused_reasons": {},
            "commands": {}, "ignored_types": {}}
        self._decoder = Decoder(
            forced_flavor=None if flavor == "auto" else Flavor.parse(flavor), home=home,
            source_system=source_system, battery_capacity_j=self.battery_capacity_j,
            stats=self._stats)
        self._link = Link(
            url, self.device, self.baud, source_system=source_system,
            source_component=source_component, target_system=target_system,
            target_component=target_component, signing_key=signing_key,
            link_timeout_s=self.link_timeout_s, telemetry_rate_hz=self.telemetry_rate_hz,
            clock=clock, decoder=self._decoder, stats=self._stats)
        self._lock = self._link.lock  # one lock for the connection and what it decoded
        self._envelope: Envelope | None = None  # set_envelope: the gate's limits
        self._up_window = (-math.inf, math.inf)

    # -- lifecycle ------------------------------------------------------------------
    def start(self) -> MavlinkIO:
        """Open the connection and start the threads. A UDP bind failure (port in use)
        raises MavlinkIOError; tcp and serial links that cannot open yet are retried in
        the background with backoff."""
        self._link.start()
        return self

    def stop(self) -> None:
        """Stop both threads (joined within 1 s) and close the connection; idempotent."""
        self._link.stop()

    def __enter__(self) -> MavlinkIO:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def report_healthy(self) -> None:
        """Called by the control loop every slot; our HEARTBEAT is sent only while the
        last call is younger than 1.5 s, so a hung loop goes silent on the link."""
        self._link.report_healthy()

    # -- what the autopilot told us -------------------------------------------------
    @property
    def link_ok(self) -> bool:
        with self._lock:
            return self._link.alive(self.clock())

    @property
    def flavor(self) -> str | None:
        with self._lock:
            return self._decoder.flavor

    @property
    def home(self) -> Home | None:
        with self._lock:
            return self._decoder.home

    @property
    def autopilot_home(self) -> Home | None:
        with self._lock:
            return self._decoder.autopilot_home

    def state(self) -> VehicleState | None:
        """The latest vehicle state (None until a position and the home are known)."""
        with self._lock:
            return self._decoder.state

    def params(self) -> dict[str, float]:
        with self._lock:
            return dict(self._decoder.params)

    def params_complete(self) -> bool:
        """All envelope parameters of the flavour have been read."""
        with self._lock:
            return self._decoder.flavor is not None and not self.params_missing()

    def params_missing(self) -> list[str]:
        """Envelope parameters not answered (still retried, every 10 s after 10 tries)."""
        with self._lock:
            flavor, params = self._decoder.flavor, self._decoder.params
            if flavor is None:
                return []
            return [n for n in ENVELOPE_PARAMS[flavor] if n not in params]

    def last_ack(self, command_id: int) -> Ack | None:
        """The latest COMMAND_ACK for ``command_id``: commands are fire-and-forget, acks
        are matched by command id (and counted in ``stats()['acks']``)."""
        with self._lock:
            return self._decoder.acks.get(int(command_id))

    def stats(self) -> dict:
        with self._lock:
            out = dict(self._stats)
            out["acks"] = {k: dict(v) for k, v in self._stats["acks"].items()}
            out["commands"] = dict(self._stats["commands"])
            out["ignored_types"] = dict(self._stats["ignored_types"])
            out["refused_reasons"] = dict(self._stats["refused_reasons"])
            out["link_ok"] = self._link.alive(self.clock())
            return out

    def time_boot_ms(self) -> int:
        return self._link.time_boot_ms()

    # -- commands out ---------------------------------------------------------------
    def send(self, cmd) -> bool:
        """Send one command of service.daemon.commands; returns False if the link could
        not take it (no connection), raises CommandError if the gate refuses it
        (service.daemon.command_gate: a non-finite field, outside the envelope) or it
        cannot be encoded (flavour or home unknown, unsupported by the flavour; what each
        command becomes is documented in encode.py)."""
        with self._lock:
            envelope, window = self._envelope, self._up_window
        refused = command_gate.refusal(envelope, window, cmd)
        if refused is not None:
            reason, message = refused
            with self._lock:
                if reason == command_gate.NONFINITE:
                    self._stats["refused_nonfinite"] += 1
                else:
                    self._stats["refused_envelope"] += 1
                    per = self._stats["refused_reasons"]
                    per[reason] = per.get(reason, 0) + 1
            raise CommandError(message)
        try:
            return self._send(cmd)
        except CommandError:
            with self._lock:
                self._stats["refused_other"] += 1
            raise

    def set_envelope(self, envelope: Envelope | None, up_min_m: float = -math.inf,
                     up_max_m: float = math.inf) -> None:
        """The gate's limits: from now on every command is checked against this envelope
        (airspeed, bank, pitch) and height window (metres above our home) and refused
        (CommandError, counted in ``refused_envelope`` by reason) outside it."""
        with self._lock:
            self._envelope = envelope
            self._up_window = (float(up_min_m), float(up_max_m))

    def envelope_violation(self, cmd) -> tuple[str, str] | None:
        """(reason, detail) if ``cmd`` leaves the envelope set by ``set_envelope``."""
        with self._lock:
            envelope, window = self._envelope, self._up_window
        return command_gate.envelope_violation(envelope, window, cmd)

    def _send(self, cmd) -> bool:
        """Encode ``cmd`` for the autopilot as it is known now and write it."""
        with self._lock:
            d = self._decoder
            context = Context(d.flavor, d.home, d.autopilot_home, d.autopilot_home_local_ned,
                              d.attitude, dict(d.params))
        return self._emit(encode(cmd, context))

    def _emit(self, frame: Frame) -> bool:
        return self._link.send(frame)
