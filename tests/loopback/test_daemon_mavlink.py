"""service.daemon.mavlink (MavlinkIO) against the real simulator and real pymavlink peers on
loopback: link and flavour, state in the planner frame, envelope parameters, commands
and acks, refused NaN, the healthy-only heartbeat, link loss and recovery, garbage,
signing, MAVProxy beside the daemon. Protocol behaviour is asserted, not flight numbers
(the simulator's plant and defaults change independently)."""

from __future__ import annotations

import math
import os
import random
import shutil
import socket
import struct
import subprocess
import threading
import time
from contextlib import contextmanager

import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from service.daemon.commands import (  # noqa: E402
    AttitudeTarget,
    ChangeAltitude,
    ChangeHeading,
    ChangeSpeed,
    CommandError,
    GlobalAltitudeTarget,
    PositionTarget,
    Reposition,
    SetMode,
)
from service.daemon.mavlink import MavlinkIO, MavlinkIOError  # noqa: E402
from service.daemon.mavlink.decode import ENVELOPE_PARAMS, decode_param_value  # noqa: E402
from service.daemon.mavlink.encode import (  # noqa: E402
    attitude_type_mask,
    euler_to_quaternion,
)
from service.daemon.mavlink.io import split_url  # noqa: E402
from service.daemon.mavlink.link import HEARTBEAT_TIMEOUT_FACTOR  # noqa: E402
from service.scenario_files import load_scenario  # noqa: E402
from sim_bridge.runner import SimHandle, SimOptions  # noqa: E402
from wire.geodesy import DEFAULT_HOME, to_local  # noqa: E402

mav = mavutil.mavlink
HOME = DEFAULT_HOME
SCENARIO = load_scenario("paper-linear")


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def running_sim(flavor: str, url: str, **kw):
    sim = SimHandle(SimOptions(flavor=flavor, mavlink=[url], scenario=SCENARIO, airborne=True,
                               target=False, **kw))
    try:
        sim.start()
        yield sim
    finally:
        sim.stop()


@contextmanager
def running_io(url: str, **kw):
    io = MavlinkIO(url, **kw)
    try:
        io.start()
        yield io
    finally:
        io.stop()


def wait_for(io: MavlinkIO, cond, timeout: float = 5.0, healthy: bool = True) -> bool:
    """Poll ``cond`` (reporting the loop healthy meanwhile) until true or timeout."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if healthy:
            io.report_healthy()
        if cond():
            return True
        time.sleep(0.05)
    return bool(cond())


@contextmanager
def sim_and_io(flavor: str = "ardupilot", **io_kw):
    port = free_port()
    with running_io(f"udpin:127.0.0.1:{port}", **io_kw) as io, \
            running_sim(flavor, f"udpout:127.0.0.1:{port}") as sim:
        assert wait_for(io, lambda: io.link_ok and io.state() is not None), io.stats()
        yield sim, io


def angle_diff(a: float, b: float) -> float:
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


# -- pure helpers ----------------------------------------------------------------------
def test_decode_param_value_c_cast_and_bytewise():
    as_float_bits = struct.unpack("<f", struct.pack("<i", 5))[0]
    assert decode_param_value(as_float_bits, mav.MAV_PARAM_TYPE_INT32, bytewise=True) == 5
    negative = struct.unpack("<f", struct.pack("<i", -3))[0]
    assert decode_param_value(negative, mav.MAV_PARAM_TYPE_INT32, bytewise=True) == -3
    byte = struct.unpack("<f", struct.pack("<B", 200) + b"\0\0\0")[0]
    assert decode_param_value(byte, mav.MAV_PARAM_TYPE_UINT8, bytewise=True) == 200
    # ArduPilot casts: the float is the value; a REAL32 is never reinterpreted
    assert decode_param_value(80.0, mav.MAV_PARAM_TYPE_INT32, bytewise=False) == 80.0
    assert decode_param_value(22.5, mav.MAV_PARAM_TYPE_REAL32, bytewise=True) == 22.5


def test_quaternion_round_trip_and_masks():
    for roll, pitch, yaw in ((0.3, -0.1, 2.0), (-0.9, 0.2, -3.0), (0.0, 0.0, 0.0)):
        w, x, y, z = euler_to_quaternion(roll, pitch, yaw)
        assert w * w + x * x + y * y + z * z == pytest.approx(1.0)
        assert math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)) == pytest.approx(roll)
        assert math.asin(2 * (w * y - z * x)) == pytest.approx(pitch)
        assert math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)) == pytest.approx(yaw)
    assert attitude_type_mask("ardupilot", use_pitch=False, use_thrust=False) == 198
    assert attitude_type_mask("ardupilot", use_pitch=True, use_thrust=False) == 196
    assert attitude_type_mask("ardupilot", use_pitch=True, use_thrust=True) == 132
    assert attitude_type_mask("px4", use_pitch=False, use_thrust=True) == 7


def test_bad_constructor_values_name_the_argument():
    with pytest.raises(MavlinkIOError, match="PREFIX:HOST:PORT"):
        split_url("udpin:127.0.0.1", 57600)
    with pytest.raises(MavlinkIOError, match="unknown prefix"):
        split_url("http:example", 57600)
    assert split_url("/dev/ttyAMA0,921600", 57600) == ("/dev/ttyAMA0", 921600)
    with pytest.raises(MavlinkIOError, match="flavor"):
        MavlinkIO("udpin:127.0.0.1:1", flavor="inav")
    with pytest.raises(MavlinkIOError, match="signing_key"):
        MavlinkIO("udpin:127.0.0.1:1", signing_key=b"short")
    with pytest.raises(MavlinkIOError, match="telemetry_rate_hz"):
        MavlinkIO("udpin:127.0.0.1:1", telemetry_rate_hz=math.nan)


def test_udp_port_in_use_is_a_clear_error():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        io = MavlinkIO(f"udpin:127.0.0.1:{port}")
        try:
            with pytest.raises(MavlinkIOError, match="cannot open"):
                io.start()
        finally:
            io.stop()


# -- against the simulator --------------------------------------------------------------
@pytest.mark.parametrize("flavor", ["ardupilot", "px4"])
def test_link_flavor_home_params_and_state(flavor):
    with sim_and_io(flavor, telemetry_rate_hz=10) as (sim, io):
        assert io.flavor == flavor
        # home taken from HOME_POSITION (requested), equal to the sim's
        assert io.home is not None
        assert io.home.as_tuple() == pytest.approx(DEFAULT_HOME.as_tuple(), abs=1e-6)
        # streams requested at our rates: the sim's own intervals changed
        assert wait_for(io, lambda: sim.endpoint.intervals["ATTITUDE"] == pytest.approx(0.1))
        assert wait_for(io, lambda: sim.endpoint.intervals["HOME_POSITION"]
                        == pytest.approx(5.0))
        assert io.stats()["acks"]["MAV_CMD_SET_MESSAGE_INTERVAL"]["ACCEPTED"] >= 8
        # envelope parameters: every one the sim implements is read and decoded
        implemented = [n for n in ENVELOPE_PARAMS[flavor] if n in sim.autopilot.params]
        assert implemented, "the simulator implements none of the envelope parameters"
        assert wait_for(io, lambda: all(n in io.params() for n in implemented))
        for name in implemented:
            assert io.params()[name] == pytest.approx(sim.autopilot.params[name].value)
        assert io.params_complete() == (len(implemented) == len(ENVELOPE_PARAMS[flavor]))
        # state: converted into the planner frame, agreeing with the plant
        time.sleep(0.5)
        for _ in range(5):
            s, p = io.state(), sim.state
            age = io.clock() - s.t_s
            assert 0 <= age < 0.5
            assert s.finite
            predicted = s.position_m + s.velocity_m_s * age
            gps = (p.gps_east_m, p.gps_north_m, p.gps_up_m)
            assert math.dist(predicted, gps) < 3.0, (s, p)
            assert math.dist(s.velocity_m_s, (p.ground_vel_east_m_s, p.ground_vel_north_m_s,
                                              p.ground_vel_up_m_s)) < 1.5
            assert angle_diff(s.roll_rad, p.roll_rad) < 0.1
            assert angle_diff(s.yaw_rad, p.yaw_rad) < 0.25
            assert 0 <= s.yaw_rad < 2 * math.pi
            # VFR_HUD carries what the autopilot reads (its filtered pitot), not the truth
            reads = sim.autopilot.guidance.airspeed_estimate_m_s
            assert s.airspeed_m_s == pytest.approx(reads, abs=1.0)
            time.sleep(0.1)
        assert s.armed and s.airborne
        assert s.mode_name == ("LOITER" if flavor == "ardupilot" else "AUTO.LOITER")
        assert s.flavor == flavor
        assert 0 <= s.battery_remaining_pct <= 100
        assert math.isnan(s.battery_j)  # no capacity configured: not guessed


def test_battery_energy_from_configured_capacity():
    with sim_and_io("ardupilot", battery_capacity_j=1.0e6) as (sim, io):
        assert wait_for(io, lambda: math.isfinite(io.state().battery_j))
        s = io.state()
        assert 0 < s.battery_j <= 1.0e6


def test_ardupilot_command_round_trip():
    with sim_and_io("ardupilot") as (sim, io):
        assert io.send(SetMode("GUIDED"))
        assert wait_for(io, lambda: io.last_ack(mav.MAV_CMD_DO_SET_MODE) is not None)
        assert io.last_ack(mav.MAV_CMD_DO_SET_MODE).result_name == "ACCEPTED"
        assert wait_for(io, lambda: io.state().mode_name == "GUIDED")
        assert sim.mode_name == "GUIDED"
        s = io.state()
        commands = [
            (Reposition(s.east_m + 300.0, s.north_m, 100.0, radius_m=30.0),
             mav.MAV_CMD_DO_REPOSITION),
            (ChangeSpeed(sim.autopilot.params["AIRSPEED_CRUISE"].value),
             mav.MAV_CMD_GUIDED_CHANGE_SPEED),
            (ChangeAltitude(110.0, rate_m_s=2.0), mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE),
            (ChangeHeading(90.0), mav.MAV_CMD_GUIDED_CHANGE_HEADING),
        ]
        for cmd, command_id in commands:
            assert io.send(cmd)
            assert wait_for(io, lambda c=command_id: io.last_ack(c) is not None), cmd
            assert io.last_ack(command_id).result_name == "ACCEPTED", cmd
        stats = io.stats()
        assert stats["acks"]["MAV_CMD_DO_REPOSITION"] == {"ACCEPTED": 1}
        assert stats["commands"]["MAV_CMD_DO_REPOSITION"] == 1
        with pytest.raises(CommandError, match="unknown ardupilot mode"):
            io.send(SetMode("OFFBOARD"))


def test_px4_offboard_after_setpoint_stream():
    with sim_and_io("px4") as (sim, io):
        s = io.state()
        with pytest.raises(CommandError, match="ArduPlane GUIDED command"):
            io.send(ChangeHeading(90.0))
        for _ in range(8):  # > 2 Hz stream before the switch, as PX4 requires
            assert io.send(PositionTarget(s.east_m + 200.0, s.north_m, 100.0,
                                          vel_east_m_s=15.0))
            io.report_healthy()
            time.sleep(0.1)
        assert io.send(SetMode("OFFBOARD"))
        assert wait_for(io, lambda: io.last_ack(mav.MAV_CMD_DO_SET_MODE) is not None)
        assert io.last_ack(mav.MAV_CMD_DO_SET_MODE).result_name == "ACCEPTED"
        for _ in range(5):
            io.send(PositionTarget(s.east_m + 200.0, s.north_m, 100.0))
            io.report_healthy()
            time.sleep(0.1)
        assert wait_for(io, lambda: io.state().mode_name == "OFFBOARD")
        assert io.send(ChangeSpeed(sim.autopilot.params["FW_AIRSPD_TRIM"].value))
        assert wait_for(io, lambda: io.last_ack(mav.MAV_CMD_DO_CHANGE_SPEED) is not None)


# -- the wire, seen by a plain pymavlink peer ---------------------------------------------
@contextmanager
def io_with_peer(**kw):
    """MavlinkIO sending to a pymavlink listener (no autopilot: flavour and home given)."""
    port = free_port()
    peer = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=1,
                                      source_component=1, dialect="ardupilotmega")
    kw.setdefault("flavor", "ardupilot")
    kw.setdefault("home", HOME)
    try:
        with running_io(f"udpout:127.0.0.1:{port}", **kw) as io:
            yield io, peer
    finally:
        peer.close()


def drain(peer, seconds: float, types=None) -> list:
    out, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        msg = peer.recv_match(blocking=True, timeout=0.05)
        if msg is not None and msg.get_type() != "BAD_DATA" and (
                types is None or msg.get_type() in types):
            out.append(msg)
    return out


def test_nan_commands_are_refused_and_never_sent():
    nan = math.nan
    bad = [Reposition(nan, 0.0, 100.0), Reposition(0.0, 0.0, 100.0, radius_m=math.inf),
           ChangeSpeed(nan), ChangeAltitude(nan), ChangeHeading(nan),
           AttitudeTarget(nan), AttitudeTarget(0.1, pitch_rad=nan, use_pitch=True),
           PositionTarget(0.0, 0.0, 100.0, vel_up_m_s=nan), GlobalAltitudeTarget(0, 0, nan)]
    with io_with_peer() as (io, peer):
        sent0 = io.stats()["sent"]
        for cmd in bad:
            with pytest.raises(CommandError, match="not finite"):
                io.send(cmd)
        stats = io.stats()
        assert stats["refused_nonfinite"] == len(bad)
        assert stats["sent"] == sent0
        received = drain(peer, 0.5)
        assert all(m.get_type() == "HEARTBEAT" for m in received), received


def test_wire_encoding_of_each_command():
    with io_with_peer() as (io, peer):
        io.report_healthy()
        assert io.send(Reposition(100.0, 200.0, 80.0, radius_m=25.0, counter_clockwise=True,
                                  change_mode=True))
        msg = drain(peer, 0.5, {"COMMAND_INT"})[0]
        assert msg.command == mav.MAV_CMD_DO_REPOSITION
        assert msg.frame == mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        assert (msg.param2, msg.param3, msg.param4) == (1.0, 25.0, 1.0)
        e, n, _ = to_local(HOME, msg.x * 1e-7, msg.y * 1e-7, HOME.alt_m)
        assert (e, n, msg.z) == pytest.approx((100.0, 200.0, 80.0), abs=0.02)
        assert (msg.get_srcSystem(), msg.get_srcComponent()) == (1, 191)
        assert (msg.target_system, msg.target_component) == (1, 1)

        assert io.send(AttitudeTarget(math.radians(30.0)))
        att = drain(peer, 0.5, {"SET_ATTITUDE_TARGET"})[0]
        assert att.type_mask == 198
        w, x, y, z = att.q
        assert math.degrees(math.atan2(2 * (w * x + y * z),
                                       1 - 2 * (x * x + y * y))) == pytest.approx(30.0)
        assert 0 <= att.time_boot_ms < 60_000

        assert io.send(PositionTarget(10.0, 20.0, 30.0, 1.0, 2.0, 3.0))
        pos = drain(peer, 0.5, {"SET_POSITION_TARGET_LOCAL_NED"})[0]
        assert pos.coordinate_frame == mav.MAV_FRAME_LOCAL_NED
        assert (pos.x, pos.y, pos.z, pos.vx, pos.vy, pos.vz) == pytest.approx(
            (20.0, 10.0, -30.0, 2.0, 1.0, -3.0))
        assert pos.type_mask & 0b111 == 0 and pos.type_mask & 0b111000 == 0
        assert pos.type_mask & (64 | 128 | 256 | 1024 | 2048) == 64 | 128 | 256 | 1024 | 2048
        assert io.send(PositionTarget(10.0, 20.0, 30.0, use_velocity=False))
        pos = drain(peer, 0.5, {"SET_POSITION_TARGET_LOCAL_NED"})[0]
        assert pos.type_mask & 0b111000 == 0b111000

        assert io.send(GlobalAltitudeTarget(0.0, 0.0, 120.0))
        glob = drain(peer, 0.5, {"SET_POSITION_TARGET_GLOBAL_INT"})[0]
        assert glob.coordinate_frame == mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        assert glob.alt == pytest.approx(120.0) and not glob.type_mask & 4

        assert io.send(ChangeHeading(360.0))  # 360 is DENIED by ArduPlane: sent as 0
        head = drain(peer, 0.5, {"COMMAND_INT"})[0]
        assert head.command == mav.MAV_CMD_GUIDED_CHANGE_HEADING
        assert head.param2 == 0.0 and head.param3 > 1.0  # never ArduPlane's 0.05 floor

        assert io.send(SetMode("GUIDED"))
        mode = drain(peer, 0.5, {"COMMAND_LONG"})[0]
        assert (mode.command, mode.param1, mode.param2) == (mav.MAV_CMD_DO_SET_MODE, 1.0, 15.0)


def test_heartbeat_only_while_the_loop_reports_healthy():
    with io_with_peer() as (io, peer):
        end = time.monotonic() + 2.6
        beats = []
        while time.monotonic() < end:
            io.report_healthy()
            beats += drain(peer, 0.1, {"HEARTBEAT"})
        assert len(beats) >= 2
        hb = beats[0]
        assert hb.type == mav.MAV_TYPE_ONBOARD_CONTROLLER
        assert hb.autopilot == mav.MAV_AUTOPILOT_INVALID
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 191)
        assert hb.get_header().mlen > 0 and peer.mavlink20()
        # the loop hangs: within 1.5 s the heartbeat stops, and stays stopped
        drain(peer, 1.6)
        assert drain(peer, 2.2, {"HEARTBEAT"}) == []
        assert io.stats()["heartbeats_withheld"] >= 2


# -- link supervision ---------------------------------------------------------------------
def test_link_loss_and_recovery_on_the_same_port():
    port = free_port()
    url = f"udpout:127.0.0.1:{port}"
    with running_io(f"udpin:127.0.0.1:{port}", link_timeout_s=1.6,
                    telemetry_rate_hz=5) as io:
        with running_sim("ardupilot", url) as sim:
            implemented = [n for n in ENVELOPE_PARAMS["ardupilot"] if n in sim.autopilot.params]
            assert wait_for(io, lambda: io.link_ok and all(n in io.params() for n in implemented))
            requests = io.stats()["param_requests"]
        assert io.stats()["link_losses"] == 0
        assert wait_for(io, lambda: not io.link_ok, timeout=3.0)
        assert wait_for(io, lambda: io.stats()["link_losses"] == 1, timeout=1.0)
        with running_sim("ardupilot", url) as sim2:
            assert wait_for(io, lambda: io.link_ok)
            # streams, home and parameters are asked for again on the new link
            assert wait_for(io, lambda: sim2.endpoint.intervals["ATTITUDE"]
                            == pytest.approx(0.2))
            assert wait_for(io, lambda: io.stats()["param_requests"] >= requests + len(implemented))
            stats = io.stats()
            assert stats["reconnects"] == 1 and stats["link_ups"] == 2
            assert stats["home_requests"] >= 2
            t_before = io.state().t_s
            assert wait_for(io, lambda: io.state().t_s > t_before)


def test_the_link_lives_on_telemetry_and_dies_without_heartbeats():
    """Lost heartbeats alone (a noisy radio) do not drop a link whose streams still
    arrive, for up to HEARTBEAT_TIMEOUT_FACTOR x link_timeout_s; silence drops it after
    link_timeout_s."""
    port = free_port()
    timeout_s = 1.0
    with running_io(f"udpin:127.0.0.1:{port}", link_timeout_s=timeout_s) as io:
        ap = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1,
                                        source_component=1)
        try:
            ap.mav.heartbeat_send(mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                  0, 0, 0)
            assert wait_for(io, lambda: io.link_ok, timeout=2.0)
            last_beat = time.monotonic()
            alive = []
            while time.monotonic() - last_beat < HEARTBEAT_TIMEOUT_FACTOR * timeout_s + 0.5:
                ap.mav.attitude_send(0, 0.1, 0.0, 1.0, 0.0, 0.0, 0.0)
                io.report_healthy()
                time.sleep(0.1)
                alive.append((time.monotonic() - last_beat, io.link_ok))
            up = [dt for dt, ok in alive if ok]
            down = [dt for dt, ok in alive if not ok]
            # up well past link_timeout_s on ATTITUDE alone, down once the heartbeat is
            # 2 x link_timeout_s old, and it stays down
            assert max(up) > 1.5 * timeout_s and min(down) >= 1.5 * timeout_s, alive
            assert min(down) <= HEARTBEAT_TIMEOUT_FACTOR * timeout_s + 0.3, alive
            assert max(up) < min(down), alive
            assert wait_for(io, lambda: io.stats()["link_losses"] == 1, timeout=1.0)
            # a heartbeat brings it back; then silence drops it after link_timeout_s
            ap.mav.heartbeat_send(mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                  0, 0, 0)
            assert wait_for(io, lambda: io.link_ok, timeout=2.0)
            quiet = time.monotonic()
            assert wait_for(io, lambda: not io.link_ok, timeout=3.0)
            assert 0.8 * timeout_s <= time.monotonic() - quiet <= timeout_s + 0.5
            assert wait_for(io, lambda: io.stats()["link_losses"] == 2, timeout=1.0)
        finally:
            ap.close()


def test_tcp_link_reopens_with_backoff():
    port = free_port(socket.SOCK_STREAM)
    with running_sim("ardupilot", f"tcpin:127.0.0.1:{port}"):
        with running_io(f"tcp:127.0.0.1:{port}", link_timeout_s=1.6) as io:
            assert wait_for(io, lambda: io.link_ok and io.flavor == "ardupilot")
            with_sim = True
        assert with_sim
    with running_io(f"tcp:127.0.0.1:{port}", link_timeout_s=1.6) as io:
        # nobody listens: start() does not raise, the reader keeps trying
        assert wait_for(io, lambda: io.stats()["reopens"] >= 2, timeout=4.0)
        assert not io.link_ok
        with running_sim("ardupilot", f"tcpin:127.0.0.1:{port}"):
            assert wait_for(io, lambda: io.link_ok, timeout=8.0), io.stats()


def test_garbage_and_other_systems_are_ignored_and_counted():
    with sim_and_io("ardupilot") as (sim, io):
        port = int(io.device.rsplit(":", 1)[1])
        rogue = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1,
                                           source_component=1)
        other = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=42,
                                           source_component=1)
        try:
            before = io.stats()
            rng = random.Random(7)
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as raw:
                # a truncated frame first (the parser must resynchronise), then noise
                # without start bytes, and frames with an id no dialect knows
                raw.sendto(bytes([0xFD, 200, 0, 0, 0, 1, 1, 0, 0, 0]), ("127.0.0.1", port))
                for i in range(20):
                    noise = bytes(b for b in rng.randbytes(60) if b not in (0xFD, 0xFE))
                    raw.sendto(noise, ("127.0.0.1", port))
                    unknown = bytes([0xFD, 4, 0, 0, i, 1, 1]) + (60123).to_bytes(3, "little")
                    raw.sendto(unknown + b"\x01\x02\x03\x04" + b"\x00\x00", ("127.0.0.1", port))
            time.sleep(0.3)
            for _ in range(5):
                other.mav.heartbeat_send(mav.MAV_TYPE_FIXED_WING,
                                         mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0)
                other.mav.global_position_int_send(0, 0, 0, 0, 0, 0, 0, 0, 0)
                # the autopilot's ids, but absurd numbers: dropped, never a state
                rogue.mav.global_position_int_send(0, 900000000, 1800000000, 10**9, 0,
                                                   30000, 30000, 0, 0)
            assert wait_for(io, lambda: io.stats()["other_system"] >= 10)
            stats = io.stats()
            assert stats["bad_data"] > before["bad_data"]
            assert stats["ignored_types"].get("UNKNOWN_60123", 0) >= 10
            assert stats["rejected"] >= before["rejected"] + 5
            assert io.flavor == "ardupilot" and io.link_ok
            t_before = io.state().t_s
            assert wait_for(io, lambda: io.state().t_s > t_before)
            s = io.state()
            assert s.finite and math.hypot(s.east_m, s.north_m) < 5_000
        finally:
            rogue.close()
            other.close()


def test_signing_with_the_sim_key(tmp_path):
    key = bytes(range(32))
    key_file = tmp_path / "key"
    key_file.write_bytes(key)
    port = free_port()
    with running_io(f"udpin:127.0.0.1:{port}", signing_key=key) as io, \
            running_sim("ardupilot", f"udpout:127.0.0.1:{port}",
                        signing_key_file=str(key_file)):
        assert wait_for(io, lambda: io.link_ok and io.state() is not None)
        assert io.send(SetMode("GUIDED"))  # signed, or the sim would drop it
        assert wait_for(io, lambda: io.last_ack(mav.MAV_CMD_DO_SET_MODE) is not None)
    port = free_port()
    with running_io(f"udpin:127.0.0.1:{port}", signing_key=bytes(32)) as io, \
            running_sim("ardupilot", f"udpout:127.0.0.1:{port}",
                        signing_key_file=str(key_file)):
        assert not wait_for(io, lambda: io.link_ok, timeout=2.0)
        assert io.stats()["bad_data"] > 0


@pytest.mark.skipif(shutil.which("mavproxy.py") is None, reason="MAVProxy not installed")
def test_mavproxy_beside_the_daemon(tmp_path):
    """sim -> MAVProxy (the ground station) -> two --out: the daemon and a pymavlink
    'pilot'. The daemon flies through MAVProxy (state, GUIDED acked), MAVProxy reports
    the mode change, and the pilot takes over (LOITER) which the daemon sees at once."""
    master, out, pilot_port = free_port(), free_port(), free_port()
    cmd = [shutil.which("mavproxy.py") or "mavproxy.py", f"--master=udpin:127.0.0.1:{master}",
           f"--out=udpout:127.0.0.1:{out}", f"--out=udpout:127.0.0.1:{pilot_port}",
           "--daemon", "--non-interactive", f"--state-basedir={tmp_path}",
           "--default-modules=link,mode,cmdlong,output"]
    proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    pilot = mavutil.mavlink_connection(f"udpin:127.0.0.1:{pilot_port}", source_system=255,
                                       source_component=190)
    try:
        with running_sim("ardupilot", f"udpout:127.0.0.1:{master}"), \
                running_io(f"udpin:127.0.0.1:{out}") as io:
            assert wait_for(io, lambda: io.link_ok and io.state() is not None, timeout=15.0), \
                io.stats()
            assert io.send(SetMode("GUIDED"))
            assert wait_for(io, lambda: io.last_ack(mav.MAV_CMD_DO_SET_MODE) is not None)
            assert io.last_ack(mav.MAV_CMD_DO_SET_MODE).result_name == "ACCEPTED"
            assert wait_for(io, lambda: io.state().mode_name == "GUIDED")
            assert pilot.recv_match(type="HEARTBEAT", blocking=True, timeout=3.0) is not None
            pilot.mav.command_long_send(1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, 12, 0, 0, 0, 0, 0)
            assert wait_for(io, lambda: io.state().mode_name == "LOITER")
            # the pilot's ack went to the pilot (target 255), not recorded as ours
            assert io.stats()["acks"]["MAV_CMD_DO_SET_MODE"] == {"ACCEPTED": 1}
    finally:
        pilot.close()
        proc.terminate()
        try:
            output, _ = proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            output, _ = proc.communicate()
    assert "GUIDED" in output, output[-2000:]


def test_stop_is_prompt_and_idempotent():
    with sim_and_io("ardupilot") as (_sim, io):
        threads = [t for t in threading.enumerate() if t.name.startswith("mavlink-")]
        assert len(threads) == 2
        t = time.monotonic()
        io.stop()
        assert time.monotonic() - t < 1.2
        assert not any(t.is_alive() for t in threads)
        io.stop()
        assert io.stats()["link_ok"] is False
