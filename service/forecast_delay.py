"""How late the forecast learns of a manoeuvre: the IMM's outlier gate on the built-ins.

    python -m service.forecast_delay [--json FILE]

For each manoeuvre-* built-in the scenario's own forecaster (its kind and measurement
noise, seed 0, one measurement per slot of the true target) forecasts every slot of the
mission; the error of the forecast at leads of 1, 5 and 10 slots is measured against the
true path. Three gate settings: ``max_outliers = 5`` alone (the filter restarts at the
fifth consecutive outlier), the same with ``confirm_outliers = 2`` (restart at the second
outlier already when both grow the same way: the default since 2026-12-16), and
``max_outliers = 1`` (restart at the first, which trusts a lone bad fix the same way).
Forecaster only: no planner, a few seconds in all.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from planner.predictor import FilterTuning, TargetForecaster
from planner.targets import TargetTrajectory
from service.scenario_files import load_scenario

SCENARIOS = ("manoeuvre-corners", "manoeuvre-reverse", "manoeuvre-stop-go")
GATES = (("5 alone", 5, 0), ("5, confirm 2 (default)", 5, 2), ("1", 1, 0))
LEADS = (1, 5, 10)
ERROR_M = 2.0  # a lead-1 error above this counts as a slot the forecast got wrong


def measure(name: str, max_outliers: int, confirm: int, seed: int = 0) -> dict:
    sc = load_scenario(name)
    dt, slots = sc.planner.slot_s, sc.slots
    trajectory = TargetTrajectory(sc.target, sc.duration_s + 60.0)
    fc = TargetForecaster(sc.forecast, trajectory, seed,
                          FilterTuning(max_outliers=max_outliers, confirm_outliers=confirm))
    worst = {lead: 0.0 for lead in LEADS}
    wrong = 0
    for k in range(slots):
        t = k * dt
        f = fc.forecast(t, dt, max(LEADS))
        truth = np.asarray(trajectory.position_m(t + dt * np.arange(1, max(LEADS) + 1)))
        err = np.linalg.norm(f.position_m - truth.reshape(-1, 3), axis=1)
        for lead in LEADS:
            worst[lead] = max(worst[lead], float(err[lead - 1]))
        wrong += int(err[0] > ERROR_M)
    return {"scenario": name, "max_outliers": max_outliers, "confirm_outliers": confirm,
            "slots": slots, "slots_lead1_over_2m": wrong,
            "worst_m": {str(lead): round(worst[lead], 1) for lead in LEADS}}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", help="also write the rows to this file")
    args = parser.parse_args(argv)
    rows = []
    print("| built-in | gate (max_outliers) | slots with lead-1 error > 2 m | "
          "worst error at lead 1 / 5 / 10 slots |")
    print("| --- | --- | --- | --- |")
    for name in SCENARIOS:
        for label, n, confirm in GATES:
            r = measure(name, n, confirm)
            rows.append(r)
            w = r["worst_m"]
            print(f"| {name.removeprefix('manoeuvre-')} | {label} | "
                  f"{r['slots_lead1_over_2m']} of {r['slots']} | "
                  f"{w['1']} / {w['5']} / {w['10']} m |")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(rows, fh, indent=1)
    return 0 if all(math.isfinite(v) for r in rows for v in r["worst_m"].values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
