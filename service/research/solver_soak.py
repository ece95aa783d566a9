"""A long flight for the planner's solver: does one reused Clarabel solver keep its
time budget for thousands of slots? (docs/reliability.md)

    python -m service.research.solver_soak --slots 1800 [--scenario demo] [--no-guard]"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections import Counter

import numpy as np

from planner.mission import closed_loop
from planner.mpc import MpcPlanner
from service.scenario_files import load_scenario


def solver_soak(scenario_name: str, slots: int, guard: bool, window: int) -> dict:
    scenario = load_scenario(scenario_name)
    planner = MpcPlanner(scenario.planner, scenario.vehicle)
    direct = planner.sub._direct
    direct.options = dataclasses.replace(direct.options, reuse_guard=guard)
    rows, statuses, leftovers = [], Counter(), []
    for step in closed_loop(scenario, planner, slots):
        statuses[step.result.status.value] += 1
        leftovers.append(direct.phantom_s)
        if (step.k + 1) % window == 0 or step.k + 1 == slots:
            rows.append({"slots": step.k + 1,
                         "leftover_ms_median": round(1e3 * float(np.median(leftovers)), 2),
                         "leftover_ms_max": round(1e3 * float(np.max(leftovers)), 2),
                         "rebuilds": direct.rebuilds, "statuses": dict(statuses)})
            statuses, leftovers = Counter(), []
    return {"scenario": scenario_name, "slots": slots, "guard": guard,
            "time_budget_s": scenario.planner.time_budget_s,
            "horizon": planner.horizon, "windows": rows}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m service.research.solver_soak",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="demo")
    parser.add_argument("--slots", type=int, default=1800)
    parser.add_argument("--window", type=int, default=300)
    parser.add_argument("--no-guard", action="store_true")
    parser.add_argument("--json", default=None)
    args = parser.parse_args(argv)
    if args.slots < 1 or args.window < 1:
        parser.error("--slots and --window must be >= 1")
    report = solver_soak(args.scenario, args.slots, not args.no_guard, args.window)
    print(f"{report['scenario']}, L = {report['horizon']}, budget "
          f"{report['time_budget_s']} s, guard {'on' if report['guard'] else 'off'}")
    print("| slots | leftover ms median / max | rebuilds | fallback slots | statuses |")
    print("|---|---|---|---|---|")
    for r in report["windows"]:
        print(f"| {r['slots']} | {r['leftover_ms_median']} / {r['leftover_ms_max']} | "
              f"{r['rebuilds']} | {r['statuses'].get('fallback', 0)} | {r['statuses']} |")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
