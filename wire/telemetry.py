"""The daemon's telemetry wire formats: status, plan and operator commands over Zenoh.

Pure (no zenoh). Every payload is compact UTF-8 JSON validated against its schema in
``wire/schemas/`` on encode and decode; malformed input raises ``TelemetryError``
naming the field. The keys and the NaN rule: docs/daemon.md, *Telemetry*.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cache
from importlib import resources
from typing import Any

import numpy as np
from jsonschema import Draft202012Validator
from jsonschema.exceptions import best_match

from wire.geodesy import Home, to_geodetic_array
from wire.tracks import track_key

__all__ = [
    "COMMANDS", "KEY_ROOT", "REJECT_REASONS", "SOLVE_STATUSES", "STATES", "CommandMessage",
    "TelemetryError", "cmd_key", "config_key", "decode_command", "decode_plan",
    "decode_status", "encode_command", "encode_config", "encode_plan", "encode_status",
    "plan_key", "schema", "status_key", "to_json_value", "track_key", "validate_id",
]

KEY_ROOT = "shadowwing"
STATES = ("idle", "ready", "planning", "engaged", "fallback", "disengaged")
SOLVE_STATUSES = ("converged", "max_iter", "deadline", "solver_failed", "fallback", "rejoin")
COMMANDS = ("engage", "disengage")
# Why a track sample was rejected (status.tracks_rejected keys; service.daemon.track_gate).
REJECT_REASONS = ("decode_error", "schema", "wrong_target", "range", "stale_or_reordered",
                  "too_old", "future", "speed")

MAX_ID_CHARS = 64
MAX_PAYLOAD_BYTES = {"status": 16 * 1024, "plan": 512 * 1024, "command": 2048}
_SCHEMA_FILES = {"status": "schemas/status.schema.json", "plan": "schemas/plan.schema.json",
                 "command": "schemas/command.schema.json"}
_BAD_ID_CHARS = re.compile(r"[/*$#?\s]")
_LATLON_DECIMALS = 8  # 1e-8 deg is about 1.1 mm
_ALT_DECIMALS = 3


class TelemetryError(ValueError):
    """A telemetry payload (or the values to encode) is malformed; the message says which field."""


@dataclass(frozen=True)
class CommandMessage:
    """One decoded operator command."""

    command: str  # one of COMMANDS
    stamp_s: float | None = None
    source: str | None = None


# -- key expressions -----------------------------------------------------------------

def validate_id(value: object, what: str = "vehicle_id") -> str:
    """``value`` if it is usable as one Zenoh key segment, else ``TelemetryError``.

    Non-empty, at most 64 characters, none of ``/`` (separator), ``*`` and ``$``
    (wildcards), ``#`` and ``?`` (selector syntax) nor whitespace.
    """
    if not isinstance(value, str):
        raise TelemetryError(f"{what} must be a string, got {type(value).__name__}")
    if not value:
        raise TelemetryError(f"{what} must not be empty")
    if len(value) > MAX_ID_CHARS:
        raise TelemetryError(f"{what} is longer than {MAX_ID_CHARS} characters: {value[:20]!r}...")
    bad = _BAD_ID_CHARS.search(value)
    if bad:
        raise TelemetryError(f"{what} {value!r} contains {bad.group()!r} "
                             "(not allowed in a Zenoh key segment: / * $ # ? whitespace)")
    return value


def status_key(vehicle_id: str) -> str:
    return f"{KEY_ROOT}/{validate_id(vehicle_id)}/status"


def plan_key(vehicle_id: str) -> str:
    return f"{KEY_ROOT}/{validate_id(vehicle_id)}/plan"


def config_key(vehicle_id: str) -> str:
    return f"{KEY_ROOT}/{validate_id(vehicle_id)}/config"


def cmd_key(vehicle_id: str) -> str:
    return f"{KEY_ROOT}/{validate_id(vehicle_id)}/cmd"


# -- schemas -------------------------------------------------------------------------

@cache
def schema(kind: str) -> dict[str, Any]:
    """The parsed JSON Schema of ``kind`` ('status', 'plan' or 'command')."""
    if kind not in _SCHEMA_FILES:
        raise KeyError(f"no telemetry schema {kind!r} (have {', '.join(_SCHEMA_FILES)})")
    text = resources.files("wire").joinpath(_SCHEMA_FILES[kind]).read_text(encoding="utf-8")
    return json.loads(text)


@cache
def _validator(kind: str) -> Draft202012Validator:
    doc = schema(kind)
    Draft202012Validator.check_schema(doc)
    return Draft202012Validator(doc)


def _validate(kind: str, obj: Any) -> None:
    validator = _validator(kind)
    if validator.is_valid(obj):
        return
    error = best_match(validator.iter_errors(obj))
    where = "/".join(str(p) for p in error.absolute_path) or "payload"
    if error.validator == "required" and isinstance(error.validator_value, list):
        instance = error.instance if isinstance(error.instance, dict) else {}
        missing = [k for k in error.validator_value if k not in instance]
        if missing:
            prefix = "" if where == "payload" else f"{where}/"
            raise TelemetryError(f"invalid {kind} ({prefix}{missing[0]}): missing required field")
    if error.validator == "additionalProperties" and isinstance(error.instance, dict):
        known = error.schema.get("properties", {})
        unknown = sorted(k for k in error.instance if k not in known and not k.startswith("x_"))
        prefix = "" if where == "payload" else f"{where}/"
        raise TelemetryError(f"invalid {kind} ({prefix}{unknown[0] if unknown else '?'}): "
                             f"unknown field (allowed: {', '.join(known)}; "
                             "extensions must start with 'x_')")
    if error.validator == "type" and error.instance is None:
        raise TelemetryError(f"invalid {kind} ({where}): null is not allowed here (a non-finite "
                             f"number is encoded as null); expected {error.validator_value}")
    raise TelemetryError(f"invalid {kind} ({where}): {error.message}")


def _check_ids(kind: str, obj: dict[str, Any], names: Sequence[str]) -> None:
    # The schema's pattern uses '$', which Python's re also matches before a final "\n".
    for name in names:
        if name in obj:
            try:
                validate_id(obj[name], name)
            except TelemetryError as exc:
                raise TelemetryError(f"invalid {kind} ({name}): {exc}") from None


# -- plain values -> JSON ------------------------------------------------------------

def to_json_value(value: Any, where: str = "payload") -> Any:
    """Plain JSON types from dataclasses, mappings, sequences, numpy values; non-finite
    floats become None. Raises ``TelemetryError`` for anything else (naming ``where``)."""
    if value is None or isinstance(value, bool | str):
        return value
    if isinstance(value, np.generic):
        value = value.item()
        if isinstance(value, bool):
            return value
    if isinstance(value, int):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        value = {f.name: getattr(value, f.name) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise TelemetryError(f"{where}: keys must be strings, got {k!r}")
            out[k] = to_json_value(v, f"{k}" if where == "payload" else f"{where}/{k}")
        return out
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, list | tuple):
        return [to_json_value(v, f"{where}/{i}") for i, v in enumerate(value)]
    raise TelemetryError(f"{where}: {type(value).__name__} is not JSON-serialisable")


def _dump(obj: Any) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode("utf-8")


def _encode(kind: str, obj: dict[str, Any], checked: dict[str, Any] | None = None) -> bytes:
    """``obj`` as JSON bytes after its schema check (of ``checked`` in its place, if given)."""
    _validate(kind, obj if checked is None else checked)
    payload = _dump(obj)
    if len(payload) > MAX_PAYLOAD_BYTES[kind]:
        raise TelemetryError(f"encoded {kind} of {len(payload)} bytes exceeds "
                             f"{MAX_PAYLOAD_BYTES[kind]}")
    return payload


def _reject_constant(name: str) -> float:
    raise TelemetryError(f"{name} is not valid JSON (numbers must be finite)")


def _load(kind: str, payload: bytes | bytearray | memoryview) -> dict[str, Any]:
    if not isinstance(payload, bytes | bytearray | memoryview):
        raise TelemetryError(f"{kind} payload must be bytes, got {type(payload).__name__}")
    if len(payload) > MAX_PAYLOAD_BYTES[kind]:
        raise TelemetryError(f"{kind} payload of {len(payload)} bytes exceeds "
                             f"{MAX_PAYLOAD_BYTES[kind]}")
    try:
        obj = json.loads(bytes(payload).decode("utf-8"), parse_constant=_reject_constant)
    except TelemetryError as exc:
        raise TelemetryError(f"invalid {kind} (payload): {exc}") from None
    except UnicodeDecodeError as exc:
        raise TelemetryError(f"{kind} payload is not UTF-8: {exc.reason} at byte "
                             f"{exc.start}") from exc
    except (ValueError, RecursionError) as exc:
        raise TelemetryError(f"{kind} payload is not valid JSON: {exc}") from exc
    if not isinstance(obj, dict):
        raise TelemetryError(f"{kind} payload must be a JSON object, got {type(obj).__name__}")
    _check_overflow(kind, obj, "payload")
    _validate(kind, obj)
    return obj


def _check_overflow(kind: str, value: Any, where: str) -> None:
    # json.loads turns 1e400 into inf without calling parse_constant.
    if isinstance(value, float) and not math.isfinite(value):
        raise TelemetryError(f"invalid {kind} ({where}): {value!r} is not a finite number")
    if isinstance(value, dict):
        for k, v in value.items():
            _check_overflow(kind, v, k if where == "payload" else f"{where}/{k}")
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _check_overflow(kind, v, f"{where}/{i}")


# -- status ----------------------------------------------------------------------------

def encode_status(status: Mapping[str, Any] | Any) -> bytes:
    """A status (mapping or dataclass with the schema's field names) as JSON bytes.

    Non-finite numbers become null. Optional fields that are None (or non-finite) are left out
    (required ones stay as null). Raises ``TelemetryError`` naming the bad field.
    """
    obj = to_json_value(status)
    if not isinstance(obj, dict):
        raise TelemetryError(f"status must be a mapping or dataclass, got {type(status).__name__}")
    required = set(schema("status")["required"])
    obj = {k: v for k, v in obj.items() if v is not None or k in required}
    if isinstance(obj.get("limits"), dict):
        obj["limits"] = {k: v for k, v in obj["limits"].items()
                         if v is not None or k != "airspeed_cruise_m_s"}
    _check_ids("status", obj, ("vehicle_id", "target_id"))
    return _encode("status", obj)


def decode_status(payload: bytes) -> dict[str, Any]:
    """The validated status document (a dict with the schema's fields)."""
    obj = _load("status", payload)
    _check_ids("status", obj, ("vehicle_id", "target_id"))
    return obj


# -- plan ------------------------------------------------------------------------------

def _as_home(home: Home | Sequence[float]) -> Home:
    if isinstance(home, Home):
        return home
    try:
        lat, lon, alt = (float(v) for v in home)
    except (TypeError, ValueError) as exc:
        raise TelemetryError(f"home must be Home or (lat_deg, lon_deg, alt_m), got {home!r}") \
            from exc
    return Home(lat, lon, alt)


def _geodetic_path(name: str, positions_enu: Any, home: Home) -> list[dict[str, float]]:
    arr = np.asarray(positions_enu, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] == 0:
        raise TelemetryError(f"invalid plan ({name}): expected an (N, 3) array of east, north, "
                             f"up metres with N >= 1, got shape {arr.shape}")
    bad = np.flatnonzero(~np.all(np.isfinite(arr), axis=1))
    if bad.size:
        raise TelemetryError(f"invalid plan ({name}/{int(bad[0])}): non-finite position "
                             f"{arr[bad[0]].tolist()}")
    return [{"lat_deg": round(lat, _LATLON_DECIMALS), "lon_deg": round(lon, _LATLON_DECIMALS),
             "alt_m": round(alt, _ALT_DECIMALS)}
            for lat, lon, alt in to_geodetic_array(home, arr).tolist()]


def encode_plan(vehicle_id: str, stamp_s: float, plan_t0_s: float, slot_s: float,
                status: str, positions_enu: Any, home: Home | Sequence[float],
                forecast_enu: Any | None = None, *, objective_j: float | None = None,
                iterations: int | None = None) -> bytes:
    """A plan as JSON bytes; positions are local ENU (N, 3) metres about ``home``.

    Each row becomes {lat_deg, lon_deg, alt_m AMSL} (``wire.geodesy.to_geodetic_array``),
    rounded to 1e-8 deg and 1 mm. A non-finite position is an error (never sent as
    null); a non-finite objective is sent as null.
    """
    home = _as_home(home)
    obj: dict[str, Any] = {
        "stamp_s": to_json_value(stamp_s, "stamp_s"),
        "vehicle_id": vehicle_id,
        "plan_t0_s": to_json_value(plan_t0_s, "plan_t0_s"),
        "slot_s": to_json_value(slot_s, "slot_s"),
        "status": status,
        "points": _geodetic_path("points", positions_enu, home),
    }
    if forecast_enu is not None:
        obj["forecast"] = _geodetic_path("forecast", forecast_enu, home)
    if objective_j is not None:
        obj["objective_j"] = to_json_value(objective_j, "objective_j")
    if iterations is not None:
        obj["iterations"] = to_json_value(iterations, "iterations")
    _check_ids("plan", obj, ("vehicle_id",))
    # every row of a path is built alike from finite floats: the schema checks the first
    # (checking all 200 rows took most of the daemon's CPU at 5 Hz)
    head = {k: v[:1] if k in ("points", "forecast") else v for k, v in obj.items()}
    return _encode("plan", obj, checked=head)


def decode_plan(payload: bytes) -> dict[str, Any]:
    """The validated plan document (points as a list of {lat_deg, lon_deg, alt_m})."""
    obj = _load("plan", payload)
    _check_ids("plan", obj, ("vehicle_id",))
    return obj


# -- config (queryable answer) ---------------------------------------------------------

def encode_config(config: Mapping[str, Any] | Any) -> bytes:
    """The running config as JSON bytes (non-finite numbers as null); no schema: the
    config file's own loader is its contract."""
    obj = to_json_value(config, "config")
    if not isinstance(obj, dict):
        raise TelemetryError(f"config must be a mapping or dataclass, got {type(config).__name__}")
    return _dump(obj)


# -- commands --------------------------------------------------------------------------

def encode_command(command: str, stamp_s: float | None = None,
                   source: str | None = None) -> bytes:
    obj: dict[str, Any] = {"command": command}
    if stamp_s is not None:
        obj["stamp_s"] = to_json_value(stamp_s, "stamp_s")
    if source is not None:
        obj["source"] = source
    return _encode("command", obj)


def decode_command(payload: bytes) -> CommandMessage:
    obj = _load("command", payload)
    stamp = obj.get("stamp_s")
    return CommandMessage(command=obj["command"],
                          stamp_s=None if stamp is None else float(stamp),
                          source=obj.get("source"))
