"""``shadowwing demo``'s entry: checks the arguments, writes the flight's files, flies
(service.demo.flight), writes ``summary.json`` and the plots, and returns the exit status."""

from __future__ import annotations

import argparse
import os
import socket
import sys
import time
from pathlib import Path
from typing import Any

from service.demo import display
from service.demo.config import (
    DEMO_AIRFRAME,
    apply_overrides,
    client_config,
    daemon_command,
    daemon_config,
    fault_arguments,
    free_port,
    sim_command,
)
from service.demo.flight import FlightPlan, fly
from service.demo.hub import Hub
from service.demo.processes import Signals
from service.demo.sched import sched_command, unit_scheduling
from service.demo.summary import add_flown
from service.outputs import write_json
from service.scenario_files import ScenarioError, load_scenario
from sim_bridge.airframes import airframe as sim_airframe


def _error(message: Any) -> int:
    print(f"shadowwing demo: {message}", file=sys.stderr)
    return 2


def main(args: argparse.Namespace) -> int:
    """Three processes on loopback, as on a real vehicle: the simulator, the daemon and
    this orchestrator, which holds the Zenoh router both connect to and plays the operator
    (the aircraft is handed over airborne, straight and level behind the target at its
    speed, in FBWA / POSCTL with the cruise airspeed set to the target's speed).

    Exit status: 0 if the system behaved; 1 if a process crashed, a NaN or
    out-of-envelope setpoint was sent, or the daemon never engaged; 2 for bad arguments;
    128 + N after signal N (SIGTERM, SIGINT: every child is stopped and the summary of
    what was flown so far says ``"interrupted": true``)."""
    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as exc:
        return _error(exc)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    record_dir = out / "record"
    # a fresh flight: an earlier one's record and engagement marker (a daemon stopped
    # while engaged leaves it, and would then wait for an engage command) go
    for stale in (record_dir / "record.jsonl", record_dir / "engaged.marker"):
        stale.unlink(missing_ok=True)
    truth = out / "truth.csv"
    fault_log = out / "faults.json"
    if fault_log.exists():
        fault_log.unlink()
    try:
        fault_args = fault_arguments(getattr(args, "fault", None),
                                     getattr(args, "fault_file", None), fault_log.resolve())
    except ValueError as exc:  # FaultError
        return _error(exc)
    flavor = args.flavor
    mport = free_port(socket.SOCK_DGRAM)
    zenoh_file = out / "zenoh-client.json5"
    # every check of the user's input before the router opens: its session's threads
    # would keep a process that returns here alive
    airframe_name = args.airframe or DEMO_AIRFRAME
    try:
        capacity_j = sim_airframe(airframe_name).battery_capacity_j
    except (KeyError, ValueError) as exc:
        return _error(exc)
    load_n = int(getattr(args, "load", 0) or 0)
    sched_mode = getattr(args, "sched", None) or "default"
    sched = None
    if sched_mode == "unit":
        try:
            sched = unit_scheduling()
        except ValueError as exc:
            return _error(exc)
    cfg_path = out / "daemon.toml"
    # The daemon is told the aircraft's battery, as an operator configures it.
    text = daemon_config(scenario, flavor, mport, str(zenoh_file.resolve()), args.strategy,
                         capacity_j)
    try:
        text = apply_overrides(text, args.set or [])
    except ValueError as exc:
        return _error(exc)
    zport = free_port(socket.SOCK_STREAM)
    try:
        hub = Hub(args.zenoh_config, zport)
    except Exception as exc:  # noqa: BLE001 - zenoh raises its own error types
        return _error(f"cannot open the Zenoh router: {exc}")
    zenoh_file.write_text(client_config(hub.connect))
    sim_cmd = sim_command(scenario, args.scenario, flavor, mport, zenoh_file, truth,
                          args.speedup, airframe_name, fault_args)
    cfg_path.write_text(text)
    run_cmd = daemon_command(cfg_path, record_dir)
    if sched is not None:
        run_cmd = sched_command(sched, run_cmd)
    plan = FlightPlan(
        out=out, daemon_cmd=run_cmd,
        daemon_new_session=bool(sched and sched["group_nice"] is not None),
        sim_cmd=sim_cmd, env=dict(os.environ, PYTHONUNBUFFERED="1"), load_n=load_n,
        dashboard=getattr(args, "dashboard", None), zenoh_file=zenoh_file,
        duration_s=args.duration, quiet=args.quiet,
        banner=f"shadowwing demo: {flavor}, scenario {scenario.name}, {args.duration:g} s "
               f"engaged, zenoh {','.join(hub.connect)} -> {out}")
    signals = Signals()
    flown = fly(plan, hub, signals)
    interrupted = signals.name
    summary: dict[str, Any] = {"scenario": scenario.name, "flavor": flavor,
                               "duration_s_requested": args.duration,
                               "wall_time_s": time.monotonic() - flown.t0,
                               "interrupted": interrupted is not None,
                               "daemon_exit": flown.daemon_rc,
                               "daemon_stop_s": flown.daemon_stop_s,
                               "sim_exit": flown.sim_rc,
                               "status_messages": flown.status_messages,
                               "router_tracks_seen": flown.router_tracks_seen}
    if interrupted:
        summary["signal"] = interrupted
    summary["load"] = {"busy_processes": load_n, "sched": sched_mode, "unit_sched": sched,
                       "nice_seen": flown.nices}
    problems = flown.problems
    log = add_flown(summary, scenario, truth, record_dir, fault_log if fault_args else None,
                    interrupted, problems)
    write_json(out / "summary.json", summary)
    if log is not None and not args.no_plots and signals.signum is None:
        display.save_plots(out, log, scenario, flavor)
    if not args.quiet:
        display.closing_line(summary, out)
    if load_n or sched is not None:  # the benchmark's line, quiet or not
        display.bench_line(summary, load_n, sched_mode, flown.nices)
    display.problem_lines(problems)
    signals.restore()
    if signals.signum is not None:  # also a signal during the analysis: no plots
        print(f"shadowwing demo: interrupted by {signals.name}", file=sys.stderr)
        return 128 + signals.signum
    return 0 if not problems else 1
