"""``shadowwing demo`` stopped by a signal: SIGTERM once engaged, SIGINT while still
waiting to engage. Either way every process the demo started is gone, the summary of
what was flown so far is written and says interrupted, and the exit status is the
shell's 128 + signal number."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest
from support.loopback import child_env, wait_until

EXIT_TIMEOUT_S = 30.0  # the demo's own stop: 5 s per child at most, then SIGKILL


def _shadowwing() -> list[str]:
    exe = Path(sys.executable).parent / "shadowwing"
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "service.cli"]


def _gone(p: psutil.Process) -> bool:
    try:
        return not p.is_running() or p.status() == psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return True


@pytest.mark.parametrize("sig, when, load", [(signal.SIGTERM, "engaged", 1),
                                             (signal.SIGINT, "flying", 0)],
                         ids=["SIGTERM", "SIGINT"])
def test_demo_stops_its_children_and_writes_an_interrupted_summary(sig, when, load, tmp_path):
    """With ``--load 1`` the busy process it starts is stopped on the signal too."""
    out = tmp_path / "demo"
    demo = subprocess.Popen([*_shadowwing(), "demo", "--duration", "120", "--out", str(out),
                             "--quiet", "--no-plots", "--load", str(load)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=child_env())
    children: list[psutil.Process] = []
    try:
        # engaged: the daemon's engagement marker; flying: the simulator is up and the
        # daemon runs (its links open, not yet engaged)
        if when == "engaged":
            ready = wait_until(lambda: (out / "record" / "engaged.marker").exists()
                               or demo.poll() is not None, 120.0)
        else:
            ready = wait_until(lambda: ("shadowwing sim: ready" in _text(out / "sim.log")
                                        and "shadowwing running" in _text(out / "daemon.log"))
                               or demo.poll() is not None, 90.0)
        assert ready and demo.poll() is None, _text(out / "daemon.log")[-2000:]
        if when == "engaged":
            time.sleep(3.0)  # a few engaged slots for the summary to measure
        children = psutil.Process(demo.pid).children(recursive=True)
        names = " ".join(" ".join(c.cmdline()) for c in children)
        # the daemon and the simulator; once engaged also the daemon's planner worker
        assert " run " in names and " sim " in names, names
        assert len(children) >= (3 if when == "engaged" else 2) + load, names
        assert names.count("while True") == load, names
        demo.send_signal(sig)
        try:
            text, _ = demo.communicate(timeout=EXIT_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            pytest.fail(f"the demo did not exit within {EXIT_TIMEOUT_S:g} s of {sig.name}")
        assert demo.returncode == 128 + sig, (demo.returncode, text[-2000:])
        assert f"interrupted by {sig.name}" in text, text[-2000:]
        left = [c for c in children if not _gone(c)]
        assert not left, [(c.pid, c.cmdline()) for c in left]
        summary = json.loads((out / "summary.json").read_text())
        assert summary["interrupted"] is True and summary["signal"] == sig.name, summary
        assert summary["ok"] is False and summary["daemon_exit"] == 0, summary
        assert summary["load"]["busy_processes"] == load, summary["load"]
        if when == "engaged":  # the flight so far was measured, as a full flight is
            assert summary["engaged_s"] > 0 and summary["setpoints_sent"] > 0, summary
            assert 0.0 <= summary["in_band_fraction"] <= 1.0, summary
            assert summary["setpoint_checks"]["nonfinite"] == 0, summary
    finally:
        if demo.poll() is None:
            demo.kill()
            demo.wait(10)
        for c in children:
            if not _gone(c):
                c.kill()


def _text(path: Path) -> str:
    try:
        return path.read_text(errors="replace")
    except OSError:
        return ""
