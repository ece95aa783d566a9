"""sd_notify(3) without libsystemd: one datagram to ``$NOTIFY_SOCKET``.

A no-op returning False outside systemd or on a send error, so supervision never takes
the loop down (docs/deploy.md, *4. The service*)."""

from __future__ import annotations

import os
import socket

__all__ = ["notify", "ready", "stopping", "watchdog", "status", "watchdog_interval_s"]


def _address(name: str) -> str | bytes:
    if name.startswith("@"):
        return b"\0" + name[1:].encode()
    return name


def notify(state: str) -> bool:
    """Send ``state`` (e.g. "READY=1\\nSTATUS=tailing") to systemd; True if it was sent."""
    name = os.environ.get("NOTIFY_SOCKET", "")
    if not name or not (name.startswith("/") or name.startswith("@")):
        return False  # unset, or a transport this module does not speak (e.g. vsock:)
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC) as sock:
            sock.sendto(state.encode("utf-8"), _address(name))
    except OSError:
        return False
    return True


def ready(status_text: str | None = None) -> bool:
    """READY=1: start-up is done (Type=notify units count as started only now)."""
    return notify("READY=1" + (f"\nSTATUS={_one_line(status_text)}" if status_text else ""))


def stopping() -> bool:
    """STOPPING=1: shutdown has begun."""
    return notify("STOPPING=1")


def watchdog() -> bool:
    """WATCHDOG=1: the control loop is alive. Send it only from the loop itself."""
    return notify("WATCHDOG=1")


def status(text: str) -> bool:
    """STATUS=<text>: shown by ``systemctl status`` (one line)."""
    return notify(f"STATUS={_one_line(text)}")


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def watchdog_interval_s() -> float | None:
    """The watchdog interval systemd expects pings within, in seconds, or None.

    None when WATCHDOG_USEC is unset or not a positive integer, or when WATCHDOG_PID is
    set and names another process (the watchdog is then not ours). Ping at about half
    this interval.
    """
    usec = os.environ.get("WATCHDOG_USEC", "")
    pid = os.environ.get("WATCHDOG_PID", "")
    try:
        interval = int(usec)
    except ValueError:
        return None
    if interval <= 0:
        return None
    if pid:
        try:
            if int(pid) != os.getpid():
                return None
        except ValueError:
            return None
    return interval / 1e6
