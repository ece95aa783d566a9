"""``shadowwing export RECORD --format rerun|mcap``: a flight record for robotics
viewers, in the planner's frame (entities and channels: docs/dashboard.md)."""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from service.daemon.record import RECORD_NAME, read_record

FRAME = "enu"
METRICS = ("dist3d_m", "up_m", "airspeed_m_s", "battery_j", "latency_ms", "deadline_misses",
           "solve_ms")


class ExportError(ValueError):
    """The record cannot be exported (missing, empty, or the writer is not installed)."""


# -- reading the record ------------------------------------------------------------------

def load(path: str | Path) -> tuple[dict, list[dict], dict | None]:
    """(header, slot lines, footer) of a record file or directory."""
    p = Path(path)
    if p.is_dir():
        p = p / RECORD_NAME
    if not p.is_file():
        raise ExportError(f"no flight record at {p}")
    lines = read_record(p)
    header = next((ln for ln in lines if ln.get("kind") == "header"), {})
    footer = next((ln for ln in lines if ln.get("kind") == "footer"), None)
    slots = [ln for ln in lines if ln.get("kind") == "slot" and _num(ln.get("t_s")) is not None]
    if not slots:
        raise ExportError(f"{p}: no slot lines (is this a flight record?)")
    return header, slots, footer


def _num(x: Any) -> float | None:
    if isinstance(x, bool) or not isinstance(x, int | float):
        return None
    return float(x) if math.isfinite(x) else None


def _xyz(d: dict | None) -> list[float] | None:
    if not isinstance(d, dict):
        return None
    v = [_num(d.get(k)) for k in ("x_m", "y_m", "z_m")]
    return None if any(c is None for c in v) else v


def _path(rows: Any) -> list[list[float]]:
    out = []
    for row in rows or []:
        if isinstance(row, list | tuple) and len(row) == 3:
            v = [_num(c) for c in row]
            if all(c is not None for c in v):
                out.append(v)
    return out


def metrics(slot: dict) -> dict[str, float | None]:
    """The numbers of one slot line that are worth a plot (None where unknown)."""
    m = _xyz(slot.get("vehicle"))
    t = _xyz(slot.get("track"))
    v = slot.get("vehicle") or {}
    timings = slot.get("timings") or {}
    plan = slot.get("plan") or {}
    return {"dist3d_m": math.dist(m, t) if m and t else None,
            "up_m": m[2] if m else None,
            "airspeed_m_s": _num(v.get("airspeed_m_s")),
            "battery_j": _num(v.get("battery_j")),
            "latency_ms": _num(timings.get("latency_ms")),
            "deadline_misses": _num(timings.get("deadline_misses")),
            "solve_ms": _num(plan.get("solve_ms"))}


def _yaw_quat(slot: dict) -> dict[str, float]:
    v = slot.get("vehicle") or {}
    vx, vy = _num(v.get("vx_m_s")), _num(v.get("vy_m_s"))
    yaw = math.atan2(vy, vx) if vx is not None and vy is not None and (vx or vy) else 0.0
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}


def _stamp(t_s: float) -> dict[str, int]:
    ns = int(round(t_s * 1e9))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


# -- MCAP --------------------------------------------------------------------------------

_VEC3 = {"type": "object", "required": ["x", "y", "z"],
         "properties": {k: {"type": "number"} for k in ("x", "y", "z")}}
_QUAT = {"type": "object", "required": ["x", "y", "z", "w"],
         "properties": {k: {"type": "number"} for k in ("x", "y", "z", "w")}}
_TIME = {"type": "object", "required": ["sec", "nsec"],
         "properties": {"sec": {"type": "integer", "minimum": 0},
                        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}
_POSE = {"type": "object", "required": ["position", "orientation"],
         "properties": {"position": _VEC3, "orientation": _QUAT}}
SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.PoseInFrame": {
        "title": "foxglove.PoseInFrame", "type": "object",
        "description": "A position and orientation in a named frame (metres, ENU here).",
        "required": ["timestamp", "frame_id", "pose"],
        "properties": {"timestamp": _TIME, "frame_id": {"type": "string"}, "pose": _POSE}},
    "foxglove.PosesInFrame": {
        "title": "foxglove.PosesInFrame", "type": "object",
        "description": "A list of poses in a named frame: the plan, point k at t0 + k slot.",
        "required": ["timestamp", "frame_id", "poses"],
        "properties": {"timestamp": _TIME, "frame_id": {"type": "string"},
                       "poses": {"type": "array", "items": _POSE}}},
    "shadowwing.Metrics": {
        "title": "shadowwing.Metrics", "type": "object",
        "description": "Per-slot numbers from the flight record; null where unknown.",
        "required": ["t_s", "state", *METRICS],
        "properties": {"t_s": {"type": "number"}, "state": {"type": "string"},
                       **{k: {"type": ["number", "null"]} for k in METRICS}}},
    "shadowwing.RecordLine": {
        "title": "shadowwing.RecordLine", "type": "object",
        "description": "One line of the daemon's flight record, as written "
                       "(service/daemon/record.py).",
        "required": ["kind"], "properties": {"kind": {"type": "string"}}},
}
CHANNELS = {"/monitor/pose": "foxglove.PoseInFrame", "/target/pose": "foxglove.PoseInFrame",
            "/plan": "foxglove.PosesInFrame", "/metrics": "shadowwing.Metrics",
            "/slot": "shadowwing.RecordLine", "/header": "shadowwing.RecordLine",
            "/footer": "shadowwing.RecordLine"}


def _pose(p: list[float], q: dict[str, float] | None = None) -> dict[str, Any]:
    return {"position": {"x": p[0], "y": p[1], "z": p[2]},
            "orientation": q or {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def mcap_messages(header: dict, slots: list[dict],
                  footer: dict | None) -> Iterable[tuple[str, float, dict]]:
    """(topic, t_s, message) in time order."""
    t0 = float(slots[0]["t_s"])
    if header:
        yield "/header", t0, header
    for slot in slots:
        t = float(slot["t_s"])
        stamp = _stamp(t)
        m = _xyz(slot.get("vehicle"))
        if m:
            yield "/monitor/pose", t, {"timestamp": stamp, "frame_id": FRAME,
                                       "pose": _pose(m, _yaw_quat(slot))}
        tr = _xyz(slot.get("track"))
        if tr:
            yield "/target/pose", t, {"timestamp": stamp, "frame_id": FRAME, "pose": _pose(tr)}
        plan = _path((slot.get("plan") or {}).get("position_m"))
        if plan:
            yield "/plan", t, {"timestamp": stamp, "frame_id": FRAME,
                               "poses": [_pose(p) for p in plan]}
        yield "/metrics", t, {"t_s": t, "state": str(slot.get("state")), **metrics(slot)}
        yield "/slot", t, slot
    if footer:
        yield "/footer", float(slots[-1]["t_s"]), footer


def write_mcap(header: dict, slots: list[dict], footer: dict | None, out: Path) -> dict:
    try:
        from mcap.writer import Writer
    except ImportError:
        raise ExportError("MCAP export needs the mcap package: "
                          "pip install 'shadowwing[viz]'") from None
    counts: dict[str, int] = dict.fromkeys(CHANNELS, 0)
    with open(out, "wb") as f:
        writer = Writer(f)
        writer.start(profile="", library="shadowwing export")
        schema_ids = {name: writer.register_schema(name=name, encoding="jsonschema",
                                                   data=json.dumps(doc).encode())
                      for name, doc in SCHEMAS.items()}
        channel_ids = {topic: writer.register_channel(topic=topic, message_encoding="json",
                                                      schema_id=schema_ids[schema])
                       for topic, schema in CHANNELS.items()}
        for topic, t, msg in mcap_messages(header, slots, footer):
            ns = int(round(t * 1e9))
            writer.add_message(channel_id=channel_ids[topic], log_time=ns, publish_time=ns,
                               sequence=counts[topic],
                               data=json.dumps(msg, allow_nan=False,
                                               separators=(",", ":")).encode())
            counts[topic] += 1
        writer.finish()
    return counts


# -- Rerun -------------------------------------------------------------------------------

def write_rerun(header: dict, slots: list[dict], footer: dict | None, out: Path) -> dict:
    try:
        import rerun as rr
    except ImportError:
        raise ExportError("Rerun export needs rerun-sdk: pip install 'shadowwing[viz]'") \
            from None
    counts: dict[str, int] = {}

    def log(rec: Any, entity: str, value: Any) -> None:
        rec.log(entity, value)
        counts[entity] = counts.get(entity, 0) + 1

    rec = rr.RecordingStream("shadowwing")
    rec.save(str(out))
    try:
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        if header:
            rec.log("record/header", rr.TextDocument(json.dumps(header, indent=1)), static=True)
        flown_m: list[list[float]] = []
        flown_t: list[list[float]] = []
        state = None
        for slot in slots:
            rec.set_time("flight", timestamp=float(slot["t_s"]))
            m, tr = _xyz(slot.get("vehicle")), _xyz(slot.get("track"))
            if m:
                flown_m.append(m)
                log(rec, "world/monitor", rr.Points3D([m], radii=3.0, colors=[[37, 99, 235]]))
                log(rec, "world/monitor/path", rr.LineStrips3D([flown_m],
                                                               colors=[[37, 99, 235]]))
            if tr:
                flown_t.append(tr)
                log(rec, "world/target", rr.Points3D([tr], radii=3.0, colors=[[220, 38, 38]]))
                log(rec, "world/target/path", rr.LineStrips3D([flown_t],
                                                              colors=[[220, 38, 38]]))
            plan = _path((slot.get("plan") or {}).get("position_m"))
            if plan:
                log(rec, "world/plan", rr.LineStrips3D([plan], colors=[[99, 102, 241]]))
            forecast = _path(slot.get("forecast_m"))
            if forecast:
                log(rec, "world/forecast", rr.Points3D(forecast, radii=1.5,
                                                       colors=[[156, 163, 175]]))
            for name, value in metrics(slot).items():
                if value is not None:
                    log(rec, f"metrics/{name}", rr.Scalars(value))
            if slot.get("state") != state:
                state = slot.get("state")
                log(rec, "log/state", rr.TextLog(f"{state}: {slot.get('reason') or ''}"))
            for cmd in slot.get("commands") or []:
                log(rec, "log/commands", rr.TextLog(json.dumps(cmd)))
        if footer:
            rec.log("record/footer", rr.TextDocument(json.dumps(footer, indent=1)), static=True)
        rec.flush()
    finally:
        rec.disconnect()
    return counts


# -- entry -------------------------------------------------------------------------------

def export(record: str | Path, fmt: str, out: str | Path | None = None) -> tuple[Path, dict]:
    """Write ``record`` as ``fmt`` ('rerun' or 'mcap'); returns (file, messages per topic)."""
    if fmt not in ("rerun", "mcap"):
        raise ExportError(f"unknown format {fmt!r} (rerun or mcap)")
    header, slots, footer = load(record)
    src = Path(record)
    default = (src if src.is_dir() else src.parent) / ("flight.rrd" if fmt == "rerun"
                                                       else "flight.mcap")
    target = Path(out) if out else default
    target.parent.mkdir(parents=True, exist_ok=True)
    writer = write_rerun if fmt == "rerun" else write_mcap
    return target, writer(header, slots, footer, target)


def main(args: Any) -> int:
    try:
        target, counts = export(args.record, args.format, args.out)
    except (ExportError, OSError) as exc:
        print(f"shadowwing export: {exc}", file=sys.stderr)
        return 2
    total = sum(counts.values())
    print(f"shadowwing export: {total} messages ({len(counts)} topics) -> {target}")
    return 0
