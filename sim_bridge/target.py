"""The stand-in target UAV: flies ``planner.targets.TargetTrajectory`` and publishes it as
tracks over Zenoh at the rate, noise and rounding of its ``target.track_source``
(docs/simulator.md, *The target*). ``python -m sim_bridge.target --help`` runs it alone.
"""

from __future__ import annotations

import argparse
import logging
import math
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import zenoh

from planner.targets import TARGET_KINDS, TRACK_SOURCES, TargetSpec, TargetTrajectory
from wire.geodesy import DEFAULT_HOME, GeodesyError, Home, to_geodetic
from wire.tracks import Track, TrackError, track_key
from wire.zenoh_config import make_config

log = logging.getLogger(__name__)

# 95 % bound -> 1-sigma: a circular 2-D Gaussian holds 95 % within 2.448 sigma, a 1-D
# one within 1.960 sigma
_R95_2D = math.sqrt(-2.0 * math.log(0.05))
_R95_1D = 1.959964


@dataclass(frozen=True)
class TrackSource:
    """How the target reports itself: rate, noise (1-sigma) and message rounding."""

    name: str
    rate_hz: float
    pos_sigma_m: float  # per horizontal axis
    alt_sigma_m: float = 0.0
    vel_sigma_m_s: float = 0.0  # per horizontal axis
    vz_sigma_m_s: float = 0.0
    remote_id_rounding: bool = False  # the F3411 Location message's resolutions


def track_source(spec: TargetSpec) -> TrackSource:
    """The source profile a ``[target]`` table asks for (docs/simulator.md)."""
    if spec.track_source == "remote-id":
        speed = spec.remote_id_speed_accuracy_m_s
        return TrackSource("remote-id", 1.0,
                           pos_sigma_m=spec.remote_id_horizontal_accuracy_m / _R95_2D,
                           alt_sigma_m=spec.remote_id_vertical_accuracy_m / _R95_1D,
                           vel_sigma_m_s=speed / _R95_2D, vz_sigma_m_s=speed / _R95_1D,
                           remote_id_rounding=True)
    return TrackSource("cooperative", 10.0, pos_sigma_m=spec.cooperative_sigma_m)


def _round_remote_id(stamp_s: float, alt_m: float, vel: np.ndarray) -> tuple[float, ...]:
    """Stamp, altitude and velocity (east, north, up) at the resolutions of the Remote ID
    Location message (opendroneid-core-c, libopendroneid/opendroneid.c): time 0.1 s,
    altitude 0.5 m, speed 0.25 m/s (0.75 m/s above 63.75), direction 1 deg, climb 0.5 m/s."""
    stamp = math.floor(stamp_s * 10.0 + 1e-6) / 10.0
    alt = round(alt_m / 0.5) * 0.5
    speed = float(math.hypot(vel[0], vel[1]))
    speed = round(speed / 0.25) * 0.25 if speed <= 63.75 else \
        63.75 + round((speed - 63.75) / 0.75) * 0.75
    direction = math.radians(round(math.degrees(math.atan2(vel[0], vel[1]))) % 360)
    climb = round(float(vel[2]) / 0.5) * 0.5
    return stamp, alt, speed * math.sin(direction), speed * math.cos(direction), climb


class TargetPublisher:
    """Publishes a target trajectory as tracks on its own thread, at the rate and with
    the noise of the trajectory spec's ``track_source`` unless told otherwise."""

    def __init__(self, trajectory: TargetTrajectory, home: Home | tuple[float, float, float],
                 zenoh_config: str | None = None, listen: str | None = None,
                 connect: str | None = None, rate_hz: float | None = None,
                 target_id: str = "target-1", seed: int = 0,
                 clock: Callable[[], float] | None = None, noise_sigma_m: float | None = None,
                 dropout_prob: float = 0.0, faults=None,
                 open_session: Callable[[zenoh.Config], zenoh.Session] | None = None) -> None:
        source = track_source(trajectory.spec)
        if noise_sigma_m is not None:
            source = replace(source, pos_sigma_m=float(noise_sigma_m))
        rate_hz = source.rate_hz if rate_hz is None else rate_hz
        noise_sigma_m = source.pos_sigma_m
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz!r}")
        if not noise_sigma_m >= 0:
            raise ValueError(f"noise_sigma_m must be >= 0, got {noise_sigma_m!r}")
        if not 0 <= dropout_prob < 1:
            raise ValueError(f"dropout_prob must be in [0, 1), got {dropout_prob!r}")
        self.trajectory = trajectory
        self._home = Home.of(home)  # GeodesyError (a ValueError) if not a valid home
        self.home = self._home.as_tuple()
        self.zenoh_config = zenoh_config
        self.listen = listen
        self.connect = connect
        self.rate_hz = float(rate_hz)
        self.target_id = target_id
        self.key = track_key(target_id)
        self.seed = int(seed)
        self.source = source
        self.dropout_prob = float(dropout_prob)
        self._open = open_session or zenoh.open  # a test passes a recording stand-in
        self._rng = np.random.default_rng(self.seed)
        self.faults = faults  # sim_bridge.faults.FaultInjector, or None
        self._peer_lost = False  # the zenoh-peer-loss fault closed our session
        self._user_clock = clock
        self._clock: Callable[[], float] = clock or (lambda: 0.0)
        self._epoch_s = 0.0
        self._session: zenoh.Session | None = None
        self._publisher: zenoh.Publisher | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self.published = 0
        self.dropped = 0
        self.last_error: str | None = None
        # Fail here, not on the thread, for a bad target_id or home.
        self.sample_at(0.0, noise=False).to_bytes()

    # -- pure part -------------------------------------------------------------------
    def sample_at(self, t_s: float, noise: bool = True) -> Track:
        """The track of mission time t_s (noise drawn from the seeded generator)."""
        pos = np.asarray(self.trajectory.position_m(t_s), dtype=float)
        vel = np.asarray(self.trajectory.velocity_m_s(t_s), dtype=float)
        east, north, up = float(pos[0]), float(pos[1]), float(pos[2])
        src = self.source
        if noise and src.pos_sigma_m > 0:
            de, dn = self._rng.normal(0.0, src.pos_sigma_m, size=2)
            east, north = east + float(de), north + float(dn)
        if noise and src.alt_sigma_m > 0:
            up += float(self._rng.normal(0.0, src.alt_sigma_m))
        if noise and (src.vel_sigma_m_s > 0 or src.vz_sigma_m_s > 0):
            sig = np.array([src.vel_sigma_m_s, src.vel_sigma_m_s, src.vz_sigma_m_s])
            vel = vel + self._rng.normal(0.0, 1.0, size=3) * sig
        lat, lon, alt = to_geodetic(self._home, east, north, up)
        stamp = self._epoch_s + float(t_s)
        ve, vn, vu = float(vel[0]), float(vel[1]), float(vel[2])
        if src.remote_id_rounding:
            stamp, alt, ve, vn, vu = _round_remote_id(stamp, float(alt), vel)
        return Track(target_id=self.target_id, stamp_s=stamp,
                     lat_deg=float(lat), lon_deg=float(lon), alt_m=float(alt),
                     vn_m_s=vn, ve_m_s=ve, vd_m_s=-vu, pos_sigma_m=src.pos_sigma_m)

    # -- lifecycle -------------------------------------------------------------------
    @property
    def epoch_s(self) -> float:
        """Unix time of mission time 0 (set by start()); stamp_s = epoch_s + mission t."""
        return self._epoch_s

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> None:
        """Open the Zenoh session and start publishing (raises zenoh.ZError on failure)."""
        with self._lock:
            if self._thread is not None:
                raise RuntimeError("TargetPublisher already started")
            if self._user_clock is None:
                t0 = time.monotonic()
                self._clock = lambda: time.monotonic() - t0
            self._epoch_s = time.time() - self._clock()
            config = make_config(self.zenoh_config, self.listen, self.connect)
            self._session = self._open(config)
            try:
                self._publisher = self._session.declare_publisher(
                    self.key, encoding=zenoh.Encoding.APPLICATION_JSON)
            except Exception:
                self._session.close()
                self._session = None
                raise
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name=f"target-{self.target_id}",
                                            daemon=True)
            self._thread.start()

    def stop(self) -> None:
        """Stop the thread, undeclare and close the session. Idempotent."""
        with self._lock:
            self._stop.set()
            thread, self._thread = self._thread, None
            if thread is not None and thread is not threading.current_thread():
                thread.join(timeout=5.0)
            publisher, self._publisher = self._publisher, None
            session, self._session = self._session, None
            for closer in (publisher.undeclare if publisher else None,
                           session.close if session else None):
                if closer is None:
                    continue
                try:
                    closer()
                except Exception as exc:  # closing must not fail the caller's shutdown
                    log.warning("target publisher: error while closing: %s", exc)

    def __enter__(self) -> TargetPublisher:
        self.start()
        return self

    def __exit__(self, *_exc: object) -> None:
        self.stop()

    # -- the thread ------------------------------------------------------------------
    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        next_tick = time.monotonic()
        while not self._stop.is_set():
            try:
                self._tick()
            except (TrackError, zenoh.ZError) as exc:
                self.last_error = str(exc)
                log.error("target publisher: %s", exc)
            next_tick += period
            delay = next_tick - time.monotonic()
            if delay < -period:  # fell behind (suspended?): do not burst to catch up
                next_tick = time.monotonic()
                delay = 0.0
            if delay > 0:
                self._stop.wait(delay)

    def _tick(self) -> None:
        t = self._clock()
        if self.faults is not None and self._peer_fault(t):
            return
        publisher = self._publisher
        if publisher is None:
            return
        if self.dropout_prob > 0 and self._rng.random() < self.dropout_prob:
            self.dropped += 1
            return
        track = self.sample_at(t)
        payloads = [track.to_bytes()] if self.faults is None else self.faults.tracks(t, track)
        for payload in payloads:
            publisher.put(payload)
            self.published += 1

    def _peer_fault(self, t_s: float) -> bool:
        """The zenoh-peer-loss fault: close the session while it lasts, reopen after.
        True while the peer is gone (nothing published)."""
        down = self.faults.zenoh_down(t_s)
        if down and not self._peer_lost:
            self._peer_lost = True
            publisher, self._publisher = self._publisher, None
            session, self._session = self._session, None
            for closer in (publisher.undeclare if publisher else None,
                           session.close if session else None):
                if closer is not None:
                    try:
                        closer()
                    except Exception as exc:  # noqa: BLE001 - injected loss, keep going
                        log.warning("target publisher: closing for the fault: %s", exc)
        elif not down and self._peer_lost and not self._stop.is_set():
            session = self._open(make_config(self.zenoh_config, self.listen, self.connect))
            self._session = session
            self._publisher = session.declare_publisher(
                self.key, encoding=zenoh.Encoding.APPLICATION_JSON)
            self._peer_lost = False
        return self._peer_lost


# -- stand-alone entry point ---------------------------------------------------------

def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m sim_bridge.target",
                                description="Publish a simulated target's tracks over Zenoh.")
    p.add_argument("--config", help="Zenoh JSON5 config file")
    p.add_argument("--listen", help="endpoint(s) to listen on, e.g. tcp/127.0.0.1:7447")
    p.add_argument("--connect", help="endpoint(s) to connect to")
    p.add_argument("--rate", type=float, default=None,
                   help="publish rate, Hz (default: the source's, 10 or 1)")
    p.add_argument("--duration", type=float, default=None,
                   help="seconds to run (default: until SIGINT/SIGTERM)")
    p.add_argument("--target-id", default="target-1")
    p.add_argument("--kind", choices=[k for k in TARGET_KINDS  # those without waypoints
                                      if k not in ("waypoints", "patrol", "multirotor")],
                   default="linear")
    p.add_argument("--speed", type=float, default=9.0, help="m/s")
    p.add_argument("--heading", type=float, default=90.0, help="deg clockwise from north")
    p.add_argument("--altitude", type=float, default=100.0, help="m above home")
    p.add_argument("--home", default=None, metavar="LAT_DEG,LON_DEG,ALT_M",
                   help="home, altitude AMSL (default: wire.geodesy.DEFAULT_HOME)")
    p.add_argument("--noise", type=float, default=None,
                   help="horizontal position noise sigma, m (default: the source's)")
    p.add_argument("--source", choices=TRACK_SOURCES, default="cooperative",
                   help="track source profile (docs/simulator.md)")
    p.add_argument("--dropout", type=float, default=0.0, help="probability of a skipped tick")
    p.add_argument("--seed", type=int, default=0)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        home = Home.parse(args.home) if args.home is not None else DEFAULT_HOME
    except GeodesyError as exc:
        parser.error(f"argument --home: {exc}")
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    spec = TargetSpec(kind=args.kind, speed_m_s=args.speed, heading_deg=args.heading,
                      altitude_m=args.altitude, seed=args.seed, track_source=args.source)
    trajectory = TargetTrajectory(spec, args.duration or 600.0)
    publisher = TargetPublisher(trajectory, home, zenoh_config=args.config,
                                listen=args.listen, connect=args.connect, rate_hz=args.rate,
                                target_id=args.target_id, seed=args.seed,
                                noise_sigma_m=args.noise, dropout_prob=args.dropout)
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    publisher.start()
    print(f"READY {publisher.key}", flush=True)
    try:
        done.wait(args.duration)
    finally:
        publisher.stop()
    print(f"STOPPED published={publisher.published} dropped={publisher.dropped}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
