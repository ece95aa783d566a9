"""The daemon's TOML config, loaded strictly into frozen dataclasses.

One dataclass per TOML section ([ids] [mavlink] [zenoh] [home] [tracks] [predictor]
[engagement] [adapter] [record] [log]), plus the planner's own settings ([planner],
[fixed_wing], [solar], [battery]) from ``planner.settings``. Every value is checked
against its field's annotation (``typing.get_type_hints``): ``bool`` is not an integer,
an integer is accepted for a float, NaN and infinities are refused everywhere, a
``float | None`` field left out stays unset (TOML has no null). Enumerated strings,
ranges and a few cross-key rules are checked too. Every failure is one ``ConfigError``
whose message is a single line ``<file>: <section>.<key>: <what is wrong>``.

Every key carries a doc (field metadata for the daemon's sections, ``_PLANNER_KEYS``
for the planner's), which ``documented_keys`` and ``explain`` list, so docs/deploy.md
and ``shadowwing check-config --explain`` cannot drift from the code.

Relative file names (``zenoh.config_file``, ``mavlink.signing_key_file``) are resolved
against the config file's folder by ``load_config``.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
import os
import re
import stat
import sys
import tomllib
import types
import typing
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from planner.settings import (
    LOAD_FACTOR_BOUNDS,
    POWER_MODES,
    SOLAR_BOUNDS,
    BatterySettings,
    FixedWingSettings,
    PlannerSettings,
    SettingsError,
    SolarSettings,
    VehicleModel,
    file_key,
)


class ConfigError(ValueError):
    """A config value is unknown, of the wrong type or out of range.

    ``str(err)`` is one line: ``<source>: <key>: <reason>``; ``key`` is ``section.key``
    (or the section alone, for a section-level problem).
    """

    def __init__(self, source: str, key: str, reason: str) -> None:
        self.source, self.key = _one_line(source), _one_line(key)
        self.reason = " ".join(str(reason).split())  # one line, whatever the cause said
        super().__init__(f"{self.source}: {self.key}: {self.reason}")

    def with_source(self, source: str) -> ConfigError:
        return ConfigError(source, self.key, self.reason)


def _one_line(text: str) -> str:
    return text if text.isprintable() else json.dumps(text)


def _name(key: Any) -> str:
    """A TOML key as the message shows it: bare if it is a bare key, else quoted."""
    key = str(key)
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else json.dumps(key)


# ---------------------------------------------------------------------------------------
# field specs: doc and rules
# ---------------------------------------------------------------------------------------

Check = Callable[[Any], str | None]  # returns what is wrong, or None


def _key(default: Any, doc: str, *, gt: float | None = None, ge: float | None = None,
         lt: float | None = None, le: float | None = None,
         choices: tuple[str, ...] | None = None, check: Check | None = None,
         check_doc: str = "") -> Any:
    """A dataclass field with its doc and the rules the loader checks."""
    rules = {"doc": doc, "gt": gt, "ge": ge, "lt": lt, "le": le, "choices": choices,
             "check": check, "check_doc": check_doc}
    return field(default=default, metadata=rules)


def _rules(doc: str, **kw: Any) -> dict[str, Any]:
    return {"doc": doc, "gt": kw.get("gt"), "ge": kw.get("ge"), "lt": kw.get("lt"),
            "le": kw.get("le"), "choices": kw.get("choices"), "check": kw.get("check"),
            "check_doc": kw.get("check_doc", "")}


_ID_RE = re.compile(r"[A-Za-z0-9_.-]{1,64}")
_HOSTPORT_RE = re.compile(r"(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(?P<port>[0-9]{1,5})")
_MAV_NET_PREFIXES = ("udpin:", "udpout:", "udpbcast:", "udp:", "tcpin:", "tcp:")
_ZENOH_PROTOS = ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream", "serial")


def _check_id(value: str) -> str | None:
    if _ID_RE.fullmatch(value):
        return None
    return (f"must be 1-64 characters of letters, digits, '_', '.', '-' (it is part of a "
            f"Zenoh key expression), got {_show(value)}")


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
            return f"{prefix} needs HOST:PORT with a port in 1..65535, got {_show(value)}"
    return ("must be a pymavlink connection string: udpin:HOST:PORT, udpout:HOST:PORT, "
            "udp:HOST:PORT, udpbcast:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT or a serial "
            f"device path such as /dev/ttyAMA0; got {_show(value)}")


def _check_endpoints(values: tuple[str, ...], lowest_port: int = 1) -> str | None:
    for i, value in enumerate(values):
        proto, sep, rest = value.partition("/")
        address = re.split(r"[?#]", rest, maxsplit=1)[0]
        if not sep or proto not in _ZENOH_PROTOS or not address:
            return (f"[{i}] must look like tcp/HOST:PORT (protocols: "
                    f"{', '.join(_ZENOH_PROTOS)}), got {_show(value)}")
        if proto in ("tcp", "udp", "tls", "quic", "ws") and not _port_ok(address, lowest_port):
            return (f"[{i}] needs HOST:PORT with a port in {lowest_port}..65535, "
                    f"got {_show(value)}")
    return None


def _check_listen(values: tuple[str, ...]) -> str | None:
    return _check_endpoints(values, lowest_port=0)  # port 0: the system picks one


_ENDPOINT_DOC = "each like tcp/HOST:PORT"


# ---------------------------------------------------------------------------------------
# the daemon's sections
# ---------------------------------------------------------------------------------------


class _Checked:
    """Mixin: a section that validates itself when constructed (from TOML or from code)."""

    _section: ClassVar[str]

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            value = _coerce_and_check(_hints(type(self))[f.name], getattr(self, f.name),
                                      f"{self._section}.{f.name}", f.metadata)
            object.__setattr__(self, f.name, value)
        self._cross_check()

    def _cross_check(self) -> None:
        """Rules between keys of the section; raise ConfigError naming one key."""


@dataclass(frozen=True)
class IdsConfig(_Checked):
    _section: ClassVar[str] = "ids"
    vehicle_id: str = _key("monitor-1", "this aircraft's name in Zenoh key expressions: "
                           "`shadowwing/<vehicle_id>/status`, `/plan`, `/config`, `/cmd`",
                           check=_check_id, check_doc="[A-Za-z0-9_.-], 1-64 chars")
    target_id: str = _key("target-1", "the tailed aircraft: tracks are read from "
                          "`shadowwing/tracks/<target_id>`; must differ from vehicle_id",
                          check=_check_id, check_doc="[A-Za-z0-9_.-], 1-64 chars")

    def _cross_check(self) -> None:
        if self.vehicle_id == self.target_id:
            raise ConfigError("<config>", "ids.target_id", "must differ from ids.vehicle_id "
                              f"(both {self.target_id!r})")


@dataclass(frozen=True)
class MavlinkConfig(_Checked):
    _section: ClassVar[str] = "mavlink"
    url: str = _key("udpin:127.0.0.1:14550",
                    "autopilot link, a pymavlink connection string as MAVProxy spells it: "
                    "a serial device (/dev/ttyAMA0, /dev/serial/by-id/...) or udpin:/"
                    "udpout:/udp:/tcp:/tcpin:HOST:PORT",
                    check=_check_mavlink_url, check_doc="serial path or PROTO:HOST:PORT")
    baud: int = _key(57600, "serial baud rate (ignored for network links); must match the "
                     "autopilot's SERIALn_BAUD (ArduPilot) / SER_TELn_BAUD (PX4)",
                     ge=1200, le=4_000_000)
    source_system: int = _key(1, "our MAVLink system id; the same as the autopilot's, as "
                              "a companion computer on the aircraft", ge=1, le=255)
    source_component: int = _key(191, "our MAVLink component id (191 = "
                                 "MAV_COMP_ID_ONBOARD_COMPUTER)", ge=1, le=255)
    target_system: int = _key(1, "the autopilot's system id (SYSID_THISMAV / MAV_SYS_ID)",
                              ge=1, le=255)
    target_component: int = _key(1, "the autopilot's component id (1 = "
                                 "MAV_COMP_ID_AUTOPILOT1)", ge=1, le=255)
    flavor: str = _key("auto", "autopilot firmware: auto = detected from its HEARTBEAT "
                       "(MAV_AUTOPILOT_ARDUPILOTMEGA / MAV_AUTOPILOT_PX4), or forced",
                       choices=("auto", "ardupilot", "px4"))
    signing_key_file: str = _key("", "file holding the MAVLink 2 signing key (32 raw "
                                 "bytes, 64 hex digits or a passphrase); empty = "
                                 "unsigned link")
    link_timeout_s: float = _key(3.0, "the link counts as lost after this long without a "
                                 "frame from the autopilot, or twice this long without "
                                 "its HEARTBEAT", gt=0, le=60)
    telemetry_rate_hz: float = _key(10.0, "rate requested with SET_MESSAGE_INTERVAL for "
                                    "GLOBAL_POSITION_INT, LOCAL_POSITION_NED, ATTITUDE",
                                    gt=0, le=50)
    battery_capacity_j: float | None = _key(None, "full energy of the flight battery, J, to "
                                            "turn BATTERY_STATUS's remaining % into joules; "
                                            "unset = [battery].capacity_J", gt=0)


@dataclass(frozen=True)
class ZenohSection(_Checked):
    _section: ClassVar[str] = "zenoh"
    config_file: str = _key("", "Zenoh JSON5 config file (e.g. client mode to a router, "
                            "see examples/zenoh-client.json5); empty = a peer with "
                            "multicast scouting off")
    listen: tuple[str, ...] = _key((), "endpoints to listen on; they override the file's; "
                                   "with neither file nor endpoints: tcp/127.0.0.1:7447",
                                   check=_check_listen, check_doc=_ENDPOINT_DOC)
    connect: tuple[str, ...] = _key((), "endpoints to connect to (a router or a peer); "
                                    "they override the file's",
                                    check=_check_endpoints, check_doc=_ENDPOINT_DOC)
    status_rate_hz: float = _key(5.0, "rate of `shadowwing/<vehicle_id>/status`", gt=0, le=50)


def _check_confirm(v: int) -> str | None:
    return None if v != 1 else "must be 0 (off) or at least 2 (1 would trust every bad fix)"


def _check_lat(v: float | None) -> str | None:
    return None if v is None or -90 <= v <= 90 else f"must be in -90..90 degrees, got {v}"


def _check_lon(v: float | None) -> str | None:
    return None if v is None or -180 <= v <= 180 else f"must be in -180..180 degrees, got {v}"


@dataclass(frozen=True)
class HomeConfig(_Checked):
    _section: ClassVar[str] = "home"
    source: str = _key("autopilot", "origin of the planner's local frame: autopilot = its "
                       "HOME_POSITION, config = lat_deg/lon_deg/alt_m below",
                       choices=("autopilot", "config"))
    lat_deg: float | None = _key(None, "home latitude, WGS84 degrees (source = config)",
                                 check=_check_lat, check_doc="-90..90")
    lon_deg: float | None = _key(None, "home longitude, WGS84 degrees (source = config)",
                                 check=_check_lon, check_doc="-180..180")
    alt_m: float | None = _key(None, "home altitude, metres above mean sea level "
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
    _section: ClassVar[str] = "tracks"
    max_age_s: float = _key(1.5, "reject a track sample older than this on arrival", gt=0)
    max_future_s: float = _key(0.5, "reject a track sample stamped further than this in the "
                               "future (clock skew allowance)", ge=0)
    max_speed_m_s: float = _key(80.0, "reject a sample implying a faster target (its own "
                                "velocity, or the jump from the previous sample)", gt=0)
    stale_s: float = _key(2.0, "no valid track for this long = track stale (fallback)", gt=0)
    min_alt_m: float = _key(-500.0, "reject a target below this altitude, m AMSL",
                            ge=-1000, le=20000)
    max_alt_m: float = _key(10000.0, "reject a target above this altitude, m AMSL",
                            ge=-1000, le=20000)

    def _cross_check(self) -> None:
        if not self.min_alt_m < self.max_alt_m:
            raise ConfigError("<config>", "tracks.min_alt_m",
                              f"must be below tracks.max_alt_m ({self.max_alt_m})")


@dataclass(frozen=True)
class PredictorConfig(_Checked):
    _section: ClassVar[str] = "predictor"
    kind: str = _key("cv-kalman", "target forecaster: cv-kalman (constant velocity) or imm "
                     "(interacting multiple models)", choices=("cv-kalman", "imm"))
    measurement_sigma_m: float = _key(1.0, "standard deviation of a track position, m, per "
                                      "axis (the filter's R)", gt=0, le=1000)
    max_outliers: int = _key(5, "consecutive tracks outside the filter's gate after which it "
                             "re-initialises on the track (1 = at the first: reacts to a sharp "
                             "turn a slot after it, trusts a lone bad fix the same way)",
                             ge=1, le=100)
    confirm_outliers: int = _key(2, "re-initialise already at this many consecutive "
                                 "outliers whose innovations grow the same way (a turn or a "
                                 "stop; a lone bad fix is still ignored); 0 = off",
                                 ge=0, le=100, check=_check_confirm, check_doc="0 or 2..100")


@dataclass(frozen=True)
class EngagementConfig(_Checked):
    _section: ClassVar[str] = "engagement"
    auto_engage: bool = _key(False, "engage as soon as ready; false = wait for an engage "
                             "command on `shadowwing/<vehicle_id>/cmd`")
    request_mode: bool = _key(False, "ask the autopilot for GUIDED (ArduPilot) / OFFBOARD "
                              "(PX4); false = engage only once the pilot selected it")
    fallback_hold_s: float = _key(3.0, "in fallback, keep flying the last valid plan this "
                                  "long before the standoff loiter", ge=0)
    standoff_radius_m: float = _key(80.0, "radius of the standoff loiter about the last "
                                    "prediction", gt=0, le=5000)
    reserve_action: str = _key("rtl", "when the battery reserve is projected to be "
                               "breached: disengage and request RTL, loiter, or only "
                               "disengage", choices=("rtl", "loiter", "none"))
    cold_start_budget_s: float = _key(1.0, "wall-time budget of the cold start (the SCA's "
                                      "last iterate when spent); its plan starts this "
                                      "much (+ 0.4 s) ahead of the measured state, carried "
                                      "forward in a straight line", gt=0, le=10)
    cold_start_timeout_s: float = _key(60.0, "give up engaging if no usable cold-start "
                                       "plan arrived within this time", gt=0)
    marker_file: str = _key("", "file that exists while the daemon commands the aircraft; "
                            "found at start-up (a crash or restart while engaged), "
                            "auto_engage is off for that run and an engage command is "
                            "needed; empty = next to the flight record, or none")


@dataclass(frozen=True)
class AdapterConfig(_Checked):
    _section: ClassVar[str] = "adapter"
    ardupilot_strategy: str = _key("attitude", "how the plan is flown in ArduPlane GUIDED: "
                                   "attitude (SET_ATTITUDE_TARGET), heading "
                                   "(GUIDED_CHANGE_HEADING), far-carrot / carrot "
                                   "(DO_REPOSITION)",
                                   choices=("attitude", "heading", "far-carrot", "carrot"))
    px4_strategy: str = _key("position", "how the plan is flown in PX4 OFFBOARD: position "
                             "(+ velocity feed-forward) or attitude setpoints",
                             choices=("position", "attitude"))
    latency_s: float = _key(0.1, "link + autopilot latency the setpoint is advanced by",
                            ge=0, le=2)
    replan_tolerance_m: float = _key(5.0, "a slot is planned from the previous plan's state "
                                     "while the aircraft is within this distance of it "
                                     "(else from the measured state); 0 = always measured",
                                     ge=0, le=100)
    replan_tolerance_m_s: float = _key(3.0, "... and within this speed difference", ge=0,
                                       le=50)
    band_margin_m: float = _key(5.0, "the planner plans inside the mission's distance band "
                                "tightened by this much at both ends, room for the "
                                "autopilot's tracking error (the band is judged untightened)",
                                ge=0, le=100)
    command_rate_hz: float = _key(10.0, "setpoint stream rate; above 2 Hz (PX4 leaves "
                                  "OFFBOARD below it, ArduPlane's attitude override lapses "
                                  "after 3 s)", gt=2, le=50)


@dataclass(frozen=True)
class RecordConfig(_Checked):
    _section: ClassVar[str] = "record"
    dir: str = _key("", "flight record folder (append-only, flushed every slot); empty = "
                    "no record unless --record is given")


@dataclass(frozen=True)
class LogConfig(_Checked):
    _section: ClassVar[str] = "log"
    level: str = _key("info", "least severe log message written",
                      choices=("debug", "info", "warning", "error"))
    json: bool = _key(False, "JSON lines instead of human-readable lines (also --log-json)")


@dataclass(frozen=True)
class PlannerFaultsConfig(_Checked):
    """TEST ONLY: solver faults injected into the daemon's own planning (docs/reliability.md).
    Times count seconds of engaged flight (engaged + fallback); a window of 0 s is off."""

    _section: ClassVar[str] = "planner_faults"
    fail_after_s: float = _key(0.0, "TEST ONLY: from this many engaged seconds, every solve "
                               "fails (no plan returned)", ge=0)
    fail_for_s: float = _key(0.0, "TEST ONLY: length of the solver-failure window, s "
                             "(0 = off)", ge=0)
    nan_after_s: float = _key(0.0, "TEST ONLY: from this many engaged seconds, every plan "
                              "comes back with NaN positions", ge=0)
    nan_for_s: float = _key(0.0, "TEST ONLY: length of the NaN-plan window, s (0 = off)",
                            ge=0)
    overrun_after_s: float = _key(0.0, "TEST ONLY: from this many engaged seconds, every "
                                  "solve is delayed by overrun_s", ge=0)
    overrun_for_s: float = _key(0.0, "TEST ONLY: length of the overrun window, s (0 = off)",
                                ge=0)
    overrun_s: float = _key(0.5, "TEST ONLY: extra time each solve takes in the overrun "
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


# ---------------------------------------------------------------------------------------
# the planner's sections (dataclasses of planner.settings; docs and rules kept here)
# ---------------------------------------------------------------------------------------

_PLANNER_KEYS: dict[str, dict[str, dict[str, Any]]] = {
    "planner": {
        "slot_s": _rules("slot length delta, s: the control loop's period", gt=0, le=5),
        "horizon": _rules("planning horizon L, slots", ge=2, le=2000),
        "mu_horizontal": _rules("disguise weight mu1 of the horizontal distance", ge=0),
        "mu_vertical": _rules("disguise weight mu2 of the vertical distance", ge=0),
        "d_min_m": _rules("distance band lower edge, m (never closer)", gt=0),
        "d_max_m": _rules("distance band upper edge, m (never further)", gt=0),
        "z_min_m": _rules("lowest planned height above home, m (above the target's)"),
        "z_max_m": _rules("highest planned height above home, m"),
        "power_mode": _rules("how F V counts: clip = max(0, F V), abs = |F| V, signed = F V",
                             choices=POWER_MODES),
        "load_factor_bound": _rules("convex load-factor bound of the surrogate power",
                                    choices=LOAD_FACTOR_BOUNDS),
        "method": _rules("sca = Algorithm 1 (the paper's SCA); nlp = the exact per-slot "
                         "problem by CasADi + fatrop (pip install shadowwing[nlp]; "
                         "docs/bench.md: its p95 latency is above the slot budget on 2 "
                         "cores)", choices=("sca", "nlp")),
        "sca_tol": _rules("relative objective change that ends the SCA loop", gt=0),
        "sca_max_iter": _rules("SCA iterations per slot (1 = real-time iteration)", ge=1),
        "slack_penalty_dist_per_m": _rules("penalty per metre of distance-band slack", gt=0),
        "slack_penalty_energy_per_j": _rules("penalty per joule of reserve slack", gt=0),
        "margin_sigmas": _rules("band tightening, in forecast standard deviations", ge=0),
        "margin_max_m": _rules("cap of the band tightening, m", ge=0),
        "robust_band": _rules("band against a manoeuvring target (docs/manoeuvres.md): off = "
                              "about the mean forecast, reach = tightened by the target's "
                              "reachable set, trail = held behind the target, contingency "
                              "= branch plans for a turn, reversal or stop must keep the band",
                              choices=("off", "reach", "trail", "contingency")),
        "robust_lead_s": _rules("how far into the horizon the robust band applies, s", gt=0),
        "target_accel_max_m_s2": _rules("the target's largest acceleration (reach), m/s^2",
                                        gt=0),
        "target_speed_max_m_s": _rules("the target's largest speed (reach), m/s", gt=0),
        "terminal_kinetic_credit": _rules("credit the kinetic energy left at the horizon end"),
        "rejoin_enter_m": _rules("beyond d_max by this much the plan is the rejoin guidance "
                                 "(docs/daemon.md), not the SCA, until back within 5 m of "
                                 "the band at under 3 m/s relative; 0 = off", ge=0, le=10000),
        "rejoin_brake_m_s2": _rules("the rejoin plan's largest deceleration along the flight "
                                    "path (a low-drag fixed wing brakes at its drag)",
                                    gt=0, le=20),
        "rejoin_closing_max_m_s": _rules("the rejoin plan's fastest approach relative to the "
                                         "target", gt=0, le=100),
        "solver_tol": _rules("convex solver tolerance", gt=0),
        "time_budget_s": _rules("anytime budget per slot, s; 0 or unset = no deadline",
                                ge=0),
        "grid": _rules("time grid of the plan's subproblem (docs/planner.md): uniform = one "
                       "stage per slot (the paper's), graded = stages lengthening with the "
                       "lead", choices=("uniform", "graded")),
        "grid_fine_slots": _rules("graded grid: a stage starting s slots ahead lasts "
                                  "1 + s // this many slots (at most grid_coarse_slots)",
                                  ge=1, le=1000),
        "grid_coarse_slots": _rules("graded grid: the longest stage, slots", ge=1, le=1000),
        "shed_levels": _rules("load shedding: coarser grids the planner may move to under "
                              "sustained overload; 0 = off", ge=0, le=1000),
        "shed_after_slots": _rules("load shedding: slots in a row over shed_load_fraction "
                                   "of the budget before a coarser grid", ge=1, le=1000),
        "shed_load_fraction": _rules("load shedding: share of time_budget_s a slot may take",
                                     gt=0, lt=1),
        "recover_after_slots": _rules("load shedding: slots in a row whose finer-grid "
                                      "estimate is under recover_load_fraction of the budget "
                                      "before the finer grid again", ge=1, le=1000),
        "recover_load_fraction": _rules("load shedding: share of the budget under which the "
                                        "finer grid comes back", gt=0, lt=1),
    },
    "fixed_wing": {
        "mass_kg": _rules("airframe mass, kg", gt=0),
        "c1_kg_m": _rules("parasitic drag coefficient c1 (D = c1 V^2 + ...)", gt=0),
        "c2_kg_m3_s4": _rules("induced drag coefficient c2 (... + c2 kappa^2 / V^2)", gt=0),
        "gravity_m_s2": _rules("gravity, m/s^2", gt=0),
        "v_min_m_s": _rules("lowest planned speed, m/s (the tighter of this and the "
                            "autopilot's minimum airspeed is used)", gt=0),
        "v_max_m_s": _rules("highest planned speed, m/s", gt=0),
        "a_max_m_s2": _rules("largest planned acceleration, m/s^2", gt=0),
        "sin_climb_max": _rules("sine of the steepest climb", gt=0, lt=1),
        "sin_dive_max": _rules("sine of the steepest dive", gt=0, lt=1),
        "bank_max_deg": _rules("bank angle limit, degrees", gt=0, lt=90),
    },
    "solar": {
        "efficiency": _rules("panel efficiency eta", gt=0, lt=1),
        "panel_area_m2": _rules("panel area S, m^2", gt=0),
        "irradiance_w_m2": _rules("solar irradiance P_i above the atmosphere, W/m^2", gt=0),
        "extinction": _rules("atmospheric extinction alpha", gt=0),
        "bound": _rules("linear harvest bound: tangent (a true lower bound) or paper",
                        choices=SOLAR_BOUNDS),
        "paper_c3_w_m": _rules("paper's linear harvest slope c3, W/m (bound = paper)"),
        "paper_c4_w": _rules("paper's linear harvest offset c4, W (bound = paper)"),
        "enabled": _rules("harvest solar energy at all"),
    },
    "battery": {
        "capacity_j": _rules("battery energy E0 the planner budgets, J", gt=0),
        "consumable_fraction": _rules("consumable share eta0; the reserve is "
                                      "(1 - eta0) E0", gt=0, lt=1),
    },
}

_PLANNER_CLASSES: dict[str, type] = {"planner": PlannerSettings,
                                     "fixed_wing": FixedWingSettings,
                                     "solar": SolarSettings, "battery": BatterySettings}


# ---------------------------------------------------------------------------------------
# the whole config
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DaemonConfig:
    """Everything ``shadowwing run`` is configured with (one attribute per section)."""

    ids: IdsConfig = field(default_factory=IdsConfig)
    mavlink: MavlinkConfig = field(default_factory=MavlinkConfig)
    zenoh: ZenohSection = field(default_factory=ZenohSection)
    home: HomeConfig = field(default_factory=HomeConfig)
    tracks: TrackConfig = field(default_factory=TrackConfig)
    predictor: PredictorConfig = field(default_factory=PredictorConfig)
    engagement: EngagementConfig = field(default_factory=EngagementConfig)
    adapter: AdapterConfig = field(default_factory=AdapterConfig)
    record: RecordConfig = field(default_factory=RecordConfig)
    log: LogConfig = field(default_factory=LogConfig)
    planner_faults: PlannerFaultsConfig = field(default_factory=PlannerFaultsConfig)
    planner: PlannerSettings = field(default_factory=PlannerSettings)
    vehicle: VehicleModel = field(default_factory=VehicleModel)


_DAEMON_SECTIONS: dict[str, type] = {
    f.name: typing.get_type_hints(DaemonConfig)[f.name]
    for f in dataclasses.fields(DaemonConfig) if f.name not in ("planner", "vehicle")}
SECTIONS: tuple[str, ...] = (*_DAEMON_SECTIONS, *_PLANNER_CLASSES)
"""Every TOML section, in the order the docs list them."""
_VEHICLE_ATTR = {"fixed_wing": "airframe", "solar": "solar", "battery": "battery"}


def _section_class(section: str) -> type:
    return _DAEMON_SECTIONS.get(section) or _PLANNER_CLASSES[section]


def _section_rules(section: str) -> dict[str, dict[str, Any]]:
    cls = _section_class(section)
    if section in _PLANNER_KEYS:
        return {f.name: _PLANNER_KEYS[section].get(f.name, {})
                for f in dataclasses.fields(cls)}
    return {f.name: dict(f.metadata) for f in dataclasses.fields(cls)}


_HINTS: dict[type, dict[str, Any]] = {}


def _hints(cls: type) -> dict[str, Any]:
    if cls not in _HINTS:
        _HINTS[cls] = typing.get_type_hints(cls)
    return _HINTS[cls]


# ---------------------------------------------------------------------------------------
# type and rule checks
# ---------------------------------------------------------------------------------------


def _show(value: Any) -> str:
    """A value as a TOML reader would name it, short and on one line."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list | tuple):
        return "an array"
    if value is None:
        return "nothing (null)"
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _is_optional(hint: Any) -> tuple[bool, Any]:
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(hint)) == 2:
            return True, args[0]
    return False, hint


def _coerce(hint: Any, value: Any, key: str) -> Any:
    """``value`` checked against ``hint`` (and converted: int -> float, array -> tuple)."""
    optional, inner = _is_optional(hint)
    if optional:
        return None if value is None else _coerce(inner, value, key)
    if inner is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError("<config>", key, f"must be true or false, got {_show(value)}")
    if inner is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise ConfigError("<config>", key, f"must be an integer, got {_show(value)}")
    if inner is float:
        if isinstance(value, int) and not isinstance(value, bool):
            try:
                value = float(value)
            except OverflowError:
                raise ConfigError("<config>", key, "is too large for a float") from None
        if not isinstance(value, float) or isinstance(value, bool):
            raise ConfigError("<config>", key, f"must be a number, got {_show(value)}")
        if not math.isfinite(value):
            raise ConfigError("<config>", key, f"must be a finite number, got {value}")
        return value
    if inner is str:
        if isinstance(value, str):
            return value
        raise ConfigError("<config>", key, f"must be a string, got {_show(value)}")
    if typing.get_origin(inner) is tuple and typing.get_args(inner) == (str, Ellipsis):
        if not isinstance(value, list | tuple):
            raise ConfigError("<config>", key,
                              f"must be an array of strings, got {_show(value)}")
        for i, item in enumerate(value):
            if not isinstance(item, str):
                raise ConfigError("<config>", key,
                                  f"[{i}] must be a string, got {_show(item)}")
        return tuple(value)
    if isinstance(inner, type) and issubclass(inner, enum.Enum):
        allowed = [m.value for m in inner]
        if isinstance(value, inner):
            return value
        for member in inner:
            if value == member.value and type(value) is type(member.value):
                return member
        raise ConfigError("<config>", key, f"must be one of {', '.join(map(str, allowed))}, "
                          f"got {_show(value)}")
    raise TypeError(f"{key}: unsupported annotation {hint!r}")  # a programming error


def _check_rules(value: Any, rules: typing.Mapping[str, Any], key: str) -> None:
    if value is None:
        return
    if isinstance(value, int | float) and not isinstance(value, bool):
        gt, ge, lt, le = (rules.get(k) for k in ("gt", "ge", "lt", "le"))
        if ((gt is not None and not value > gt) or (ge is not None and not value >= ge)
                or (lt is not None and not value < lt) or (le is not None and not value <= le)):
            raise ConfigError("<config>", key,
                              f"must be {_range_text(rules)}, got {_show(value)}")
    choices = rules.get("choices")
    if choices is not None and value not in choices:
        raise ConfigError("<config>", key, f"must be one of {', '.join(choices)}; "
                          f"got {_show(value)}")
    check = rules.get("check")
    if check is not None:
        problem = check(value)
        if problem:
            raise ConfigError("<config>", key, problem)


def _coerce_and_check(hint: Any, value: Any, key: str, rules: typing.Mapping[str, Any]) -> Any:
    value = _coerce(hint, value, key)
    _check_rules(value, rules, key)
    return value


def _num(x: float) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


def _range_text(rules: typing.Mapping[str, Any]) -> str:
    lo = ("> " + _num(rules["gt"])) if rules.get("gt") is not None else (
        (">= " + _num(rules["ge"])) if rules.get("ge") is not None else "")
    hi = ("< " + _num(rules["lt"])) if rules.get("lt") is not None else (
        ("<= " + _num(rules["le"])) if rules.get("le") is not None else "")
    if rules.get("ge") is not None and rules.get("le") is not None:
        return f"in {_num(rules['ge'])}..{_num(rules['le'])}"
    return " and ".join(t for t in (lo, hi) if t)


# ---------------------------------------------------------------------------------------
# loading
# ---------------------------------------------------------------------------------------


def _settings_error_key(section: str, cls: type, exc: Exception) -> ConfigError:
    """Turn a planner SettingsError (or TypeError) into a ConfigError naming one key."""
    text = " ".join(str(exc).split())
    names = {f.name for f in dataclasses.fields(cls)}
    for m in re.finditer(rf"\b{re.escape(section)}\.(\w+)", text):
        if m.group(1) in names:
            key = f"{section}.{m.group(1)}"
            reason = text[len(key):].strip() if text.startswith(key) else text
            return ConfigError("<config>", key, reason.lstrip(": ") or text)
    return ConfigError("<config>", section, text)


def _build_section(section: str, data: Any) -> Any:
    if not isinstance(data, dict):
        raise ConfigError("<config>", section,
                          f"must be a table [{section}], got {_show(data)}")
    cls = _section_class(section)
    rules = _section_rules(section)
    # keys are written in the SI symbol case of the project's files (docs/formats.md):
    # capacity_J for the attribute capacity_j
    to_attr = {file_key(attr): attr for attr in rules}
    for key in sorted(data, key=str):
        if key in to_attr:
            continue
        if isinstance(key, str) and key in rules:
            raise ConfigError("<config>", f"{section}.{key}",
                              f"write {file_key(key)} (unit symbols J and W are upper case)")
        raise ConfigError("<config>", f"{section}.{_name(key)}",
                          f"unknown key; allowed in [{section}]: {', '.join(to_attr)}")
    hints = _hints(cls)
    kwargs = {to_attr[key]: _coerce_and_check(hints[to_attr[key]], value, f"{section}.{key}",
                                              rules[to_attr[key]])
              for key, value in data.items()}
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (SettingsError, TypeError, ValueError) as exc:
        raise _settings_error_key(section, cls, exc) from None


def config_from_mapping(data: dict, source: str = "<config>") -> DaemonConfig:
    """Build a DaemonConfig from a parsed TOML document (or ``config_to_dict``'s output)."""
    try:
        if not isinstance(data, dict):
            raise ConfigError("<config>", "<document>",
                              f"must be a table of sections, got {_show(data)}")
        unknown = sorted(set(data) - set(SECTIONS), key=str)
        if unknown:
            raise ConfigError("<config>", _name(unknown[0]),
                              f"unknown section; allowed: {', '.join(SECTIONS)}")
        built = {name: _build_section(name, data[name]) for name in SECTIONS if name in data}
        vehicle = VehicleModel(**{_VEHICLE_ATTR[name]: built.pop(name)
                                  for name in list(built) if name in _VEHICLE_ATTR})
        return DaemonConfig(vehicle=vehicle, **built)
    except ConfigError as exc:
        raise exc.with_source(source) from None


def _resolve(cfg: DaemonConfig, folder: Path) -> DaemonConfig:
    def rel(name: str) -> str:
        return str(folder / name) if name and not Path(name).is_absolute() else name

    zenoh = dataclasses.replace(cfg.zenoh, config_file=rel(cfg.zenoh.config_file))
    mav = dataclasses.replace(cfg.mavlink, signing_key_file=rel(cfg.mavlink.signing_key_file))
    return dataclasses.replace(cfg, zenoh=zenoh, mavlink=mav)


def load_config(path: str | Path) -> DaemonConfig:
    """Read and validate a TOML config file; every failure is a one-line ConfigError."""
    path = Path(path)
    source = str(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(source, "<file>", f"cannot read: {exc.strerror or exc}") from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ConfigError(source, "<file>", f"not UTF-8 text: {exc.reason} at byte "
                          f"{exc.start}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(source, "<file>", f"not valid TOML: {exc}") from None
    except RecursionError:  # tomllib recurses per nested array / inline table
        raise ConfigError(source, "<file>", "not usable TOML: arrays or tables nested too "
                          "deeply") from None
    return _resolve(config_from_mapping(data, source), path.parent)


def check_paths(cfg: DaemonConfig, source: str = "<config>") -> None:
    """Check that the files the config names exist and are readable (check-config does)."""
    for key, name in (("zenoh.config_file", cfg.zenoh.config_file),
                      ("mavlink.signing_key_file", cfg.mavlink.signing_key_file)):
        if not name:
            continue
        try:
            with open(name, "rb") as fh:
                data = fh.read(4096) if key == "mavlink.signing_key_file" else b""
                mode = os.fstat(fh.fileno()).st_mode
        except OSError as exc:
            raise ConfigError(source, key, f"cannot read {name}: {exc.strerror or exc}") \
                from None
        if key == "mavlink.signing_key_file":
            _check_signing_key(source, name, data, mode)


def signing_key_bytes(data: bytes) -> bytes | None:
    """The 32-byte MAVLink signing key in a key file's content: 32 raw bytes, or 64 hex
    digits (surrounding whitespace allowed); None for anything else."""
    if len(data) == 32:
        return data
    text = data.strip()
    if len(text) == 64 and all(c in b"0123456789abcdefABCDEF" for c in text):
        return bytes.fromhex(text.decode("ascii"))
    return None


def _check_signing_key(source: str, name: str, data: bytes, mode: int) -> None:
    """The MAVLink signing key file: private to its owner (no group/other permission
    bits, like ssh's private keys) and 32 raw bytes or 64 hex digits. The key itself
    never appears in a message."""
    key = "mavlink.signing_key_file"
    if mode & 0o077:
        raise ConfigError(source, key, f"{name} is accessible by group or others (mode "
                          f"{stat.S_IMODE(mode):04o}); the signing key must be private: "
                          f"chmod 600 {name}")
    if signing_key_bytes(data) is not None:
        return
    raise ConfigError(source, key, f"{name} does not hold a MAVLink signing key (32 raw "
                      f"bytes or 64 hex digits; it holds {len(data)} bytes)")


# ---------------------------------------------------------------------------------------
# output: dict, docs, check-config
# ---------------------------------------------------------------------------------------


def _section_value(cfg: DaemonConfig, section: str) -> Any:
    if section in _VEHICLE_ATTR:
        return getattr(cfg.vehicle, _VEHICLE_ATTR[section])
    return getattr(cfg, section)


def _plain(value: Any) -> Any:
    if isinstance(value, tuple):
        return list(value)
    if isinstance(value, enum.Enum):
        return value.value
    return value


def config_to_dict(cfg: DaemonConfig) -> dict[str, dict[str, Any]]:
    """The config as plain JSON-able data, one table per TOML section (unset = None)."""
    out: dict[str, dict[str, Any]] = {}
    for section in SECTIONS:
        obj = _section_value(cfg, section)
        out[section] = {file_key(f.name): _plain(getattr(obj, f.name))
                        for f in dataclasses.fields(obj)}
    return out


def documented_keys() -> dict[str, dict[str, str]]:
    """section -> key -> doc for every key; raises RuntimeError for an undocumented key."""
    out: dict[str, dict[str, str]] = {}
    for section in SECTIONS:
        docs = {file_key(key): rules.get("doc", "")
                for key, rules in _section_rules(section).items()}
        missing = [k for k, d in docs.items() if not d]
        if missing:
            raise RuntimeError(f"undocumented config key(s): "
                               f"{', '.join(f'{section}.{k}' for k in missing)}")
        out[section] = docs
    return out


def _type_text(hint: Any) -> str:
    optional, inner = _is_optional(hint)
    names = {bool: "bool", int: "integer", float: "number", str: "string"}
    if isinstance(inner, type) and issubclass(inner, enum.Enum):
        text = "string: " + " | ".join(str(m.value) for m in inner)
    else:
        text = names.get(inner, "array of strings")
    return f"{text}, optional" if optional else text


def _default_text(value: Any) -> str:
    if isinstance(value, enum.Enum):
        value = value.value
    if value is None:
        return "unset"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, tuple):
        return "[" + ", ".join(f'"{v}"' for v in value) + "]"
    return _num(value)


def explain() -> str:
    """The key reference as Markdown, one table per section (docs/deploy.md embeds it)."""
    docs = documented_keys()
    lines: list[str] = []
    for section in SECTIONS:
        cls = _section_class(section)
        defaults = cls()
        rules = _section_rules(section)
        lines += [f"### [{section}]", "", "| key | type | default | allowed | meaning |",
                  "| --- | --- | --- | --- | --- |"]
        for f in dataclasses.fields(cls):
            r = rules[f.name]
            allowed = (" \\| ".join(r["choices"]) if r.get("choices")
                       else r.get("check_doc") or _range_text(r) or "any")
            key = file_key(f.name)
            lines.append(f"| `{key}` | {_type_text(_hints(cls)[f.name])} | "
                         f"`{_default_text(getattr(defaults, f.name))}` | {allowed} | "
                         f"{docs[section][key]} |")
        lines.append("")
    return "\n".join(lines).rstrip() + "\n"


def summary(cfg: DaemonConfig) -> str:
    """One line: who tails whom, over which links, with which planner."""
    m, z = cfg.mavlink, cfg.zenoh
    link = f"{m.url} @ {m.baud} baud" if m.url.startswith("/") else m.url
    zen = []
    if z.config_file:
        zen.append(f"file {z.config_file}")
    if z.connect:
        zen.append("connect " + ",".join(z.connect))
    if z.listen:
        zen.append("listen " + ",".join(z.listen))
    return (f"{cfg.ids.vehicle_id} tails {cfg.ids.target_id}; mavlink {link} (flavor "
            f"{m.flavor}{', signed' if m.signing_key_file else ''}); zenoh "
            f"{'; '.join(zen) or 'peer on tcp/127.0.0.1:7447'}; home {cfg.home.source}; "
            f"predictor {cfg.predictor.kind}; horizon {cfg.planner.horizon} x "
            f"{cfg.planner.slot_s:g} s; auto_engage {str(cfg.engagement.auto_engage).lower()}")


def check_config_main(path: str | Path) -> int:
    """``shadowwing check-config FILE``: 0 and "ok: ..." on stdout, or 2 and one line on
    stderr (unreadable file, invalid TOML, any bad key; never a traceback)."""
    try:
        cfg = load_config(path)
        check_paths(cfg, str(path))
    except ConfigError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    print(f"ok: {path}: {summary(cfg)}")
    return 0
