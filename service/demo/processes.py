"""The demo's child processes and signals: each child leads its own process group, is
stopped with SIGTERM then SIGKILL (its whole group), and a SIGTERM / SIGINT to the demo
ends the flight without leaving a child behind."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

STOP_TIMEOUT_S = 5.0


class Interrupted(Exception):
    """SIGTERM or SIGINT to the demo, raised in its main thread to end the flight."""


class Signals:
    """SIGTERM / SIGINT handlers for the flight. While armed, the first signal raises
    Interrupted (out of the wait loop); once disarmed (the stop is running) a signal is
    only noted, so that the children are stopped and the summary written all the same."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self.armed = False
        self._previous: dict[int, Any] = {}

    def install(self) -> None:
        try:
            for sig in (signal.SIGTERM, signal.SIGINT):
                self._previous[sig] = signal.signal(sig, self._on_signal)
        except ValueError:  # not the main thread (the demo run from a library): no handlers
            pass
        self.armed = True

    def _on_signal(self, signum: int, _frame: Any) -> None:
        first = self.signum is None
        if first:
            self.signum = signum
        if first and self.armed:
            self.armed = False
            raise Interrupted(signal.Signals(signum).name)

    @contextlib.contextmanager
    def held(self):
        """No Interrupted raised inside (a Popen half done would leave its child
        unrecorded); a signal that came meanwhile raises it on the way out."""
        armed, self.armed = self.armed, False
        try:
            yield
        finally:
            self.armed = armed and self.signum is None
            if armed and self.signum is not None:
                raise Interrupted(self.name)

    @property
    def name(self) -> str | None:
        return signal.Signals(self.signum).name if self.signum is not None else None

    def restore(self) -> None:
        self.armed = False
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()


class Child(subprocess.Popen):
    """A child process leading its own process group: a Ctrl-C at the terminal reaches
    the demo only (which stops the children in order), and a kill of the group reaches
    what the child started itself (the daemon's planner worker). ``new_session``: also
    its own session (its own autogroup)."""

    def __init__(self, cmd: list[str], log_file: Any, env: dict[str, str],
                 new_session: bool = False) -> None:
        group = {"start_new_session": True} if new_session else {"process_group": 0}
        super().__init__(cmd, stdout=log_file, stderr=subprocess.STDOUT, env=env, **group)


def kill_group(proc: subprocess.Popen) -> None:
    if isinstance(proc, Child):
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):  # the group is empty: all gone
            pass


def stop_child(proc: subprocess.Popen | None,
               timeout_s: float = STOP_TIMEOUT_S) -> tuple[int | None, float]:
    """SIGTERM, wait, then SIGKILL (the whole group of a Child, also what its leader
    left behind); returns (exit code, seconds it took)."""
    if proc is None:
        return None, 0.0
    t0 = time.monotonic()
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            kill_group(proc)
            proc.kill()
            proc.wait(5.0)
    kill_group(proc)
    return proc.returncode, time.monotonic() - t0


def wait_line(path: Path, text: str, proc: subprocess.Popen, timeout_s: float) -> bool:
    """Whether ``text`` appears in the log at ``path`` within ``timeout_s`` (False as
    soon as ``proc`` exits)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if path.exists() and text in path.read_text(errors="replace"):
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.1)
    return False


def last_line(path: Path) -> str:
    """The last non-empty line a child process wrote (its error, when it exited early)."""
    try:
        lines = [ln for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return "no log"
    return lines[-1][-300:] if lines else "no output"
