"""What the demo shows its operator: the progress line while it flies, the closing lines
(the summary, the ``--load`` / ``--sched`` benchmark line, the problems) and the plots."""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path
from typing import Any

from planner.scenarios import Scenario
from planner.types import MissionLog
from service.demo.hub import Hub
from service.outputs import plots_or_warning, save_figures


def _num(x: Any, fmt: str) -> str:
    return "-" if x is None else format(x, fmt)


def progress(hub: Hub, t0: float, quiet: bool) -> None:
    if quiet:
        return
    s = hub.latest()
    if not s:
        print(f"  {time.monotonic() - t0:6.1f} s  waiting for the daemon's status", flush=True)
        return
    print(f"  {time.monotonic() - t0:6.1f} s  {s.get('state', '?'):10s} mode {s.get('mode')}"
          f"  dist {_num(s.get('dist3d_m'), '6.1f')} m  plan "
          f"{_num(s.get('plan_latency_ms'), '5.0f')} ms  misses {s.get('deadline_misses')}"
          f"  setpoints {s.get('setpoints_sent')}", flush=True)


def save_plots(out: Path, log: MissionLog, scenario: Scenario, flavor: str) -> None:
    """The flown 3-D trajectory and the distance to the target (with the ``plots``
    extra; without it, a warning)."""
    plots = plots_or_warning()
    if plots is not None:
        save_figures(out, {
            "trajectory_3d": plots.trajectory_3d({f"monitor ({flavor})": log},
                                                 title=f"demo ({flavor}): flown 3-D trajectory"),
            "relative_2d": plots.relative_2d(log, scenario.planner.d_min_m,
                                             scenario.planner.d_max_m),
        })


def closing_line(summary: dict[str, Any], out: Path) -> None:
    eng = summary.get("engaged_dist3d_m") or {}
    print(f"shadowwing demo: engaged {summary.get('engaged_s')} s, in band "
          f"{summary.get('in_band_fraction', 0):.3f}, distance median "
          f"{eng.get('median', math.nan):.1f} m p95 {eng.get('p95', math.nan):.1f} m, "
          f"setpoints {summary.get('setpoints_sent')}, deadline misses "
          f"{summary.get('deadline_misses')}, tracks {summary.get('tracks_received')} "
          f"(rejected {summary.get('tracks_rejected')}) -> {out / 'summary.json'}")


def bench_line(summary: dict[str, Any], load_n: int, sched_mode: str,
               nices: dict[str, Any]) -> None:
    """The deadline figures under ``--load`` / ``--sched unit``, printed quiet or not."""
    b = summary["bench"]
    lat = b["plan_latency_ms"]
    print(f"shadowwing demo: load {load_n} busy process(es), sched {sched_mode}: "
          f"deadline misses {b['deadline_misses']} of {b['slots']} slots "
          f"({_num(b['miss_percent'], '.2f')} %), plan latency p50 "
          f"{_num(lat['p50'], '.0f')} ms p95 {_num(lat['p95'], '.0f')} ms max "
          f"{_num(lat['max'], '.0f')} ms, in band {_num(b['in_band_fraction'], '.3f')}, "
          f"nice {nices}", flush=True)


def problem_lines(problems: list[str]) -> None:
    for p in problems:  # quiet or not: a failed flight says why (on stderr)
        print(f"shadowwing demo: problem: {p}", file=sys.stderr)
