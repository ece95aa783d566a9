"""The reliability tests' harnesses: a daemon flight on loopback (simulator, daemon,
Zenoh router) with its record, and a Zenoh bus watching every track key."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
from pathlib import Path

from service.daemon.record import read_record
from service.demo.config import CRUISE_PARAM, START_MODE, client_config, daemon_config, free_port
from service.demo.hub import Hub
from service.demo.processes import stop_child
from service.demo.summary import read_truth
from service.scenario_files import load_scenario
from sim_bridge.airframes import airframe as sim_airframe
from support.loopback import child_env, wait_until
from wire.telemetry import cmd_key, encode_command
from wire.tracks import Track, TrackError, decode_track, track_key


class Flight:
    """Hub + daemon + sim (with faults) as the demo runs them, driven by the test."""

    def __init__(self, out: Path, flavor: str = "ardupilot", faults: tuple[str, ...] = (),
                 auto_engage: bool = True, extra_toml: str = "", seed: int = 1) -> None:
        self.out, self.flavor, self.faults = out, flavor, faults
        self.scenario = load_scenario("demo")
        self.mport = free_port(socket.SOCK_DGRAM)
        self.hub = Hub(None, free_port(socket.SOCK_STREAM))
        self.zfile = out / "zenoh-client.json5"
        self.zfile.write_text(client_config(self.hub.connect))
        self.capacity_j = sim_airframe("paper").battery_capacity_j
        cfg = daemon_config(self.scenario, flavor, self.mport, str(self.zfile), None,
                            self.capacity_j)
        if not auto_engage:
            cfg = cfg.replace("auto_engage = true", "auto_engage = false")
        (out / "daemon.toml").write_text(cfg + extra_toml)
        self.seed = seed
        self.procs: list[subprocess.Popen] = []
        self._logs: list = []
        self.daemon: subprocess.Popen | None = None
        self.sim: subprocess.Popen | None = None
        self.statuses: list[dict] = []

    def _start(self, name: str, args: list[str]) -> subprocess.Popen:
        log = open(self.out / f"{name}.log", "a")  # noqa: SIM115 - closed in stop()
        self._logs.append(log)
        p = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, env=child_env(),
                             cwd=self.out)
        self.procs.append(p)
        return p

    def start_daemon(self) -> None:
        self.daemon = self._start("daemon", [sys.executable, "-m", "service.cli", "run",
                                             "--config", str(self.out / "daemon.toml"),
                                             "--record", str(self.out / "record")])

    def start(self) -> Flight:
        self.start_daemon()
        args = [sys.executable, "-m", "service.cli", "sim", "--flavor", self.flavor,
                "--mavlink", f"udpout:127.0.0.1:{self.mport}", "--scenario", "demo",
                "--zenoh-config", str(self.zfile), "--airborne", "--airframe", "paper",
                "--start-mode", START_MODE[self.flavor], "--param",
                f"{CRUISE_PARAM[self.flavor]}={self.scenario.target.speed_m_s}",
                "--truth-log", str(self.out / "truth.csv"), "--fault-anchor", "command-mode",
                "--fault-seed", str(self.seed), "--fault-log", str(self.out / "faults.json")]
        for spec in self.faults:
            args += ["--fault", spec]
        self.sim = self._start("sim", args)
        return self

    def status(self) -> dict:
        s = self.hub.latest()
        if s and (not self.statuses or self.statuses[-1].get("stamp_s") != s.get("stamp_s")):
            self.statuses.append(s)
        return s

    def wait_state(self, states: tuple[str, ...], timeout_s: float) -> bool:
        return bool(wait_until(lambda: self.status().get("state") in states, timeout_s))

    def engage(self) -> None:
        self.hub.session.put(cmd_key("monitor-1"), encode_command("engage", time.time(), "test"))

    def fly(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.status()
            for p in (self.daemon, self.sim):
                assert p is None or p.poll() is None, self.logs()
            time.sleep(0.2)

    def logs(self) -> str:
        return "\n".join(f"--- {n}\n" + (self.out / f"{n}.log").read_text(errors="replace")[-3000:]
                         for n in ("daemon", "sim") if (self.out / f"{n}.log").exists())

    def stop(self) -> None:
        for p in self.procs:
            stop_child(p)
        for log in self._logs:
            log.close()
        self.hub.close()

    # -- results --------------------------------------------------------------------
    def record(self) -> list[dict]:
        return read_record(self.out / "record")

    def slots(self) -> list[dict]:
        return [ln for ln in self.record() if ln.get("kind") == "slot"]

    def footer(self) -> dict:
        return next(ln for ln in self.record() if ln.get("kind") == "footer")["summary"]

    def fault_log(self) -> dict:
        return json.loads((self.out / "faults.json").read_text())

    def anchor_unix_s(self) -> float:
        ev = next(e for e in self.fault_log()["events"] if e["event"] == "anchor")
        return float(ev["unix_s"])

    def truth(self) -> dict:
        return read_truth(self.out / "truth.csv")


class TrackBus:
    """A subscriber on every target's key (``shadowwing/tracks/*``) at the flight's
    router: arrivals by key, with their Unix times, and the simulator's latest track of
    ``target-1`` (samples the test published itself are told apart by their stamps)."""

    def __init__(self, session) -> None:
        import threading

        self._lock = threading.Lock()
        self.arrivals: dict[str, list[float]] = {}
        self.own_stamps: set[float] = set()
        self.latest: tuple[Track, float] | None = None  # (sim track, monotonic arrival)
        self._sub = session.declare_subscriber("shadowwing/tracks/*", self._on_sample)

    def _on_sample(self, sample) -> None:
        key, now = str(sample.key_expr), time.time()
        track = None
        if key == track_key("target-1"):
            try:
                track = decode_track(sample.payload.to_bytes())
            except TrackError:
                pass
        with self._lock:
            self.arrivals.setdefault(key, []).append(now)
            if track is not None and track.target_id == "target-1" and \
                    track.stamp_s not in self.own_stamps and track.has_velocity and \
                    (self.latest is None or track.stamp_s > self.latest[0].stamp_s):
                self.latest = (track, time.monotonic())

    def count(self, key: str, t0: float, t1: float) -> int:
        with self._lock:
            return sum(1 for t in self.arrivals.get(key, []) if t0 < t <= t1)

    def close(self) -> None:
        self._sub.undeclare()
