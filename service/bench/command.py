"""``shadowwing bench``'s entry: checks the flags, runs the horizon sweep, the per-slot gate
(``--per-slot``) and the soak (``--soak``) on the scenario with the real-time SCA knobs, and
prints the table and writes the JSON report (schema in docs/bench.md)."""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path
from typing import Any

from service.bench.common import machine_info, peak_rss_mb, realtime_scenario
from service.bench.per_slot import per_slot_gaps
from service.bench.soak import soak
from service.bench.sweep import bench_horizon, format_table, scaling_exponent
from service.outputs import EXIT_BAD_INPUT, write_json
from service.scenario_files import ScenarioError, load_scenario

SCHEMA_VERSION = 1
BIG_HORIZON = 150  # above this, the default is a shorter mission (the reference is slow)
BIG_HORIZON_SLOTS = 30


def _bad_flags(args) -> str | None:
    """The first bad command-line number, as a message naming the flag (or None)."""
    def number(name: str) -> float | None:
        return getattr(args, name, None)

    for flag, name in (("--sca-tol", "sca_tol"), ("--time-budget", "time_budget")):
        value = number(name)
        if value is not None and not (math.isfinite(value) and value > 0):
            return f"{flag} must be a finite number > 0, got {value!r}"
    for flag, name, low in (("--max-iter", "max_iter", 1), ("--slots", "slots", 1),
                            ("--per-slot", "per_slot", 1), ("--soak", "soak", 1),
                            ("--soak-horizon", "soak_horizon", 2)):
        value = number(name)
        if value is not None and value < low:
            return f"{flag} must be an integer >= {low}, got {value!r}"
    return None


def run(args) -> int:
    """``shadowwing bench``; exit 2 (one line on stderr) on a bad scenario or flag."""
    problem = _bad_flags(args)
    if problem is None:
        try:
            scenario = load_scenario(args.scenario)
        except ScenarioError as exc:
            problem = str(exc)
    if problem is not None:
        print(f"shadowwing bench: error: {problem}", file=sys.stderr)
        return EXIT_BAD_INPUT
    rt = realtime_scenario(scenario, getattr(args, "max_iter", None),
                           getattr(args, "sca_tol", None), getattr(args, "time_budget", None),
                           getattr(args, "no_budget", False))
    reference_sc = dataclasses.replace(
        scenario, planner=dataclasses.replace(scenario.planner, time_budget_s=None))
    quiet = getattr(args, "quiet", False)
    st = rt.planner
    report: dict[str, Any] = {
        "schema_version": SCHEMA_VERSION,
        "scenario": args.scenario,
        "machine": machine_info(),
        "settings": {"sca_max_iter": st.sca_max_iter, "sca_tol": st.sca_tol,
                     "time_budget_s": st.time_budget_s, "solver_tol": st.solver_tol},
        "horizons": [],
        "scaling_exponent": None,
        "soak": None,
    }
    for horizon in args.horizons:
        slots = args.slots if args.slots is not None else (
            scenario.slots if horizon <= BIG_HORIZON else min(scenario.slots,
                                                              BIG_HORIZON_SLOTS))
        entry = bench_horizon(rt, horizon, slots, not args.no_reference, reference_sc)
        report["horizons"].append(entry)
        if not quiet:
            ref = entry["reference"]
            extra = (f"; reference {ref['wall_s']:.1f} s, objective gap "
                     f"{ref['gap']['objective_J']:+.3%}"
                     + (f", CAP HIT in {ref['cap_hit_slots']} slots"
                        if ref["cap_hit_slots"] else "") if ref else "")
            print(f"L = {horizon}: {slots} slots, p95 {entry['latency_ms']['p95']:.1f} ms"
                  f"{extra}", file=sys.stderr, flush=True)
        if args.json:  # after every horizon, so that a long run can be inspected
            write_json(Path(args.json), report)
    report["scaling_exponent"] = scaling_exponent(report["horizons"])
    every = getattr(args, "per_slot", None)
    if every:
        method = getattr(args, "method", None) or "sca"
        warm = getattr(args, "warm_start", None) or "shift"
        ref_kind = getattr(args, "per_slot_reference", None) or "sca"
        report["per_slot"] = [per_slot_gaps(rt, h, args.slots or min(scenario.slots, 150),
                                            every, method, warm, ref_kind)
                              for h in args.horizons]
        for row in report["per_slot"]:
            gap, lat = row["objective_gap"], row["latency_ms"]
            print(f"per slot, L = {row['horizon']} ({row['method']}, warm start "
                  f"{row['warm_start']}): executed plan objective vs the plan converged "
                  f"({row['reference']}) from the same state, {row['samples']} slots: min "
                  f"{gap['min']:+.1%}, median {gap['median']:+.1%}, p95 {gap['p95']:+.1%}, "
                  f"max {gap['max']:+.1%}; latency median {lat['median']:.0f} ms, p95 "
                  f"{lat['p95']:.0f} ms; iterations median {row['iterations']['median']:g}; "
                  f"plans breaking a hard bound: {row['infeasible_plans']}")
    soak_slots = getattr(args, "soak", None)
    if soak_slots:
        report["soak"] = soak(rt, getattr(args, "soak_horizon", 100), soak_slots)
    report["peak_rss_mb"] = peak_rss_mb()
    print(format_table(report))
    if report["soak"]:
        s = report["soak"]
        print(f"soak: {s['slots']} slots at L = {s['horizon']} in {s['wall_s']:.0f} s, "
              f"p95 {s['latency_ms']['p95']:.1f} ms, RSS growth {s['rss_growth_mb']:+.1f} MB, "
              f"peak RSS {s['peak_rss_mb']:.0f} MB")
    if args.json:
        write_json(Path(args.json), report)
    return 0
