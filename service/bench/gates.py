"""``python -m service.bench``: one planner configuration (method, warm start, budget)
through one gate (per slot, whole missions over seeds, or the graded-grid missions,
latency or table), printed and optionally written as JSON."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

from service.bench.common import machine_info, realtime_scenario
from service.bench.grid import GRID_PLANNERS, grid_latency, grid_missions, grid_table
from service.bench.missions import mission_spread
from service.bench.per_slot import per_slot_gaps
from service.outputs import EXIT_BAD_INPUT, json_safe, write_json
from service.scenario_files import ScenarioError, load_scenario


def main(argv: list[str] | None = None) -> int:
    """``python -m service.bench``: the per-slot gate for one planner configuration
    (method, warm start, budget), printed and optionally written as JSON."""
    parser = argparse.ArgumentParser(prog="python -m service.bench")
    parser.add_argument("--scenario", default="paper-linear")
    parser.add_argument("--horizon", type=int, default=100)
    parser.add_argument("--slots", type=int, default=60)
    parser.add_argument("--every", type=int, default=5)
    parser.add_argument("--method", choices=("sca", "nlp"), default="sca")
    parser.add_argument("--warm-start", choices=("shift", "track"), default="shift")
    parser.add_argument("--reference", choices=("sca", "nlp", "best", "none"), default="nlp")
    parser.add_argument("--max-iter", type=int, default=None)
    parser.add_argument("--nlp-solver", choices=("ipopt", "fatrop"), default="fatrop")
    parser.add_argument("--nlp-max-iter", type=int, default=300)
    parser.add_argument("--nlp-mu-init", type=float, default=1e-2)
    parser.add_argument("--nlp-tol", type=float, default=None,
                        help="the NLP's optimality tolerance (default: NlpOptions')")
    parser.add_argument("--nlp-jit", action="store_true")
    parser.add_argument("--nlp-objective-scale", type=float, default=None,
                        help="fatrop's objective factor (default: NlpOptions')")
    parser.add_argument("--nlp-cold-start", choices=("sca", "nlp"), default="sca")
    parser.add_argument("--restart-floor", action="store_true",
                        help="(nlp) also solve each sampled slot again from its own "
                             "executed plan: the iterations no primal warm start can beat")
    parser.add_argument("--time-budget", type=float, default=None)
    parser.add_argument("--no-budget", action="store_true")
    parser.add_argument("--json", default=None)
    parser.add_argument("--missions", type=int, default=None, metavar="SEEDS",
                        help="the mission gate over SEEDS seeds instead of the per-slot one")
    parser.add_argument("--grid-missions", type=int, default=None, metavar="SEEDS",
                        help="fly --scenario over SEEDS seeds with --grid-planner (the "
                             "graded-grid comparison, docs/bench.md)")
    parser.add_argument("--grid-planner", choices=GRID_PLANNERS, default="graded")
    parser.add_argument("--mission-slots", type=int, default=None,
                        help="slots per mission (default: the scenario's)")
    parser.add_argument("--reference-iter", type=int, default=15)
    parser.add_argument("--mission-no-budget", action="store_true",
                        help="--grid-missions: the real-time planners without the budget")
    parser.add_argument("--grid-latency", type=int, default=None, metavar="SLOTS",
                        help="per-slot latency of the uniform and the graded planner "
                             "over SLOTS slots of --scenario, and the ratio")
    parser.add_argument("--grid-table", nargs="+", default=None, metavar="JSON",
                        help="print the table of --grid-missions JSON files")
    args = parser.parse_args(argv)
    if args.grid_latency is not None:
        try:
            row = grid_latency(args.scenario, args.grid_latency)
        except ScenarioError as exc:
            print(f"python -m service.bench: error: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        for name, r in row["planners"].items():
            w, c = r["wall_ms"], r["cpu_ms"]
            print(f"{name:10s} {r['stages']:3d} stages  wall median {w['median']:6.1f} "
                  f"p95 {w['p95']:6.1f} ms  CPU median {c['median']:6.1f} p95 {c['p95']:6.1f} "
                  f"ms  p95 / {next(iter(row['planners']))}'s {r['p95_share']:.2f}")
        row["machine"] = machine_info()
        if args.json:
            write_json(Path(args.json), row)
        return 0
    if args.grid_table:
        rows = [json.loads(open(f, encoding="utf-8").read()) for f in args.grid_table]
        print(grid_table(rows))
        return 0
    if args.grid_missions is not None:
        try:
            row = grid_missions(args.scenario, args.grid_planner, args.grid_missions,
                                args.mission_slots, args.reference_iter,
                                budget=not args.mission_no_budget)
        except ScenarioError as exc:
            print(f"python -m service.bench: error: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        row["machine"] = machine_info()
        print(grid_table([row]))
        if args.json:
            write_json(Path(args.json), row)
        return 0
    if args.horizon < 2 or args.slots < 2 or args.every < 1:
        print("python -m service.bench: error: --horizon >= 2, --slots >= 2, --every >= 1",
              file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as exc:
        print(f"python -m service.bench: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    rt = realtime_scenario(scenario, args.max_iter, None, args.time_budget, args.no_budget)
    nlp_options = None
    if args.method == "nlp":
        from planner.nlp import NlpOptions

        nlp_options = NlpOptions(solver=args.nlp_solver, max_iter=args.nlp_max_iter,
                                 mu_init=args.nlp_mu_init,
                                 jit=args.nlp_jit, cold_start=args.nlp_cold_start,
                                 time_limit_s=rt.planner.time_budget_s,
                                 **({} if args.nlp_tol is None else {"tol": args.nlp_tol}),
                                 **({} if args.nlp_objective_scale is None else
                                    {"objective_scale": args.nlp_objective_scale}))
    if args.missions is not None:
        row = mission_spread(scenario, args.horizon, args.missions, args.method,
                             nlp_options)
        row["machine"] = machine_info()
        print(json.dumps(json_safe(row), indent=1))
        if args.json:
            write_json(Path(args.json), row)
        return 0
    if args.restart_floor and args.method != "nlp":
        print("python -m service.bench: error: --restart-floor needs --method nlp",
              file=sys.stderr)
        return EXIT_BAD_INPUT
    row = per_slot_gaps(rt, args.horizon, args.slots, args.every, args.method,
                        args.warm_start, args.reference, nlp_options, args.restart_floor)
    row["nlp_options"] = None if nlp_options is None else dataclasses.asdict(nlp_options)
    row["time_budget_s"] = rt.planner.time_budget_s
    row["sca_max_iter"] = rt.planner.sca_max_iter
    row["machine"] = machine_info()
    print(json.dumps(json_safe(row), indent=1))
    if args.json:
        write_json(Path(args.json), row)
    return 0
