"""The daemon config's own sections ([ids] [mavlink] [zenoh] [home] [tracks] [predictor]
[engagement] [adapter] [record] [log] [planner_faults]) as frozen dataclasses, each key
declared once with ``planner.keys.key`` (default, doc, range or format check), and
``ConfigError``, the one-line error of a daemon config. Loading: service/daemon/config.py.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import ClassVar

from planner.keys import SettingsError, check_fields, key, one_line, show
from planner.settings import check_confirm_outliers


class ConfigError(SettingsError):
    """A config value is unknown, of the wrong type or out of range.

    ``str(err)`` is one line: ``<source>: <key>: <reason>``; ``key`` is ``section.key``
    (or the section alone, for a section-level problem).
    """

    def __init__(self, source: str, key: str, reason: str) -> None:
        super().__init__(key, reason)
        self.source = one_line(source)
        self.args = (source, key, reason)

    def __str__(self) -> str:
        return f"{self.source}: {self.key}: {self.reason}"

    def with_source(self, source: str) -> ConfigError:
        return ConfigError(source, self.key, self.reason)


_ID_RE = re.compile(r"[A-Za-z0-9_.-]{1,64}")
_HOSTPORT_RE = re.compile(r"(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(?P<port>[0-9]{1,5})")
_MAV_NET_PREFIXES = ("udpin:", "udpout:", "udpbcast:", "udp:", "tcpin:", "tcp:")
_ZENOH_PROTOS = ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream", "serial")


def _check_id(value: str) -> str | None:
    if _ID_RE.fullmatch(value):
        return None
    return (f"must be 1-64 characters of letters, digits, '_', '.', '-' (it is part of a "
            f"Zenoh key expression), got {show(value)}")


def _port_ok(text: str, lowest: int = 1) -> bool:
    m = _HOSTPORT_RE.fullmatch(text)
    return bool(m) and lowest <= int(m.group("port")) <= 65535


def _check_mavlink_url(value: str) -> str | None:
    if value.startswith("/") and len(value) > 1 and not value.endswith("/"):
        return None  # serial device, e.g. /dev/ttyAMA0 or /dev/serial/by-id/...
    for prefix in _MAV_NET_PREFIXES:
        if value.startswith(prefix):
            if _port_ok(value[len(prefix):]):
                return None
            return f"{prefix} needs HOST:PORT with a port in 1..65535, got {show(value)}"
    return ("must be a pymavlink connection string: udpin:HOST:PORT, udpout:HOST:PORT, "
            "udp:HOST:PORT, udpbcast:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT or a serial "
            f"device path such as /dev/ttyAMA0; got {show(value)}")


def _check_endpoints(values: tuple[str, ...], lowest_port: int = 1) -> str | None:
    for i, value in enumerate(values):
        proto, sep, rest = value.partition("/")
        address = re.split(r"[?#]", rest, maxsplit=1)[0]
        if not sep or proto not in _ZENOH_PROTOS or not address:
            return (f"[{i}] must look like tcp/HOST:PORT (protocols: "
                    f"{', '.join(_ZENOH_PROTOS)}), got {show(value)}")
        if proto in ("tcp", "udp", "tls", "quic", "ws") and not _port_ok(address, lowest_port):
            return (f"[{i}] needs HOST:PORT with a port in {lowest_port}..65535, "
                    f"got {show(value)}")
    return None


def _check_listen(values: tuple[str, ...]) -> str | None:
    return _check_endpoints(values, lowest_port=0)  # port 0: the system picks one


_ENDPOINT_DOC = "each like tcp/HOST:PORT"


# ---------------------------------------------------------------------------------------
# the daemon's sections
# ---------------------------------------------------------------------------------------


class _Checked:
    """Mixin: a section that validates itself when constructed (from TOML or from code)."""

    SECTION: ClassVar[str]

    def __post_init__(self) -> None:
        try:
            check_fields(self)
            self._cross_check()
        except ConfigError:
            raise
        except SettingsError as exc:
            raise ConfigError("<config>", exc.key, exc.reason) from None

    def _cross_check(self) -> None:
        """Rules between keys of the section; raise ConfigError naming one key."""


@dataclass(frozen=True)
class IdsConfig(_Checked):
    SECTION: ClassVar[str] = "ids"
    vehicle_id: str = key("monitor-1", "this aircraft's name in Zenoh key expressions: "
                           "`shadowwing/<vehicle_id>/status`, `/plan`, `/config`, `/cmd`",
                           check=_check_id, allowed_doc="[A-Za-z0-9_.-], 1-64 chars")
    target_id: str = key("target-1", "the tailed aircraft: tracks are read from "
                          "`shadowwing/tracks/<target_id>`; must differ from vehicle_id",
                          check=_check_id, allowed_doc="[A-Za-z0-9_.-], 1-64 chars")

    def _cross_check(self) -> None:
        if self.vehicle_id == self.target_id:
            raise ConfigError("<config>", "ids.target_id", "must differ from ids.vehicle_id "
                              f"(both {self.target_id!r})")


@dataclass(frozen=True)
class MavlinkConfig(_Checked):
    SECTION: ClassVar[str] = "mavlink"
    url: str = key("udpin:127.0.0.1:14550",
                    "autopilot link, a pymavlink connection string as MAVProxy spells it: "
                    "a serial device (/dev/ttyAMA0, /dev/serial/by-id/...) or udpin:/"
                    "udpout:/udp:/tcp:/tcpin:HOST:PORT",
                    check=_check_mavlink_url, allowed_doc="serial path or PROTO:HOST:PORT")
    baud: int = key(57600, "serial baud rate (ignored for network links); must match the "
                     "autopilot's SERIALn_BAUD (ArduPilot) / SER_TELn_BAUD (PX4)",
                     ge=1200, le=4_000_000)
    source_system: int = key(1, "our MAVLink system id; the same as the autopilot's, as "
                              "a companion computer on the aircraft", ge=1, le=255)
    source_component: int = key(191, "our MAVLink component id (191 = "
                                 "MAV_COMP_ID_ONBOARD_COMPUTER)", ge=1, le=255)
    target_system: int = key(1, "the autopilot's system id (SYSID_THISMAV / MAV_SYS_ID)",
                              ge=1, le=255)
    target_component: int = key(1, "the autopilot's component id (1 = "
                                 "MAV_COMP_ID_AUTOPILOT1)", ge=1, le=255)
    flavor: str = key("auto", "autopilot firmware: auto = detected from its HEARTBEAT "
                       "(MAV_AUTOPILOT_ARDUPILOTMEGA / MAV_AUTOPILOT_PX4), or forced",
                       choices=("auto", "ardupilot", "px4"))
    signing_key_file: str = key("", "file holding the MAVLink 2 signing key (32 raw "
                                 "bytes, 64 hex digits or a passphrase); empty = "
                                 "unsigned link")
    link_timeout_s: float = key(3.0, "the link counts as lost after this long without a "
                                 "frame from the autopilot, or twice this long without "
                                 "its HEARTBEAT", gt=0, le=60)
    telemetry_rate_hz: float = key(10.0, "rate requested with SET_MESSAGE_INTERVAL for "
                                    "GLOBAL_POSITION_INT, LOCAL_POSITION_NED, ATTITUDE",
                                    gt=0, le=50)
    battery_capacity_j: float | None = key(None, "full energy of the flight battery, J, to "
                                            "turn BATTERY_STATUS's remaining % into joules; "
                                            "unset = [battery].capacity_J", gt=0)


@dataclass(frozen=True)
class ZenohSection(_Checked):
    SECTION: ClassVar[str] = "zenoh"
    config_file: str = key("", "Zenoh JSON5 config file (e.g. client mode to a router, "
                            "see examples/zenoh-client.json5); empty = a peer with "
                            "multicast scouting off")
    listen: tuple[str, ...] = key((), "endpoints to listen on; they override the file's; "
                                   "with neither file nor endpoints: tcp/127.0.0.1:7447",
                                   check=_check_listen, allowed_doc=_ENDPOINT_DOC)
    connect: tuple[str, ...] = key((), "endpoints to connect to (a router or a peer); "
                                    "they override the file's",
                                    check=_check_endpoints, allowed_doc=_ENDPOINT_DOC)
    status_rate_hz: float = key(5.0, "rate of `shadowwing/<vehicle_id>/status`", gt=0, le=50)


def _check_lat(v: float | None) -> str | None:
    return None if v is None or -90 <= v <= 90 else f"must be in -90..90 degrees, got {v}"


def _check_lon(v: float | None) -> str | None:
    return None if v is None or -180 <= v <= 180 else f"must be in -180..180 degrees, got {v}"


@dataclass(frozen=True)
class HomeConfig(_Checked):
    SECTION: ClassVar[str] = "home"
    source: str = key("autopilot", "origin of the planner's local frame: autopilot = its "
                       "HOME_POSITION, config = lat_deg/lon_deg/alt_m below",
                       choices=("autopilot", "config"))
    lat_deg: float | None = key(None, "home latitude, WGS84 degrees (source = config)",
                                 check=_check_lat, allowed_doc="-90..90")
    lon_deg: float | None = key(None, "home longitude, WGS84 degrees (source = config)",
                                 check=_check_lon, allowed_doc="-180..180")
    alt_m: float | None = key(None, "home altitude, metres above mean sea level "
                               "(source = config)", ge=-500, le=9000)

    def _cross_check(self) -> None:
        given = [k for k in ("lat_deg", "lon_deg", "alt_m") if getattr(self, k) is not None]
        if self.source == "config":
            for k in ("lat_deg", "lon_deg", "alt_m"):
                if k not in given:
                    raise ConfigError("<config>", f"home.{k}",
                                      'required when home.source = "config"')
        elif given:
            raise ConfigError("<config>", f"home.{given[0]}",
                              'only used when home.source = "config" (it is "autopilot")')


@dataclass(frozen=True)
class TrackConfig(_Checked):
    SECTION: ClassVar[str] = "tracks"
    max_age_s: float = key(1.5, "reject a track sample older than this on arrival", gt=0)
    max_future_s: float = key(0.5, "reject a track sample stamped further than this in the "
                               "future (clock skew allowance)", ge=0)
    max_speed_m_s: float = key(80.0, "reject a sample implying a faster target (its own "
                                "velocity, or the jump from the previous sample)", gt=0)
    stale_s: float = key(2.0, "no valid track for this long = track stale (fallback)", gt=0)
    min_alt_m: float = key(-500.0, "reject a target below this altitude, m AMSL",
                            ge=-1000, le=20000)
    max_alt_m: float = key(10000.0, "reject a target above this altitude, m AMSL",
                            ge=-1000, le=20000)

    def _cross_check(self) -> None:
        if not self.min_alt_m < self.max_alt_m:
            raise ConfigError("<config>", "tracks.min_alt_m",
                              f"must be below tracks.max_alt_m ({self.max_alt_m})")


@dataclass(frozen=True)
class PredictorConfig(_Checked):
    SECTION: ClassVar[str] = "predictor"
    kind: str = key("cv-kalman", "target forecaster: cv-kalman (constant velocity) or imm "
                     "(interacting multiple models: constant velocity and coordinated turn)",
                     choices=("cv-kalman", "imm"))
    measurement_sigma_m: float = key(1.0, "standard deviation of a track position, m, per "
                                      "axis (the filter's R)", gt=0, le=1000)
    max_outliers: int = key(5, "consecutive tracks outside the filter's gate after which it "
                             "re-initialises on the track (1 = at the first: reacts to a sharp "
                             "turn a slot after it, trusts a lone bad fix the same way)",
                             ge=1, le=100)
    confirm_outliers: int = key(2, "re-initialise already at this many consecutive "
                                 "outliers whose innovations grow the same way (a turn or a "
                                 "stop; a lone bad fix is still ignored); 0 = off",
                                 ge=0, le=100, check=check_confirm_outliers,
                                 allowed_doc="0 or 2..100")
    course_reversion_s: float = key(1.6, "with ArduPlane, a target weaving faster than "
                                    "the monitor can follow is forecast back on its mean "
                                    "course with this time constant, s (PX4 keeps the "
                                    "filter's forecast; docs/manoeuvres.md); 0 = off",
                                    ge=0, le=60)
    course_mean_tau_s: float = key(10.0, "the mean course: a straight-line fit of the "
                                   "track that forgets it with this time constant, s",
                                   gt=0, le=600)


@dataclass(frozen=True)
class EngagementConfig(_Checked):
    SECTION: ClassVar[str] = "engagement"
    auto_engage: bool = key(False, "engage as soon as ready; false = wait for an engage "
                             "command on `shadowwing/<vehicle_id>/cmd`")
    request_mode: bool = key(False, "ask the autopilot for GUIDED (ArduPilot) / OFFBOARD "
                              "(PX4); false = engage only once the pilot selected it")
    fallback_hold_s: float = key(3.0, "in fallback, keep flying the last valid plan this "
                                  "long before the standoff loiter", ge=0)
    standoff_radius_m: float = key(80.0, "radius of the standoff loiter about the last "
                                    "prediction", gt=0, le=5000)
    reserve_action: str = key("rtl", "when the battery reserve is projected to be "
                               "breached: disengage and request RTL, loiter, or only "
                               "disengage", choices=("rtl", "loiter", "none"))
    cold_start_budget_s: float = key(1.0, "wall-time budget of the cold start (the SCA's "
                                      "last iterate when spent); its plan starts this "
                                      "much (+ 0.4 s) ahead of the measured state, carried "
                                      "forward in a straight line", gt=0, le=10)
    cold_start_timeout_s: float = key(60.0, "give up engaging if no usable cold-start "
                                       "plan arrived within this time", gt=0)
    marker_file: str = key("", "file that exists while the daemon commands the aircraft; "
                            "found at start-up (a crash or restart while engaged), "
                            "auto_engage is off for that run and an engage command is "
                            "needed; empty = next to the flight record, or none")


@dataclass(frozen=True)
class AdapterConfig(_Checked):
    SECTION: ClassVar[str] = "adapter"
    ardupilot_strategy: str = key("attitude", "how the plan is flown in ArduPlane GUIDED: "
                                   "attitude (SET_ATTITUDE_TARGET), heading "
                                   "(GUIDED_CHANGE_HEADING), far-carrot / carrot "
                                   "(DO_REPOSITION)",
                                   choices=("attitude", "heading", "far-carrot", "carrot"))
    px4_strategy: str = key("position", "how the plan is flown in PX4 OFFBOARD: position "
                             "(+ velocity feed-forward) or attitude setpoints",
                             choices=("position", "attitude"))
    latency_s: float = key(0.1, "link + autopilot latency the setpoint is advanced by",
                            ge=0, le=2)
    replan_tolerance_m: float = key(5.0, "a slot is planned from the previous plan's "
                                     "horizontal state while the aircraft is within this "
                                     "horizontal distance of it (else from the measured "
                                     "one); 0 = always measured", ge=0, le=100)
    replan_tolerance_m_s: float = key(3.0, "... and within this horizontal speed "
                                       "difference", ge=0, le=50)
    replan_tolerance_up_m: float = key(10.0, "the vertical state likewise, within this "
                                        "height difference (above the TECS wander of a "
                                        "real ArduPlane: up to 7.3 m)", ge=0, le=100)
    replan_tolerance_vz_m_s: float = key(6.0, "... and within this vertical speed "
                                          "difference (TECS swings reach 5.3 m/s)",
                                          ge=0, le=50)
    target_clearance_m: float = key(1.0, "altitude commands stay at least this far above "
                                     "the target's predicted height (and inside "
                                     "[planner.z_min_m, planner.z_max_m])", ge=0, le=100)
    band_margin_m: float = key(5.0, "the planner plans inside the mission's distance band "
                                "tightened by this much at both ends, room for the "
                                "autopilot's tracking error (the band is judged untightened)",
                                ge=0, le=100)
    command_rate_hz: float = key(10.0, "setpoint stream rate; above 2 Hz (PX4 leaves "
                                  "OFFBOARD below it, ArduPlane's attitude override lapses "
                                  "after 3 s)", gt=2, le=50)


@dataclass(frozen=True)
class RecordConfig(_Checked):
    SECTION: ClassVar[str] = "record"
    dir: str = key("", "flight record folder (append-only, flushed every slot); empty = "
                    "no record unless --record is given")


@dataclass(frozen=True)
class LogConfig(_Checked):
    SECTION: ClassVar[str] = "log"
    level: str = key("info", "least severe log message written",
                      choices=("debug", "info", "warning", "error"))
    json: bool = key(False, "JSON lines instead of human-readable lines (also --log-json)")


@dataclass(frozen=True)
class PlannerFaultsConfig(_Checked):
    """TEST ONLY: solver faults injected into the daemon's own planning (docs/reliability.md).
    Times count seconds of engaged flight (engaged + fallback); a window of 0 s is off."""

    SECTION: ClassVar[str] = "planner_faults"
    fail_after_s: float = key(0.0, "TEST ONLY: from this many engaged seconds, every solve "
                               "fails (no plan returned)", ge=0)
    fail_for_s: float = key(0.0, "TEST ONLY: length of the solver-failure window, s "
                             "(0 = off)", ge=0)
    nan_after_s: float = key(0.0, "TEST ONLY: from this many engaged seconds, every plan "
                              "comes back with NaN positions", ge=0)
    nan_for_s: float = key(0.0, "TEST ONLY: length of the NaN-plan window, s (0 = off)",
                            ge=0)
    overrun_after_s: float = key(0.0, "TEST ONLY: from this many engaged seconds, every "
                                  "solve is delayed by overrun_s", ge=0)
    overrun_for_s: float = key(0.0, "TEST ONLY: length of the overrun window, s (0 = off)",
                                ge=0)
    overrun_s: float = key(0.5, "TEST ONLY: extra time each solve takes in the overrun "
                            "window, s", gt=0, le=30)

    def active(self, engaged_s: float) -> tuple[str, float]:
        """(kind, extra delay s) injected into a solve submitted at ``engaged_s``:
        kind "" (none), "fail", "nan" or "overrun"."""
        for kind, start, length in (("fail", self.fail_after_s, self.fail_for_s),
                                    ("nan", self.nan_after_s, self.nan_for_s),
                                    ("overrun", self.overrun_after_s, self.overrun_for_s)):
            if length > 0 and start <= engaged_s < start + length:
                return kind, (self.overrun_s if kind == "overrun" else 0.0)
        return "", 0.0
