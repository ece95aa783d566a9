"""Checks shared by the tests that fly in real time: the deadline-miss allowance and
the longest gap between slot lines.

A companion computer is never idle (it encodes and streams video), and neither is the
machine the suite runs on: a flight may miss at most 5 % of its slots (rounded up), and
a short flight at most 8, since scheduler stalls on a shared core are not a planner over
its budget (that misses nearly every slot). The benchmarks measure the real rate
(docs/bench.md, *Deadline under CPU contention*). Deliberate overruns count apart.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

MISS_ALLOWANCE_FRACTION = 0.05
MISS_ALLOWANCE_MIN = 8
# A loop stalled by what a test throws at it (a flood, a load) stalls for seconds; a
# scheduler hiccup on a shared 2-core machine has reached 0.91 s between slot lines.
MAX_SLOT_GAP_S = 1.5


def deadline_allowance(slots: int) -> int:
    """Deadline misses a flight of ``slots`` slots may have."""
    if slots <= 0:
        return 0
    return max(MISS_ALLOWANCE_MIN, math.ceil(MISS_ALLOWANCE_FRACTION * slots))


def assert_deadline_ok(summary: Mapping[str, Any], misses: int | None = None) -> None:
    """The daemon's summary (or record footer): its misses within the allowance. With
    ``misses``, those (a window's) are held to the whole flight's allowance."""
    slots = int(summary["slots"])
    count = int(summary["deadline_misses"] if misses is None else misses)
    allowed = deadline_allowance(slots)
    assert slots > 0, f"no slots in the flight's summary: {dict(summary)}"
    assert 0 <= count <= allowed, (f"{count} deadline misses in a flight of {slots} slots: "
                                   f"more than {allowed} ({MISS_ALLOWANCE_FRACTION:.0%}, at least "
                                   f"{MISS_ALLOWANCE_MIN})")


def assert_slot_gaps_ok(slot_times_s: list[float]) -> None:
    """Consecutive slot lines at most MAX_SLOT_GAP_S apart: the loop never stalled."""
    assert len(slot_times_s) >= 2, f"only {len(slot_times_s)} slot lines"
    gap = max(b - a for a, b in zip(slot_times_s, slot_times_s[1:], strict=False))
    assert gap < MAX_SLOT_GAP_S, f"the loop stalled {gap:.2f} s between two slots"
