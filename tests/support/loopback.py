"""Helpers the process-level tests share: the environment a child process of the
project gets, and polling for a condition with a deadline."""

from __future__ import annotations

import os
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def child_env() -> dict[str, str]:
    """This environment, unbuffered, with the checkout importable."""
    return dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=str(ROOT))


def wait_until(pred, timeout_s: float, step_s: float = 0.2):
    """Poll ``pred`` until it returns something truthy (returned) or ``timeout_s``
    passes (None)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        value = pred()
        if value:
            return value
        time.sleep(step_s)
    return None
