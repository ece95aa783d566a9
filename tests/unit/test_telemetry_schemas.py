"""wire.telemetry: keys, status / plan / command schemas, NaN handling, plan geodesy."""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field

import numpy as np
import pymap3d
import pytest
from jsonschema import Draft202012Validator

from wire import telemetry as tm
from wire.geodesy import Home, to_geodetic, to_geodetic_array, to_local
from wire.telemetry import TelemetryError

HOME = Home(47.397742, 8.545594, 488.0)


def _status(**over):
    doc = {"stamp_s": 1_797_000_000.25, "vehicle_id": "mon-1", "state": "engaged",
           "target_id": "target-1", "track_age_s": 0.12, "dist3d_m": 14.5,
           "plan_latency_ms": 61.0, "solve_status": "converged", "deadline_misses": 0,
           "battery_J": 3.1e5, "setpoints_sent": 120, "link_ok": True}
    doc.update(over)
    return doc


LIMITS = {"airspeed_min_m_s": 10.0, "airspeed_max_m_s": 22.0, "airspeed_cruise_m_s": 15.0,
          "bank_max_deg": 45.0, "pitch_max_deg": 20.0, "pitch_min_deg": -25.0,
          "loiter_radius_m": 60.0, "params": {"AIRSPEED_MIN": 10.0},
          "sources": {"airspeed_min_m_s": "autopilot AIRSPEED_MIN", "bank_max_deg": "config"}}


def _raises(fn, *args, field_name: str, **kw):
    with pytest.raises(TelemetryError) as info:
        fn(*args, **kw)
    assert f"({field_name})" in str(info.value), str(info.value)
    return str(info.value)


# -- schemas themselves ----------------------------------------------------------------

@pytest.mark.parametrize("kind", ["status", "plan", "command"])
def test_schemas_are_valid_draft_2020_12(kind):
    doc = tm.schema(kind)
    assert doc["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    Draft202012Validator.check_schema(doc)
    assert doc["additionalProperties"] is False


def test_schema_enums_match_the_module_constants():
    props = tm.schema("status")["properties"]
    assert tuple(props["state"]["enum"]) == tm.STATES
    assert tuple(props["solve_status"]["enum"]) == (*tm.SOLVE_STATUSES, None)
    assert tuple(props["tracks_rejected"]["propertyNames"]["enum"]) == tm.REJECT_REASONS
    assert tuple(tm.schema("plan")["properties"]["status"]["enum"]) == tm.SOLVE_STATUSES
    assert tuple(tm.schema("command")["properties"]["command"]["enum"]) == tm.COMMANDS
    required = tm.schema("status")["required"]
    for name in ("stamp_s", "state", "target_id", "track_age_s", "dist3d_m", "plan_latency_ms",
                 "solve_status", "deadline_misses", "battery_J", "setpoints_sent", "link_ok"):
        assert name in required


# -- keys and ids ----------------------------------------------------------------------

def test_keys():
    assert tm.status_key("mon-1") == "shadowwing/mon-1/status"
    assert tm.plan_key("mon-1") == "shadowwing/mon-1/plan"
    assert tm.config_key("mon-1") == "shadowwing/mon-1/config"
    assert tm.cmd_key("mon-1") == "shadowwing/mon-1/cmd"
    assert tm.track_key("target-1") == "shadowwing/tracks/target-1"


@pytest.mark.parametrize("bad", ["", "a/b", "a*", "**", "$*", "a#b", "a?b", "a b", "a\tb",
                                 "ab\n", "x" * 65, None, 7])
def test_bad_ids_are_refused(bad):
    with pytest.raises(TelemetryError):
        tm.validate_id(bad)
    if isinstance(bad, str):
        with pytest.raises(TelemetryError):
            tm.status_key(bad)


@pytest.mark.parametrize("good", ["mon-1", "M", "uav_7.b", "x" * 64, "ÆØ"])
def test_good_ids(good):
    assert tm.validate_id(good) == good


# -- status ----------------------------------------------------------------------------

def test_status_round_trip_with_optional_fields():
    doc = _status(flavor="ardupilot", mode="GUIDED", strategy="attitude", tracks_received=50,
                  tracks_rejected={"speed": 1, "too_old": 0}, limits=LIMITS,
                  message="tailing", engaged_s=12.5, reserve_breach_projected=False,
                  x_debug={"anything": [1, 2]})
    payload = tm.encode_status(doc)
    assert isinstance(payload, bytes)
    assert tm.decode_status(payload) == doc
    assert Draft202012Validator(tm.schema("status")).is_valid(json.loads(payload))


def test_status_from_a_dataclass_and_numpy_values():
    @dataclass
    class Status:
        stamp_s: float
        vehicle_id: str
        state: str
        target_id: str
        track_age_s: float | None
        dist3d_m: float | None
        plan_latency_ms: float | None
        solve_status: str | None
        deadline_misses: int
        battery_J: float | None
        setpoints_sent: int
        link_ok: bool
        mode: str | None = None  # optional and None: left out
        tracks_rejected: dict = field(default_factory=dict)

    s = Status(np.float64(1.8e9), "mon-1", "idle", "target-1", None, None, None, None,
               np.int64(0), np.float32(100.0), 0, np.bool_(False))
    doc = tm.decode_status(tm.encode_status(s))
    assert doc["state"] == "idle" and doc["track_age_s"] is None and "mode" not in doc
    assert doc["battery_J"] == 100.0 and doc["link_ok"] is False and doc["deadline_misses"] == 0


def test_status_non_finite_numbers_become_null():
    payload = tm.encode_status(_status(track_age_s=math.nan, dist3d_m=math.inf,
                                       battery_J=-math.inf, plan_latency_ms=np.float64("nan")))
    text = payload.decode()
    assert "NaN" not in text and "Infinity" not in text
    doc = json.loads(text)
    assert doc["track_age_s"] is None and doc["dist3d_m"] is None
    assert doc["battery_J"] is None and doc["plan_latency_ms"] is None
    # Where null is not allowed, the NaN is an error naming the field, never sent.
    msg = _raises(tm.encode_status, _status(stamp_s=math.nan), field_name="stamp_s")
    assert "non-finite" in msg
    # An optional field that is NaN becomes null and is left out like any None.
    assert "engaged_s" not in json.loads(tm.encode_status(_status(engaged_s=math.nan)))
    limits = dict(LIMITS, bank_max_deg=math.nan)
    _raises(tm.encode_status, _status(limits=limits), field_name="limits/bank_max_deg")


@pytest.mark.parametrize("over, field_name", [
    ({"state": "flying"}, "state"),
    ({"solve_status": "optimal"}, "solve_status"),
    ({"deadline_misses": 1.5}, "deadline_misses"),
    ({"deadline_misses": -1}, "deadline_misses"),
    ({"setpoints_sent": "3"}, "setpoints_sent"),
    ({"link_ok": 1}, "link_ok"),
    ({"vehicle_id": "a/b"}, "vehicle_id"),
    ({"target_id": "t\n"}, "target_id"),
    ({"tracks_rejected": {"bogus": 1}}, "tracks_rejected"),
    ({"tracks_rejected": {"speed": -1}}, "tracks_rejected/speed"),
    ({"limits": {k: v for k, v in LIMITS.items() if k != "sources"}}, "limits/sources"),
    ({"limits": dict(LIMITS, bank_max_deg=120.0)}, "limits/bank_max_deg"),
    ({"limits": dict(LIMITS, yaw_max=1.0)}, "limits/yaw_max"),
    ({"flavor": "inav"}, "flavor"),
    ({"dist3d_m": -1.0}, "dist3d_m"),
    ({"speling": 1}, "speling"),
])
def test_status_rejects_bad_fields_by_name(over, field_name):
    _raises(tm.encode_status, _status(**over), field_name=field_name)
    payload = json.dumps(_status(**over)).encode()
    _raises(tm.decode_status, payload, field_name=field_name)


@pytest.mark.parametrize("missing", ["stamp_s", "vehicle_id", "state", "target_id",
                                     "track_age_s", "battery_J", "link_ok"])
def test_status_missing_required_field_is_named(missing):
    doc = _status()
    del doc[missing]
    _raises(tm.encode_status, doc, field_name=missing)


def test_status_decoder_refuses_non_json_numbers_and_junk():
    base = json.dumps(_status())
    _raises(tm.decode_status, base.replace("0.12", "NaN").encode(), field_name="payload")
    _raises(tm.decode_status, base.replace("0.12", "1e400").encode(), field_name="track_age_s")
    for junk in (b"", b"{", b"[1,2]", b"\xff\xfe", b"x" * 20000):
        with pytest.raises(TelemetryError):
            tm.decode_status(junk)
    with pytest.raises(TelemetryError):
        tm.decode_status("not bytes")  # type: ignore[arg-type]


# -- plan ------------------------------------------------------------------------------

def _enu_path(n=40):
    t = np.arange(n) * 0.2
    return np.column_stack([300 * np.cos(t / 5), 250 * np.sin(t / 5), 100 + 3 * t])


def test_plan_geodetic_round_trip():
    enu = _enu_path()
    forecast = enu + np.array([10.0, -5.0, 2.0])
    stamp = time.time()
    payload = tm.encode_plan("mon-1", stamp, stamp - 0.05, 0.2, "converged", enu, HOME,
                             forecast_enu=forecast, objective_j=1234.5, iterations=4)
    doc = tm.decode_plan(payload)
    assert Draft202012Validator(tm.schema("plan")).is_valid(json.loads(payload))
    assert doc["slot_s"] == 0.2 and doc["status"] == "converged" and doc["iterations"] == 4
    assert doc["plan_t0_s"] == stamp - 0.05
    assert len(doc["points"]) == len(enu) and len(doc["forecast"]) == len(enu)
    # Geodetic values against an independent pymap3d conversion: the point lies at the
    # plan's east/north (its foot at home's altitude, on home's tangent plane), at the
    # plan's height above home.
    for row, point in zip(enu, doc["points"], strict=True):
        e, n, _ = pymap3d.geodetic2enu(point["lat_deg"], point["lon_deg"], HOME.alt_m,
                                       *HOME.as_tuple())
        assert abs(e - row[0]) < 1e-3 and abs(n - row[1]) < 1e-3
        assert abs(point["alt_m"] - (HOME.alt_m + row[2])) < 1e-3
    # And back into the local frame: millimetres.
    back = np.array([to_local(HOME, p["lat_deg"], p["lon_deg"], p["alt_m"])
                     for p in doc["forecast"]])
    np.testing.assert_allclose(back, forecast, atol=5e-3)
    # Home given as a tuple is the same thing.
    again = tm.encode_plan("mon-1", stamp, stamp - 0.05, 0.2, "converged", enu,
                           HOME.as_tuple(), forecast_enu=forecast, objective_j=1234.5,
                           iterations=4)
    assert again == payload


def test_geodetic_array_rows_are_the_scalar_conversion_and_invert_to_local():
    rng = np.random.default_rng(3)
    enu = np.column_stack([rng.uniform(-20e3, 20e3, 50), rng.uniform(-20e3, 20e3, 50),
                           rng.uniform(-50.0, 3000.0, 50)])
    geo = to_geodetic_array(HOME, enu)
    assert geo.shape == (50, 3)
    for row, g in zip(enu, geo, strict=True):
        assert tuple(g) == to_geodetic(HOME, *row)
        np.testing.assert_allclose(to_local(HOME, *g), row, atol=1e-6)


def test_plan_errors_and_nan():
    enu = _enu_path(5)
    now = time.time()
    doc = json.loads(tm.encode_plan("mon-1", now, now, 0.2, "max_iter", enu, HOME,
                                    objective_j=math.nan))
    assert doc["objective_j"] is None and "forecast" not in doc
    bad = enu.copy()
    bad[3, 1] = math.nan
    _raises(tm.encode_plan, "mon-1", now, now, 0.2, "converged", bad, HOME,
            field_name="points/3")
    _raises(tm.encode_plan, "mon-1", now, now, 0.2, "converged", enu, HOME,
            forecast_enu=np.zeros((2, 2)), field_name="forecast")
    _raises(tm.encode_plan, "mon-1", now, now, 0.2, "converged", np.zeros((0, 3)), HOME,
            field_name="points")
    _raises(tm.encode_plan, "mon-1", now, now, 0.2, "solved", enu, HOME, field_name="status")
    _raises(tm.encode_plan, "mon-1", now, now, 0.0, "converged", enu, HOME, field_name="slot_s")
    _raises(tm.encode_plan, "mon-1", now, math.inf, 0.2, "converged", enu, HOME,
            field_name="plan_t0_s")
    _raises(tm.encode_plan, "mon 1", now, now, 0.2, "converged", enu, HOME,
            field_name="vehicle_id")
    _raises(tm.encode_plan, "mon-1", now, now, 0.2, "converged", enu, HOME, iterations=-1,
            field_name="iterations")
    good = json.loads(tm.encode_plan("mon-1", now, now, 0.2, "converged", enu, HOME))
    good["points"][2]["lat_deg"] = 91.0
    _raises(tm.decode_plan, json.dumps(good).encode(), field_name="points/2/lat_deg")
    del good["points"][1]["alt_m"]
    _raises(tm.decode_plan, json.dumps(good).encode(), field_name="points/1/alt_m")


# -- commands and config ---------------------------------------------------------------

def test_commands():
    msg = tm.decode_command(tm.encode_command("engage", stamp_s=1.8e9, source="gcs"))
    assert msg == tm.CommandMessage("engage", 1.8e9, "gcs")
    assert tm.decode_command(b'{"command":"disengage"}') == tm.CommandMessage("disengage")
    assert tm.decode_command(b'{"command":"engage","x_note":"hi"}').command == "engage"
    _raises(tm.decode_command, b'{"command":"land"}', field_name="command")
    _raises(tm.decode_command, b'{}', field_name="command")
    _raises(tm.decode_command, b'{"command":"engage","force":true}', field_name="force")
    _raises(tm.decode_command, b'{"command":"engage","stamp_s":NaN}', field_name="payload")
    _raises(tm.encode_command, "engage", stamp_s=math.nan, field_name="stamp_s")
    with pytest.raises(TelemetryError):
        tm.decode_command(b"engage")


def test_config_encoding():
    @dataclass(frozen=True)
    class Section:
        rate_hz: float = 5.0
        margin_m: float = math.nan

    payload = tm.encode_config({"vehicle": {"id": "mon-1"}, "loop": Section(), "home": (1, 2, 3)})
    assert json.loads(payload) == {"vehicle": {"id": "mon-1"},
                                   "loop": {"rate_hz": 5.0, "margin_m": None},
                                   "home": [1, 2, 3]}
    with pytest.raises(TelemetryError, match="config/path"):
        tm.encode_config({"path": object()})
