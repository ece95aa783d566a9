"""Plausibility gate for incoming target tracks: pure, no I/O, no clock of its own.

Every reject has a reason (the checks in order: docs/daemon.md, *The track gate*); not
thread-safe, ``zenoh_io`` serialises calls."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

from wire.geodesy import Home, to_local
from wire.telemetry import REJECT_REASONS
from wire.tracks import Track, TrackError, TrackSchemaError, decode_track, track_schema


@dataclass(frozen=True)
class TrackGateSettings:
    """Thresholds of the gate (config section ``[tracks]``)."""

    min_alt_m: float = -500.0  # AMSL
    max_alt_m: float = 10_000.0  # AMSL
    max_age_s: float = 2.0  # now - stamp
    max_future_s: float = 0.5  # stamp - now (clock skew between target and daemon)
    max_speed_m_s: float = 80.0  # reported and implied ground speed
    position_slack_m: float = 5.0  # allowance on the implied-speed distance
    speed_reference_s: float = 5.0  # older last fix: no implied-speed test

    def __post_init__(self) -> None:
        for f in ("min_alt_m", "max_alt_m", "max_age_s", "max_future_s", "max_speed_m_s",
                  "position_slack_m", "speed_reference_s"):
            value = getattr(self, f)
            if isinstance(value, bool) or not isinstance(value, int | float) \
                    or not math.isfinite(value):
                raise ValueError(f"tracks.{f} must be a finite number, got {value!r}")
        if not self.min_alt_m < self.max_alt_m:
            raise ValueError(f"tracks.min_alt_m ({self.min_alt_m}) must be below "
                             f"tracks.max_alt_m ({self.max_alt_m})")
        for f in ("max_age_s", "max_speed_m_s", "speed_reference_s"):
            if not getattr(self, f) > 0:
                raise ValueError(f"tracks.{f} must be > 0, got {getattr(self, f)!r}")
        for f in ("max_future_s", "position_slack_m"):
            if getattr(self, f) < 0:
                raise ValueError(f"tracks.{f} must be >= 0, got {getattr(self, f)!r}")


@dataclass(frozen=True)
class Verdict:
    """The gate's answer: ``reason`` None means accepted; ``detail`` is for the log."""

    reason: str | None = None
    detail: str = ""

    @property
    def accepted(self) -> bool:
        return self.reason is None


ACCEPT = Verdict()


def _reject(reason: str, detail: str) -> Verdict:
    return Verdict(reason, detail)  # reason is one of REJECT_REASONS (counted by key)


@dataclass
class TrackGate:
    """Decodes and checks tracks of one target; counts accepts and rejects by reason."""

    target_id: str
    settings: TrackGateSettings = field(default_factory=TrackGateSettings)
    accepted: int = 0
    rejected: dict[str, int] = field(default_factory=lambda: dict.fromkeys(REJECT_REASONS, 0))
    last: Track | None = None

    def __post_init__(self) -> None:
        pattern = track_schema()["properties"]["target_id"]["pattern"]
        if not isinstance(self.target_id, str) or "\n" in self.target_id \
                or not re.search(pattern, self.target_id):
            raise ValueError(f"target_id {self.target_id!r} can never match a track "
                             f"(track.schema.json requires {pattern})")
        if not isinstance(self.settings, TrackGateSettings):
            raise TypeError("settings must be a TrackGateSettings")

    @property
    def received(self) -> int:
        return self.accepted + sum(self.rejected.values())

    def admit(self, payload: bytes, now_s: float) -> tuple[Track | None, Verdict]:
        """Decode and check one payload; the track is None unless it decoded."""
        try:
            track = decode_track(payload)
        except TrackSchemaError as exc:
            return None, self._count(_reject("schema", str(exc)))
        except TrackError as exc:
            return None, self._count(_reject("decode_error", str(exc)))
        return track, self.check(track, now_s)

    def check(self, track: Track, now_s: float) -> Verdict:
        """Check one decoded track received at ``now_s``; accepted ones become the reference."""
        verdict = self._verdict(track, now_s)
        if verdict.accepted:
            self.last = track
        return self._count(verdict)

    def _count(self, verdict: Verdict) -> Verdict:
        if verdict.accepted:
            self.accepted += 1
        else:
            self.rejected[verdict.reason] += 1
        return verdict

    def _verdict(self, track: Track, now_s: float) -> Verdict:
        s = self.settings
        if track.target_id != self.target_id:
            return _reject("wrong_target", f"target_id {track.target_id!r} != {self.target_id!r}")
        numbers = {"stamp_s": track.stamp_s, "lat_deg": track.lat_deg,
                   "lon_deg": track.lon_deg, "alt_m": track.alt_m, "vn_m_s": track.vn_m_s,
                   "ve_m_s": track.ve_m_s, "vd_m_s": track.vd_m_s,
                   "pos_sigma_m": track.pos_sigma_m}
        for name, value in numbers.items():
            if value is not None and not math.isfinite(value):
                return _reject("range", f"{name} is not finite ({value!r})")
        if abs(track.lat_deg) > 90 or abs(track.lon_deg) > 180:
            return _reject("range", f"lat/lon out of range ({track.lat_deg}, {track.lon_deg})")
        if not s.min_alt_m <= track.alt_m <= s.max_alt_m:
            return _reject("range", f"alt_m {track.alt_m} outside [{s.min_alt_m}, {s.max_alt_m}]")
        if track.pos_sigma_m is not None and track.pos_sigma_m < 0:
            return _reject("range", f"pos_sigma_m {track.pos_sigma_m} < 0")
        age_s = now_s - track.stamp_s
        if -age_s > s.max_future_s:
            return _reject("future", f"stamp {-age_s:.3f} s in the future (max {s.max_future_s})")
        if age_s > s.max_age_s:
            return _reject("too_old", f"age {age_s:.3f} s > {s.max_age_s}")
        last = self.last
        if last is not None and track.stamp_s <= last.stamp_s:
            return _reject("stale_or_reordered",
                           f"stamp {track.stamp_s:.3f} not after {last.stamp_s:.3f}")
        if track.has_velocity:
            speed = math.sqrt(track.vn_m_s**2 + track.ve_m_s**2 + track.vd_m_s**2)
            if speed > s.max_speed_m_s:
                return _reject("speed", f"reported speed {speed:.1f} m/s > {s.max_speed_m_s}")
        if last is not None:
            dt = track.stamp_s - last.stamp_s
            if dt <= s.speed_reference_s:
                ref = Home(last.lat_deg, last.lon_deg, last.alt_m)
                dist = math.hypot(*to_local(ref, track.lat_deg, track.lon_deg, track.alt_m))
                sigma = math.hypot(last.pos_sigma_m or 0.0, track.pos_sigma_m or 0.0)
                allowed = s.max_speed_m_s * dt + s.position_slack_m + 3.0 * sigma
                if dist > allowed:
                    return _reject("speed", f"moved {dist:.1f} m in {dt:.3f} s "
                                            f"(allowed {allowed:.1f} m)")
        return ACCEPT
