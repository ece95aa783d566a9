"""Checks shared by the tests that fly in real time: the deadline-miss allowance.

A companion computer is never idle (it encodes and streams video), and neither is the
machine the suite runs on: a flight may miss at most 1 % of its slots, counted from the
flight's own slot count. Tests of deliberate overruns keep their own counts.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

MISS_ALLOWANCE_FRACTION = 0.01


def deadline_allowance(slots: int) -> int:
    """Deadline misses a flight of ``slots`` slots may have."""
    return math.floor(MISS_ALLOWANCE_FRACTION * slots)


def assert_deadline_ok(summary: Mapping[str, Any], misses: int | None = None) -> None:
    """The daemon's summary (or record footer): at most 1 % of its slots missed. With
    ``misses``, those (a window's) are held to the whole flight's allowance."""
    slots = int(summary["slots"])
    count = int(summary["deadline_misses"] if misses is None else misses)
    allowed = deadline_allowance(slots)
    assert slots > 0, f"no slots in the flight's summary: {dict(summary)}"
    assert 0 <= count <= allowed, (f"{count} deadline misses in a flight of {slots} slots: "
                                   f"more than {allowed} ({MISS_ALLOWANCE_FRACTION:.0%})")
