"""Fault injection for the simulator: a schedule (pure description, parsed from
``KIND@AT[+FOR][:key=value,...]`` specs or a fault file's mapping) and ``FaultInjector``,
the logic that the target publisher, the MAVLink endpoint and the sim loop call. The
kinds, anchors and spec syntax: docs/reliability.md, *Fault injection*.
"""

from __future__ import annotations

import heapq
import math
import random
import threading
import time
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from wire.geodesy import Home, to_geodetic, to_local
from wire.tracks import Track

ANCHORS = ("start", "command-mode")
COMMAND_MODES = ("GUIDED", "OFFBOARD")
FAULT_KINDS: dict[str, dict[str, Any]] = {
    "track-dropout": {},
    "track-delay": {"delay_s": 0.5},
    "track-jitter": {"jitter_s": 0.3},
    "track-reorder": {"window": 4},
    "track-teleport": {"offset_m": 2000.0},
    "track-overspeed": {"speed_m_s": 200.0},
    "zenoh-peer-loss": {},
    "mavlink-cut": {},
    "mavlink-loss": {"prob": 0.2},
    "mavlink-corrupt": {"prob": 0.2, "garbage_hz": 20.0},
    "mode-change": {"mode": "FBWA"},
    "gps-glitch": {"offset_m": 30.0},
    "battery-sag": {"remaining": 0.3},
}
INSTANT = frozenset({"mode-change", "battery-sag"})
# ranges of the numeric parameters (inclusive)
_PARAM_RANGES = {"delay_s": (0.0, 30.0), "jitter_s": (0.0, 30.0), "window": (2, 100),
                 "offset_m": (-1e6, 1e6), "speed_m_s": (0.0, 1e4), "prob": (0.0, 1.0),
                 "garbage_hz": (0.0, 1000.0), "remaining": (0.0, 1.0)}


class FaultError(ValueError):
    """A fault spec or schedule is malformed; the message says which part and why."""


@dataclass(frozen=True)
class Fault:
    kind: str
    at_s: float  # after the anchor, s of sim time
    for_s: float = 0.0  # 0 for an instant fault
    params: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise FaultError(f"unknown fault kind {self.kind!r}; known: "
                             f"{', '.join(FAULT_KINDS)}")
        for name in ("at_s", "for_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) \
                    or v < 0:
                raise FaultError(f"{self.kind}: {name} must be a finite number >= 0, got {v!r}")
        if self.kind not in INSTANT and not self.for_s > 0:
            raise FaultError(f"{self.kind}: needs a duration (KIND@AT+FOR), got for_s "
                             f"{self.for_s!r}")
        defaults = FAULT_KINDS[self.kind]
        unknown = sorted(set(self.params) - set(defaults))
        if unknown:
            raise FaultError(f"{self.kind}: unknown parameter(s) {', '.join(unknown)}; "
                             f"allowed: {', '.join(defaults) or 'none'}")
        merged = dict(defaults)
        for name, value in self.params.items():
            merged[name] = _param_value(self.kind, name, value, defaults[name])
        object.__setattr__(self, "params", merged)
        object.__setattr__(self, "at_s", float(self.at_s))
        object.__setattr__(self, "for_s", 0.0 if self.kind in INSTANT else float(self.for_s))

    @property
    def end_s(self) -> float:
        return self.at_s + self.for_s

    def spec(self) -> str:
        """The command-line spelling (round-trips through ``parse_fault``)."""
        text = f"{self.kind}@{self.at_s:g}" + (f"+{self.for_s:g}" if self.for_s else "")
        changed = {k: v for k, v in self.params.items() if v != FAULT_KINDS[self.kind][k]}
        if changed:
            text += ":" + ",".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
                                   for k, v in changed.items())
        return text


def _param_value(kind: str, name: str, value: Any, default: Any) -> Any:
    if isinstance(default, str):
        if not isinstance(value, str) or not value:
            raise FaultError(f"{kind}: {name} must be a non-empty string, got {value!r}")
        return value
    if isinstance(value, str):
        try:
            value = float(value)
        except ValueError:
            raise FaultError(f"{kind}: {name} must be a number, got {value!r}") from None
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise FaultError(f"{kind}: {name} must be a finite number, got {value!r}")
    lo, hi = _PARAM_RANGES[name]
    if not lo <= value <= hi:
        raise FaultError(f"{kind}: {name} must be in [{lo:g}, {hi:g}], got {value!r}")
    if isinstance(default, int):
        if value != int(value):
            raise FaultError(f"{kind}: {name} must be an integer, got {value!r}")
        return int(value)
    return float(value)


def parse_fault(text: str) -> Fault:
    """``KIND@AT[+FOR][:key=value,...]`` -> Fault (FaultError naming what is wrong)."""
    if not isinstance(text, str) or "@" not in text:
        raise FaultError(f"fault spec must look like KIND@AT[+FOR][:key=value,...], "
                         f"got {text!r}")
    kind, _, rest = text.strip().partition("@")
    timing, _, params_text = rest.partition(":")
    at_text, plus, for_text = timing.partition("+")
    try:
        at_s = float(at_text)
        for_s = float(for_text) if plus else 0.0
    except ValueError:
        raise FaultError(f"fault spec {text!r}: AT and FOR must be numbers of seconds") from None
    params: dict[str, str] = {}
    if params_text:
        for item in params_text.split(","):
            name, eq, value = item.partition("=")
            if not eq or not name.strip():
                raise FaultError(f"fault spec {text!r}: parameters are key=value, got {item!r}")
            params[name.strip()] = value.strip()
    return Fault(kind.strip(), at_s, for_s, params)


@dataclass(frozen=True)
class FaultSchedule:
    faults: tuple[Fault, ...] = ()
    anchor: str = "start"
    seed: int = 0

    def __post_init__(self) -> None:
        if self.anchor not in ANCHORS:
            raise FaultError(f"anchor must be one of {', '.join(ANCHORS)}, got {self.anchor!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise FaultError(f"seed must be an integer, got {self.seed!r}")
        object.__setattr__(self, "faults", tuple(sorted(self.faults, key=lambda f: f.at_s)))

    def __bool__(self) -> bool:
        return bool(self.faults)

    def kinds(self) -> Counter:
        return Counter(f.kind for f in self.faults)


def schedule_from_mapping(data: Any, source: str = "fault file") -> FaultSchedule:
    """A schedule from a parsed fault file: ``anchor``, ``seed``, ``fault`` = a list of
    tables with ``kind``, ``at_s``, ``for_s`` and the kind's parameters."""
    if not isinstance(data, Mapping):
        raise FaultError(f"{source}: must be a table, got {type(data).__name__}")
    unknown = sorted(set(data) - {"anchor", "seed", "fault"})
    if unknown:
        raise FaultError(f"{source}: unknown key(s) {', '.join(unknown)}; allowed: anchor, "
                         f"seed, fault")
    items = data.get("fault", [])
    if not isinstance(items, list):
        raise FaultError(f"{source}: fault must be an array of tables ([[fault]])")
    faults = []
    for i, item in enumerate(items):
        if not isinstance(item, Mapping):
            raise FaultError(f"{source}: fault[{i}] must be a table")
        item = dict(item)
        try:
            kind = item.pop("kind")
            at_s = item.pop("at_s")
        except KeyError as exc:
            raise FaultError(f"{source}: fault[{i}] needs {exc.args[0]}") from None
        for_s = item.pop("for_s", 0.0)
        try:
            faults.append(Fault(kind, at_s, for_s, item))
        except FaultError as exc:
            raise FaultError(f"{source}: fault[{i}]: {exc}") from None
    try:
        return FaultSchedule(tuple(faults), anchor=data.get("anchor", "start"),
                             seed=data.get("seed", 0))
    except FaultError as exc:
        raise FaultError(f"{source}: {exc}") from None


# kinds a random (soak) schedule draws from, with their durations, s
RANDOM_KINDS: dict[str, tuple[float, float]] = {
    "track-dropout": (3.0, 8.0), "track-delay": (2.0, 6.0), "track-jitter": (2.0, 6.0),
    "track-reorder": (2.0, 5.0), "track-teleport": (1.0, 3.0), "track-overspeed": (1.0, 3.0),
    "mavlink-loss": (2.0, 6.0), "mavlink-corrupt": (2.0, 6.0), "gps-glitch": (1.0, 4.0),
}


def random_schedule(seed: int, duration_s: float, mean_gap_s: float = 20.0,
                    kinds: tuple[str, ...] | None = None, start_s: float = 5.0,
                    anchor: str = "command-mode") -> FaultSchedule:
    """Non-overlapping faults drawn from ``RANDOM_KINDS`` (or ``kinds``) with exponential
    gaps of mean ``mean_gap_s``, inside [start_s, duration_s]."""
    rng = random.Random(seed)
    names = tuple(kinds or RANDOM_KINDS)
    faults = []
    t = start_s
    while True:
        t += rng.expovariate(1.0 / mean_gap_s)
        kind = rng.choice(names)
        lo, hi = RANDOM_KINDS.get(kind, (1.0, 3.0))
        length = round(rng.uniform(lo, hi), 1)
        if t + length > duration_s:
            break
        faults.append(Fault(kind, round(t, 1), 0.0 if kind in INSTANT else length))
        t += length
    return FaultSchedule(tuple(faults), anchor=anchor, seed=seed)


# ---------------------------------------------------------------------------------------
# the running side
# ---------------------------------------------------------------------------------------


class FaultInjector:
    """Applies a schedule. Every hook takes the sim time ``t_s`` it is called at."""

    def __init__(self, schedule: FaultSchedule | None = None,
                 wall_clock=time.time) -> None:
        self.schedule = schedule or FaultSchedule()
        self._rng = random.Random(self.schedule.seed)
        self._lock = threading.Lock()
        self._wall = wall_clock
        self._anchor_s: float | None = 0.0 if self.schedule.anchor == "start" else None
        self._counts: Counter = Counter()
        self._started: set[int] = set()
        self._ended: set[int] = set()
        self._instant_done: set[int] = set()
        self.events: list[dict[str, Any]] = []
        self._held: list[tuple[float, int, bytes]] = []  # delayed tracks: (release, seq, b)
        self._seq = 0
        self._reorder: list[bytes] = []
        self._teleport_from: dict[int, tuple[float, Track]] = {}
        self._next_garbage_s = 0.0

    # -- time -----------------------------------------------------------------------
    @property
    def anchor_s(self) -> float | None:
        with self._lock:
            return self._anchor_s

    def observe_mode(self, t_s: float, mode_name: str) -> None:
        """The sim loop reports the autopilot's mode; the first command mode arms a
        ``command-mode`` schedule."""
        with self._lock:
            if self._anchor_s is None and mode_name in COMMAND_MODES:
                self._anchor_s = float(t_s)
                self.events.append({"event": "anchor", "t_s": t_s, "unix_s": self._wall(),
                                    "mode": mode_name})

    def _active(self, kind: str, t_s: float) -> tuple[int, Fault] | None:
        """The active fault of ``kind`` (locked by the caller); logs starts and ends."""
        if self._anchor_s is None:
            return None
        rel = t_s - self._anchor_s
        found = None
        for i, f in enumerate(self.schedule.faults):
            if f.kind != kind or f.kind in INSTANT:
                continue
            if f.at_s <= rel < f.end_s:
                if i not in self._started:
                    self._started.add(i)
                    self._counts[f"{kind}:injected"] += 1
                    self.events.append({"event": "start", "kind": kind, "spec": f.spec(),
                                        "t_s": t_s, "unix_s": self._wall()})
                found = (i, f)
            elif rel >= f.end_s and i in self._started and i not in self._ended:
                self._ended.add(i)
                self.events.append({"event": "end", "kind": kind, "spec": f.spec(),
                                    "t_s": t_s, "unix_s": self._wall()})
        return found

    def active(self, kind: str, t_s: float) -> Fault | None:
        with self._lock:
            hit = self._active(kind, t_s)
            return hit[1] if hit else None

    def counts(self) -> dict[str, int]:
        with self._lock:
            return dict(self._counts)

    def _count(self, what: str, n: int = 1) -> None:
        self._counts[what] += n

    # -- instant faults (the sim loop) ------------------------------------------------
    def due_instant(self, t_s: float) -> list[Fault]:
        """Instant faults whose time has come (each returned once)."""
        with self._lock:
            if self._anchor_s is None:
                return []
            rel = t_s - self._anchor_s
            out = []
            for i, f in enumerate(self.schedule.faults):
                if f.kind in INSTANT and i not in self._instant_done and rel >= f.at_s:
                    self._instant_done.add(i)
                    self._count(f"{f.kind}:injected")
                    self.events.append({"event": "instant", "kind": f.kind, "spec": f.spec(),
                                        "t_s": t_s, "unix_s": self._wall()})
                    out.append(f)
            return out

    def gps_offset_m(self, t_s: float) -> tuple[float, float, float]:
        """(east, north, up) error to add to the reported own position."""
        with self._lock:
            hit = self._active("gps-glitch", t_s)
            if hit is None:
                return (0.0, 0.0, 0.0)
            self._count("gps-glitch:samples")
            return (0.0, float(hit[1].params["offset_m"]), 0.0)

    # -- MAVLink (the endpoint) -------------------------------------------------------
    def link_cut(self, t_s: float) -> bool:
        with self._lock:
            return self._active("mavlink-cut", t_s) is not None

    def drop_frame(self, t_s: float, direction: str) -> bool:
        """Lose this frame? (``direction`` "in" or "out", for the counts)."""
        with self._lock:
            if self._active("mavlink-cut", t_s) is not None:
                self._count(f"mavlink-cut:frames_{direction}")
                return True
            hit = self._active("mavlink-loss", t_s)
            if hit is not None and self._rng.random() < hit[1].params["prob"]:
                self._count(f"mavlink-loss:frames_{direction}")
                return True
            return False

    def corrupt_frame(self, t_s: float, frame: bytes) -> bytes:
        """The outgoing frame, with one byte flipped (past the start byte) if corrupted."""
        with self._lock:
            hit = self._active("mavlink-corrupt", t_s)
            if hit is None or len(frame) < 4 or self._rng.random() >= hit[1].params["prob"]:
                return frame
            self._count("mavlink-corrupt:frames")
            i = self._rng.randrange(1, len(frame))
            out = bytearray(frame)
            out[i] ^= 1 << self._rng.randrange(8)
            return bytes(out)

    def garbage(self, t_s: float) -> bytes | None:
        """Random bytes to write between frames (at ``garbage_hz``), or None."""
        with self._lock:
            hit = self._active("mavlink-corrupt", t_s)
            if hit is None or hit[1].params["garbage_hz"] <= 0 or t_s < self._next_garbage_s:
                return None
            self._next_garbage_s = t_s + 1.0 / hit[1].params["garbage_hz"]
            self._count("mavlink-corrupt:garbage_bursts")
            return bytes(self._rng.randrange(256) for _ in range(self._rng.randrange(8, 64)))

    # -- tracks (the target publisher) ------------------------------------------------
    def zenoh_down(self, t_s: float) -> bool:
        with self._lock:
            return self._active("zenoh-peer-loss", t_s) is not None

    def tracks(self, t_s: float, track: Track | None) -> list[bytes]:
        """What to publish now for the track of this tick (None: none this tick):
        zero, one or several payloads (delayed ones released, a reordered batch)."""
        with self._lock:
            out: list[bytes] = []
            if track is not None:
                payload = self._shape(t_s, track)
                if payload is not None:
                    out.extend(self._route(t_s, payload))
            while self._held and self._held[0][0] <= t_s:
                out.append(heapq.heappop(self._held)[2])
            if self._reorder and self._active("track-reorder", t_s) is None:
                out.extend(reversed(self._reorder))  # the fault ended: flush
                self._reorder = []
            return out

    def _shape(self, t_s: float, track: Track) -> bytes | None:
        if self._active("track-dropout", t_s) is not None:
            self._count("track-dropout:tracks")
            return None
        hit = self._active("track-teleport", t_s)
        if hit is not None:
            self._count("track-teleport:tracks")
            track = _moved(track, float(hit[1].params["offset_m"]), 0.0)
        hit = self._active("track-overspeed", t_s)
        if hit is not None:
            i, f = hit
            speed = float(f.params["speed_m_s"])
            if i not in self._teleport_from:
                self._teleport_from[i] = (track.stamp_s, track)
            t0, first = self._teleport_from[i]
            run = speed * (track.stamp_s - t0)
            moved = _moved(first, run, 0.0)
            track = Track(track.target_id, track.stamp_s, moved.lat_deg, moved.lon_deg,
                          track.alt_m, vn_m_s=0.0, ve_m_s=speed, vd_m_s=0.0,
                          pos_sigma_m=track.pos_sigma_m)
            self._count("track-overspeed:tracks")
        return track.to_bytes()

    def _route(self, t_s: float, payload: bytes) -> list[bytes]:
        delay = 0.0
        hit = self._active("track-delay", t_s)
        if hit is not None:
            delay += float(hit[1].params["delay_s"])
            self._count("track-delay:tracks")
        hit = self._active("track-jitter", t_s)
        if hit is not None:
            delay += self._rng.uniform(0.0, float(hit[1].params["jitter_s"]))
            self._count("track-jitter:tracks")
        if delay > 0:
            self._seq += 1
            heapq.heappush(self._held, (t_s + delay, self._seq, payload))
            return []
        hit = self._active("track-reorder", t_s)
        if hit is not None:
            self._reorder.append(payload)
            self._count("track-reorder:tracks")
            if len(self._reorder) >= hit[1].params["window"]:
                batch, self._reorder = self._reorder, []
                return list(reversed(batch))
            return []
        return [payload]


def _moved(track: Track, east_m: float, north_m: float) -> Track:
    """The track with its position moved (east_m, north_m) metres."""
    ref = Home(track.lat_deg, track.lon_deg, track.alt_m)
    e, n, u = to_local(ref, track.lat_deg, track.lon_deg, track.alt_m)
    lat, lon, alt = to_geodetic(ref, e + east_m, n + north_m, u)
    return Track(track.target_id, track.stamp_s, float(lat), float(lon), float(alt),
                 vn_m_s=track.vn_m_s, ve_m_s=track.ve_m_s, vd_m_s=track.vd_m_s,
                 pos_sigma_m=track.pos_sigma_m)
