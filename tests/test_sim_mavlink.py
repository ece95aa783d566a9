"""``shadowwing sim`` as a subprocess on loopback, driven by real clients: MAVSDK 4.x
(PX4 flavour), pymavlink and MAVProxy (ArduPlane flavour), and a garbage sender."""

from __future__ import annotations

import asyncio
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pymap3d
import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

HOME = (-35.363261, 149.165230, 584.0)
HOME_ARG = ",".join(str(c) for c in HOME)
REPO = Path(__file__).resolve().parents[1]


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class SimProcess:
    """``python -m service.cli sim ...``; waits for the ready line, stops with SIGINT."""

    def __init__(self, tmp_path: Path, *args: str) -> None:
        zenoh = f"tcp/127.0.0.1:{free_port(socket.SOCK_STREAM)}"
        cmd = [sys.executable, "-m", "service.cli", "sim", f"--home={HOME_ARG}",
               "--zenoh-listen", zenoh, *args]
        self.stderr_path = tmp_path / f"sim-{time.monotonic_ns()}.err"
        self._stderr = open(self.stderr_path, "w")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE,
                                     stderr=self._stderr, text=True)
        self.lines: list[str] = []
        self._ready = threading.Event()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        end = time.monotonic() + 20.0
        while not self._ready.wait(0.1) and self.proc.poll() is None and time.monotonic() < end:
            pass
        if not self._ready.is_set():
            self.stop()
            raise AssertionError(f"sim not ready: {self.stderr_path.read_text()[-2000:]}")

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line)
            if "ready" in line:
                self._ready.set()

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self) -> int | None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(10.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)
        self._reader.join(2.0)
        self._stderr.close()
        return self.proc.returncode

    def __enter__(self) -> SimProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def gcs_link(port: int):
    return mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                      source_component=190)


def recv(conn, types, timeout: float = 5.0, cond=None):
    """The first message of ``types`` satisfying ``cond`` within ``timeout`` s, or None."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        msg = conn.recv_match(type=types, blocking=True, timeout=0.2)
        if msg is not None and (cond is None or cond(msg)):
            return msg
    return None


def command_long(conn, command: int, *params: float, timeout: float = 5.0):
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(1, 1, command, 0, *p)
    return recv(conn, "COMMAND_ACK", timeout, lambda m: m.command == command)


def set_param(conn, name: str, value: float) -> None:
    conn.mav.param_set_send(1, 1, name.encode(), value, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
    msg = recv(conn, "PARAM_VALUE", 5.0, lambda m: m.param_id == name)
    assert msg is not None and msg.param_value == pytest.approx(value)


def local_of(msg) -> tuple[float, float, float]:
    e, n, _ = pymap3d.geodetic2enu(msg.lat * 1e-7, msg.lon * 1e-7, HOME[2], *HOME)
    return float(e), float(n), msg.relative_alt * 1e-3


def track(conn, seconds: float) -> list[tuple[float, float, float]]:
    out, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        msg = conn.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=0.3)
        if msg is not None:
            out.append(local_of(msg))
    return out


# --------------------------------------------------------------------------------------
def test_mavsdk_px4_telemetry_arm_offboard_position(tmp_path):
    mavsdk_aio = pytest.importorskip("mavsdk.asyncio")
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
                await off.set_position_ned(PositionNedYaw(0.0, 0.0, -102.0, 0.0))
                await asyncio.sleep(0.6)
                await off.start()  # raises OffboardError without the COMMAND_ACK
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
    assert d[-1] < d[0] - 150.0  # about 4 x 12 m/s x 7 s toward the point


def test_pymavlink_ardupilot_takeoff_guided_alt_only_and_reposition(tmp_path):
    port = free_port()
    with SimProcess(tmp_path, "--flavor", "ardupilot", "--mavlink",
                    f"udpout:127.0.0.1:{port}", "--speedup", "8") as sim:
        gcs = gcs_link(port)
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


@pytest.mark.skipif(shutil.which("mavproxy.py") is None and not
                    (Path(sys.executable).parent / "mavproxy.py").exists(),
                    reason="MAVProxy not installed")
def test_mavproxy_sees_vehicle_and_mode(tmp_path):
    port = free_port()
    exe = shutil.which("mavproxy.py") or str(Path(sys.executable).parent / "mavproxy.py")
    state = tmp_path / "mavproxy"
    state.mkdir()
    with SimProcess(tmp_path, "--flavor", "ardupilot", "--mavlink",
                    f"udpout:127.0.0.1:{port}", "--speedup", "2", "--airborne") as sim:
        proxy = subprocess.Popen(
            [sys.executable, exe, f"--master=udpin:127.0.0.1:{port}", "--daemon",
             "--non-interactive", f"--state-basedir={state}",
             "--default-modules=link,signing,log,param,mode,cmdlong,output"],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path)
        try:
            time.sleep(6.0)
        finally:
            proxy.send_signal(signal.SIGINT)
            try:
                output, _ = proxy.communicate(timeout=10.0)
            except subprocess.TimeoutExpired:
                proxy.kill()
                output, _ = proxy.communicate(timeout=5.0)
        assert sim.alive()
    assert "Detected vehicle 1:1" in output, output
    assert "Mode LOITER" in output and "ARMED" in output, output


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
