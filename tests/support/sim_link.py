"""The simulator as a subprocess and a pymavlink ground station beside it, for the
tests that talk to it over loopback."""

from __future__ import annotations

import os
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


REPO = Path(__file__).resolve().parents[2]


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def interrupt(proc: subprocess.Popen, reader: threading.Thread) -> None:
    """SIGINT ``proc`` (a clean stop), SIGKILL it after 10 s, then let its reader finish."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5.0)
    reader.join(2.0)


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
        interrupt(self.proc, self._reader)
        self._stderr.close()
        return self.proc.returncode

    def __enter__(self) -> SimProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def gcs_link(port: int, stream_hz: int = 0):
    """A GCS link; ``stream_hz`` > 0 asks for every stream group at that rate once the
    vehicle is heard, as MAVProxy does (REQUEST_DATA_STREAM, ArduPilot)."""
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                      source_component=190)
    if stream_hz:
        assert conn.wait_heartbeat(timeout=15.0) is not None
        conn.mav.request_data_stream_send(1, 1, mavutil.mavlink.MAV_DATA_STREAM_ALL,
                                          stream_hz, 1)
    return conn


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
