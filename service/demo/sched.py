"""The CPU scheduling of the demo's daemon: what shadowwing.service gives it (``--sched
unit``), applied before the daemon starts, and the nice values it really ran with."""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path
from typing import Any

UNIT_FILE = Path(__file__).resolve().parents[2] / "systemd" / "shadowwing.service"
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
    nice the command must start a session of its own (Child's new_session)."""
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
