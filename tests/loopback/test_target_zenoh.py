"""sim_bridge.target over real Zenoh on loopback: a publisher subprocess, a subscriber here."""

from __future__ import annotations

import json
import queue
import socket
import subprocess
import sys
import time

import numpy as np
import pymap3d
import pytest
import zenoh

from planner.targets import TargetSpec, TargetTrajectory
from sim_bridge.target import TargetPublisher
from wire.geodesy import DEFAULT_HOME, Home
from wire.tracks import Track, decode_track
from wire.zenoh_config import make_config

SPEED_M_S = 9.0
ALT_M = 100.0


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _subscriber_config(port: int) -> zenoh.Config:
    return zenoh.Config.from_json5(json.dumps({
        "mode": "peer",
        "listen": {"endpoints": []},
        "connect": {"endpoints": [f"tcp/127.0.0.1:{port}"]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
    }))


def _collect(session: zenoh.Session, key: str, seconds: float) -> list[tuple[float, str, bytes]]:
    """(receive time, key, payload) of every sample in a window; the callback only hands over."""
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    sub = session.declare_subscriber(
        key, lambda s: inbox.put((time.monotonic(), str(s.key_expr), s.payload.to_bytes())))
    try:
        time.sleep(seconds)
    finally:
        sub.undeclare()
    out = []
    while not inbox.empty():
        out.append(inbox.get())
    return out


def _to_enu(track: Track, home=DEFAULT_HOME) -> np.ndarray:
    return np.array(pymap3d.geodetic2enu(track.lat_deg, track.lon_deg, track.alt_m,
                                         *Home.of(home).as_tuple()))


def test_subprocess_publisher_rate_and_positions():
    port = _free_port()
    rate_hz = 20.0
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim_bridge.target", "--listen", f"tcp/127.0.0.1:{port}",
         "--rate", str(rate_hz), "--duration", "20", "--speed", str(SPEED_M_S),
         "--heading", "90", "--altitude", str(ALT_M), "--target-id", "tgt-7"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        ready = proc.stdout.readline()
        assert ready.startswith("READY shadowwing/tracks/tgt-7"), (ready, proc.poll())
        with zenoh.open(_subscriber_config(port)) as session:
            _collect(session, "shadowwing/tracks/*", 0.5)  # let the link settle
            samples = _collect(session, "shadowwing/tracks/*", 3.0)
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)
    assert len(samples) >= 10
    span = samples[-1][0] - samples[0][0]
    measured_hz = (len(samples) - 1) / span
    assert measured_hz == pytest.approx(rate_hz, rel=0.15)
    tracks = [decode_track(payload) for _, _, payload in samples]  # schema-valid or raises
    assert {key for _, key, _ in samples} == {"shadowwing/tracks/tgt-7"}
    stamps = np.array([t.stamp_s for t in tracks])
    assert np.all(np.diff(stamps) > 0)
    assert abs(stamps[-1] - time.time()) < 10.0  # Unix time
    enu = np.array([_to_enu(t) for t in tracks])
    # Linear target due east from home: on the line, at the right altitude ...
    np.testing.assert_allclose(enu[:, 1], 0.0, atol=0.05)
    np.testing.assert_allclose(enu[:, 2], ALT_M, atol=0.05)
    # ... and where it should be at its mission time: x / speed = stamp - epoch.
    epoch = stamps - enu[:, 0] / SPEED_M_S
    assert np.ptp(epoch) < 0.01
    for t in tracks:
        assert (t.ve_m_s, t.vn_m_s, t.vd_m_s) == pytest.approx((SPEED_M_S, 0.0, 0.0), abs=1e-6)
        assert t.pos_sigma_m == 0.0


def test_in_process_publisher_clock_noise_dropouts_and_stop():
    port = _free_port()
    traj = TargetTrajectory(TargetSpec(kind="sinusoid"), 60.0)
    mission = {"t": 0.0}

    def clock() -> float:  # a 4x sped-up mission clock
        mission["t"] = 4.0 * (time.monotonic() - t0)
        return mission["t"]

    t0 = time.monotonic()
    pub = TargetPublisher(traj, DEFAULT_HOME, listen=f"tcp/127.0.0.1:{port}", rate_hz=50.0,
                          target_id="noisy", seed=3, clock=clock, noise_sigma_m=2.0,
                          dropout_prob=0.3)
    try:
        pub.start()
        with pytest.raises(RuntimeError):
            pub.start()
        with zenoh.open(_subscriber_config(port)) as session:
            _collect(session, "shadowwing/tracks/noisy", 0.3)
            samples = _collect(session, "shadowwing/tracks/noisy", 2.0)
    finally:
        pub.stop()
    pub.stop()  # idempotent
    assert not pub.running
    assert pub.published > 0 and pub.dropped > 0
    ratio = pub.dropped / (pub.published + pub.dropped)
    assert 0.15 < ratio < 0.45
    tracks = [decode_track(p) for _, _, p in samples]
    assert len(tracks) >= 20
    epoch = pub.epoch_s
    residual = []
    for t in tracks:
        truth = traj.position_m(t.stamp_s - epoch)
        residual.append(_to_enu(t)[:2] - truth[:2])
        assert t.pos_sigma_m == 2.0
    residual = np.array(residual)
    assert np.all(np.abs(residual) < 10.0)  # 5 sigma
    assert 1.0 < np.std(residual) < 3.5
    stamp_rate = (tracks[-1].stamp_s - tracks[0].stamp_s) / (samples[-1][0] - samples[0][0])
    assert stamp_rate == pytest.approx(4.0, rel=0.1)  # stamps follow the mission clock


def test_seeded_samples_are_deterministic_and_config_helper():
    traj = TargetTrajectory(TargetSpec(kind="random", seed=2), 30.0)
    a = TargetPublisher(traj, DEFAULT_HOME, seed=9, noise_sigma_m=1.0)
    b = TargetPublisher(traj, DEFAULT_HOME, seed=9, noise_sigma_m=1.0)
    c = TargetPublisher(traj, DEFAULT_HOME, seed=10, noise_sigma_m=1.0)
    sa = [a.sample_at(0.1 * k) for k in range(20)]
    assert sa == [b.sample_at(0.1 * k) for k in range(20)]
    assert sa != [c.sample_at(0.1 * k) for k in range(20)]
    exact = a.sample_at(5.0, noise=False)
    np.testing.assert_allclose(_to_enu(exact), traj.position_m(5.0), atol=1e-3)
    with pytest.raises(ValueError):
        TargetPublisher(traj, DEFAULT_HOME, dropout_prob=1.0)
    with pytest.raises(ValueError):
        TargetPublisher(traj, DEFAULT_HOME, target_id="bad/id")

    config = make_config(None, listen="tcp/127.0.0.1:1234", connect=None)
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False
    assert json.loads(config.get_json("scouting/gossip/enabled")) is False
    assert json.loads(config.get_json("listen/endpoints")) == ["tcp/127.0.0.1:1234"]
    assert json.loads(config.get_json("mode")) == "peer"
    both = make_config(None, connect="tcp/127.0.0.1:1,tcp/127.0.0.1:2")
    assert json.loads(both.get_json("connect/endpoints")) == ["tcp/127.0.0.1:1",
                                                              "tcp/127.0.0.1:2"]
    assert json.loads(both.get_json("listen/endpoints")) == []
    with pytest.raises(ValueError):
        make_config(None, listen="127.0.0.1:7447")
