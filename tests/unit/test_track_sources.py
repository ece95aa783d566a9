"""The simulated target's track sources: cooperative link and Remote ID (sim_bridge/target.py).

No network: the statistics come from ``sample_at``; the rate from the publishing thread
writing into a recording stand-in for the Zenoh session.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest

from planner.targets import TargetSpec, TargetTrajectory
from service.daemon.track_gate import TrackGate
from sim_bridge.target import TargetPublisher, track_source
from wire.geodesy import DEFAULT_HOME, to_local
from wire.tracks import decode_track

R95_2D = math.sqrt(-2.0 * math.log(0.05))


def _trajectory(**keys) -> TargetTrajectory:
    spec = TargetSpec(kind="loiter", speed_m_s=14.0, loiter_radius_m=60.0, **keys)
    return TargetTrajectory(spec, 400.0)


def _errors(pub: TargetPublisher, times: np.ndarray):
    """Position (east, north, up) and velocity (east, north, up) errors of noisy tracks."""
    pos, vel = [], []
    truth_p = pub.trajectory.position_m(times)
    truth_v = pub.trajectory.velocity_m_s(times)
    for k, t in enumerate(times):
        tr = pub.sample_at(float(t))
        pos.append(np.array(to_local(DEFAULT_HOME, tr.lat_deg, tr.lon_deg, tr.alt_m))
                   - truth_p[k])
        vel.append(np.array([tr.ve_m_s, tr.vn_m_s, -tr.vd_m_s]) - truth_v[k])
    return np.array(pos), np.array(vel)


def test_the_two_profiles():
    coop = track_source(TargetSpec())
    rid = track_source(TargetSpec(track_source="remote-id", remote_id_horizontal_accuracy_m=10.0))
    assert (coop.rate_hz, coop.pos_sigma_m, coop.remote_id_rounding) == (10.0, 0.0, False)
    assert rid.rate_hz == 1.0 and rid.remote_id_rounding
    assert rid.pos_sigma_m == pytest.approx(10.0 / R95_2D)


def test_cooperative_default_is_exact_and_its_sigma_is_honoured():
    times = np.arange(0.0, 200.0, 0.1)
    exact = TargetPublisher(_trajectory(), DEFAULT_HOME, seed=1)
    pos, vel = _errors(exact, times[:200])
    assert np.abs(pos).max() < 1e-6 and np.abs(vel).max() < 1e-9
    noisy = TargetPublisher(_trajectory(cooperative_sigma_m=1.5), DEFAULT_HOME, seed=1)
    pos, vel = _errors(noisy, times)
    assert np.std(pos[:, 0]) == pytest.approx(1.5, rel=0.06)
    assert np.std(pos[:, 1]) == pytest.approx(1.5, rel=0.06)
    assert np.abs(pos[:, 2]).max() < 1e-6 and np.abs(vel).max() < 1e-9
    assert noisy.sample_at(1.0).pos_sigma_m == 1.5


def test_remote_id_noise_matches_its_accuracy_categories():
    pub = TargetPublisher(_trajectory(track_source="remote-id"), DEFAULT_HOME, seed=4)
    times = np.arange(0.0, 2000.0, 1.0)
    pos, vel = _errors(pub, times)
    sigma = 3.0 / R95_2D
    assert np.std(pos[:, 0]) == pytest.approx(sigma, rel=0.06)
    assert np.std(pos[:, 1]) == pytest.approx(sigma, rel=0.06)
    # 95 % of the horizontal errors inside the category's 3 m
    assert np.mean(np.hypot(pos[:, 0], pos[:, 1]) < 3.0) == pytest.approx(0.95, abs=0.02)
    # altitude: N(0, (3 / 1.96)^2) plus the message's 0.5 m rounding (variance 0.5^2 / 12)
    assert np.std(pos[:, 2]) == pytest.approx(math.hypot(3.0 / 1.96, 0.5 / math.sqrt(12)),
                                              rel=0.06)
    # velocity: the 1 m/s category, plus rounding to 0.25 m/s and to the degree
    assert np.std(vel[:, 0]) == pytest.approx(1.0 / R95_2D, rel=0.12)
    assert np.std(vel[:, 1]) == pytest.approx(1.0 / R95_2D, rel=0.12)
    assert np.std(vel[:, 2]) == pytest.approx(math.hypot(1.0 / 1.96, 0.5 / math.sqrt(12)),
                                              rel=0.08)
    assert np.abs(np.mean(pos, axis=0)).max() < 0.1  # unbiased


def test_remote_id_values_carry_the_message_resolutions():
    pub = TargetPublisher(_trajectory(track_source="remote-id"), DEFAULT_HOME, seed=2)
    for t in np.arange(0.0, 40.0, 1.0) + 0.037:
        tr = pub.sample_at(float(t))
        assert tr.stamp_s * 10 == pytest.approx(round(tr.stamp_s * 10), abs=1e-6)
        assert pub.epoch_s + t - 0.1 < tr.stamp_s <= pub.epoch_s + t
        assert tr.alt_m * 2 == pytest.approx(round(tr.alt_m * 2), abs=1e-9)
        speed = math.hypot(tr.ve_m_s, tr.vn_m_s)
        assert speed * 4 == pytest.approx(round(speed * 4), abs=1e-9)
        direction = math.degrees(math.atan2(tr.ve_m_s, tr.vn_m_s))
        assert direction == pytest.approx(round(direction), abs=1e-6)
        assert tr.vd_m_s * 2 == pytest.approx(round(tr.vd_m_s * 2), abs=1e-9)


def test_the_same_seed_gives_the_same_tracks():
    traj = _trajectory(track_source="remote-id")
    a, b = (TargetPublisher(traj, DEFAULT_HOME, seed=9) for _ in range(2))
    c = TargetPublisher(traj, DEFAULT_HOME, seed=10)
    ta = [a.sample_at(float(t)) for t in range(30)]
    assert ta == [b.sample_at(float(t)) for t in range(30)]
    assert ta != [c.sample_at(float(t)) for t in range(30)]


class _Recorder:
    """Stands in for a zenoh session and publisher: records each put with its time."""

    def __init__(self) -> None:
        self.puts: list[tuple[float, bytes]] = []
        self.closed = threading.Event()

    def declare_publisher(self, _key, **_kw):
        return self

    def put(self, payload: bytes) -> None:
        self.puts.append((time.monotonic(), payload))

    def undeclare(self) -> None:
        pass

    def close(self) -> None:
        self.closed.set()


@pytest.mark.parametrize("source, window_s, rate_hz", [("remote-id", 3.5, 1.0),
                                                        ("cooperative", 1.5, 10.0)])
def test_the_publisher_runs_at_the_source_rate(source, window_s, rate_hz):
    rec = _Recorder()
    pub = TargetPublisher(_trajectory(track_source=source), DEFAULT_HOME,
                          open_session=lambda _config: rec)
    assert pub.rate_hz == rate_hz
    pub.start()
    try:
        time.sleep(window_s)
    finally:
        pub.stop()
    assert rec.closed.is_set()
    expected = int(window_s * rate_hz) + 1  # a put at t = 0, then one per period
    assert expected - 1 <= len(rec.puts) <= expected + 1
    tracks = [decode_track(p) for _, p in rec.puts]
    stamps = np.diff([tr.stamp_s for tr in tracks])
    assert np.median(stamps) == pytest.approx(1.0 / rate_hz, abs=0.12 / rate_hz)


def test_the_daemon_gate_admits_remote_id_at_1_hz():
    pub = TargetPublisher(_trajectory(track_source="remote-id"), DEFAULT_HOME, seed=3)
    gate = TrackGate("target-1")
    for t in range(120):
        tr = pub.sample_at(float(t))
        verdict = gate.check(tr, now_s=pub.epoch_s + t + 0.05)
        assert verdict.accepted, verdict.detail
