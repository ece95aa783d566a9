"""The control loop's counters and clock: slot statistics, a bounded latency histogram,
a monotonic clock read as Unix time."""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field


def unix_monotonic() -> Callable[[], float]:
    offset = time.time() - time.monotonic()
    return lambda: time.monotonic() + offset


class LatencyHistogram:
    """Per-slot planning latencies in bounded memory for a flight of any length:
    0.5 ms bins up to 5 s (10,000 counters) and an exact maximum; quantiles come back as
    the upper edge of their bin (so at most 0.5 ms high)."""

    BIN_MS = 0.5
    BINS = 10_000

    def __init__(self) -> None:
        self.counts = [0] * (self.BINS + 1)  # the last bin: 5 s and beyond
        self.n = 0
        self.max_ms = -math.inf

    def add(self, ms: float) -> None:
        if not math.isfinite(ms) or ms < 0.0:
            return
        self.counts[min(int(ms / self.BIN_MS), self.BINS)] += 1
        self.n += 1
        self.max_ms = max(self.max_ms, ms)

    def quantile(self, q: float) -> float | None:
        """The q-quantile (nearest rank), None before the first sample."""
        if self.n == 0:
            return None
        rank = max(1, math.ceil(q * self.n))
        seen = 0
        for i, c in enumerate(self.counts):
            seen += c
            if seen >= rank:
                return self.max_ms if i == self.BINS else min((i + 1) * self.BIN_MS,
                                                               self.max_ms)
        return self.max_ms


@dataclass
class LoopStats:
    slots: int = 0
    deadline_misses: int = 0
    setpoints_sent: int = 0
    commands_refused: int = 0
    plans: int = 0
    plan_failures: int = 0
    plans_nonfinite: int = 0
    faults_injected: Counter = field(default_factory=Counter)  # [planner_faults], TEST ONLY
    solve_status: Counter = field(default_factory=Counter)
    state_s: Counter = field(default_factory=Counter)
    engaged_s: float = 0.0
    last_latency_ms: float = math.nan
    latency_ms: LatencyHistogram = field(default_factory=LatencyHistogram)
    plan_cpu_ms: LatencyHistogram = field(default_factory=LatencyHistogram)
