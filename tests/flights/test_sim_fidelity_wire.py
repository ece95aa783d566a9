"""The fidelity check of tests/unit/test_sim_fidelity.py over the wire: `shadowwing sim` as a
process, a pymavlink follower of our own on loopback, wall-clock time.

The in-process check steps the autopilot and the plant in sim time; this one runs the
rig the real numbers came from: the follower sees the aircraft only through
GLOBAL_POSITION_INT at the 4 Hz MAVProxy asks for (REQUEST_DATA_STREAM), commands it
with SET_ATTITUDE_TARGET (type_mask 198, roll only) at 10 Hz and GUIDED_CHANGE_SPEED /
GUIDED_CHANGE_ALTITUDE as COMMAND_INT, and measures the 3D distance from what it
received to a synthetic target it integrates itself. Real: ArduPlane 4.7.0-dev SITL,
shared/notes/autopilot-notes.md. Acceptance as in the in-process check (30 % or 3 m).
The default variant measures 20 s after the settle; the 120 s one is marked slow.
"""

from __future__ import annotations

import math
import os
import re
import time

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402
from support.fidelity import ALT_M, SETTLE_S, Target, within  # noqa: E402
from support.loopback import ROOT  # noqa: E402
from support.sim_link import SimProcess, free_port, gcs_link, local_of  # noqa: E402

G = 9.80665
K1, K2 = 0.04, 0.4  # the cross-track law of test_sim_fidelity.follower_attitude
REAL = {False: (0.8, 3.6), True: (4.4, 6.9)}  # attitude roll law at 18 m/s: median, p95


def _command_int(conn, command: int, p1=0.0, p2=0.0, p3=0.0, p4=0.0, z=0.0) -> None:
    conn.mav.command_int_send(1, 1, mavutil.mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                              command, 0, 0, p1, p2, p3, p4, 0, 0, z)


def _roll_quaternion(roll_rad: float) -> list[float]:
    return [math.cos(roll_rad / 2), math.sin(roll_rad / 2), 0.0, 0.0]


def _scenario(tmp_path) -> str:
    """The demo scenario with the in-process rig's start: level at ALT_M, 22 m/s (the
    SITL cruise speed, as after a takeoff), so both checks settle from the same state."""
    text = (ROOT / "service" / "scenarios" / "demo.toml").read_text()
    start = text.index("[start]")
    head, tail = text[:start], text[start:]
    tail = re.sub(r"(?m)^vx_m_s = [-\d.]+", "vx_m_s = 22.0", tail, count=1)
    tail = re.sub(r"(?m)^z_m = [-\d.]+", f"z_m = {ALT_M}", tail, count=1)
    path = tmp_path / "fidelity.toml"
    path.write_text(head + tail)
    return str(path)


def fly_over_the_wire(tmp_path, weave: bool, measure_s: float,
                      speed_m_s: float = 18.0) -> tuple[float, float, dict]:
    port = free_port()
    with SimProcess(tmp_path, "--flavor", "ardupilot", "--mavlink",
                    f"udpout:127.0.0.1:{port}", "--scenario", _scenario(tmp_path),
                    "--airborne", "--start-mode", "GUIDED") as sim:
        conn = gcs_link(port, stream_hz=4)
        try:
            first = conn.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=10.0)
            assert first is not None, "no GLOBAL_POSITION_INT from the sim"
            e0, n0, _ = local_of(first)
            base = math.atan2(first.vy, first.vx)  # course, rad from north (NED velocities)
            # the target: 20 m ahead of the aircraft on its course, at ALT_M, flying that
            # course (straight, or weaving about it), integrated on the follower's clock
            tgt = Target(speed_m_s, weave)
            tgt.east_m, tgt.north_m = 0.0, 0.0

            def target_world():
                ce, cn = math.cos(base), math.sin(base)
                # rotate the target's own frame (north = base course) into east/north
                east = e0 + 20.0 * math.sin(base) + tgt.east_m * ce + tgt.north_m * cn
                north = n0 + 20.0 * math.cos(base) - tgt.east_m * cn + tgt.north_m * ce
                ve, vn = tgt.velocity()
                return east, north, (ve * ce + vn * cn, -ve * cn + vn * ce)

            _command_int(conn, mavutil.mavlink.MAV_CMD_GUIDED_CHANGE_ALTITUDE, z=ALT_M)
            seen = local_of(first) + (first.vy * 1e-2, first.vx * 1e-2)  # e, n, up, ve, vn
            integral, dists, rates = 0.0, [], {"position": 0}
            t0 = last = time.monotonic()
            tick = 0
            while True:
                now = time.monotonic()
                if now - t0 >= SETTLE_S + measure_s:
                    break
                while (msg := conn.recv_match(type="GLOBAL_POSITION_INT", blocking=False)):
                    seen = local_of(msg) + (msg.vy * 1e-2, msg.vx * 1e-2)
                    rates["position"] += 1
                tgt.advance(now - last)
                last = now
                te, tn, (tve, tvn) = target_world()
                v = math.hypot(tve, tvn)
                ue, un = tve / v, tvn / v
                de, dn = seen[0] - te, seen[1] - tn
                y = de * un - dn * ue
                y_dot = (seen[3] - tve) * un - (seen[4] - tvn) * ue
                a_lat = speed_m_s * tgt.turn_rate(tgt.t_s) - K1 * y - K2 * y_dot
                conn.mav.set_attitude_target_send(
                    0, 1, 1, 198, _roll_quaternion(math.atan(a_lat / G)), 0, 0, 0, 0.0)
                if tick % 2 == 0:
                    gap = -(de * ue + dn * un)
                    integral = float(np.clip(integral + gap * 0.2, -200.0, 200.0))
                    speed = float(np.clip(v + 0.25 * gap + 0.02 * integral, 10.0, 30.0))
                    _command_int(conn, mavutil.mavlink.MAV_CMD_GUIDED_CHANGE_SPEED, 0.0, speed)
                if now - t0 >= SETTLE_S:
                    dists.append(math.dist(seen[:3], (te, tn, ALT_M)))
                tick += 1
                time.sleep(max(0.0, t0 + tick * 0.1 - time.monotonic()))
            assert sim.alive(), sim.stderr_path.read_text()[-2000:]
        finally:
            conn.close()
    rates["position_hz"] = rates["position"] / (SETTLE_S + measure_s)
    d = np.array(dists)
    return float(np.median(d)), float(np.percentile(d, 95)), rates


def _check(tmp_path, weave: bool, measure_s: float) -> None:
    med, p95, rates = fly_over_the_wire(tmp_path, weave, measure_s)
    assert 3.0 <= rates["position_hz"] <= 5.0, rates  # the rate asked for, on the wall clock
    real_med, real_p95 = REAL[weave]
    assert within(med, real_med), f"median {med:.1f} m vs real {real_med} m"
    assert within(p95, real_p95), f"p95 {p95:.1f} m vs real {real_p95} m"


def test_attitude_law_over_the_wire_weave_short(tmp_path):
    _check(tmp_path, True, 20.0)


@pytest.mark.slow
@pytest.mark.parametrize("weave", [False, True], ids=["straight", "weave"])
def test_attitude_law_over_the_wire_120s(tmp_path, weave):
    _check(tmp_path, weave, 120.0)


# PYTHONPATH=tests python tests/flights/test_sim_fidelity_wire.py [measure_s]
if __name__ == "__main__":
    import sys
    import tempfile
    from pathlib import Path

    span = float(sys.argv[1]) if len(sys.argv) > 1 else 120.0
    for weave in (False, True):
        with tempfile.TemporaryDirectory() as tmp:
            med, p95, rates = fly_over_the_wire(Path(tmp), weave, span)
        print(f"| attitude roll law, over the wire | {'weave' if weave else 'straight'} 18 m/s"
              f" | {med:.1f} / {p95:.1f} | {REAL[weave][0]} / {REAL[weave][1]} | "
              f"{rates['position_hz']:.1f} Hz |", flush=True)
