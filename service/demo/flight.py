"""The demo's flight: starts the ``--load`` processes, the dashboard, the daemon and the
simulator, waits for the engagement and the requested duration (or a crash, or a signal),
then stops them all in order, each stop guarded so that one failing still stops the rest."""

from __future__ import annotations

import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from service.demo.display import progress
from service.demo.hub import Hub
from service.demo.processes import (
    Child,
    Interrupted,
    Signals,
    kill_group,
    last_line,
    stop_child,
    wait_line,
)
from service.demo.sched import process_tree_nices

ENGAGE_TIMEOUT_S = 90.0
# ``--load N``: N of these, the video pipeline's stand-in (a core each, when they get it)
BUSY_LOOP = "while True:\n    pass\n"


@dataclass(frozen=True)
class FlightPlan:
    """What to run: the commands, their environment and output directory, and when to end."""

    out: Path
    daemon_cmd: list[str]
    daemon_new_session: bool  # a session of its own (its own autogroup: sched_command)
    sim_cmd: list[str]
    env: dict[str, str]
    load_n: int
    dashboard: str | None  # the dashboard's listen address, None for no dashboard
    zenoh_file: Path
    duration_s: float
    quiet: bool
    banner: str  # the line that opens the flight (unless quiet)


@dataclass(frozen=True)
class Flown:
    """How the processes ran: ``t0`` (monotonic) is when the flight began."""

    t0: float
    problems: list[str]
    daemon_rc: int | None
    daemon_stop_s: float
    sim_rc: int | None
    status_messages: int
    router_tracks_seen: int
    nices: dict[str, Any]


def _start_dashboard(listen: str, zenoh_file: Path, out: Path,
                     env: dict[str, str]) -> tuple[subprocess.Popen, Any]:
    """``shadowwing dashboard`` as a client of the flight's router; (process, its log)."""
    log_file = open(out / "dashboard.log", "w")  # noqa: SIM115 - closed by the caller
    proc = Child([sys.executable, "-m", "service.cli", "dashboard",
                  "--zenoh-config", str(zenoh_file), "--listen", listen], log_file, env)
    return proc, log_file


def _dashboard_url(out: Path, proc: subprocess.Popen) -> str | None:
    """The URL the dashboard printed, or None if it did not come up."""
    log_path = out / "dashboard.log"
    if wait_line(log_path, "shadowwing dashboard: http", proc, 20.0):
        line = next(ln for ln in log_path.read_text().splitlines()
                    if "shadowwing dashboard: http" in ln)
        return line.split("shadowwing dashboard: ", 1)[1].strip()
    return None


def _watch(plan: FlightPlan, hub: Hub, daemon: subprocess.Popen, sim: subprocess.Popen,
           t0: float, problems: list[str], nices: dict[str, Any]) -> None:
    """Until the daemon has been engaged ``duration_s`` (or a process exits, or the
    engagement times out); fills ``nices`` (what the daemon's processes ran with) on the
    way, so that a flight interrupted later keeps them."""
    out = plan.out
    if not wait_line(out / "sim.log", "shadowwing sim: ready", sim, 60.0):
        problems.append("the simulator did not start (see sim.log)")
    engaged_at = None
    last_print = 0.0
    while not problems:
        time.sleep(0.2)
        now = time.monotonic()
        if daemon.poll() is not None:
            problems.append(f"the daemon exited with {daemon.returncode}: "
                            f"{last_line(out / 'daemon.log')} (daemon.log)")
            break
        if sim.poll() is not None:
            problems.append(f"the simulator exited with {sim.returncode}: "
                            f"{last_line(out / 'sim.log')} (sim.log)")
            break
        state = hub.latest().get("state")
        if engaged_at is None and state in ("engaged", "fallback"):
            engaged_at = now
        if engaged_at is None and now - t0 > ENGAGE_TIMEOUT_S:
            problems.append(f"never engaged within {ENGAGE_TIMEOUT_S:g} s")
            break
        if engaged_at is not None and not nices and now - engaged_at >= 2.0:
            nices.update(process_tree_nices(daemon.pid))  # the worker is up once engaged
        if engaged_at is not None and now - engaged_at >= plan.duration_s:
            break
        if now - last_print >= 2.0:
            progress(hub, t0, plan.quiet)
            last_print = now


def fly(plan: FlightPlan, hub: Hub, signals: Signals) -> Flown:
    """The flight, from the first process started to the last stopped; closes ``hub``.
    ``signals`` are installed here: a SIGTERM / SIGINT ends the flight early."""
    out, env = plan.out, plan.env
    sim = daemon = None
    sim_log = open(out / "sim.log", "w")  # noqa: SIM115
    daemon_log = open(out / "daemon.log", "w")  # noqa: SIM115
    t0 = time.monotonic()
    problems: list[str] = []
    dash = dash_log = None
    daemon_rc = sim_rc = None
    daemon_stop_s = 0.0
    load: list[subprocess.Popen] = []
    nices: dict[str, Any] = {}
    try:
        signals.install()
        for _ in range(plan.load_n):  # the competing load, before the flight
            with signals.held():
                load.append(Child([sys.executable, "-c", BUSY_LOOP], subprocess.DEVNULL, env))
        if plan.dashboard:
            with signals.held():
                dash, dash_log = _start_dashboard(plan.dashboard, plan.zenoh_file, out, env)
            url = _dashboard_url(out, dash)
            print(f"shadowwing demo: dashboard at {url}" if url else
                  "shadowwing demo: the dashboard did not start (see dashboard.log)",
                  flush=True)
        if not plan.quiet:
            print(plan.banner, flush=True)
        with signals.held():
            daemon = Child(plan.daemon_cmd, daemon_log, env,
                           new_session=plan.daemon_new_session)
        with signals.held():
            sim = Child(plan.sim_cmd, sim_log, env)
        _watch(plan, hub, daemon, sim, t0, problems, nices)
    except Interrupted as exc:
        if not plan.quiet:
            print(f"shadowwing demo: {exc}: stopping the daemon and the simulator", flush=True)
    finally:
        # the daemon first (it stops commanding and closes its record), then its world;
        # each stop guarded so that one failing still stops the others
        signals.armed = False
        stops = [("load", proc) for proc in load]  # the flight is over: the load first
        stops += [("daemon", daemon), ("simulator", sim), ("dashboard", dash)]
        for name, proc in stops:
            try:
                rc, took_s = stop_child(proc)
            except Exception as exc:  # noqa: BLE001 - stop the rest anyway
                problems.append(f"stopping the {name} failed: {type(exc).__name__}: {exc}")
                kill_group(proc)
                rc, took_s = None, 0.0
            if name == "daemon":
                daemon_rc, daemon_stop_s = rc, took_s
            elif name == "simulator":
                sim_rc = rc
        for f in (dash_log, sim_log, daemon_log):
            if f is not None:
                f.close()
        status_count = hub.status_count
        hub_tracks = hub.tracks_seen
        hub.close()
    if daemon_rc not in (0, None) and not problems:
        problems.append(f"the daemon exited with {daemon_rc} on SIGTERM")
    return Flown(t0=t0, problems=problems, daemon_rc=daemon_rc, daemon_stop_s=daemon_stop_s,
                 sim_rc=sim_rc, status_messages=status_count, router_tracks_seen=hub_tracks,
                 nices=nices)
