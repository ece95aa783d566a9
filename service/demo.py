"""``shadowwing demo``: the built-in simulator flown end to end through the daemon.

Three processes on loopback, as on a real vehicle: the simulator (``shadowwing sim``:
autopilot on MAVLink, target on Zenoh), the daemon (``shadowwing run``) and this
orchestrator, which holds the Zenoh router both connect to (an outside peer, such as
a dashboard, joins the flight by connecting to the same endpoint: ``--zenoh-config``
sets it), plays the operator (the aircraft is handed over airborne, flying straight
and level behind the target at its speed, in FBWA / POSCTL with the cruise airspeed
set to the target's speed), shows progress, and stops everything.

The summary is measured on the FLOWN trajectory against the TRUE target: the
simulator writes its true plant and target state (``truth.csv``), the daemon writes
its flight record (``record/record.jsonl``: state per slot, every command sent), and
``analyse`` joins them on Unix time. Exit status: 0 if the system behaved; 1 if a
process crashed, a NaN or out-of-envelope setpoint was sent, or the daemon never
engaged; 2 for bad arguments; 128 + N after signal N (SIGTERM, SIGINT: every child is
stopped and the summary of what was flown so far says ``"interrupted": true``).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import enum
import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from planner.scenarios import Scenario
from planner.settings import file_key
from planner.summary import summarize
from planner.types import MissionLog
from service.daemon.record import read_record
from service.outputs import plots_or_warning, save_figures, write_json
from service.scenario_files import ScenarioError, load_scenario
from sim_bridge.airframes import airframe as sim_airframe
from wire.geodesy import DEFAULT_HOME

DEMO_AIRFRAME = "paper"  # the simulated aircraft: the paper's Table I airframe
CRUISE_PARAM = {"ardupilot": "AIRSPEED_CRUISE", "px4": "FW_AIRSPD_TRIM"}
START_MODE = {"ardupilot": "FBWA", "px4": "POSCTL"}
ENGAGE_TIMEOUT_S = 90.0
STOP_TIMEOUT_S = 5.0
UNIT_FILE = Path(__file__).resolve().parents[1] / "systemd" / "shadowwing.service"
# ``--load N``: N of these, the video pipeline's stand-in (a core each, when they get it)
BUSY_LOOP = "while True:\n    pass\n"
SCHED_POLICIES = {"other": os.SCHED_OTHER, "batch": os.SCHED_BATCH, "idle": os.SCHED_IDLE,
                  "fifo": os.SCHED_FIFO, "rr": os.SCHED_RR}
# applies the scheduling, then execs the daemon: what systemd does before ExecStart
# (the group nice goes to the new session's autogroup, "" for none)
_SCHED_EXEC = """import os, sys
nice, policy, priority = (int(a) for a in sys.argv[1:4])
try:
    if sys.argv[4]:
        with open("/proc/self/autogroup", "w") as f:
            f.write(sys.argv[4])
    if policy >= 0:
        os.sched_setscheduler(0, policy, os.sched_param(priority))
    os.setpriority(os.PRIO_PROCESS, 0, nice)
except OSError as exc:
    sys.exit(f"shadowwing demo: --sched unit: cannot apply nice {nice}: {exc} "
             "(needs root or CAP_SYS_NICE)")
os.execv(sys.argv[5], sys.argv[5:])
"""
AUTOGROUP_SWITCH = Path("/proc/sys/kernel/sched_autogroup_enabled")


def autogroup_enabled() -> bool:
    """The kernel groups processes by session (sched(7), "The autogroup feature"):
    between sessions the group's nice decides, as the cgroup's weight does under systemd."""
    try:
        return AUTOGROUP_SWITCH.read_text().strip() == "1"
    except OSError:
        return False


def weight_as_nice(cpu_weight: float) -> int:
    """The nice whose CFS weight stands to nice 0's as ``cpu_weight`` to CPUWeight's
    default 100 (the kernel's weights step 1.25x a nice level)."""
    return max(-20, min(19, round(-math.log(cpu_weight / 100.0) / math.log(1.25))))


def free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def client_config(connect: list[str]) -> str:
    """A Zenoh client config (JSON5) for a session that joins the flight's router. Peers
    connected to a router do not get each other's data through it (peer-to-peer
    routing wants a mesh); clients do."""
    return json.dumps({"mode": "client", "connect": {"endpoints": connect},
                       "scouting": {"multicast": {"enabled": False},
                                    "gossip": {"enabled": False}}}, indent=2) + "\n"


def daemon_config(scenario: Scenario, flavor: str, mavlink_port: int, zenoh_file: str,
                  strategy: str | None, battery_capacity_j: float | None) -> str:
    """The daemon's TOML for this flight: the scenario's planner and vehicle model."""
    p, af, so, ba = (scenario.planner, scenario.vehicle.airframe, scenario.vehicle.solar,
                     scenario.vehicle.battery)

    def val(x: Any) -> str:
        if isinstance(x, enum.Enum):
            x = x.value
        if isinstance(x, bool):
            return "true" if x else "false"
        if isinstance(x, str):
            return json.dumps(x)
        if x is None:
            return "0"
        return repr(float(x)) if isinstance(x, float) else str(x)

    def section(name: str, obj: Any, skip: tuple[str, ...] = ()) -> str:
        lines = [f"[{name}]"]
        for key, value in vars(obj).items():
            if key not in skip:
                lines.append(f"{file_key(key)} = {val(value)}")
        return "\n".join(lines)

    lines = [
        "# generated by shadowwing demo",
        "[ids]", 'vehicle_id = "monitor-1"', 'target_id = "target-1"',
        "[mavlink]", f'url = "udpin:127.0.0.1:{mavlink_port}"', f'flavor = "{flavor}"',
    ]
    if battery_capacity_j:
        lines.append(f"battery_capacity_J = {float(battery_capacity_j)!r}")
    lines += ["[zenoh]", f"config_file = {json.dumps(zenoh_file)}",
              "[engagement]", "auto_engage = true", "request_mode = true",
              "[adapter]"]
    if strategy:
        lines.append(f'{"ardupilot" if flavor == "ardupilot" else "px4"}_strategy = '
                     f'"{strategy}"')
    lines.append(section("planner", p))
    lines.append(section("fixed_wing", af))
    lines.append(section("solar", so))
    capacity = battery_capacity_j or ba.capacity_j
    lines.append(f"[battery]\ncapacity_J = {float(capacity)!r}\n"
                 f"consumable_fraction = {ba.consumable_fraction!r}")
    return "\n".join(lines) + "\n"


def apply_overrides(text: str, overrides: list[str]) -> str:
    """``SECTION.KEY=VALUE`` (a TOML value) set in the daemon config text; the daemon's
    strict loader then checks them like any config key."""
    import tomllib

    doc = tomllib.loads(text)
    extra: dict[str, list[str]] = {}
    for item in overrides:
        key, sep, value = item.partition("=")
        section, dot, name = key.strip().partition(".")
        if not (sep and dot and section and name):
            raise ValueError(f"--set expects SECTION.KEY=VALUE, got {item!r}")
        try:
            tomllib.loads(f"v = {value}")
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"--set {item!r}: the value is not TOML ({exc})") from None
        if name in doc.get(section, {}):
            raise ValueError(f"--set {item!r}: {section}.{name} is set by the demo itself")
        extra.setdefault(section, []).append(f"{name} = {value}")
    lines = text.splitlines()
    for section, assignments in extra.items():
        if f"[{section}]" in lines:
            i = lines.index(f"[{section}]") + 1
            lines[i:i] = assignments
        else:
            lines += [f"[{section}]", *assignments]
    return "\n".join(lines) + "\n"


class Hub:
    """The Zenoh router of the flight, with a status subscriber for the progress line."""

    def __init__(self, config_file: str | None, port: int) -> None:
        import zenoh

        from wire.telemetry import status_key, track_key

        if config_file:
            conf = zenoh.Config.from_file(config_file)
            conf.insert_json5("mode", '"router"')
            listen = json.loads(conf.get_json("listen/endpoints") or "[]")
            if not listen:
                raise ValueError(f"{config_file}: listen/endpoints must name the endpoint "
                                 f"peers connect to")
        else:
            listen = [f"tcp/127.0.0.1:{port}"]
            conf = zenoh.Config.from_json5(json.dumps({
                "mode": "router", "listen": {"endpoints": listen},
                "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}}}))
        self.connect = [e.replace("0.0.0.0", "127.0.0.1") for e in listen]
        self.session = zenoh.open(conf)
        self.status: dict[str, Any] = {}
        self.status_count = 0
        self._lock = threading.Lock()
        self._sub = self.session.declare_subscriber(status_key("monitor-1"), self._on_status)
        self.tracks_seen = 0  # what the router saw on the track key (diagnoses a link)
        self._tracks = self.session.declare_subscriber(track_key("target-1"),
                                                       self._on_track)

    def _on_track(self, _sample) -> None:
        with self._lock:
            self.tracks_seen += 1

    def _on_status(self, sample) -> None:
        try:
            doc = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        with self._lock:
            self.status = doc
            self.status_count += 1

    def latest(self) -> dict[str, Any]:
        with self._lock:
            return dict(self.status)

    def close(self) -> None:
        try:
            self._sub.undeclare()
            self._tracks.undeclare()
        finally:
            self.session.close()


def unit_scheduling(path: Path = UNIT_FILE) -> dict[str, Any]:
    """The CPU scheduling shadowwing.service gives the daemon (its [Service] Nice=,
    CPUSchedulingPolicy=, CPUSchedulingPriority=, CPUWeight=); ValueError if unreadable."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ValueError(f"--sched unit: cannot read the unit ({exc})") from None
    keys: dict[str, str] = {}
    section = ""
    for raw in text.splitlines():
        line = raw.strip()
        if line.startswith("[") and line.endswith("]"):
            section = line
        elif section == "[Service]" and "=" in line and not line.startswith(("#", ";")):
            key, _, value = line.partition("=")
            keys[key.strip()] = value.strip()
    try:
        nice = int(keys.get("Nice", "0"))
        priority = int(keys.get("CPUSchedulingPriority", "0"))
        policy = keys.get("CPUSchedulingPolicy")
        if policy is not None and policy not in SCHED_POLICIES:
            raise ValueError(f"CPUSchedulingPolicy={policy}")
    except ValueError as exc:
        raise ValueError(f"--sched unit: {path}: {exc}") from None
    try:
        weight = float(keys["CPUWeight"]) if "CPUWeight" in keys else None
    except ValueError:
        raise ValueError(f"--sched unit: {path}: CPUWeight={keys['CPUWeight']}") from None
    return {"unit": str(path), "nice": nice, "policy": policy, "priority": priority,
            "cpu_weight": keys.get("CPUWeight"),
            # where sessions are the groups, CPUWeight= becomes the session's nice
            "group_nice": weight_as_nice(weight) if weight and autogroup_enabled() else None}


def sched_command(sched: dict[str, Any], cmd: list[str]) -> list[str]:
    """``cmd`` run under ``sched`` (unit_scheduling's): set, then exec. With a group
    nice the command must start a session of its own (_Child's new_session)."""
    policy = SCHED_POLICIES[sched["policy"]] if sched["policy"] else -1
    group = "" if sched.get("group_nice") is None else str(sched["group_nice"])
    return [sys.executable, "-c", _SCHED_EXEC, str(sched["nice"]), str(policy),
            str(sched["priority"]), group, *cmd]


def _proc_nices(pid: int) -> list[int]:
    """The nice value of each thread of ``pid`` (/proc/PID/task/TID/stat, field 19)."""
    out = set()
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return []
    for tid in tids:
        try:
            stat = Path(f"/proc/{pid}/task/{tid}/stat").read_text()
        except OSError:
            continue
        out.add(int(stat.rsplit(")", 1)[1].split()[16]))
    return sorted(out)


def process_tree_nices(pid: int) -> dict[str, Any]:
    """Nice values of a process's threads and of its direct children's, by role: what
    scheduling the daemon and its planner worker really ran with."""
    roles: dict[str, Any] = {"daemon": _proc_nices(pid)}
    try:
        roles["daemon_autogroup"] = Path(f"/proc/{pid}/autogroup").read_text().strip()
    except OSError:
        pass
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
            cmdline = Path(f"/proc/{entry}/cmdline").read_bytes().decode(errors="replace")
        except OSError:
            continue
        if int(stat.rsplit(")", 1)[1].split()[1]) != pid:
            continue
        role = ("planner_worker" if "spawn_main" in cmdline else
                "resource_tracker" if "resource_tracker" in cmdline else f"child {entry}")
        roles[role] = _proc_nices(int(entry))
    return roles


def bench_figures(summary: dict[str, Any]) -> dict[str, Any]:
    """The deadline figures of a flight (``--load``, docs/bench.md): misses as a count
    and a share of the daemon's slots, plan latency quantiles, share in band."""
    slots = summary.get("slots") or 0
    misses = summary.get("deadline_misses")
    lat = summary.get("plan_latency_ms") or {}
    return {"deadline_misses": misses, "slots": slots,
            "miss_percent": (100.0 * misses / slots) if slots and misses is not None
            else None,
            "plan_latency_ms": {"p50": lat.get("median"), "p95": lat.get("p95"),
                                "max": lat.get("max")},
            "in_band_fraction": summary.get("in_band_fraction")}


class Interrupted(Exception):
    """SIGTERM or SIGINT to the demo, raised in its main thread to end the flight."""


class _Signals:
    """SIGTERM / SIGINT handlers for the flight. While armed, the first signal raises
    Interrupted (out of the wait loop); once disarmed (the stop is running) a signal is
    only noted, so that the children are stopped and the summary written all the same."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self.armed = False
        self._previous: dict[int, Any] = {}

    def install(self) -> None:
        try:
            for sig in (signal.SIGTERM, signal.SIGINT):
                self._previous[sig] = signal.signal(sig, self._on_signal)
        except ValueError:  # not the main thread (the demo run from a library): no handlers
            pass
        self.armed = True

    def _on_signal(self, signum: int, _frame: Any) -> None:
        first = self.signum is None
        if first:
            self.signum = signum
        if first and self.armed:
            self.armed = False
            raise Interrupted(signal.Signals(signum).name)

    @contextlib.contextmanager
    def held(self):
        """No Interrupted raised inside (a Popen half done would leave its child
        unrecorded); a signal that came meanwhile raises it on the way out."""
        armed, self.armed = self.armed, False
        try:
            yield
        finally:
            self.armed = armed and self.signum is None
            if armed and self.signum is not None:
                raise Interrupted(self.name)

    @property
    def name(self) -> str | None:
        return signal.Signals(self.signum).name if self.signum is not None else None

    def restore(self) -> None:
        self.armed = False
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()


class _Child(subprocess.Popen):
    """A child process leading its own process group: a Ctrl-C at the terminal reaches
    the demo only (which stops the children in order), and a kill of the group reaches
    what the child started itself (the daemon's planner worker). ``new_session``: also
    its own session (its own autogroup)."""

    def __init__(self, cmd: list[str], log_file: Any, env: dict[str, str],
                 new_session: bool = False) -> None:
        group = {"start_new_session": True} if new_session else {"process_group": 0}
        super().__init__(cmd, stdout=log_file, stderr=subprocess.STDOUT, env=env, **group)


def _kill_group(proc: subprocess.Popen) -> None:
    if isinstance(proc, _Child):
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):  # the group is empty: all gone
            pass


def _stop(proc: subprocess.Popen | None, timeout_s: float = STOP_TIMEOUT_S) -> tuple[int | None,
                                                                                     float]:
    """SIGTERM, wait, then SIGKILL (the whole group of a _Child, also what its leader
    left behind); returns (exit code, seconds it took)."""
    if proc is None:
        return None, 0.0
    t0 = time.monotonic()
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            _kill_group(proc)
            proc.kill()
            proc.wait(5.0)
    _kill_group(proc)
    return proc.returncode, time.monotonic() - t0


def _wait_line(path: Path, text: str, proc: subprocess.Popen, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if path.exists() and text in path.read_text(errors="replace"):
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.1)
    return False


def _start_dashboard(listen: str, zenoh_file: Path, out: Path,
                     env: dict[str, str]) -> tuple[subprocess.Popen, Any]:
    """``shadowwing dashboard`` as a client of the flight's router; (process, its log)."""
    log_file = open(out / "dashboard.log", "w")  # noqa: SIM115 - closed by the caller
    proc = _Child([sys.executable, "-m", "service.cli", "dashboard",
                   "--zenoh-config", str(zenoh_file), "--listen", listen], log_file, env)
    return proc, log_file


def _dashboard_url(out: Path, proc: subprocess.Popen) -> str | None:
    """The URL the dashboard printed, or None if it did not come up."""
    log_path = out / "dashboard.log"
    if _wait_line(log_path, "shadowwing dashboard: http", proc, 20.0):
        line = next(ln for ln in log_path.read_text().splitlines()
                    if "shadowwing dashboard: http" in ln)
        return line.split("shadowwing dashboard: ", 1)[1].strip()
    return None


# -- analysis -------------------------------------------------------------------------

def read_truth(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    out = {k: np.array([float(r[k]) for r in rows]) for k in rows[0] if k != "mode"} \
        if rows else {}
    out["mode"] = np.array([r["mode"] for r in rows]) if rows else np.array([])
    return out


def _interp(t: np.ndarray, tt: np.ndarray, values: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(t, tt, values[:, i]) for i in range(values.shape[1])])


def setpoint_checks(lines: list[dict], envelope: dict | None) -> dict[str, Any]:
    """Every command the daemon sent: finite, and inside the envelope in force."""
    nonfinite, out_of_envelope, total = [], [], 0
    for line in lines:
        if line.get("kind") != "slot":
            continue
        for cmd in line.get("commands", []):
            total += 1
            numbers = {k: v for k, v in cmd.items() if k != "type" and not isinstance(v, bool)}
            if any(v is None or (isinstance(v, float) and not math.isfinite(v))
                   for v in numbers.values() if not isinstance(v, str)):
                nonfinite.append(cmd)
                continue
            if envelope is None:
                continue
            if "airspeed_m_s" in cmd and not (envelope["airspeed_min_m_s"] - 1e-6
                                              <= cmd["airspeed_m_s"]
                                              <= envelope["airspeed_max_m_s"] + 1e-6):
                out_of_envelope.append(cmd)
            if "roll_rad" in cmd and abs(math.degrees(cmd["roll_rad"])) > \
                    envelope["bank_max_deg"] + 1e-6:
                out_of_envelope.append(cmd)
            if cmd.get("use_pitch") and not (envelope["pitch_min_deg"] - 1e-6
                                             <= math.degrees(cmd["pitch_rad"])
                                             <= envelope["pitch_max_deg"] + 1e-6):
                out_of_envelope.append(cmd)
    return {"commands": total, "nonfinite": len(nonfinite),
            "out_of_envelope": len(out_of_envelope),
            "examples": (nonfinite + out_of_envelope)[:5]}


def analyse(scenario: Scenario, truth_path: Path, record_dir: Path) -> tuple[dict, MissionLog
                                                                               | None]:
    """The demo summary, from the truth and the record (see the module docstring)."""
    lines = read_record(record_dir)
    slots = [ln for ln in lines if ln.get("kind") == "slot"]
    footer = next((ln for ln in lines if ln.get("kind") == "footer"), None)
    daemon = footer["summary"] if footer else {}
    truth = read_truth(truth_path)
    p = scenario.planner
    out: dict[str, Any] = {}
    engaged_t = np.array([ln["t_s"] for ln in slots if ln["state"] in ("engaged", "fallback")])
    if len(truth.get("unix_s", [])) < 2:
        out["error"] = "no truth recorded"
        return out, None
    tt = truth["unix_s"]
    monitor = np.column_stack([truth["x_m"], truth["y_m"], truth["z_m"]])
    target = np.column_stack([truth["target_x_m"], truth["target_y_m"], truth["target_z_m"]])
    dist_all = np.linalg.norm(monitor - target, axis=1)
    inside = engaged_t[(engaged_t >= tt[0]) & (engaged_t <= tt[-1])]
    d_engaged = np.linalg.norm(_interp(inside, tt, monitor) - _interp(inside, tt, target),
                               axis=1) if len(inside) else np.array([])
    in_band = (d_engaged >= p.d_min_m) & (d_engaged <= p.d_max_m)
    out["in_band_fraction"] = float(np.mean(in_band)) if len(d_engaged) else 0.0
    out["engaged_dist3d_m"] = ({"median": float(np.median(d_engaged)),
                                "p95": float(np.percentile(d_engaged, 95)),
                                "min": float(np.min(d_engaged)),
                                "max": float(np.max(d_engaged))} if len(d_engaged) else None)
    out["dist3d_all_m"] = {"median": float(np.median(dist_all)), "max": float(np.max(dist_all))}
    log = None
    if len(inside) >= 3:
        dt = p.slot_s
        t = np.arange(inside[0], inside[-1], dt)
        pos = _interp(t, tt, monitor)
        vel = _interp(t, tt, np.column_stack([truth["air_vx_m_s"], truth["air_vy_m_s"],
                                              truth["air_vz_m_s"]]))
        acc = np.vstack([np.diff(vel, axis=0) / dt, np.zeros((1, 3))])
        battery = np.interp(t, tt, truth["battery_j"])
        power = np.interp(t[:-1], tt, truth["power_w"])
        harvest = np.interp(t[:-1], tt, truth["harvest_w"])
        no_harvest = battery[0] - np.concatenate([[0.0], np.cumsum(power * dt)])
        log = MissionLog(slot_s=dt, t_s=t - t[0], position_m=pos, velocity_m_s=vel,
                         accel_m_s2=acc, target_m=_interp(t, tt, target), battery_j=battery,
                         battery_no_harvest_j=no_harvest, power_w=power, harvest_w=harvest)
        # the harvest (5) is taken above sea level: the simulator's home is its altitude
        scored = replace(scenario, vehicle=replace(scenario.vehicle,
                                                   home_alt_m=DEFAULT_HOME.alt_m))
        flown = summarize(log, scored)
        flown.pop("model_check", None)  # the plant is not the planner's model: see below
        out.update(flown)
        out["plant_energy_used_J"] = float(np.sum(power) * dt)
        out["plant_mean_power_W"] = float(np.mean(power))
        out["model_power_vs_plant_W"] = {
            "note": "the planner's point-mass power on the flown (v, a) vs the simulator "
                    "airframe's actual thrust x airspeed",
            "model_mean_W": flown["mean_power_W"], "plant_mean_W": float(np.mean(power))}
    header = next((ln for ln in lines if ln.get("kind") == "header"), {})
    out["limits"] = daemon.get("limits")
    out["setpoint_checks"] = setpoint_checks(lines, daemon.get("limits"))
    for key in ("slots", "setpoints_sent", "tracks_received", "tracks_rejected",
                "deadline_misses", "engaged_s", "states", "flavor", "strategy",
                "plan_latency_ms", "solve_status", "transitions", "plans", "plan_failures"):
        out[key] = daemon.get(key)
    out["record_lines"] = len(lines)
    out["record_header"] = bool(header)
    return out, log


def fault_arguments(specs: list[str] | None, fault_file: str | None,
                    fault_log: Path) -> list[str]:
    """The simulator's arguments for ``demo --fault`` / ``--fault-file``, checked here so
    that a bad schedule is a one-line error before anything starts (FaultError). Fault
    times count from the autopilot's first GUIDED / OFFBOARD (the daemon's engagement,
    which comes after a start-up of variable length) unless the file names its anchor."""
    import tomllib

    from sim_bridge.faults import FaultError, parse_fault, schedule_from_mapping

    if not specs and not fault_file:
        return []
    args: list[str] = []
    anchor = "command-mode"
    if fault_file:
        path = Path(fault_file)
        try:
            text = path.read_text(encoding="utf-8")
            data = json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
        except (OSError, ValueError) as exc:
            raise FaultError(f"--fault-file {fault_file}: {exc}") from None
        schedule = schedule_from_mapping(data, f"--fault-file {fault_file}")
        if "anchor" in data:
            anchor = schedule.anchor
        args += ["--fault-file", str(path.resolve())]
    for spec in specs or []:
        parse_fault(spec)
        args += ["--fault", spec]
    return args + ["--fault-anchor", anchor, "--fault-log", str(fault_log)]


def _progress(hub: Hub, t0: float, quiet: bool) -> None:
    if quiet:
        return
    s = hub.latest()
    if not s:
        print(f"  {time.monotonic() - t0:6.1f} s  waiting for the daemon's status", flush=True)
        return

    def f(x: Any, fmt: str) -> str:
        return "-" if x is None else format(x, fmt)

    print(f"  {time.monotonic() - t0:6.1f} s  {s.get('state', '?'):10s} mode {s.get('mode')}"
          f"  dist {f(s.get('dist3d_m'), '6.1f')} m  plan {f(s.get('plan_latency_ms'), '5.0f')}"
          f" ms  misses {s.get('deadline_misses')}  setpoints {s.get('setpoints_sent')}",
          flush=True)


def _last_line(path: Path) -> str:
    """The last non-empty line a child process wrote (its error, when it exited early)."""
    try:
        lines = [ln for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return "no log"
    return lines[-1][-300:] if lines else "no output"


def main(args: argparse.Namespace) -> int:
    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as exc:
        print(f"shadowwing demo: {exc}", file=sys.stderr)
        return 2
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
        print(f"shadowwing demo: {exc}", file=sys.stderr)
        return 2
    flavor = args.flavor
    mport = free_port(socket.SOCK_DGRAM)
    zenoh_file = out / "zenoh-client.json5"
    # every check of the user's input before the router opens: its session's threads
    # would keep a process that returns here alive
    airframe_name = args.airframe or DEMO_AIRFRAME
    try:
        capacity_j = sim_airframe(airframe_name).battery_capacity_j
    except (KeyError, ValueError) as exc:
        print(f"shadowwing demo: {exc}", file=sys.stderr)
        return 2
    load_n = int(getattr(args, "load", 0) or 0)
    sched_mode = getattr(args, "sched", None) or "default"
    sched = None
    if sched_mode == "unit":
        try:
            sched = unit_scheduling()
        except ValueError as exc:
            print(f"shadowwing demo: {exc}", file=sys.stderr)
            return 2
    cfg_path = out / "daemon.toml"
    # The daemon is told the aircraft's battery, as an operator configures it.
    text = daemon_config(scenario, flavor, mport, str(zenoh_file.resolve()), args.strategy,
                         capacity_j)
    try:
        text = apply_overrides(text, args.set or [])
    except ValueError as exc:
        print(f"shadowwing demo: {exc}", file=sys.stderr)
        return 2
    zport = free_port(socket.SOCK_STREAM)
    try:
        hub = Hub(args.zenoh_config, zport)
    except Exception as exc:  # noqa: BLE001 - zenoh raises its own error types
        print(f"shadowwing demo: cannot open the Zenoh router: {exc}", file=sys.stderr)
        return 2
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    zenoh_file.write_text(client_config(hub.connect))
    sim_cmd = [sys.executable, "-m", "service.cli", "sim", "--flavor", flavor,
               "--mavlink", f"udpout:127.0.0.1:{mport}", "--scenario", args.scenario,
               "--zenoh-config", str(zenoh_file), "--airborne",
               "--start-mode", START_MODE[flavor],
               "--param", f"{CRUISE_PARAM[flavor]}={scenario.target.speed_m_s}",
               "--truth-log", str(truth), "--speedup", str(args.speedup),
               "--airframe", airframe_name, *fault_args]
    cfg_path.write_text(text)
    run_cmd = [sys.executable, "-m", "service.cli", "run", "--config", str(cfg_path),
               "--record", str(record_dir)]
    if sched is not None:
        run_cmd = sched_command(sched, run_cmd)
    sim = daemon = None
    sim_log = open(out / "sim.log", "w")  # noqa: SIM115
    daemon_log = open(out / "daemon.log", "w")  # noqa: SIM115
    t0 = time.monotonic()
    engaged_at = None
    problems: list[str] = []
    dash = dash_log = None
    signals = _Signals()
    daemon_rc = sim_rc = None
    daemon_stop_s = 0.0
    load: list[subprocess.Popen] = []
    nices: dict[str, Any] = {}
    try:
        signals.install()
        for _ in range(load_n):  # the competing load, before the flight
            with signals.held():
                load.append(_Child([sys.executable, "-c", BUSY_LOOP], subprocess.DEVNULL, env))
        if getattr(args, "dashboard", None):
            with signals.held():
                dash, dash_log = _start_dashboard(args.dashboard, zenoh_file, out, env)
            url = _dashboard_url(out, dash)
            print(f"shadowwing demo: dashboard at {url}" if url else
                  "shadowwing demo: the dashboard did not start (see dashboard.log)",
                  flush=True)
        if not args.quiet:
            print(f"shadowwing demo: {flavor}, scenario {scenario.name}, {args.duration:g} s "
                  f"engaged, zenoh {','.join(hub.connect)} -> {out}", flush=True)
        with signals.held():
            daemon = _Child(run_cmd, daemon_log, env,
                            new_session=bool(sched and sched["group_nice"] is not None))
        with signals.held():
            sim = _Child(sim_cmd, sim_log, env)
        if not _wait_line(out / "sim.log", "shadowwing sim: ready", sim, 60.0):
            problems.append("the simulator did not start (see sim.log)")
        last_print = 0.0
        while not problems:
            time.sleep(0.2)
            now = time.monotonic()
            if daemon.poll() is not None:
                problems.append(f"the daemon exited with {daemon.returncode}: "
                                f"{_last_line(out / 'daemon.log')} (daemon.log)")
                break
            if sim.poll() is not None:
                problems.append(f"the simulator exited with {sim.returncode}: "
                                f"{_last_line(out / 'sim.log')} (sim.log)")
                break
            state = hub.latest().get("state")
            if engaged_at is None and state in ("engaged", "fallback"):
                engaged_at = now
            if engaged_at is None and now - t0 > ENGAGE_TIMEOUT_S:
                problems.append(f"never engaged within {ENGAGE_TIMEOUT_S:g} s")
                break
            if engaged_at is not None and not nices and now - engaged_at >= 2.0:
                nices = process_tree_nices(daemon.pid)  # the worker is up once engaged
            if engaged_at is not None and now - engaged_at >= args.duration:
                break
            if now - last_print >= 2.0:
                _progress(hub, t0, args.quiet)
                last_print = now
    except Interrupted as exc:
        if not args.quiet:
            print(f"shadowwing demo: {exc}: stopping the daemon and the simulator", flush=True)
    finally:
        # the daemon first (it stops commanding and closes its record), then its world;
        # each stop guarded so that one failing still stops the others
        signals.armed = False
        stops = [("load", proc) for proc in load]  # the flight is over: the load first
        stops += [("daemon", daemon), ("simulator", sim), ("dashboard", dash)]
        for name, proc in stops:
            try:
                rc, took_s = _stop(proc)
            except Exception as exc:  # noqa: BLE001 - stop the rest anyway
                problems.append(f"stopping the {name} failed: {type(exc).__name__}: {exc}")
                _kill_group(proc)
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
    interrupted = signals.name
    if daemon_rc not in (0, None) and not problems:
        problems.append(f"the daemon exited with {daemon_rc} on SIGTERM")
    summary: dict[str, Any] = {"scenario": scenario.name, "flavor": flavor,
                               "duration_s_requested": args.duration,
                               "wall_time_s": time.monotonic() - t0,
                               "interrupted": interrupted is not None,
                               "daemon_exit": daemon_rc, "daemon_stop_s": daemon_stop_s,
                               "sim_exit": sim_rc, "status_messages": status_count,
                               "router_tracks_seen": hub_tracks}
    if interrupted:
        summary["signal"] = interrupted
    summary["load"] = {"busy_processes": load_n, "sched": sched_mode, "unit_sched": sched,
                       "nice_seen": nices}
    log = None
    if (record_dir / "record.jsonl").exists() and truth.exists():
        try:
            flown, log = analyse(scenario, truth, record_dir)
            summary.update(flown)
        except Exception as exc:  # noqa: BLE001 - report what went wrong, do not hide it
            problems.append(f"analysis failed: {type(exc).__name__}: {exc}")
    else:
        problems.append("no flight record or truth log")
    if fault_args:  # what the simulator injected (sim_bridge/faults.py counts)
        try:
            summary["faults"] = json.loads(fault_log.read_text())["counts"]
        except (OSError, ValueError, KeyError) as exc:
            problems.append(f"no fault log from the simulator ({exc})")
    summary["bench"] = bench_figures(summary)
    checks = summary.get("setpoint_checks") or {}
    if checks.get("nonfinite"):
        problems.append(f"{checks['nonfinite']} non-finite setpoint(s) sent")
    if checks.get("out_of_envelope"):
        problems.append(f"{checks['out_of_envelope']} out-of-envelope setpoint(s) sent")
    if not summary.get("engaged_s") and not interrupted:
        problems.append("never engaged")
    summary["problems"] = problems
    # an interrupted flight is not a verdict on the system: never "ok"
    summary["ok"] = not problems and not interrupted
    write_json(out / "summary.json", summary)
    plots = (None if log is None or args.no_plots or signals.signum is not None
             else plots_or_warning())
    if plots is not None:
        save_figures(out, {
            "trajectory_3d": plots.trajectory_3d({f"monitor ({flavor})": log},
                                                 title=f"demo ({flavor}): flown 3-D trajectory"),
            "relative_2d": plots.relative_2d(log, scenario.planner.d_min_m,
                                             scenario.planner.d_max_m),
        })
    if not args.quiet:
        eng = summary.get("engaged_dist3d_m") or {}
        print(f"shadowwing demo: engaged {summary.get('engaged_s')} s, in band "
              f"{summary.get('in_band_fraction', 0):.3f}, distance median "
              f"{eng.get('median', math.nan):.1f} m p95 {eng.get('p95', math.nan):.1f} m, "
              f"setpoints {summary.get('setpoints_sent')}, deadline misses "
              f"{summary.get('deadline_misses')}, tracks {summary.get('tracks_received')} "
              f"(rejected {summary.get('tracks_rejected')}) -> {out / 'summary.json'}")
    if load_n or sched is not None:  # the benchmark's line, quiet or not
        b = summary["bench"]
        lat = b["plan_latency_ms"]

        def num(x: Any, fmt: str) -> str:
            return "-" if x is None else format(x, fmt)

        print(f"shadowwing demo: load {load_n} busy process(es), sched {sched_mode}: "
              f"deadline misses {b['deadline_misses']} of {b['slots']} slots "
              f"({num(b['miss_percent'], '.2f')} %), plan latency p50 "
              f"{num(lat['p50'], '.0f')} ms p95 {num(lat['p95'], '.0f')} ms max "
              f"{num(lat['max'], '.0f')} ms, in band {num(b['in_band_fraction'], '.3f')}, "
              f"nice {nices}", flush=True)
    for p in problems:  # quiet or not: a failed flight says why (on stderr)
        print(f"shadowwing demo: problem: {p}", file=sys.stderr)
    signals.restore()
    if signals.signum is not None:  # also a signal during the analysis: no plots
        print(f"shadowwing demo: interrupted by {signals.name}", file=sys.stderr)
        return 128 + signals.signum
    return 0 if not problems else 1
