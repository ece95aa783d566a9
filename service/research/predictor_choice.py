"""The daemon's predictor candidates flown planner-only with the daemon's kind of track
(docs/manoeuvres.md, *The daemon's predictor*).

    python -m service.research.predictor_choice [--seeds N] [--slots K] [--json FILE]
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
from unittest import mock

import numpy as np

import planner.mission
from planner.mission import run_mission
from planner.predictor import TargetForecaster
from planner.settings import ForecastKind
from service.research.manoeuvre_report import band_figures
from service.scenario_files import load_scenario

SCENARIOS = ("demo", "demo-sinusoid", "manoeuvre-corners")
KINDS = ("cv-kalman", "imm")
TRACK_VELOCITY_SIGMA_M_S = 1.0  # what the daemon states for a track's velocity


def fly(name: str, kind: str, seed: int, slots: int) -> dict:
    sc = load_scenario(name)
    planner_st = dataclasses.replace(sc.planner, time_budget_s=None)
    forecast = dataclasses.replace(sc.forecast, kind=ForecastKind(kind))
    sc = dataclasses.replace(sc, planner=planner_st, forecast=forecast)
    slots = min(slots, sc.slots)
    # run_mission builds its own forecaster: give it the daemon's track (the velocity)
    with_velocity = functools.partial(TargetForecaster,
                                      velocity_sigma_m_s=TRACK_VELOCITY_SIGMA_M_S,
                                      velocity_noise_m_s=0.0)
    with mock.patch.object(planner.mission, "TargetForecaster", with_velocity):
        log = run_mission(sc, seed=seed, slots=slots)
    row = {"scenario": name, "kind": kind, "seed": seed, "slots": slots}
    row.update(band_figures(log.position_m, log.target_m, sc.planner.d_min_m,
                            sc.planner.d_max_m))
    return row


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--slots", type=int, default=300)
    parser.add_argument("--only", choices=SCENARIOS)
    parser.add_argument("--json")
    args = parser.parse_args(argv)
    if args.seeds < 1 or args.slots < 10:
        parser.error("--seeds must be >= 1 and --slots >= 10")
    rows = []
    print("| scenario | predictor | in band per seed | mean | worst distance, m |")
    print("| --- | --- | --- | --- | --- |")
    for name in [args.only] if args.only else SCENARIOS:
        for kind in KINDS:
            runs = [fly(name, kind, seed, args.slots) for seed in range(args.seeds)]
            rows += runs
            share = [r["in_band"] for r in runs]
            print(f"| {name} | {kind} | {', '.join(f'{100 * x:.1f} %' for x in share)} | "
                  f"{100 * float(np.mean(share)):.1f} % | "
                  f"{max(r['worst_m'] for r in runs):.1f} |", flush=True)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(rows, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
