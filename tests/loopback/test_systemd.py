"""systemd integration: sd_notify over a real AF_UNIX datagram socket, the units pass
``systemd-analyze verify``, the exposure score in docs/deploy.md is the measured one, and
the daemon's stack runs inside the unit's seccomp sandbox (rebuilt with libseccomp)."""

from __future__ import annotations

import os
import re
import shutil
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from service.daemon import systemd_notify as sd

ROOT = Path(__file__).resolve().parents[2]
UNIT = ROOT / "systemd" / "shadowwing.service"
SIM_UNIT = ROOT / "systemd" / "shadowwing-sim.service"
INSTALLED_BIN = "/opt/shadowwing/.venv/bin/shadowwing"
ANALYZE = shutil.which("systemd-analyze")
needs_analyze = pytest.mark.skipif(ANALYZE is None, reason="systemd-analyze is not installed "
                                   "(.ci/run installs Debian's systemd package)")


# -------------------------------------------------------------------- sd_notify


@pytest.fixture
def notify_socket(tmp_path, monkeypatch):
    path = tmp_path / "notify.sock"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    try:
        sock.bind(str(path))
        sock.settimeout(2.0)
        monkeypatch.setenv("NOTIFY_SOCKET", str(path))
        yield sock
    finally:
        sock.close()


def test_notify_messages_reach_the_socket(notify_socket):
    assert sd.ready("links up")
    assert notify_socket.recv(4096) == b"READY=1\nSTATUS=links up"
    assert sd.watchdog()
    assert notify_socket.recv(4096) == b"WATCHDOG=1"
    assert sd.status("engaged\ntracking  target-1")
    assert notify_socket.recv(4096) == b"STATUS=engaged tracking target-1"  # one line
    assert sd.stopping()
    assert notify_socket.recv(4096) == b"STOPPING=1"
    assert sd.notify("EXTEND_TIMEOUT_USEC=5000000")
    assert notify_socket.recv(4096) == b"EXTEND_TIMEOUT_USEC=5000000"


def test_notify_abstract_socket(monkeypatch):
    name = f"shadowwing-test-{os.getpid()}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    try:
        sock.bind(b"\0" + name.encode())
        sock.settimeout(2.0)
        monkeypatch.setenv("NOTIFY_SOCKET", "@" + name)
        assert sd.ready()
        assert sock.recv(4096) == b"READY=1"
    finally:
        sock.close()


def test_notify_without_systemd_is_a_noop(monkeypatch, tmp_path):
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    assert sd.ready() is False and sd.watchdog() is False and sd.status("x") is False
    monkeypatch.setenv("NOTIFY_SOCKET", "")
    assert sd.stopping() is False
    monkeypatch.setenv("NOTIFY_SOCKET", str(tmp_path / "nobody-listens.sock"))
    assert sd.watchdog() is False  # a send error is reported, never raised
    monkeypatch.setenv("NOTIFY_SOCKET", "vsock:2:1234")
    assert sd.ready() is False


def test_watchdog_interval(monkeypatch):
    monkeypatch.delenv("WATCHDOG_PID", raising=False)
    monkeypatch.delenv("WATCHDOG_USEC", raising=False)
    assert sd.watchdog_interval_s() is None
    monkeypatch.setenv("WATCHDOG_USEC", "5000000")
    assert sd.watchdog_interval_s() == 5.0
    monkeypatch.setenv("WATCHDOG_PID", str(os.getpid()))
    assert sd.watchdog_interval_s() == 5.0
    monkeypatch.setenv("WATCHDOG_PID", str(os.getpid() + 1))
    assert sd.watchdog_interval_s() is None  # meant for another process
    monkeypatch.setenv("WATCHDOG_PID", "abc")
    assert sd.watchdog_interval_s() is None
    monkeypatch.delenv("WATCHDOG_PID")
    for bad in ("0", "-1", "5s", ""):
        monkeypatch.setenv("WATCHDOG_USEC", bad)
        assert sd.watchdog_interval_s() is None


# -------------------------------------------------------------------- units


def _unit_with_real_binary(unit: Path, tmp_path: Path) -> Path:
    """The unit as shipped, with ExecStart pointing at this checkout's installed console
    script instead of /opt/shadowwing (verify requires the binary to exist)."""
    binary = Path(sys.executable).with_name("shadowwing")
    assert binary.is_file(), f"{binary}: the package is not installed in this venv"
    text = unit.read_text(encoding="utf-8")
    assert INSTALLED_BIN in text
    copy = tmp_path / unit.name
    copy.write_text(text.replace(INSTALLED_BIN, str(binary)), encoding="utf-8")
    return copy


def _directives(unit: Path) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for line in unit.read_text(encoding="utf-8").splitlines():
        if "=" in line and not line.lstrip().startswith(("#", ";", "[")):
            key, _, value = line.partition("=")
            out.setdefault(key.strip(), []).append(value.strip())
    return out


@needs_analyze
@pytest.mark.parametrize("unit", [UNIT, SIM_UNIT], ids=lambda p: p.name)
def test_units_pass_systemd_analyze_verify(unit, tmp_path):
    copy = _unit_with_real_binary(unit, tmp_path)
    proc = subprocess.run([ANALYZE, "verify", str(copy)], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stderr.strip() == "", proc.stderr  # no warnings either


@needs_analyze
def test_verify_catches_a_broken_unit(tmp_path):
    """The verify step can fail: a misspelt directive and a missing binary are reported."""
    copy = _unit_with_real_binary(UNIT, tmp_path)
    copy.write_text(copy.read_text().replace("WatchdogSec=", "WatchdogSecs="))
    proc = subprocess.run([ANALYZE, "verify", str(copy)], capture_output=True, text=True,
                          timeout=60)
    assert "WatchdogSecs" in proc.stderr
    missing = tmp_path / "missing" / "shadowwing.service"
    missing.parent.mkdir()
    shutil.copy(UNIT, missing)  # ExecStart at /opt/shadowwing, absent here
    proc = subprocess.run([ANALYZE, "verify", str(missing)], capture_output=True, text=True,
                          timeout=60)
    if not Path(INSTALLED_BIN).exists():
        assert proc.returncode != 0 and "is not executable" in proc.stderr


def test_unit_supervision_and_sandbox_directives():
    d = _directives(UNIT)
    assert d["Type"] == ["notify"] and d["NotifyAccess"] == ["main"]
    assert d["WatchdogSec"] == ["5"] and d["Restart"] == ["on-failure"]
    assert d["RestartPreventExitStatus"] == ["2"]  # check-config's status: no restart loop
    assert d["EnvironmentFile"] == ["-/etc/shadowwing/shadowwing.env"]
    assert d["ExecStart"] == [f"{INSTALLED_BIN} run --config /etc/shadowwing/shadowwing.toml "
                              "$SHADOWWING_ARGS"]
    assert d["User"] == ["shadowwing"] and d["SupplementaryGroups"] == ["dialout"]
    assert d["DevicePolicy"] == ["closed"] and d["DeviceAllow"]
    assert d["CapabilityBoundingSet"] == [""]
    for key in ("NoNewPrivileges", "ProtectHome", "PrivateTmp", "MemoryDenyWriteExecute",
                "LockPersonality", "RestrictSUIDSGID"):
        assert d[key] == ["yes"], key
    assert d["ProtectSystem"] == ["strict"]
    env = _directives(ROOT / "systemd" / "shadowwing.env")
    assert set(env) == {"SHADOWWING_ARGS"}


def test_unit_cpu_scheduling_puts_the_flight_before_other_work():
    """Nice= and CPUWeight= above ordinary work, no real-time policy (the sandbox keeps
    RestrictRealtime=yes); the worker sits between the loop and ordinary processes."""
    from service.daemon.planner_worker import worker_nice
    from service.demo.sched import unit_scheduling

    d = _directives(UNIT)
    nice, weight = int(d["Nice"][0]), int(d["CPUWeight"][0])
    assert -20 <= nice < 0 and 100 < weight <= 10000, (nice, weight)
    assert d["RestrictRealtime"] == ["yes"] and "CPUSchedulingPolicy" not in d
    sched = unit_scheduling(UNIT)  # what `shadowwing demo --sched unit` applies
    assert (sched["nice"], sched["policy"], sched["cpu_weight"]) == (nice, None, str(weight))
    assert nice < worker_nice(nice) < 0
    assert [worker_nice(n) for n in (0, 5, -1, -3)] == [0, 5, 0, 0]


_WORKER_NICE_PROBE = textwrap.dedent('''
    import os, sys
    from service.daemon.planner_worker import PlannerWorker
    try:
        os.setpriority(os.PRIO_PROCESS, 0, int(sys.argv[1]))
    except PermissionError:
        sys.exit(77)
    worker = PlannerWorker()
    worker.start()
    pid = worker._pool.submit(os.getpid).result(timeout=120)
    nices = set()
    for tid in os.listdir(f"/proc/{pid}/task"):
        stat = open(f"/proc/{pid}/task/{tid}/stat").read()
        nices.add(int(stat.rsplit(")", 1)[1].split()[16]))
    worker.stop()
    print(os.getpriority(os.PRIO_PROCESS, 0), *sorted(nices))
''')


@pytest.mark.parametrize("loop_nice", ["unit", 0])
def test_planner_worker_runs_below_a_prioritised_loop(loop_nice):
    """A daemon at the unit's Nice= spawns its planner worker, every thread of it, at
    worker_nice(); a daemon without priority leaves its worker at its own nice."""
    from service.daemon.planner_worker import worker_nice

    nice = int(_directives(UNIT)["Nice"][0]) if loop_nice == "unit" else loop_nice
    proc = subprocess.run([sys.executable, "-c", _WORKER_NICE_PROBE, str(nice)], cwd=ROOT,
                          capture_output=True, text=True, timeout=180)
    if proc.returncode == 77:
        pytest.skip(f"not permitted to set nice {nice} here (needs root or CAP_SYS_NICE)")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert [int(v) for v in proc.stdout.split()] == [nice, worker_nice(nice)], proc.stdout


@needs_analyze
def test_exposure_score_in_docs_is_the_measured_one(tmp_path):
    copy = _unit_with_real_binary(UNIT, tmp_path)
    proc = subprocess.run([ANALYZE, "security", "--offline=yes", str(copy)],
                          capture_output=True, text=True, timeout=60)
    m = re.search(r"Overall exposure level for \S+: (\d+\.\d+) (\w+)", proc.stdout)
    assert m, proc.stdout[-500:] + proc.stderr
    score = float(m.group(1))
    assert score <= 2.0, f"exposure {score}: the sandbox got weaker"
    docs = (ROOT / "docs" / "deploy.md").read_text(encoding="utf-8")
    claimed = re.search(r"exposure level (\d+\.\d+) \((\w+)\)", docs)
    assert claimed, "docs/deploy.md does not state the exposure level"
    assert (float(claimed.group(1)), claimed.group(2)) == (score, m.group(2))


# -------------------------------------------------------------------- the sandbox itself

_SECCOMP_DIR = "/usr/lib/python3/dist-packages"


def _seccomp_available() -> bool:
    proc = subprocess.run([sys.executable, "-c", f"import sys; sys.path.append("
                           f"{_SECCOMP_DIR!r}); import seccomp"], capture_output=True)
    return proc.returncode == 0


_PROBE = textwrap.dedent('''
    """shadowwing.service's seccomp rules, as systemd 252 builds them, then the stack."""
    import asyncio, errno, json, mmap, socket, subprocess, sys, time
    sys.path.append(SECCOMP_DIR)
    import seccomp

    def expand(name):
        out = subprocess.run(["systemd-analyze", "syscall-filter", name], check=True,
                             capture_output=True, text=True).stdout
        calls = set()
        for line in out.splitlines()[1:]:
            item = line.strip()
            if item and not item.startswith("#"):
                calls |= expand(item) if item.startswith("@") else {item}
        return calls

    # RestrictAddressFamilies=AF_UNIX AF_INET AF_INET6 and MemoryDenyWriteExecute=yes
    g = seccomp.SyscallFilter(defaction=seccomp.ALLOW)
    for fam in [0, *range(3, 10)]:
        g.add_rule(seccomp.ERRNO(errno.EAFNOSUPPORT), "socket", seccomp.Arg(0, seccomp.EQ, fam))
    g.add_rule(seccomp.ERRNO(errno.EAFNOSUPPORT), "socket", seccomp.Arg(0, seccomp.GE, 11))
    wx, x = mmap.PROT_WRITE | mmap.PROT_EXEC, mmap.PROT_EXEC
    g.add_rule(seccomp.ERRNO(errno.EPERM), "mmap", seccomp.Arg(2, seccomp.MASKED_EQ, wx, wx))
    for call in ("mprotect", "pkey_mprotect"):
        g.add_rule(seccomp.ERRNO(errno.EPERM), call, seccomp.Arg(2, seccomp.MASKED_EQ, x, x))
    g.add_rule(seccomp.ERRNO(errno.EPERM), "shmat",
               seccomp.Arg(2, seccomp.MASKED_EQ, 0o100000, 0o100000))
    # SystemCallFilter=@system-service ~@privileged, SystemCallErrorNumber=EPERM
    f = seccomp.SyscallFilter(defaction=seccomp.ERRNO(errno.EPERM))
    for call in sorted(expand("@system-service") - expand("@privileged")):
        try:
            f.add_rule(seccomp.ALLOW, call)
        except (RuntimeError, ValueError, OSError):
            pass  # not a syscall on this architecture
    g.load()
    f.load()
    for probe in (lambda: socket.socket(socket.AF_NETLINK, socket.SOCK_RAW),
                  lambda: mmap.mmap(-1, 4096, prot=7), lambda: __import__("os").chroot("/")):
        try:
            probe()
            sys.exit("the sandbox is not in force")
        except OSError:
            pass
    print("sandbox in force")

    import numpy, scipy, cvxpy, clarabel, filterpy, jsonschema, pymap3d  # noqa
    import zenoh
    from pymavlink import mavutil
    from planner.mission import run_mission
    from service.scenario_files import load_scenario
    log = run_mission(load_scenario("paper-linear"), horizon=20, slots=4)
    print("planner ok")
    zport, mport = int(sys.argv[1]), int(sys.argv[2])
    cfg = zenoh.Config.from_file("examples/zenoh-client.json5")
    cfg.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{zport}"]))
    other = zenoh.open(zenoh.Config.from_json5(json.dumps({
        "mode": "peer", "listen": {"endpoints": [f"tcp/127.0.0.1:{zport}"]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}}})))
    got = []
    sub = other.declare_subscriber("shadowwing/probe", lambda s: got.append(1))
    aircraft = zenoh.open(cfg)
    t0 = time.monotonic()
    while not got and time.monotonic() - t0 < 10:
        aircraft.put("shadowwing/probe", b"1")
        time.sleep(0.1)
    sub.undeclare(); aircraft.close(); other.close()
    print("zenoh ok" if got else "zenoh FAILED")
    a = mavutil.mavlink_connection(f"udpin:127.0.0.1:{mport}", source_system=1,
                                   source_component=191)
    b = mavutil.mavlink_connection(f"udpout:127.0.0.1:{mport}", source_system=1)
    b.mav.heartbeat_send(1, 3, 0, 0, 0)
    ok = a.recv_match(type="HEARTBEAT", blocking=True, timeout=5) is not None
    a.close(); b.close()
    print("mavlink ok" if ok else "mavlink FAILED")
    print("asyncio ok" if asyncio.run(asyncio.to_thread(lambda: 42)) == 42 else "asyncio FAILED")
''')


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@needs_analyze
def test_daemon_stack_runs_inside_the_units_seccomp_sandbox():
    """numpy/cvxpy/Clarabel, Zenoh with the example config, pymavlink on UDP and asyncio
    threads, under the unit's SystemCallFilter, RestrictAddressFamilies and
    MemoryDenyWriteExecute (checked to be in force first)."""
    if not _seccomp_available():
        pytest.skip(f"libseccomp's Python module (Debian python3-seccomp, {_SECCOMP_DIR}) "
                    "does not load in this interpreter")
    code = _PROBE.replace("SECCOMP_DIR", repr(_SECCOMP_DIR))
    proc = subprocess.run([sys.executable, "-c", code, str(_free_port(socket.SOCK_STREAM)),
                           str(_free_port(socket.SOCK_DGRAM))], cwd=ROOT, capture_output=True,
                          text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout + proc.stderr[-3000:]
    assert proc.stdout.split() == ["sandbox", "in", "force", "planner", "ok", "zenoh", "ok",
                                   "mavlink", "ok", "asyncio", "ok"], proc.stdout
