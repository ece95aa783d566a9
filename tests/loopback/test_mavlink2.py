"""wire.mavlink2: both MAVLink edges speak MAVLink 2 without the MAVLINK20 environment
switch. Run in a fresh interpreter (this test process may have MAVLINK20 set by other
test modules): importing the edges leaves os.environ and pymavlink's global dialect
alone, and the bytes on the wire are MAVLink 2 frames (magic 0xFD), signed when asked."""

from __future__ import annotations

import itertools
import os
import subprocess
import sys

import pytest

from wire import mavlink2

SCRIPT = r"""
import os, socket
assert "MAVLINK20" not in os.environ
from pymavlink import mavutil
v1 = mavutil.mavlink
assert v1.WIRE_PROTOCOL_VERSION == "1.0"
import service.daemon.mavlink.link as io
import sim_bridge.mavlink_endpoint as ep
from planner.settings import BatterySettings
from sim_bridge.airframes import airframe
from sim_bridge.autopilot import Autopilot
from sim_bridge.plant import FixedWingPlant, PlantSettings
from wire import mavlink2
from wire.geodesy import DEFAULT_HOME
assert "MAVLINK20" not in os.environ, "an import set MAVLINK20"
assert mavutil.mavlink is v1, "an import switched pymavlink's global dialect"
assert io.mav.WIRE_PROTOCOL_VERSION == ep.mav.WIRE_PROTOCOL_VERSION == "2.0"

sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
sock.bind(("127.0.0.1", 0))
sock.settimeout(5.0)
port = sock.getsockname()[1]

conn = mavlink2.connect(f"udpout:127.0.0.1:{port}", source_system=7, source_component=1)
conn.mav.heartbeat_send(6, 8, 0, 0, 0)
frame = sock.recv(512)
assert frame[0] == 0xFD and frame[5] == 7, frame[:8]
conn.close()

settings = PlantSettings(airframe=airframe("small-uav"))
plant = FixedWingPlant(settings, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), on_ground=True)
ap = Autopilot("ardupilot", settings.airframe, settings.battery, {})
endpoint = ep.MavlinkEndpoint([f"udpout:127.0.0.1:{port}"], ap, DEFAULT_HOME, b"k" * 32)
try:
    endpoint.send_due(0.0, plant.state)
    frame = sock.recv(512)
    assert frame[0] == 0xFD and frame[2] & 0x01, frame[:8]  # v2, incompat flag: signed
finally:
    endpoint.close()
assert "MAVLINK20" not in os.environ and mavutil.mavlink is v1
print("ok")
"""


def test_edges_speak_mavlink2_without_the_environment_switch():
    env = {k: v for k, v in os.environ.items() if k not in ("MAVLINK20", "MAVLINK_DIALECT")}
    proc = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True,
                          env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip().endswith("ok")


def test_connect_refuses_a_dialect():
    with pytest.raises(TypeError, match="dialect"):
        mavlink2.connect("udpout:127.0.0.1:9", dialect="common")


class _Noisy:
    """A wire through the simulator's fault injector: frames written to it come out of
    ``take()`` corrupted, with line noise between them, as the sim's endpoint sends them."""

    def __init__(self, injector) -> None:
        self.injector, self.t_s, self.buf = injector, 0.0, bytearray()

    def write(self, frame: bytes) -> None:
        junk = self.injector.garbage(self.t_s)
        if junk:
            self.buf += junk
        self.buf += self.injector.corrupt_frame(self.t_s, bytes(frame))

    def take(self) -> bytes:
        out, self.buf = bytes(self.buf), bytearray()
        return out


def _stream_through(parser_cls, seed: int, prob: float, duration_s: float = 60.0):
    """An autopilot's stream (HEARTBEAT 1 Hz; GLOBAL_POSITION_INT, LOCAL_POSITION_NED,
    ATTITUDE, VFR_HUD 10 Hz) through ``mavlink-corrupt``; returns (heartbeat times, frames
    read, frames sent)."""
    from sim_bridge.faults import FaultInjector, FaultSchedule, parse_fault

    fault = parse_fault(f"mavlink-corrupt@0+{duration_s}:prob={prob}")
    wire = _Noisy(FaultInjector(FaultSchedule((fault,), seed=seed)))
    tx = mavlink2.mavlink.MAVLink(wire, srcSystem=1, srcComponent=1)
    rx = parser_cls(None, srcSystem=255, srcComponent=190)
    rx.robust_parsing = True
    beats, read, sent = [], 0, 0
    for k in range(int(duration_s * 10)):
        wire.t_s = t_s = k * 0.1
        if k % 10 == 0:
            tx.heartbeat_send(1, 3, 0, 0, 4)
            sent += 1
        tx.global_position_int_send(k, 473977418, 85455939, 600000, 100000, 1000, 2000, -30,
                                    9000)
        tx.local_position_ned_send(k, 1.0, 2.0, -100.0, 10.0, 20.0, 0.3)
        tx.attitude_send(k, 0.1, 0.05, 1.2, 0.01, 0.02, 0.03)
        tx.vfr_hud_send(25.0, 24.0, 90, 50, 100.0, 0.5)
        sent += 4
        for msg in rx.parse_buffer(wire.take()) or []:
            if msg.get_type() != "BAD_DATA":
                read += 1
            if msg.get_type() == "HEARTBEAT":
                beats.append(t_s)
    return beats, read, sent


def _max_gap(beats: list[float], duration_s: float = 60.0) -> float:
    edges = [0.0, *beats, duration_s]
    return max(b - a for a, b in itertools.pairwise(edges))


def test_rescanning_parser_reads_a_clean_stream_frame_for_frame():
    beats, read, sent = _stream_through(mavlink2.RescanningMAVLink, seed=1, prob=0.0,
                                        duration_s=0.1)
    assert read == sent == 5 and beats == [0.0]
    clean = mavlink2.mavlink.MAVLink(None)
    rx = mavlink2.RescanningMAVLink(None)
    rx.robust_parsing = True
    frames = [clean.heartbeat_encode(1, 3, 0, 0, 4).pack(clean),
              clean.attitude_encode(7, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0).pack(clean)]
    got = rx.parse_buffer(b"".join(frames))
    assert [m.get_type() for m in got] == ["HEARTBEAT", "ATTITUDE"]
    assert got[1].time_boot_ms == 7


def test_a_false_start_does_not_hold_back_the_frame_behind_it():
    """0xFE, 0xEB... claims a 243-byte frame; pymavlink's parser waits for 243 bytes and
    then drops them all. The heartbeat behind it comes out at once here."""
    clean = mavlink2.mavlink.MAVLink(None)
    beat = clean.heartbeat_encode(1, 3, 0, 0, 4).pack(clean)
    noise = bytes([0xFE, 0xEB, 0xEA, 0xCC, 0xCE, 0xE8, 0x58])
    rx = mavlink2.RescanningMAVLink(None)
    rx.robust_parsing = True
    assert "HEARTBEAT" in [m.get_type() for m in rx.parse_buffer(noise + beat)]
    base = mavlink2.mavlink.MAVLink(None)
    base.robust_parsing = True
    assert "HEARTBEAT" not in [m.get_type() for m in base.parse_buffer(noise + beat) or []]


def test_rescanning_parser_recovers_frames_behind_line_noise():
    """The simulator's mavlink-corrupt (10 % of frames flipped, 20 Hz bursts of random
    bytes), 5 seeds x 60 s: the flipped frames are lost, little else; pymavlink's own
    parser loses about a third of the heartbeats as well."""
    rows = {}
    for name, cls in (("pymavlink", mavlink2.mavlink.MAVLink),
                      ("rescanning", mavlink2.RescanningMAVLink)):
        runs = [_stream_through(cls, seed, 0.1) for seed in range(5)]
        beats = sum(len(r[0]) for r in runs) / (5 * 60)
        frames = sum(r[1] for r in runs) / sum(r[2] for r in runs)
        rows[name] = (beats, frames, max(_max_gap(r[0]) for r in runs))
    print(rows)
    beats, frames, gap = rows["rescanning"]
    assert beats >= 0.85 and frames >= 0.85, rows
    assert gap <= 3.0 + 1e-9, rows  # never three heartbeats in a row lost
    assert beats >= rows["pymavlink"][0] + 0.1, rows
