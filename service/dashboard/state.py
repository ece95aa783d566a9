"""What the dashboard knows about the flights on the bus, built from Zenoh samples.

Pure: decodes with the wire decoders, counts rejects, derives what the schemas do not
carry (docs/dashboard.md)."""

from __future__ import annotations

import json
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from wire.geodesy import GeodesyError, Home, to_local
from wire.telemetry import KEY_ROOT, TelemetryError, decode_plan, decode_status
from wire.tracks import TRACK_KEY_PREFIX, TrackError, decode_track

REJECT_KINDS = ("status", "plan", "track", "config", "key")


@dataclass(frozen=True)
class DashboardSettings:
    """How long the dashboard remembers and when it calls data stale."""

    stale_after_s: float = 2.0  # status is 5 Hz: 10 periods without one is stale
    track_stale_after_s: float = 3.0
    history_s: float = 180.0  # seconds of time plots kept
    max_points: int = 900  # per series sent to the page (downsampled beyond)

    def __post_init__(self) -> None:
        for name in ("stale_after_s", "track_stale_after_s", "history_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        if self.max_points < 10:
            raise ValueError(f"max_points must be >= 10, got {self.max_points}")


def _decoded(kind: str, decode, payload: bytes, vid: str) -> dict:
    """A status or plan document decoded and checked against its key's vehicle id."""
    try:
        doc = decode(payload)
    except TelemetryError as exc:
        raise _Reject(kind, str(exc)) from None
    if doc["vehicle_id"] != vid:
        raise _Reject(kind, f"vehicle_id {doc['vehicle_id']!r} does not match the key "
                            f"segment {vid!r}")
    return doc


def _finite(x: Any) -> float | None:
    if isinstance(x, bool) or not isinstance(x, int | float):
        return None
    return float(x) if math.isfinite(x) else None


def _r(x: float | None, nd: int = 2) -> float | None:
    return None if x is None else round(x, nd)


class _Vehicle:
    def __init__(self, vehicle_id: str, history_s: float) -> None:
        self.id = vehicle_id
        self.status: dict[str, Any] | None = None
        self.status_rx_s: float | None = None
        self.status_count = 0
        self.plan: dict[str, Any] | None = None  # local version for drawing
        self.plan_rx_s: float | None = None
        self.plan_count = 0
        self.config: dict[str, Any] | None = None
        self.config_rx_s: float | None = None
        self.history: deque[tuple] = deque()  # (rx_s, dist, battery, latency, misses)
        self.monitor: deque[tuple] = deque()  # (t_s, x, y, z, planned speed)
        self.history_s = history_s

    def trim(self, now: float) -> None:
        for dq in (self.history, self.monitor):
            while dq and dq[0][0] < now - self.history_s:
                dq.popleft()


class _Target:
    def __init__(self, target_id: str) -> None:
        self.id = target_id
        self.last: dict[str, Any] | None = None
        self.rx_s: float | None = None
        self.count = 0
        self.history: deque[tuple] = deque()  # (rx_s, x, y, z, speed)


class FleetState:
    """Thread-safe: Zenoh callbacks ingest, the HTTP handlers take snapshots."""

    def __init__(self, settings: DashboardSettings | None = None,
                 clock: Callable[[], float] = time.time) -> None:
        self.settings = settings or DashboardSettings()
        self.clock = clock
        self._lock = threading.Lock()
        self.vehicles: dict[str, _Vehicle] = {}
        self.targets: dict[str, _Target] = {}
        self.rejects: dict[str, int] = dict.fromkeys(REJECT_KINDS, 0)
        self.last_reject: dict[str, Any] | None = None
        self.accepted = 0
        self.ignored = 0  # keys under shadowwing/ the dashboard does not draw (cmd, ...)
        self.home: Home | None = None
        self.home_source: str | None = None
        self.started_s = clock()

    # -- ingest -----------------------------------------------------------------------
    def ingest(self, key: str, payload: bytes) -> bool:
        """One sample; True if it was accepted. Never raises on bad telemetry."""
        now = self.clock()
        parts = str(key).split("/")
        try:
            if len(parts) == 3 and f"{parts[0]}/{parts[1]}" == TRACK_KEY_PREFIX:
                self._track(parts[2], payload, now)
            elif len(parts) == 3 and parts[0] == KEY_ROOT and parts[2] == "status":
                self._status(parts[1], payload, now)
            elif len(parts) == 3 and parts[0] == KEY_ROOT and parts[2] == "plan":
                self._plan(parts[1], payload, now)
            else:
                with self._lock:
                    self.ignored += 1
                return False
        except _Reject as exc:
            self._reject(exc.kind, key, str(exc), now)
            return False
        with self._lock:
            self.accepted += 1
        return True

    def ingest_config(self, vehicle_id: str, payload: bytes | None,
                      error: str | None = None) -> bool:
        """An answer of ``shadowwing/<vehicle_id>/config`` (a JSON object, no schema)."""
        now = self.clock()
        key = f"{KEY_ROOT}/{vehicle_id}/config"
        try:
            if error is not None or payload is None:
                raise _Reject("config", f"query answered an error: {error}")
            try:
                doc = json.loads(bytes(payload).decode("utf-8"))
            except (UnicodeDecodeError, ValueError) as exc:
                raise _Reject("config", f"config is not JSON: {exc}") from None
            if not isinstance(doc, dict):
                raise _Reject("config", "config must be a JSON object")
            band = _band(doc)
            home = doc.get("home") if isinstance(doc.get("home"), dict) else {}
        except _Reject as exc:
            self._reject(exc.kind, key, str(exc), now)
            return False
        with self._lock:
            v = self._vehicle(vehicle_id)
            v.config = {"d_min_m": band[0], "d_max_m": band[1],
                        "slot_s": _finite((doc.get("planner") or {}).get("slot_s")
                                          if isinstance(doc.get("planner"), dict) else None),
                        "target_id": (doc.get("ids") or {}).get("target_id")
                        if isinstance(doc.get("ids"), dict) else None}
            v.config_rx_s = now
            if self.home is None and home.get("source", "config") == "config":
                try:
                    self.home = Home(float(home["lat_deg"]), float(home["lon_deg"]),
                                     float(home["alt_m"]))
                    self.home_source = f"config of {vehicle_id}"
                except (KeyError, TypeError, ValueError, GeodesyError):
                    pass
        return True

    def _reject(self, kind: str, key: str, message: str, now: float) -> None:
        with self._lock:
            self.rejects[kind] = self.rejects.get(kind, 0) + 1
            self.last_reject = {"kind": kind, "key": str(key)[:200], "error": message[:300],
                                "rx_s": now}

    def _vehicle(self, vid: str) -> _Vehicle:
        v = self.vehicles.get(vid)
        if v is None:
            v = self.vehicles[vid] = _Vehicle(vid, self.settings.history_s)
        return v

    def _local(self, lat: float, lon: float, alt: float) -> tuple[float, float, float]:
        if self.home is None:
            self.home = Home(lat, lon, alt)
            self.home_source = "first position seen"
        return to_local(self.home, lat, lon, alt)

    def _status(self, vid: str, payload: bytes, now: float) -> None:
        doc = _decoded("status", decode_status, payload, vid)
        with self._lock:
            v = self._vehicle(vid)
            v.status, v.status_rx_s = doc, now
            v.status_count += 1
            v.history.append((now, _finite(doc["dist3d_m"]), _finite(doc["battery_J"]),
                              _finite(doc["plan_latency_ms"]), doc["deadline_misses"]))
            v.trim(now)

    def _plan(self, vid: str, payload: bytes, now: float) -> None:
        doc = _decoded("plan", decode_plan, payload, vid)
        with self._lock:
            try:
                points = [self._local(p["lat_deg"], p["lon_deg"], p["alt_m"])
                          for p in doc["points"]]
                forecast = [self._local(p["lat_deg"], p["lon_deg"], p["alt_m"])
                            for p in doc.get("forecast", [])]
            except GeodesyError as exc:
                raise _Reject("plan", f"invalid plan (points): {exc}") from None
            slot = float(doc["slot_s"])
            speed = (math.dist(points[0], points[1]) / slot) if len(points) > 1 else None
            v = self._vehicle(vid)
            v.plan = {"stamp_s": doc["stamp_s"], "plan_t0_s": doc["plan_t0_s"],
                      "slot_s": slot, "status": doc["status"],
                      "iterations": doc.get("iterations"), "objective_j": doc.get("objective_j"),
                      "points": [[round(c, 2) for c in p] for p in points],
                      "forecast": [[round(c, 2) for c in p] for p in forecast],
                      "alt0_m": doc["points"][0]["alt_m"]}
            v.plan_rx_s = now
            v.plan_count += 1
            x, y, z = points[0]
            v.monitor.append((now, x, y, z, speed, doc["points"][0]["alt_m"]))
            v.trim(now)

    def _track(self, tid: str, payload: bytes, now: float) -> None:
        try:
            tr = decode_track(payload)
        except TrackError as exc:
            raise _Reject("track", str(exc)) from None
        if tr.target_id != tid:
            raise _Reject("track", f"target_id {tr.target_id!r} does not match the key "
                                   f"segment {tid!r}")
        with self._lock:
            try:
                x, y, z = self._local(tr.lat_deg, tr.lon_deg, tr.alt_m)
            except GeodesyError as exc:
                raise _Reject("track", f"invalid track: {exc}") from None
            t = self.targets.get(tid)
            if t is None:
                t = self.targets[tid] = _Target(tid)
            speed = (math.hypot(tr.vn_m_s, tr.ve_m_s, tr.vd_m_s) if tr.has_velocity else None)
            t.last = {"stamp_s": tr.stamp_s, "x_m": round(x, 2), "y_m": round(y, 2),
                      "z_m": round(z, 2), "alt_m": tr.alt_m, "speed_m_s": _r(speed),
                      "pos_sigma_m": tr.pos_sigma_m}
            t.rx_s = now
            t.count += 1
            t.history.append((now, x, y, z, speed, tr.alt_m))
            while t.history and t.history[0][0] < now - self.settings.history_s:
                t.history.popleft()

    # -- snapshot ---------------------------------------------------------------------
    def vehicle_ids(self) -> list[str]:
        with self._lock:
            return sorted(self.vehicles)

    def needs_config(self, vehicle_id: str, now: float, retry_s: float = 3.0,
                     refresh_s: float = 30.0) -> bool:
        with self._lock:
            v = self.vehicles.get(vehicle_id)
            if v is None:
                return False
            return v.config_rx_s is None or now - v.config_rx_s > refresh_s

    def _series(self, rows: deque, cols: tuple[int, ...], now: float) -> list[list]:
        step = max(1, math.ceil(len(rows) / self.settings.max_points))
        out = []
        for i in range(0, len(rows), step):
            row = rows[i]
            out.append([round(row[0] - now, 2)] + [_r(_finite(row[c])) for c in cols])
        return out

    def _age(self, rx: float | None, now: float) -> float | None:
        return None if rx is None else round(max(0.0, now - rx), 2)

    def snapshot(self) -> dict[str, Any]:
        """The page's document: everything JSON, ages in s, series as [t - now, ...]."""
        now = self.clock()
        s = self.settings
        with self._lock:
            vehicles = {}
            for vid, v in sorted(self.vehicles.items()):
                v.trim(now)
                age = self._age(v.status_rx_s, now)
                live = "nodata" if age is None else ("stale" if age > s.stale_after_s
                                                     else "live")
                plan_age = self._age(v.plan_rx_s, now)
                st = v.status or {}
                limits = st.get("limits") or {}
                vehicles[vid] = {
                    "id": vid, "live": live, "status_age_s": age,
                    "status_count": v.status_count, "plan_count": v.plan_count,
                    "plan_age_s": plan_age,
                    # numbers only while live: a stale page never shows old values as current
                    "status": st if live == "live" else None,
                    "last_status_stamp_s": st.get("stamp_s"),
                    "target_id": st.get("target_id") or (v.config or {}).get("target_id"),
                    "plan": v.plan if live == "live" else None,
                    "config": v.config,
                    "slot_s": (v.plan or {}).get("slot_s") or (v.config or {}).get("slot_s"),
                    "airspeed_limits_m_s": [limits.get("airspeed_min_m_s"),
                                            limits.get("airspeed_max_m_s")],
                    # [t, dist3d, battery, latency, misses]
                    "history": self._series(v.history, (1, 2, 3, 4), now),
                    # [t, x, y, z, planned speed, alt AMSL]
                    "monitor": self._series(v.monitor, (1, 2, 3, 4, 5), now),
                }
            targets = {}
            for tid, t in sorted(self.targets.items()):
                age = self._age(t.rx_s, now)
                live = "stale" if age is not None and age > s.track_stale_after_s else "live"
                while t.history and t.history[0][0] < now - s.history_s:
                    t.history.popleft()
                targets[tid] = {"id": tid, "live": live, "age_s": age, "count": t.count,
                                "last": t.last if live == "live" else None,
                                "history": self._series(t.history, (1, 2, 3, 4, 5), now)}
            home = self.home
            return {
                "now_s": now, "uptime_s": round(now - self.started_s, 2),
                "stale_after_s": s.stale_after_s,
                "home": None if home is None else {"lat_deg": home.lat_deg,
                                                   "lon_deg": home.lon_deg,
                                                   "alt_m": home.alt_m,
                                                   "source": self.home_source},
                "vehicles": vehicles, "targets": targets,
                "accepted": self.accepted, "ignored": self.ignored,
                "rejects": dict(self.rejects), "rejects_total": sum(self.rejects.values()),
                "last_reject": self.last_reject,
            }


class _Reject(Exception):
    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


def _band(doc: dict[str, Any]) -> tuple[float | None, float | None]:
    planner = doc.get("planner")
    if not isinstance(planner, dict):
        return None, None
    lo, hi = _finite(planner.get("d_min_m")), _finite(planner.get("d_max_m"))
    if lo is not None and hi is not None and not (0 < lo < hi):
        raise _Reject("config", f"distance band [{lo}, {hi}] is not 0 < d_min < d_max")
    return lo, hi
