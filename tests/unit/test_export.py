"""``shadowwing export``: a flight record written by the daemon's own writer
(``service.daemon.record.FlightRecord``, lines shaped as the control loop writes them),
exported to MCAP and Rerun and read back with each format's own Python reader
(``mcap.reader``, ``rerun.chunk.RrdReader``)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from service.daemon.record import FlightRecord
from service.export import CHANNELS, ExportError, export, metrics

ROOT = Path(__file__).resolve().parents[2]
T0 = 1.8e9
SLOTS = 40


def write_record(directory: Path, torn: bool = False) -> list[dict]:
    """A 40-slot engaged flight: target east at 15 m/s, monitor 120 m south, 40 m up; a
    new plan every 5th slot; one command per slot; a torn last line if asked."""
    rec = FlightRecord(directory)
    rec.write("header", {"config": {"planner": {"slot_s": 0.2, "d_min_m": 100.0,
                                                "d_max_m": 200.0}},
                         "started_unix_s": T0})
    written = []
    for k in range(SLOTS):
        t = T0 + 0.2 * k
        tx = 15.0 * 0.2 * k
        line = {"t_s": t, "state": "planning" if k < 3 else "engaged", "reason": "test",
                "vehicle": {"t_s": t, "x_m": tx, "y_m": -120.0, "z_m": 140.0 + 0.1 * k,
                            "vx_m_s": 15.0, "vy_m_s": 0.0, "vz_m_s": 0.5,
                            "airspeed_m_s": 16.0 + 0.01 * k, "roll_rad": 0.0,
                            "battery_j": 5e5 - 10.0 * k, "mode": "GUIDED"},
                "track": {"stamp_s": t - 0.1, "x_m": tx, "y_m": 0.0, "z_m": 100.0},
                "forecast_m": [[tx + 3.0 * i, 0.0, 100.0] for i in range(0, 20, 10)],
                "commands": [{"type": "attitude", "roll_rad": 0.01 * k, "airspeed_m_s": 16.0}],
                "timings": {"latency_ms": 50.0 + k, "deadline_misses": k // 20}}
        if k >= 3:
            line["plan"] = {"t0_s": t, "status": "converged", "iterations": 3,
                            "solve_ms": 40.0 + k, "first_position_m": [tx + 3, -120.0, 140.0],
                            "first_accel_m_s2": [0.0, 0.0, 0.0]}
            if k % 5 == 0:
                line["plan"]["position_m"] = np.array([[tx + 3.0 * i, -120.0, 140.0]
                                                       for i in range(20)])
        if k == 7:
            line["vehicle"]["airspeed_m_s"] = math.nan  # written as null
        rec.write("slot", line)
        written.append(line)
    rec.write("footer", {"summary": {"slots": SLOTS, "deadline_misses": 1}, "stopped_unix_s": T0})
    rec.close()
    if torn:
        with open(directory / "record.jsonl", "a") as f:
            f.write('{"kind": "slot", "t_s": ')
    return written


def test_mcap_round_trip(tmp_path):
    from mcap.reader import make_reader

    written = write_record(tmp_path / "rec", torn=True)
    out, counts = export(tmp_path / "rec", "mcap", tmp_path / "flight.mcap")
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        schemas = {s.name: json.loads(s.data) for s in summary.schemas.values()}
        topics = {c.topic: c for c in summary.channels.values()}
        messages = [(ch.topic, sch.name, msg.log_time, json.loads(msg.data))
                    for sch, ch, msg in reader.iter_messages(log_time_order=True)]
    assert set(topics) == set(CHANNELS)
    assert all(c.message_encoding == "json" for c in topics.values())
    assert all(s.encoding == "jsonschema" for s in summary.schemas.values())
    by_topic: dict[str, list] = {}
    for topic, schema_name, log_time, doc in messages:
        assert schema_name == CHANNELS[topic]
        by_topic.setdefault(topic, []).append((log_time, doc))
    assert {k: len(v) for k, v in by_topic.items()} == {k: v for k, v in counts.items() if v}
    assert len(by_topic["/slot"]) == SLOTS  # the torn last line is not a slot
    assert len(by_topic["/plan"]) == sum(1 for k in range(3, SLOTS) if k % 5 == 0)
    assert len(by_topic["/header"]) == 1 and len(by_topic["/footer"]) == 1
    # poses: stamp, frame, position and the heading quaternion (east = yaw 0)
    t, pose = by_topic["/monitor/pose"][10]
    assert t == round((T0 + 2.0) * 1e9)
    assert pose["timestamp"]["sec"] * 10**9 + pose["timestamp"]["nsec"] == t
    assert pose["frame_id"] == "enu"
    assert pose["pose"]["position"] == pytest.approx({"x": 30.0, "y": -120.0, "z": 141.0})
    assert pose["pose"]["orientation"]["w"] == pytest.approx(1.0)
    plan_t, plan = by_topic["/plan"][0]
    assert plan_t == round((T0 + 1.0) * 1e9) and len(plan["poses"]) == 20
    assert plan["poses"][19]["position"]["x"] == pytest.approx(15.0 + 57.0)
    # metrics: the 3-D distance is recomputed from the positions, a NaN stays null
    d = [doc["dist3d_m"] for _, doc in by_topic["/metrics"]]
    assert d == pytest.approx([math.hypot(120.0, 40.0 + 0.1 * k) for k in range(SLOTS)])
    assert by_topic["/metrics"][7][1]["airspeed_m_s"] is None
    assert by_topic["/metrics"][8][1]["airspeed_m_s"] == pytest.approx(16.08)
    assert by_topic["/slot"][12][1]["commands"] == written[12]["commands"]
    # every message validates against its channel's schema
    from jsonschema import Draft202012Validator

    for _topic, schema_name, _, doc in messages:
        Draft202012Validator(schemas[schema_name]).validate(doc)


def test_rerun_round_trip(tmp_path):
    import pyarrow as pa
    from rerun.chunk import RrdReader

    write_record(tmp_path / "rec")
    out, counts = export(tmp_path / "rec" / "record.jsonl", "rerun", tmp_path / "flight.rrd")
    store = RrdReader(str(out)).store()
    rows: dict[str, int] = {}
    values: dict[str, list] = {}
    times: dict[str, list] = {}
    for chunk in store.stream():
        path = str(chunk.entity_path)
        batch = chunk.to_record_batch()
        rows[path] = rows.get(path, 0) + chunk.num_rows
        for col, array in zip(batch.schema.names, batch.columns, strict=True):
            if pa.types.is_timestamp(array.type):  # ns since the epoch, as integers
                array = array.cast(pa.int64())
            vals = array.to_pylist()
            if col.startswith(("Scalars:", "Points3D:positions", "LineStrips3D:strips",
                               "TextLog:text")):
                values.setdefault(path, []).extend(vals)
            if col == "flight":
                times.setdefault(path, []).extend(vals)
    for entity, n in counts.items():
        assert rows.get("/" + entity) == n, entity
    assert counts["world/monitor"] == SLOTS and counts["world/plan"] == 7
    dist = [v[0] for v in values["/metrics/dist3d_m"]]
    assert dist == pytest.approx([math.hypot(120.0, 40.0 + 0.1 * k) for k in range(SLOTS)])
    assert counts["metrics/airspeed_m_s"] == SLOTS - 1  # the NaN slot is left out
    flight_t = sorted(times["/metrics/dist3d_m"])
    assert flight_t[0] / 1e9 == pytest.approx(T0, abs=1e-3)
    assert flight_t[-1] - flight_t[0] == pytest.approx(0.2 * (SLOTS - 1) * 1e9, abs=1e4)
    last_path = values["/world/monitor/path"][-1][0]
    assert len(last_path) == SLOTS and last_path[-1] == pytest.approx([117.0, -120.0, 143.9])
    assert values["/log/state"] == [["planning: test"], ["engaged: test"]]
    assert rows["/log/commands"] == SLOTS


def test_metrics_and_errors(tmp_path):
    assert metrics({"t_s": 1.0}) == dict.fromkeys(
        ("dist3d_m", "up_m", "airspeed_m_s", "battery_j", "latency_ms", "deadline_misses",
         "solve_ms"))
    with pytest.raises(ExportError, match="no flight record"):
        export(tmp_path / "missing", "mcap")
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "record.jsonl").write_text('{"kind": "header"}\n')
    with pytest.raises(ExportError, match="no slot lines"):
        export(tmp_path / "empty", "rerun")
    with pytest.raises(ExportError, match="unknown format"):
        export(tmp_path / "empty", "csv")


def test_cli_export(tmp_path):
    write_record(tmp_path / "rec")
    r = subprocess.run([sys.executable, "-m", "service.cli", "export", str(tmp_path / "rec"),
                        "--format", "mcap"], capture_output=True, text=True, timeout=60,
                       cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "rec" / "flight.mcap").stat().st_size > 1000
    assert "messages" in r.stdout
    r = subprocess.run([sys.executable, "-m", "service.cli", "export", str(tmp_path / "nope"),
                        "--format", "rerun"], capture_output=True, text=True, timeout=60,
                       cwd=ROOT)
    assert r.returncode == 2 and "no flight record" in r.stderr
