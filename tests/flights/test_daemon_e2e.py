"""The daemon end to end: simulator, daemon and clients as separate processes on loopback.

One flight (module fixture), ArduPlane flavour, engaged by a Zenoh engage command:
a Zenoh peer in another process validates the daemon's status and plan against the
schemas and queries its config; MAVProxy watches as a ground station; a ground station
(pymavlink) takes over by changing mode mid-flight and the daemon sends nothing after
it noticed; SIGTERM stops the daemon within 2 s with the flight record intact.
The ``shadowwing demo`` runs for both flavours are in test_demo.py.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

import pytest  # noqa: E402
from pymavlink import mavutil  # noqa: E402
from support.loopback import child_env, wait_until  # noqa: E402

from service.daemon.record import read_record  # noqa: E402
from service.demo.config import (  # noqa: E402
    DEMO_AIRFRAME,
    client_config,
    daemon_config,
    free_port,
)
from service.demo.hub import Hub  # noqa: E402
from service.demo.processes import stop_child  # noqa: E402
from service.scenario_files import load_scenario  # noqa: E402
from sim_bridge.airframes import airframe as sim_airframe  # noqa: E402
from wire.telemetry import cmd_key, encode_command  # noqa: E402

PEER = textwrap.dedent("""
    import json, sys, time, zenoh
    from wire.telemetry import decode_status, decode_plan, TelemetryError
    conf = zenoh.Config.from_file(sys.argv[1])
    out = {"status_ok": 0, "status_bad": [], "plan_ok": 0, "plan_bad": [], "config": None,
           "states": []}
    def on_status(s):
        try:
            doc = decode_status(s.payload.to_bytes())
            out["status_ok"] += 1
            out["states"].append(doc["state"])
        except TelemetryError as e:
            out["status_bad"].append(str(e))
    def on_plan(s):
        try:
            decode_plan(s.payload.to_bytes()); out["plan_ok"] += 1
        except TelemetryError as e:
            out["plan_bad"].append(str(e))
    with zenoh.open(conf) as z:
        a = z.declare_subscriber("shadowwing/monitor-1/status", on_status)
        b = z.declare_subscriber("shadowwing/monitor-1/plan", on_plan)
        time.sleep(float(sys.argv[2]))
        for reply in z.get("shadowwing/monitor-1/config", timeout=5.0):
            if reply.ok is not None:
                out["config"] = json.loads(reply.ok.payload.to_bytes())
        a.undeclare(); b.undeclare()
    print(json.dumps({k: (v[-50:] if isinstance(v, list) else v) for k, v in out.items()}))
""")


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    out = tmp_path_factory.mktemp("e2e")
    scenario = load_scenario("demo")
    daemon_port, gcs_port, proxy_port = (free_port(socket.SOCK_DGRAM) for _ in range(3))
    hub = Hub(None, free_port(socket.SOCK_STREAM))
    zfile = out / "zenoh-client.json5"
    zfile.write_text(client_config(hub.connect))
    capacity = sim_airframe(DEMO_AIRFRAME).battery_capacity_j  # told, as an operator would
    cfg = daemon_config(scenario, "ardupilot", daemon_port, str(zfile), None, capacity)
    cfg = cfg.replace("auto_engage = true", "auto_engage = false")
    (out / "daemon.toml").write_text(cfg)
    procs: list[subprocess.Popen] = []
    logs = []

    def start(name: str, args: list[str]) -> subprocess.Popen:
        log = open(out / f"{name}.log", "w")  # noqa: SIM115
        logs.append(log)
        p = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, env=child_env(), cwd=out)
        procs.append(p)
        return p

    facts: dict = {"out": out, "hub": hub}
    gcs = None
    try:
        daemon = start("daemon", [sys.executable, "-m", "service.cli", "run", "--config",
                                  str(out / "daemon.toml"), "--record", str(out / "record")])
        start("sim", [sys.executable, "-m", "service.cli", "sim", "--flavor", "ardupilot",
                      "--mavlink", f"udpout:127.0.0.1:{daemon_port}",
                      "--mavlink", f"udpout:127.0.0.1:{gcs_port}",
                      "--mavlink", f"udpout:127.0.0.1:{proxy_port}",
                      "--scenario", "demo", "--zenoh-config", str(zfile), "--airborne",
                      "--airframe", DEMO_AIRFRAME,
                      "--start-mode", "FBWA", "--param",
                      f"AIRSPEED_CRUISE={scenario.target.speed_m_s}",
                      "--truth-log", str(out / "truth.csv")])
        mavproxy = shutil.which("mavproxy.py") or str(Path(sys.executable).parent /
                                                      "mavproxy.py")
        (out / "mavproxy").mkdir()
        proxy = start("mavproxy", [sys.executable, mavproxy,
                                   f"--master=udpin:127.0.0.1:{proxy_port}", "--daemon",
                                   "--non-interactive", f"--state-basedir={out / 'mavproxy'}",
                                   "--default-modules=link,log,param,mode,cmdlong,output"])
        peer = start("peer", [sys.executable, "-c", PEER, str(zfile), "40"])
        gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255,
                                         source_component=190)
        assert gcs.wait_heartbeat(timeout=30) is not None, "the sim is not talking"
        ready = wait_until(lambda: hub.latest().get("state") == "ready", 60.0)
        facts["ready_seen"] = bool(ready)
        hub.session.put(cmd_key("monitor-1"), encode_command("engage", time.time(), "test"))
        engaged = wait_until(lambda: hub.latest().get("state") == "engaged", 60.0)
        facts["engaged_seen"] = bool(engaged)
        time.sleep(15.0)  # tail
        facts["status_before_takeover"] = hub.latest()
        # the pilot takes over: FBWA from the ground station
        takeover_unix = time.time()
        gcs.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 5, 0, 0, 0,
                                  0, 0)
        facts["takeover_unix_s"] = takeover_unix
        facts["disengaged_seen"] = bool(wait_until(
            lambda: hub.latest().get("state") == "disengaged", 10.0))
        time.sleep(3.0)
        facts["peer"] = None
        try:
            peer.wait(timeout=40.0)
        except subprocess.TimeoutExpired:
            pass
        peer_log = (out / "peer.log").read_text()
        for line in peer_log.splitlines()[::-1]:
            if line.startswith("{"):
                facts["peer"] = json.loads(line)
                break
        rc, took = stop_child(daemon, timeout_s=10.0)
        facts["daemon_rc"], facts["daemon_stop_s"] = rc, took
        stop_child(proxy)
        facts["mavproxy_log"] = (out / "mavproxy.log").read_text(errors="replace")
        facts["record"] = read_record(out / "record")
        yield facts
    finally:
        if gcs is not None:
            gcs.close()
        for p in procs:
            stop_child(p)
        for log in logs:
            log.close()
        hub.close()


def test_engage_command_over_zenoh_engages(flight) -> None:
    assert flight["ready_seen"], "the daemon never reported ready"
    assert flight["engaged_seen"], "the engage command did not engage"
    s = flight["status_before_takeover"]
    assert s["state"] in ("engaged", "fallback") and s["link_ok"] is True
    assert s["setpoints_sent"] > 0 and s["mode"] == "GUIDED"


def test_peer_in_another_process_validates_status_and_plan_and_reads_config(flight) -> None:
    peer = flight["peer"]
    assert peer is not None, (flight["out"] / "peer.log").read_text()
    assert peer["status_ok"] > 50 and not peer["status_bad"]
    assert peer["plan_ok"] > 10 and not peer["plan_bad"]
    assert peer["config"]["ids"]["vehicle_id"] == "monitor-1"
    assert peer["config"]["planner"]["horizon"] == 100


def test_pilot_takeover_stops_commanding_and_is_not_fought(flight) -> None:
    assert flight["disengaged_seen"]
    slots = [ln for ln in flight["record"] if ln.get("kind") == "slot"]
    first_off = next(ln["t_s"] for ln in slots if ln["state"] == "disengaged")
    noticed_s = first_off - flight["takeover_unix_s"]
    assert 0.0 <= noticed_s < 2.5, noticed_s  # heartbeats carry the mode at 1 Hz
    after = [c for ln in slots if ln["t_s"] > first_off for c in ln["commands"]]
    assert after == [], after[:3]
    # never back in GUIDED: the daemon did not request the mode again
    modes_after = {ln["vehicle"]["mode"] for ln in slots if ln["t_s"] > first_off + 1.5
                   and "vehicle" in ln}
    assert modes_after == {"FBWA"}, modes_after


def test_mavproxy_beside_the_daemon_sees_the_aircraft(flight) -> None:
    text = flight["mavproxy_log"]
    assert "Detected vehicle 1:1" in text, text[-2000:]
    assert "GUIDED" in text and "FBWA" in text, text[-2000:]


def test_sigterm_stops_within_2_s_with_the_record_intact(flight) -> None:
    assert flight["daemon_rc"] == 0
    assert flight["daemon_stop_s"] < 2.0, flight["daemon_stop_s"]
    kinds = [ln["kind"] for ln in flight["record"]]
    assert kinds[0] == "header" and kinds[-1] == "footer"
    assert kinds.count("slot") > 100
    footer = flight["record"][-1]["summary"]
    assert footer["setpoints_sent"] > 0 and footer["tracks_received"] > 100
    # a straight target never takes the weave's mean course
    weights = [ln["course_weight"] for ln in flight["record"] if ln["kind"] == "slot"]
    assert len(weights) == kinds.count("slot") and max(weights) == 0.0
