"""The track wire format: JSON payloads on ``shadowwing/tracks/<target_id>``.

Pure encode / decode against wire/schemas/track.schema.json; a malformed payload raises
``TrackError`` (what is rejected, and the versioning: docs/formats.md)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from typing import Any

from jsonschema import Draft202012Validator
from jsonschema.exceptions import best_match

TRACK_KEY_PREFIX = "shadowwing/tracks"
MAX_PAYLOAD_BYTES = 4096
SCHEMA_RESOURCE = ("wire", "schemas/track.schema.json")
TRACK_SCHEMA_VERSION = 1

_NUMBER_FIELDS = ("stamp_s", "lat_deg", "lon_deg", "alt_m",
                  "vn_m_s", "ve_m_s", "vd_m_s", "pos_sigma_m")


class TrackError(ValueError):
    """A track payload (or the values to encode) is malformed; the message says how."""


class TrackSchemaError(TrackError):
    """The payload is a JSON object but violates the schema (or has a non-finite number)."""


@dataclass(frozen=True)
class Track:
    """One decoded track. Velocity is NED and either fully present or None."""

    target_id: str
    stamp_s: float  # Unix seconds of the fix
    lat_deg: float
    lon_deg: float
    alt_m: float  # AMSL
    vn_m_s: float | None = None
    ve_m_s: float | None = None
    vd_m_s: float | None = None
    pos_sigma_m: float | None = None

    @property
    def has_velocity(self) -> bool:
        return self.vn_m_s is not None

    @property
    def key(self) -> str:
        return track_key(self.target_id)

    def to_bytes(self) -> bytes:
        return encode_track(self.target_id, self.stamp_s, self.lat_deg, self.lon_deg,
                            self.alt_m, vn_m_s=self.vn_m_s, ve_m_s=self.ve_m_s,
                            vd_m_s=self.vd_m_s, pos_sigma_m=self.pos_sigma_m)


def track_key(target_id: str) -> str:
    """The Zenoh key a target's tracks are published on."""
    return f"{TRACK_KEY_PREFIX}/{target_id}"


@lru_cache(maxsize=1)
def track_schema() -> dict[str, Any]:
    """The JSON Schema of the payload (parsed once)."""
    package, name = SCHEMA_RESOURCE
    text = resources.files(package).joinpath(name).read_text(encoding="utf-8")
    return json.loads(text)


@lru_cache(maxsize=1)
def _validator() -> Draft202012Validator:
    schema = track_schema()
    Draft202012Validator.check_schema(schema)
    return Draft202012Validator(schema)


def _reject_constant(name: str) -> float:
    raise TrackError(f"{name} is not valid JSON (numbers must be finite)")


def _validate(obj: Any) -> None:
    validator = _validator()
    if validator.is_valid(obj):
        return
    error = best_match(validator.iter_errors(obj))
    where = "/".join(str(p) for p in error.absolute_path) or "payload"
    if error.validator == "additionalProperties" and isinstance(obj, dict):
        known = track_schema()["properties"]
        unknown = sorted(k for k in obj if k not in known and not k.startswith("x_"))
        raise TrackSchemaError(f"invalid track ({where}): unknown field(s) {', '.join(unknown)} "
                               f"(allowed: {', '.join(known)}; extensions must start with 'x_')")
    raise TrackSchemaError(f"invalid track ({where}): {error.message}")


def _check_finite(obj: dict[str, Any]) -> None:
    for name in _NUMBER_FIELDS:
        value = obj.get(name)
        if isinstance(value, float) and not math.isfinite(value):
            raise TrackSchemaError(f"invalid track ({name}): {value!r} is not a finite number")


def _float(value: Any) -> float | None:
    return None if value is None else float(value)


def decode_track(payload: bytes) -> Track:
    """Parse and validate one payload; raises ``TrackError`` for anything malformed."""
    if not isinstance(payload, bytes | bytearray | memoryview):
        raise TrackError(f"track payload must be bytes, got {type(payload).__name__}")
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise TrackError(f"track payload of {len(payload)} bytes exceeds {MAX_PAYLOAD_BYTES}")
    try:
        text = bytes(payload).decode("utf-8")
        obj = json.loads(text, parse_constant=_reject_constant)
    except TrackError:
        raise
    except UnicodeDecodeError as exc:
        raise TrackError(f"track payload is not UTF-8: {exc.reason} at byte {exc.start}") from exc
    except (ValueError, RecursionError) as exc:  # JSONDecodeError is a ValueError
        raise TrackError(f"track payload is not valid JSON: {exc}") from exc
    if not isinstance(obj, dict):
        raise TrackError(f"track payload must be a JSON object, got {type(obj).__name__}")
    _check_finite(obj)
    version = obj.get("schema_version", 1)
    if version != TRACK_SCHEMA_VERSION or isinstance(version, bool | float):
        raise TrackSchemaError(f"invalid track (schema_version): version {version!r} is not "
                               f"supported (this decoder reads {TRACK_SCHEMA_VERSION})")
    _validate(obj)
    if "\n" in obj["target_id"]:  # Python's re lets "$" match before a final newline
        raise TrackSchemaError("invalid track (target_id): must not contain a newline")
    return Track(
        target_id=obj["target_id"],
        stamp_s=float(obj["stamp_s"]),
        lat_deg=float(obj["lat_deg"]),
        lon_deg=float(obj["lon_deg"]),
        alt_m=float(obj["alt_m"]),
        vn_m_s=_float(obj.get("vn_m_s")),
        ve_m_s=_float(obj.get("ve_m_s")),
        vd_m_s=_float(obj.get("vd_m_s")),
        pos_sigma_m=_float(obj.get("pos_sigma_m")),
    )


def encode_track(target_id: str, stamp_s: float, lat_deg: float, lon_deg: float, alt_m: float,
                 *, vn_m_s: float | None = None, ve_m_s: float | None = None,
                 vd_m_s: float | None = None, pos_sigma_m: float | None = None) -> bytes:
    """Compact UTF-8 JSON for one track; raises ``TrackError`` if it would not validate."""
    obj: dict[str, Any] = {"schema_version": TRACK_SCHEMA_VERSION, "target_id": target_id}
    values = {"stamp_s": stamp_s, "lat_deg": lat_deg, "lon_deg": lon_deg, "alt_m": alt_m,
              "vn_m_s": vn_m_s, "ve_m_s": ve_m_s, "vd_m_s": vd_m_s, "pos_sigma_m": pos_sigma_m}
    for name, value in values.items():
        if value is None:
            continue
        if isinstance(value, bool):
            raise TrackError(f"invalid track ({name}): expected a number, got {value!r}")
        try:
            number = float(value)
        except (TypeError, ValueError) as exc:
            raise TrackError(f"invalid track ({name}): expected a number, got {value!r}") from exc
        if not math.isfinite(number):
            raise TrackError(f"invalid track ({name}): {number!r} is not a finite number")
        obj[name] = number
    _validate(obj)
    if "\n" in target_id:
        raise TrackError("invalid track (target_id): must not contain a newline")
    payload = json.dumps(obj, separators=(",", ":"), allow_nan=False).encode("utf-8")
    if len(payload) > MAX_PAYLOAD_BYTES:  # cannot happen with the schema's fields
        raise TrackError("encoded track exceeds MAX_PAYLOAD_BYTES")
    return payload
