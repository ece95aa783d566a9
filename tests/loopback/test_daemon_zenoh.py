"""service.daemon.track_gate (pure) and service.daemon.zenoh_io against a Zenoh peer
running in another process on loopback (tcp/127.0.0.1:<free port>, no scouting)."""

from __future__ import annotations

import json
import math
import socket
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest
import zenoh

from service.daemon.track_gate import TrackGate, TrackGateSettings
from service.daemon.zenoh_io import ZenohIO, ZenohIOError
from wire import telemetry as tm
from wire.geodesy import Home, to_geodetic
from wire.tracks import Track, encode_track
from wire.zenoh_config import make_config

HOME = Home(47.397742, 8.545594, 488.0)
T0 = 1_797_000_000.0


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _track(east=0.0, north=0.0, up=100.0, stamp=T0, target="target-1", vel=(0.0, 9.0, 0.0),
           sigma=None) -> Track:
    lat, lon, alt = to_geodetic(HOME, east, north, up)
    vn, ve, vd = (None, None, None) if vel is None else vel
    return Track(target, stamp, lat, lon, alt, vn, ve, vd, sigma)


# -- the gate, pure -------------------------------------------------------------------

def test_gate_accepts_a_plausible_stream_and_counts():
    gate = TrackGate("target-1")
    for k in range(50):  # 9 m/s east at 10 Hz, received 50 ms after each fix
        t = T0 + 0.1 * k
        track = _track(east=0.9 * k, stamp=t)
        verdict = gate.check(track, t + 0.05)
        assert verdict.accepted, verdict
    assert gate.accepted == 50 and sum(gate.rejected.values()) == 0 and gate.received == 50
    assert gate.last == _track(east=0.9 * 49, stamp=T0 + 4.9)


def test_gate_reasons():
    s = TrackGateSettings(min_alt_m=0.0, max_alt_m=3000.0, max_age_s=1.0, max_future_s=0.2,
                          max_speed_m_s=40.0, position_slack_m=2.0)
    gate = TrackGate("target-1", s)
    now = T0 + 0.1
    assert gate.check(_track(stamp=T0), now).accepted

    def reason(track, at=None):
        return gate.check(track, now if at is None else at).reason

    assert reason(_track(stamp=T0 + 0.05, target="target-2")) == "wrong_target"
    assert reason(_track(stamp=T0 + 0.05, up=4000.0 - HOME.alt_m)) == "range"
    assert reason(_track(stamp=T0 + 0.05, up=-HOME.alt_m - 1.0)) == "range"
    assert reason(Track("target-1", T0 + 0.05, math.nan, 8.0, 500.0)) == "range"
    assert reason(Track("target-1", T0 + 0.05, 47.0, 8.0, 500.0, pos_sigma_m=-1.0)) == "range"
    assert reason(_track(stamp=now + 0.3)) == "future"
    assert reason(_track(stamp=now - 1.5)) == "too_old"
    assert reason(_track(stamp=T0)) == "stale_or_reordered"  # equal stamp
    assert reason(_track(stamp=now + 0.15)) is None  # within max_future_s: accepted
    assert reason(_track(stamp=T0 + 0.2)) == "stale_or_reordered"  # older than T0 + 0.25
    # 2 m slack + 40 m/s * 0.1 s = 6 m allowed in 0.1 s
    assert reason(_track(stamp=T0 + 0.35, east=5.0), at=T0 + 0.4) is None
    assert reason(_track(stamp=T0 + 0.45, east=15.0), at=T0 + 0.5) == "speed"
    assert reason(_track(stamp=T0 + 0.45, east=7.0, vel=(0, 41.0, 0)), at=T0 + 0.5) == "speed"
    assert reason(_track(stamp=T0 + 0.45, east=7.0, vel=(30.0, 30.0, 0)),
                  at=T0 + 0.5) == "speed"
    assert reason(_track(stamp=T0 + 0.45, east=7.0, vel=None), at=T0 + 0.5) is None
    assert gate.rejected == {"decode_error": 0, "schema": 0, "wrong_target": 1, "range": 4,
                             "stale_or_reordered": 2, "too_old": 1, "future": 1, "speed": 3}
    assert gate.accepted == 4
    assert set(gate.rejected) == set(tm.REJECT_REASONS)


def test_gate_noise_allowance_and_reacquisition():
    s = TrackGateSettings(max_speed_m_s=30.0, position_slack_m=0.0, max_age_s=100.0,
                          speed_reference_s=2.0)
    gate = TrackGate("target-1", s)
    assert gate.check(_track(stamp=T0, sigma=3.0), T0).accepted
    # 30 m/s * 0.1 s = 3 m, plus 3 * hypot(3, 3) = 12.7 m for the fixes' noise.
    assert gate.check(_track(stamp=T0 + 0.1, east=15.0, sigma=3.0), T0 + 0.1).accepted
    assert gate.check(_track(stamp=T0 + 0.2, east=32.0, sigma=3.0), T0 + 0.2).reason == "speed"
    # A jump of 2 km: rejected while the last good fix is recent ...
    assert gate.check(_track(stamp=T0 + 1.0, east=2000.0), T0 + 1.0).reason == "speed"
    # ... re-acquired once it is older than speed_reference_s.
    assert gate.check(_track(stamp=T0 + 2.2, east=2000.0), T0 + 2.2).accepted


def test_gate_payloads_and_settings():
    gate = TrackGate("target-1")
    now = T0 + 0.1
    good = encode_track("target-1", T0, 47.4, 8.5, 600.0)
    track, verdict = gate.admit(good, now)
    assert verdict.accepted and track.lat_deg == 47.4
    for payload, reason in [
        (b"{not json", "decode_error"),
        (b'{"target_id":"target-1","stamp_s":1797000000.2,"lat_deg":NaN,"lon_deg":8.5,'
         b'"alt_m":600}', "decode_error"),
        (b"\xff\xfe", "decode_error"),
        (b"x" * 5000, "decode_error"),
        (b'{"target_id":"target-1","stamp_s":1797000000.2,"lat_deg":47.4}', "schema"),
        (b'{"target_id":"target-1","stamp_s":1797000000.2,"lat_deg":1e400,"lon_deg":8.5,'
         b'"alt_m":600}', "schema"),
        (b'{"target_id":"target-1","stamp_s":1797000000.2,"lat_deg":47.4,"lon_deg":8.5,'
         b'"alt_m":600,"vn_m_s":1}', "schema"),
    ]:
        track, verdict = gate.admit(payload, now)
        assert track is None and verdict.reason == reason, (payload, verdict)
    assert gate.rejected["decode_error"] == 4 and gate.rejected["schema"] == 3
    for bad in [dict(max_age_s=0.0), dict(min_alt_m=10.0, max_alt_m=0.0),
                dict(max_speed_m_s=math.nan), dict(max_future_s=-1.0), dict(max_age_s="2")]:
        with pytest.raises(ValueError):
            TrackGateSettings(**bad)
    with pytest.raises(ValueError, match="never match"):
        TrackGate("bad id")


# -- ZenohIO against a peer in another process ----------------------------------------

PEER = textwrap.dedent(r'''
    import json, math, sys, threading, time
    import zenoh
    from jsonschema import Draft202012Validator
    from wire import telemetry as tm
    from wire.tracks import encode_track, track_key
    from wire.zenoh_config import make_config

    endpoint, mode, vehicle_id, target_id = sys.argv[1:5]

    _print_lock = threading.Lock()

    def out(**kw):  # called from Zenoh threads too: one whole line at a time
        with _print_lock:
            print(json.dumps(kw), flush=True)

    def wait_matching(pub, timeout=5.0):
        end = time.monotonic() + timeout
        while not getattr(pub.matching_status, "matching", pub.matching_status):
            if time.monotonic() > end:
                out(event="error", error="no matching subscriber")
                sys.exit(3)
            time.sleep(0.01)

    with zenoh.open(make_config(None, connect=endpoint)) as session:
        if mode == "tracks":
            pub = session.declare_publisher(track_key(target_id))
            wait_matching(pub)
            t0 = time.time()
            def good(dt, east):  # roughly 0.9 m east per 0.1 s about the same point
                return encode_track(target_id, t0 + dt, 47.4, 8.5 + east * 1.3e-5, 600.0,
                                    vn_m_s=0.0, ve_m_s=9.0, vd_m_s=0.0)
            def raw(**kw):
                doc = {"target_id": target_id, "stamp_s": t0 - 0.1, "lat_deg": 47.4,
                       "lon_deg": 8.5, "alt_m": 600.0}
                doc.update(kw)
                return json.dumps(doc).encode()
            sequence = [
                good(-0.5, 0.0),                                    # accepted
                b"{not json",                                       # decode_error
                raw(alt_m=None),                                    # schema
                raw(lat_deg=float("nan")),                          # decode_error (NaN)
                encode_track("other-9", t0 - 0.45, 47.4, 8.5, 600.0),  # wrong_target
                good(-0.4, 0.9),                                    # accepted
                good(-0.45, 0.5),                                   # stale_or_reordered
                encode_track(target_id, t0 - 0.3, 47.45, 8.5, 600.0),  # speed (5.5 km)
                raw(stamp_s=t0 - 30.0),                             # too_old
                raw(stamp_s=t0 + 10.0),                             # future
                raw(stamp_s=t0 - 0.25, alt_m=20000.0),              # range
                encode_track(target_id, t0 - 0.25, 47.4, 8.5 + 1.8 * 1.3e-5, 600.0,
                             vn_m_s=0.0, ve_m_s=300.0, vd_m_s=0.0),  # speed (reported)
                good(-0.2, 1.8),                                    # accepted: the last good
            ]
            for payload in sequence:
                pub.put(payload)
            out(event="sent", n=len(sequence), last_good=sequence[-1].decode())
            time.sleep(0.3)
        elif mode == "telemetry":
            validators = {k: Draft202012Validator(tm.schema(k)) for k in ("status", "plan")}
            got = {"status": 0, "plan": 0}
            def on_sample(sample):
                kind = str(sample.key_expr).rsplit("/", 1)[1]
                payload = sample.payload.to_bytes()
                errors = [e.message for e in validators[kind].iter_errors(json.loads(payload))]
                try:
                    doc = (tm.decode_status if kind == "status" else tm.decode_plan)(payload)
                    decoded = True
                except tm.TelemetryError as exc:
                    doc, decoded = {"error": str(exc)}, False
                got[kind] += 1
                out(event="sample", key=str(sample.key_expr), kind=kind,
                    valid=not errors and decoded, errors=errors, doc=doc,
                    nan="NaN" in payload.decode())
            subs = [session.declare_subscriber(tm.status_key(vehicle_id), on_sample),
                    session.declare_subscriber(tm.plan_key(vehicle_id), on_sample)]
            out(event="ready")
            end = time.monotonic() + 6.0
            while time.monotonic() < end and (got["status"] < 3 or got["plan"] < 1):
                time.sleep(0.02)
            for s in subs:
                s.undeclare()
            out(event="done", **got)
        elif mode == "query":
            results = {}
            for selector in (tm.config_key(vehicle_id), "shadowwing/*/config"):
                end = time.monotonic() + 5.0
                while time.monotonic() < end:
                    replies = list(session.get(selector, timeout=1.0))
                    oks = [r.ok for r in replies if r.ok is not None]
                    if oks:
                        results[selector] = [{"key": str(s.key_expr),
                                              "doc": json.loads(s.payload.to_bytes())}
                                             for s in oks]
                        break
                    time.sleep(0.05)
            out(event="replies", results=results)
        elif mode == "cmd":
            pub = session.declare_publisher(tm.cmd_key(vehicle_id))
            wait_matching(pub)
            pub.put(b'{"command": "fly"}')
            pub.put(b"\x00garbage")
            pub.put(tm.encode_command("engage", stamp_s=time.time(), source="peer-test"))
            out(event="sent")
            time.sleep(0.3)
''')


class Peer:
    """The peer process; every line it prints is one JSON event."""

    def __init__(self, script: Path, endpoint: str, mode: str, vehicle_id: str,
                 target_id: str) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, str(script), endpoint, mode, vehicle_id, target_id],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.events: list[dict] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.events.append(json.loads(line))

    def wait_event(self, name: str, timeout: float = 8.0) -> dict:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for e in list(self.events):
                if e["event"] == name:
                    return e
                if e["event"] == "error":
                    raise AssertionError(f"peer: {e}")
            if self.proc.poll() is not None and not self._reader.is_alive():
                break
            time.sleep(0.01)
        raise AssertionError(f"no {name!r} from the peer; events {self.events}, "
                             f"rc {self.proc.poll()}, stderr {self._stderr()}")

    def _stderr(self) -> str:
        if self.proc.poll() is None:
            return "(running)"
        return self.proc.stderr.read()[-2000:]

    def stop(self) -> int | None:
        if self.proc.poll() is None:
            try:
                self.proc.wait(timeout=3.0)
            except subprocess.TimeoutExpired:
                self.proc.terminate()
                try:
                    self.proc.wait(timeout=3.0)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait(timeout=3.0)
        self._reader.join(timeout=2.0)
        self.proc.stdout.close()
        self.proc.stderr.close()
        return self.proc.returncode


RUNNING_CONFIG = {"vehicle": {"id": "mon-1", "flavor": "px4"},
                  "loop": {"slot_s": 0.2, "margin_m": math.nan},
                  "zenoh": {"listen": ["tcp/127.0.0.1:7447"]}}


@pytest.fixture
def daemon(tmp_path):
    """A started ZenohIO listening on a free loopback port, and a peer factory."""
    port = _free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    gate = TrackGateSettings(min_alt_m=-100.0, max_alt_m=5000.0, max_age_s=2.0,
                             max_future_s=0.5, max_speed_m_s=60.0)
    io = ZenohIO(make_config(None, listen=endpoint), "mon-1", "target-1", gate,
                 config_provider=lambda: RUNNING_CONFIG)
    script = tmp_path / "peer.py"
    script.write_text(PEER)
    peers: list[Peer] = []

    def peer(mode: str) -> Peer:
        p = Peer(script, endpoint, mode, "mon-1", "target-1")
        peers.append(p)
        return p

    io.start()
    try:
        yield io, peer
    finally:
        for p in peers:
            p.stop()
        io.stop()


def _wait(predicate, timeout: float = 3.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


def test_tracks_from_a_peer_are_gated_and_the_last_good_kept(daemon):
    io, peer = daemon
    assert io.latest_track() is None and io.tracks_received == 0
    p = peer("tracks")
    sent = p.wait_event("sent")
    assert _wait(lambda: io.tracks_received == sent["n"]), io.counters()
    assert p.stop() == 0
    assert io.tracks_rejected() == {"decode_error": 2, "schema": 1, "wrong_target": 1,
                                    "range": 1, "stale_or_reordered": 1, "too_old": 1,
                                    "future": 1, "speed": 2}
    assert io.tracks_accepted == 3
    track, received_mono = io.latest_track()
    assert track.to_bytes() == sent["last_good"].encode()
    assert 0.0 <= time.monotonic() - received_mono < 5.0
    assert io.counters()["callback_errors"] == 0
    assert io.last_reject().reason == "speed"


def test_status_and_plan_reach_a_peer_and_validate(daemon):
    io, peer = daemon
    p = peer("telemetry")
    p.wait_event("ready")
    now = time.time()
    enu = [[0.0, 0.0, 100.0], [1.8, 0.1, 100.2], [3.6, 0.3, 100.4]]
    plan = tm.encode_plan("mon-1", now, now - 0.1, 0.2, "converged", enu, HOME,
                          forecast_enu=[[20.0, 0.0, 100.0]] * 3, objective_j=42.0,
                          iterations=3)
    status = {"stamp_s": now, "vehicle_id": "mon-1", "state": "engaged",
              "target_id": "target-1", "track_age_s": 0.1, "dist3d_m": math.nan,
              "plan_latency_ms": 55.0, "solve_status": "converged", "deadline_misses": 0,
              "battery_J": None, "setpoints_sent": 10, "link_ok": True,
              "tracks_rejected": io.tracks_rejected()}
    end = time.monotonic() + 6.0
    k = 0
    while time.monotonic() < end and not any(e["event"] == "done" for e in p.events):
        status["stamp_s"] = time.time()
        status["setpoints_sent"] = 10 + k
        assert io.publish_status(status if k % 2 else tm.encode_status(status))
        if k % 3 == 0:
            assert io.publish_plan(plan)
        k += 1
        time.sleep(0.2)  # 5 Hz
    done = p.wait_event("done", timeout=2.0)
    assert done["status"] >= 3 and done["plan"] >= 1
    samples = [e for e in p.events if e["event"] == "sample"]
    assert samples and all(e["valid"] and not e["nan"] for e in samples), samples
    statuses = [e["doc"] for e in samples if e["kind"] == "status"]
    assert {e["key"] for e in samples} == {"shadowwing/mon-1/status", "shadowwing/mon-1/plan"}
    assert all(s["dist3d_m"] is None and s["state"] == "engaged" for s in statuses)
    assert [s["setpoints_sent"] for s in statuses] == sorted(s["setpoints_sent"] for s in statuses)
    plan_doc = next(e["doc"] for e in samples if e["kind"] == "plan")
    assert plan_doc == tm.decode_plan(plan)
    assert io.status_published == k and io.plans_published >= 1


def test_config_query_answers_the_running_config(daemon):
    io, peer = daemon
    p = peer("query")
    results = p.wait_event("replies")["results"]
    expected = {"vehicle": {"id": "mon-1", "flavor": "px4"},
                "loop": {"slot_s": 0.2, "margin_m": None},
                "zenoh": {"listen": ["tcp/127.0.0.1:7447"]}}
    for selector in ("shadowwing/mon-1/config", "shadowwing/*/config"):
        assert results.get(selector) == [{"key": "shadowwing/mon-1/config", "doc": expected}]
    assert io.counters()["config_queries"] >= 2


def test_engage_command_from_a_peer(daemon):
    io, peer = daemon
    assert io.drain_commands() == []
    p = peer("cmd")
    p.wait_event("sent")
    assert _wait(lambda: io.commands_received >= 1 and io.commands_rejected >= 2)
    assert io.drain_commands() == ["engage"]
    assert io.drain_commands() == []
    assert io.commands_rejected == 2 and io.counters()["callback_errors"] == 0


# -- ZenohIO without a peer ------------------------------------------------------------

class _BrokenPayload:
    def to_bytes(self):
        raise RuntimeError("boom")


class _Sample:
    def __init__(self, payload):
        self.payload = payload


class _Bytes:
    def __init__(self, data: bytes):
        self._data = data

    def to_bytes(self):
        return self._data


def test_callbacks_never_raise_and_commands_are_bounded():
    io = ZenohIO(make_config(None, listen=f"tcp/127.0.0.1:{_free_port()}"), "mon-1",
                 "target-1", command_queue_size=2, wall_clock=lambda: T0 + 0.1,
                 monotonic_clock=lambda: 123.0)
    io._on_track(_Sample(_BrokenPayload()))
    io._on_cmd(_Sample(_BrokenPayload()))
    assert io.counters()["callback_errors"] == 2
    io._on_track(_Sample(_Bytes(encode_track("target-1", T0, 47.4, 8.5, 600.0))))
    assert io.latest_track()[1] == 123.0 and io.tracks_accepted == 1
    for cmd in ("engage", "disengage", "engage"):
        io._on_cmd(_Sample(_Bytes(tm.encode_command(cmd))))
    assert io.drain_commands() == ["disengage", "engage"] and io.commands_dropped == 1
    with pytest.raises(ZenohIOError):
        io.publish_status(b"{}")


def test_lifecycle_and_constructor_errors():
    port = _free_port()
    io = ZenohIO(make_config(None, listen=f"tcp/127.0.0.1:{port}"), "mon-1", "target-1")
    io.start()
    other = sub = None
    try:
        assert io.running
        with pytest.raises(ZenohIOError):
            io.start()
        with pytest.raises(tm.TelemetryError, match=r"\(stamp_s\): missing"):
            io.publish_status({"state": "flying"})
        with pytest.raises(TypeError):
            io.publish_plan({"points": []})  # type: ignore[arg-type]
        # A peer still connected and subscribed does not hold up stop().
        other = zenoh.open(make_config(None, connect=f"tcp/127.0.0.1:{port}"))
        sub = other.declare_subscriber("shadowwing/**", lambda _s: None)
        assert _wait(lambda: getattr(io._status_pub.matching_status, "matching",
                                     io._status_pub.matching_status))
    finally:
        t = time.monotonic()
        io.stop()
        stop_s = time.monotonic() - t
        if sub is not None:
            sub.undeclare()
        if other is not None:
            other.close()
    assert stop_s < 1.0 and not io.running
    io.stop()  # idempotent
    with pytest.raises(ZenohIOError):
        io.publish_plan(b"{}")
    config = make_config(None, listen="tcp/127.0.0.1:1")
    with pytest.raises(tm.TelemetryError):
        ZenohIO(config, "mon/1", "target-1")
    with pytest.raises(tm.TelemetryError):
        ZenohIO(config, "mon-1", "target*")
    with pytest.raises(ValueError, match="gate is for"):
        ZenohIO(config, "mon-1", "target-1", TrackGate("target-2"))
