"""``shadowwing sim`` as a subprocess on loopback, driven by real clients: MAVSDK 4.x
(PX4 flavour), pymavlink and MAVProxy (ArduPlane flavour), and a garbage sender."""

from __future__ import annotations

import asyncio
import math
import os
import shutil
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pymap3d
import pytest

from wire import modes as wire_modes

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402
from support.sim_link import (  # noqa: E402
    HOME,
    SimProcess,
    command_long,
    free_port,
    gcs_link,
    interrupt,
    local_of,
    recv,
    set_param,
    track,
)


# --------------------------------------------------------------------------------------
def test_mavsdk_px4_telemetry_arm_offboard_position(tmp_path):
    import mavsdk.asyncio as mavsdk_aio  # mavsdk>=4 (the test extra): a missing one fails
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.plugins.offboard import PositionNedYaw

    port = free_port()
    with SimProcess(tmp_path, "--flavor", "px4", "--mavlink", f"udpout:127.0.0.1:{port}",
                    "--speedup", "4", "--airborne") as sim:

        async def run() -> dict:
            out: dict = {}
            cfg = mavsdk_aio.Configuration.create_with_component_type(
                mavsdk_aio.ComponentType.GROUND_STATION)
            async with mavsdk_aio.Mavsdk(cfg) as ms:
                await ms.add_any_connection(f"udpin://127.0.0.1:{port}")
                system = await ms.first_autopilot(timeout_s=15.0)
                assert system is not None
                tel, act = TelemetryAsync(system), ActionAsync(system)
                off, par = OffboardAsync(system), ParamAsync(system)
                async for pos in tel.subscribe_position():
                    out["position"] = pos
                    break
                async for battery in tel.subscribe_battery():
                    out["battery"] = battery
                    break
                await par.set_param_float("SIM_BATT_CAP_J", 1e6)  # no battery RTL here
                await act.arm()
                # the canonical sequence: one setpoint, then start() at once (PX4's
                # offboardCheck.cpp wants one setpoint newer than COM_OF_LOSS_T)
                await off.set_position_ned(PositionNedYaw(0.0, 0.0, -102.0, 0.0))
                await off.start()  # raises OffboardError if refused or not acknowledged
                out["active"] = await off.is_active()
                goal = PositionNedYaw(600.0, 0.0, -110.0, 0.0)  # 600 m north
                await off.set_position_ned(goal)
                distances = []
                for _ in range(8):
                    pos = await tel.position()
                    e, n, _ = pymap3d.geodetic2enu(pos.latitude_deg, pos.longitude_deg,
                                                   HOME[2], *HOME)
                    distances.append(math.hypot(e - 0.0, n - 600.0))
                    await asyncio.sleep(1.0)
                out["distances"] = distances
                async for mode in tel.subscribe_flight_mode():
                    out["mode"] = mode
                    break
                await off.stop()
            return out

        out = asyncio.run(asyncio.wait_for(run(), 90.0))
        assert sim.alive()
    pos = out["position"]
    assert pos.relative_altitude_m == pytest.approx(102.0, abs=3.0)
    assert abs(pos.latitude_deg - HOME[0]) < 0.01 and abs(pos.longitude_deg - HOME[1]) < 0.01
    assert 0.0 < out["battery"].remaining_percent <= 100.0
    assert out["active"] is True and getattr(out["mode"], "name", "") == "OFFBOARD"
    d = out["distances"]
    assert d[-1] < d[0] - 150.0  # about 4 x 15 m/s (FW_AIRSPD_TRIM) x 7 s toward it


def test_pymavlink_ardupilot_takeoff_guided_alt_only_and_reposition(tmp_path):
    port = free_port()
    with SimProcess(tmp_path, "--flavor", "ardupilot", "--mavlink",
                    f"udpout:127.0.0.1:{port}", "--speedup", "8") as sim:
        gcs = gcs_link(port, stream_hz=10)
        try:
            hb = recv(gcs, "HEARTBEAT", 10.0)
            assert hb is not None and hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
            assert hb.type == mavutil.mavlink.MAV_TYPE_FIXED_WING and hb.custom_mode == 0
            assert not hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            set_param(gcs, "SIM_BATT_CAP_J", 1e6)
            set_param(gcs, "TKOFF_ALT", 40.0)
            assert command_long(gcs, 176, 1, 13).result == 0  # TAKEOFF
            assert command_long(gcs, 400, 1).result == 0  # arm
            top = recv(gcs, "GLOBAL_POSITION_INT", 20.0, lambda m: m.relative_alt > 38_000)
            assert top is not None, "TAKEOFF did not climb to TKOFF_ALT"
            assert recv(gcs, "HEARTBEAT", 5.0, lambda m: m.custom_mode == 12) is not None
            # GUIDED: a far lat/lon in SET_POSITION_TARGET_GLOBAL_INT changes only altitude
            assert command_long(gcs, 176, 1, 15).result == 0
            start = local_of(recv(gcs, "GLOBAL_POSITION_INT", 2.0))
            gcs.mav.set_position_target_global_int_send(
                0, 1, 1, mavutil.mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0,
                int((HOME[0] + 0.2) * 1e7), int((HOME[1] + 0.2) * 1e7), 90.0,
                5.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            path = track(gcs, 4.0)
            assert path[-1][2] == pytest.approx(90.0, abs=3.0)
            assert max(math.hypot(e - start[0], n - start[1]) for e, n, _ in path) < 250.0
            # DO_REPOSITION as COMMAND_INT: fly there, then circle it at param3
            goal = pymap3d.enu2geodetic(0.0, 500.0, 0.0, *HOME)
            gcs.mav.command_int_send(1, 1, mavutil.mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                     192, 0, 0, -1, 1, 100.0, 0, int(goal[0] * 1e7),
                                     int(goal[1] * 1e7), 90.0)
            ack = recv(gcs, "COMMAND_ACK", 5.0, lambda m: m.command == 192)
            assert ack is not None and ack.result == 0
            track(gcs, 8.0)  # ~64 s of sim time to get there and settle
            tail = track(gcs, 4.0)
            radii = [math.hypot(e, n - 500.0) for e, n, _ in tail]
            assert radii and all(abs(r - 100.0) < 10.0 for r in radii), radii
        finally:
            gcs.close()
        assert sim.alive()
        assert sim.stop() == 0 and any("stopped" in line for line in sim.lines)


class MavproxyProcess:
    """``mavproxy.py`` as a user runs it (interactive, commands on stdin), with the ftp and
    fence modules of its default set; output collected with wall-clock stamps."""

    MODULES = "link,signing,log,param,mode,cmdlong,output,ftp,fence"

    def __init__(self, tmp_path: Path, port: int) -> None:
        exe = shutil.which("mavproxy.py") or str(Path(sys.executable).parent / "mavproxy.py")
        state = tmp_path / "mavproxy"
        state.mkdir()
        self.proc = subprocess.Popen(
            [sys.executable, exe, f"--master=udpin:127.0.0.1:{port}",
             f"--state-basedir={state}", f"--default-modules={self.MODULES}"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True, cwd=state)
        self.t0 = time.monotonic()
        self.lines: list[tuple[float, str]] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append((time.monotonic() - self.t0, line.rstrip()))

    def wait_for(self, text: str, timeout: float) -> float | None:
        """Seconds after start at which ``text`` appeared, or None."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for t, line in list(self.lines):
                if text in line:
                    return t
            time.sleep(0.05)
        return None

    def send(self, command: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def stop(self) -> str:
        interrupt(self.proc, self._reader)
        return "\n".join(line for _, line in self.lines)


def test_mavproxy_params_fence_and_classic_guided_waypoint(tmp_path):
    """MAVProxy with its ftp and fence modules: the parameter download tries MAVLink FTP,
    gets a NAK and falls back to PARAM_REQUEST_LIST at once; SYS_STATUS carries the
    geofence bits so no false "fence breach"; ``guided`` with ``guided_use_reposition 0``
    sends MISSION_ITEM_INT current = 2, which ArduPlane acknowledges and flies."""
    port, watch_port = free_port(), free_port()
    with SimProcess(tmp_path, "--flavor", "ardupilot", "--mavlink",
                    f"udpout:127.0.0.1:{port}", "--mavlink", f"udpout:127.0.0.1:{watch_port}",
                    "--speedup", "4", "--airborne") as sim:
        watch = gcs_link(watch_port, stream_hz=5)
        proxy = MavproxyProcess(tmp_path, port)
        try:
            seen = proxy.wait_for("Detected vehicle 1:1", 15.0)
            got = proxy.wait_for("Received 13 parameters", 15.0)
            assert seen is not None and got is not None, proxy.lines[-20:]
            assert got - seen < 5.0  # MAVProxy's FTP timeouts alone would take longer
            assert proxy.wait_for("Mode LOITER", 5.0) is not None
            proxy.send("set guided_use_reposition 0")
            proxy.send("mode GUIDED")
            assert proxy.wait_for("Mode GUIDED", 10.0) is not None
            goal = pymap3d.enu2geodetic(900.0, 0.0, 0.0, *HOME)
            before = local_of(recv(watch, "GLOBAL_POSITION_INT", 3.0))
            proxy.send(f"guided {goal[0]:.7f} {goal[1]:.7f} 120")
            assert proxy.wait_for("MISSION_ACK: TYPE_MISSION: ACCEPTED", 10.0) is not None
            track(watch, 5.0)  # 20 s of sim time at 4x
            after = local_of(recv(watch, "GLOBAL_POSITION_INT", 3.0))
        finally:
            output = proxy.stop()
            watch.close()
        assert sim.alive()
    assert "ARMED" in output and "fence present" in output, output
    assert "fence breach" not in output, output
    assert "(ftp)" not in output  # the FTP download was refused, the classic one ran
    d0, d1 = (math.hypot(p[0] - 900.0, p[1]) for p in (before, after))
    assert d1 < d0 - 150.0, (before, after)  # ~22 m/s x 20 s toward the guided point


def test_garbage_bytes_do_not_crash_the_endpoint(tmp_path):
    out_port, in_port, tcp_port = free_port(), free_port(), free_port(socket.SOCK_STREAM)
    with SimProcess(tmp_path, "--flavor", "ardupilot", "--mavlink",
                    f"udpout:127.0.0.1:{out_port}", "--mavlink", f"udpin:127.0.0.1:{in_port}",
                    "--mavlink", f"tcpin:127.0.0.1:{tcp_port}", "--speedup", "2",
                    "--airborne") as sim:
        gcs = gcs_link(out_port)
        try:
            assert recv(gcs, "HEARTBEAT", 10.0) is not None
            rng = __import__("random").Random(5)
            udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            tcp = socket.create_connection(("127.0.0.1", tcp_port), timeout=5.0)
            try:
                for k in range(300):
                    junk = bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 280)))
                    if k % 3 == 0:  # things that look like MAVLink 2 / 1 frame starts
                        junk = bytes([0xFD if k % 2 else 0xFE]) + junk
                    udp.sendto(junk, ("127.0.0.1", in_port))
                    tcp.sendall(junk)
            finally:
                udp.close()
                tcp.close()
            time.sleep(1.0)
            assert sim.alive()
            gcs.mav.param_request_read_send(1, 1, b"WP_LOITER_RAD", -1)
            reply = recv(gcs, "PARAM_VALUE", 5.0, lambda m: m.param_id == "WP_LOITER_RAD")
            assert reply is not None and reply.param_value == 80.0
            assert recv(gcs, "HEARTBEAT", 3.0) is not None
        finally:
            gcs.close()
        assert sim.stop() == 0


def test_signing_key_rejects_unsigned_commands(tmp_path):
    import hashlib

    key_file = tmp_path / "signing.key"
    key_file.write_text("shadowwing test passphrase\n")
    key = hashlib.sha256(b"shadowwing test passphrase").digest()  # MAVProxy's convention
    port = free_port()
    with SimProcess(tmp_path, "--flavor", "ardupilot", "--mavlink",
                    f"udpout:127.0.0.1:{port}", "--speedup", "2", "--airborne",
                    f"--signing-key={key_file}") as sim:
        gcs = gcs_link(port)
        try:
            hb = recv(gcs, "HEARTBEAT", 10.0)  # signed frames are readable without a key
            assert hb is not None and hb.get_header().incompat_flags & 1  # signed
            gcs.mav.param_set_send(1, 1, b"TKOFF_ALT", 77.0,
                                   mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
            assert recv(gcs, "PARAM_VALUE", 2.0, lambda m: m.param_id == "TKOFF_ALT") is None
            gcs.setup_signing(key, sign_outgoing=True)
            set_param(gcs, "TKOFF_ALT", 77.0)
        finally:
            gcs.close()
        assert sim.alive()


def _rates(conn, seconds: float) -> dict[str, float]:
    counts: dict[str, int] = {}
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        msg = conn.recv_match(blocking=True, timeout=0.2)
        if msg is not None:
            counts[msg.get_type()] = counts.get(msg.get_type(), 0) + 1
    return {name: n / seconds for name, n in counts.items()}


def test_px4_onboard_stream_rates_interval_override_and_orbit(tmp_path):
    """PX4's MAVLINK_MODE_ONBOARD defaults (mavlink_main.cpp): GLOBAL_POSITION_INT 50 Hz,
    LOCAL_POSITION_NED 30 Hz, ATTITUDE 100 Hz (the sim's 100 Hz loop caps it), SYS_STATUS
    5 Hz; SET_MESSAGE_INTERVAL overrides; DO_ORBIT as COMMAND_INT puts it in AUTO.LOITER
    about the point."""
    port = free_port()
    with SimProcess(tmp_path, "--flavor", "px4", "--mavlink", f"udpout:127.0.0.1:{port}",
                    "--speedup", "8", "--airborne") as sim:
        gcs = gcs_link(port)
        try:
            assert recv(gcs, "HEARTBEAT", 10.0) is not None
            r = _rates(gcs, 2.0)
            assert r.get("GLOBAL_POSITION_INT", 0) > 30.0, r
            assert r.get("LOCAL_POSITION_NED", 0) > 20.0, r
            assert r.get("ATTITUDE", 0) > 40.0, r
            assert 3.0 < r.get("SYS_STATUS", 0) < 7.0, r
            ack = command_long(gcs, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                               mavutil.mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 500_000)
            assert ack is not None and ack.result == 0
            r = _rates(gcs, 2.0)
            assert 1.0 <= r.get("GLOBAL_POSITION_INT", 0) <= 3.0, r
            centre = pymap3d.enu2geodetic(400.0, 300.0, 0.0, *HOME)
            gcs.mav.command_int_send(1, 1, mavutil.mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                     mavutil.mavlink.MAV_CMD_DO_ORBIT, 0, 0, -150.0,
                                     float("nan"), 0, float("nan"), int(centre[0] * 1e7),
                                     int(centre[1] * 1e7), 110.0)
            ack = recv(gcs, "COMMAND_ACK", 5.0, lambda m: m.command == 34)
            assert ack is not None and ack.result == 0
            loiter = (4 << 16) | (3 << 24)
            assert recv(gcs, "HEARTBEAT", 3.0, lambda m: m.custom_mode == loiter) is not None
            track(gcs, 12.0)  # ~100 s of sim time to get there and settle
            tail = track(gcs, 3.0)
            radii = [math.hypot(e - 400.0, n - 300.0) for e, n, _ in tail]
            assert radii and all(abs(rad - 150.0) < 12.0 for rad in radii), radii
        finally:
            gcs.close()
        assert sim.alive()


def test_ardupilot_streams_modes_guided_item_and_ftp_nak(tmp_path):
    """ArduPlane's SRx_ defaults are 1 Hz (GCS_MAVLink_Parameters.cpp) until a GCS asks
    with REQUEST_DATA_STREAM; every mode a GCS shows is accepted; MISSION_ITEM_INT
    current = 2 is refused outside GUIDED and accepted in it; MAVLink FTP gets a NAK;
    SYS_STATUS reports the geofence present, disabled and healthy."""
    port = free_port()
    mav = mavutil.mavlink
    with SimProcess(tmp_path, "--flavor", "ardupilot", "--mavlink",
                    f"udpout:127.0.0.1:{port}", "--speedup", "4", "--airborne") as sim:
        gcs = gcs_link(port)
        try:
            assert recv(gcs, "HEARTBEAT", 10.0) is not None
            r = _rates(gcs, 3.0)
            assert 0.3 < r.get("GLOBAL_POSITION_INT", 0) < 1.7, r
            gcs.mav.request_data_stream_send(1, 1, mav.MAV_DATA_STREAM_POSITION, 10, 1)
            r = _rates(gcs, 2.0)
            assert 7.0 < r.get("GLOBAL_POSITION_INT", 0) < 13.0, r
            assert r.get("ATTITUDE", 0) < 2.0, r  # another group: unchanged
            status = recv(gcs, "SYS_STATUS", 3.0)
            fence = mav.MAV_SYS_STATUS_GEOFENCE
            assert status.onboard_control_sensors_present & fence
            assert status.onboard_control_sensors_health & fence
            assert not status.onboard_control_sensors_enabled & fence
            for name in ("FBWB", "CRUISE", "CIRCLE"):
                ack = command_long(gcs, 176, 1, wire_modes.ARDUPLANE_MODES[name])
                assert ack is not None and ack.result == 0, name
            goal = pymap3d.enu2geodetic(0.0, 800.0, 0.0, *HOME)

            def guided_item():
                gcs.mav.mission_item_int_send(1, 1, 0, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                              mav.MAV_CMD_NAV_WAYPOINT, 2, 1, 0, 0, 0, 0,
                                              int(goal[0] * 1e7), int(goal[1] * 1e7), 130.0)
                return recv(gcs, "MISSION_ACK", 5.0)

            assert guided_item().type == mav.MAV_MISSION_ERROR  # CIRCLE: not GUIDED
            assert command_long(gcs, 176, 1, 15).result == 0
            assert guided_item().type == mav.MAV_MISSION_ACCEPTED
            # MAVLink FTP: OpenFileRO of the parameter file -> NAK FileNotFound, seq + 1
            path = b"@PARAM/param.pck"
            req = struct.pack("<HBBBBBBI", 7, 0, 4, len(path), 0, 0, 0, 0) + path
            gcs.mav.file_transfer_protocol_send(0, 1, 1, list(req + bytes(251 - len(req))))
            reply = recv(gcs, "FILE_TRANSFER_PROTOCOL", 5.0)
            assert reply is not None
            seq, _, opcode, size, req_opcode = struct.unpack_from("<HBBBB", bytes(reply.payload))
            assert (seq, opcode, size, req_opcode) == (8, 129, 1, 4)
            assert reply.payload[12] == 10  # FileNotFound
        finally:
            gcs.close()
        assert sim.alive()
