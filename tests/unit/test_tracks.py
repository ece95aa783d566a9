"""wire.tracks: the track wire format and its schema."""

from __future__ import annotations

import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from jsonschema import Draft202012Validator

from wire.tracks import (
    MAX_PAYLOAD_BYTES,
    Track,
    TrackError,
    decode_track,
    encode_track,
    track_key,
    track_schema,
)

GOOD = {"target_id": "target-1", "stamp_s": 1.7e9, "lat_deg": 47.397742, "lon_deg": 8.545594,
        "alt_m": 588.0, "vn_m_s": 0.5, "ve_m_s": 9.0, "vd_m_s": -0.1, "pos_sigma_m": 0.7}


def _payload(**changes) -> bytes:
    obj = dict(GOOD)
    for key, value in changes.items():
        if value is ...:
            obj.pop(key)
        else:
            obj[key] = value
    return json.dumps(obj).encode()


def test_schema_is_valid_draft_2020_12():
    schema = track_schema()
    Draft202012Validator.check_schema(schema)
    assert schema["$schema"].endswith("2020-12/schema")
    assert schema["additionalProperties"] is False


def test_round_trip_full_and_minimal():
    payload = encode_track(**{k: GOOD[k] for k in ("target_id", "stamp_s", "lat_deg",
                                                   "lon_deg", "alt_m")},
                           vn_m_s=0.5, ve_m_s=9.0, vd_m_s=-0.1, pos_sigma_m=0.7)
    track = decode_track(payload)
    assert track == Track(**GOOD)
    assert track.has_velocity and track.key == "shadowwing/tracks/target-1"
    assert decode_track(track.to_bytes()) == track
    Draft202012Validator(track_schema()).validate(json.loads(payload))

    minimal = decode_track(encode_track("t2", 12.5, -33.9, 151.2, -10))
    assert minimal == Track("t2", 12.5, -33.9, 151.2, -10.0)
    assert not minimal.has_velocity and minimal.pos_sigma_m is None
    assert track_key("t2") == "shadowwing/tracks/t2"


def test_extension_fields_are_ignored():
    track = decode_track(_payload(x_source="sim", x_seq=12))
    assert track == Track(**GOOD)


@pytest.mark.parametrize("payload, fragment", [
    (b"", "not valid JSON"),
    (b"{not json", "not valid JSON"),
    (b"\xff\xfe{}", "not UTF-8"),
    (b"[1, 2]", "JSON object"),
    (b'"text"', "JSON object"),
    (b"[" * 3000, "not valid JSON"),
    (b"x" * (MAX_PAYLOAD_BYTES + 1), "exceeds"),
    (_payload(alt_m=...), "'alt_m' is a required property"),
    (_payload(target_id=...), "'target_id' is a required property"),
    (_payload(stamp_s="now"), "stamp_s"),
    (_payload(lat_deg=True), "lat_deg"),
    (_payload(lon_deg=None), "lon_deg"),
    (_payload(target_id=7), "target_id"),
    (_payload(target_id=""), "target_id"),
    (_payload(target_id="a/b"), "target_id"),
    (_payload(target_id="a\n"), "newline"),
    (_payload(lat_deg=90.0001), "lat_deg"),
    (_payload(lat_deg=-91), "lat_deg"),
    (_payload(lon_deg=180.5), "lon_deg"),
    (_payload(pos_sigma_m=-0.1), "pos_sigma_m"),
    (_payload(stamp_s=-1.0), "stamp_s"),
    (_payload(vd_m_s=...), "dependency"),
    (_payload(lat=47.0), "unknown field(s) lat"),
    (_payload(stamp_s=float("nan")), "NaN"),
    (_payload(alt_m=float("inf")), "Infinity"),
    (_payload(ve_m_s=float("-inf")), "Infinity"),
    (_payload(lat_deg=...).replace(b"}", b', "lat_deg": 1e400}'), "not a finite number"),
])
def test_malformed_payloads_raise_track_error(payload, fragment):
    with pytest.raises(TrackError) as info:
        decode_track(payload)
    assert fragment in str(info.value)


def test_encode_rejects_bad_values():
    for kwargs in ({"lat_deg": float("nan")}, {"lon_deg": 200.0}, {"alt_m": "high"},
                   {"stamp_s": True}, {"target_id": "bad id"}):
        args = {k: GOOD[k] for k in ("target_id", "stamp_s", "lat_deg", "lon_deg", "alt_m")}
        args.update(kwargs)
        with pytest.raises(TrackError):
            encode_track(**args)
    with pytest.raises(TrackError, match="dependency"):
        encode_track("t", 1.0, 0.0, 0.0, 0.0, vn_m_s=1.0)
    with pytest.raises(TrackError):
        decode_track("not bytes")  # type: ignore[arg-type]


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=300))
def test_random_bytes_only_ever_raise_track_error(data):
    try:
        track = decode_track(data)
    except TrackError:
        return
    assert isinstance(track, Track)


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner,
                                                                  max_size=3),
    max_leaves=8)


@settings(max_examples=400, deadline=None)
@given(st.dictionaries(st.sampled_from(sorted(GOOD) + ["x_extra", "other"]), json_values,
                       max_size=10),
       st.booleans())
def test_random_json_objects_only_ever_raise_track_error(obj, fill):
    if fill:
        obj = {**GOOD, **obj}
    payload = json.dumps(obj).encode()  # may contain NaN/Infinity: must be rejected too
    try:
        track = decode_track(payload)
    except TrackError:
        return
    assert -90 <= track.lat_deg <= 90 and -180 <= track.lon_deg <= 180
    assert isinstance(track.target_id, str)
