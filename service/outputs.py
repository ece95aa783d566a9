"""The I/O edge of ``shadowwing plan`` and ``shadowwing experiments``: load the
scenario, run the computation, write the files (docs/scenarios.md, docs/formats.md)."""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import sys
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

from planner.scenarios import Scenario
from planner.settings import Airframe, SettingsError
from planner.summary import (
    TRAJECTORY_COLUMNS,
    TRAJECTORY_SCHEMA_VERSION,
    TRAJECTORY_UNITS,
    summarize,
    trajectory_rows,
)
from service.extras import MissingExtra
from service.scenario_files import ScenarioError, load_scenario

EXIT_OK = 0
EXIT_BAD_INPUT = 2


def _error(message: str) -> int:
    print(f"shadowwing: error: {message}", file=sys.stderr)
    return EXIT_BAD_INPUT


def write_trajectory_csv(path: Path, rows: Iterable[Mapping[str, float]]) -> None:
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(TRAJECTORY_COLUMNS))
        writer.writeheader()
        for row in rows:
            writer.writerow({key: repr(float(row[key])) for key in TRAJECTORY_COLUMNS})


def write_trajectory_meta(path: Path) -> None:
    """The sidecar of trajectory.csv: its schema_version, columns and units."""
    write_json(path, {"schema_version": TRAJECTORY_SCHEMA_VERSION, "file": "trajectory.csv",
                      "columns": list(TRAJECTORY_COLUMNS), "units": TRAJECTORY_UNITS,
                      "rows": "one per slot start, plus the end state (zero acceleration)"})


def json_safe(value: Any) -> Any:
    """JSON has no NaN or infinity: non-finite floats become null (recursively)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return value


def write_json(path: Path, data: Mapping[str, Any]) -> None:
    path.write_text(json.dumps(json_safe(dict(data)), indent=2, allow_nan=False) + "\n",
                    encoding="utf-8")


def save_figures(out: Path, figures: Mapping[str, Any]) -> list[Path]:
    paths = []
    for name, fig in figures.items():
        path = out / f"{name}.png"
        fig.savefig(path, dpi=110)
        paths.append(path)
    return paths


def _progress_bar(quiet: bool, total: int, desc: str) -> tuple[Callable[[int, int], None] | None,
                                                               Callable[[], None]]:
    if quiet:
        return None, lambda: None
    try:
        from tqdm import tqdm
    except ImportError:
        print(f"shadowwing: no progress bar: {MissingExtra.of('tqdm', 'plots')}", file=sys.stderr)
        return None, lambda: None

    bar = tqdm(total=total, desc=desc, unit="slot", file=sys.stderr, leave=False)

    def update(done: int, total_now: int) -> None:
        if bar.total != total_now:
            bar.total = total_now
        bar.n = done
        bar.refresh()

    return update, bar.close


def scored_scenario(scenario: Scenario, mu: tuple[float, float] | None,
                    horizon: int | None) -> Scenario:
    """The scenario with the command-line overrides applied (for scoring and the record)."""
    planner = scenario.planner
    if mu is not None:
        planner = dataclasses.replace(planner, mu_horizontal=float(mu[0]),
                                      mu_vertical=float(mu[1]))
    if horizon is not None:
        planner = dataclasses.replace(planner, horizon=int(horizon))
    return dataclasses.replace(scenario, planner=planner)


def human_summary(summary: Mapping[str, Any]) -> str:
    v = summary["violations"]
    worst = {k: x for k, x in v.items() if x}
    lat = summary["plan_latency_ms"]
    lines = [
        f"{summary['slots']} slots of {summary['slot_s']:g} s, horizon {summary['horizon']}, "
        f"{summary['airframe']}",
        f"energy used {summary['energy_used_J']:.0f} J (mean {summary['mean_power_W']:.1f} W)"
        + (f", {summary['energy_mode_J']:.0f} J counted as power_mode "
           f"{summary['power_mode']}" if summary.get("energy_mode_J") is not None else "")
        + f", harvested {summary['harvested_J']:.0f} J, mechanical energy change "
        f"{summary['mechanical_energy_change_J']:+.0f} J",
        f"disguise sum f {summary['disguise_m2']:.0f} m^2, "
        f"objective {summary['objective_J']:.1f} J",
        f"battery min {summary['battery_min_J']:.0f} J, final {summary['battery_final_J']:.0f} J, "
        f"reserve {summary['reserve_J']:.0f} J (shortfall {summary['reserve_violation_J']:.0f} J)",
        f"3-D distance {summary['dist3d_min_m']:.2f} .. {summary['dist3d_max_m']:.2f} m",
        "bound violations: " + (", ".join(f"{k} {x:.3g}" for k, x in worst.items()) or "none"),
    ]
    if lat["median"] is not None:
        lines.append(f"plan latency median {lat['median']:.0f} ms, p95 {lat['p95']:.0f} ms, "
                     f"max {lat['max']:.0f} ms; fallbacks {summary['fallback_slots']}; "
                     f"slack used in {summary['slack_used']['slots']} slots")
    check = summary["model_check"]
    if check is not None and not check["agree"]:
        lines.append("WARNING: the logged trajectory/battery disagree with the slot loop's own "
                     f"integration (max battery diff {check['battery_max_abs_diff_J']} J, "
                     f"position diff {check['position_max_abs_diff_m']} m)")
    return "\n".join(lines)


def run_plan(args: argparse.Namespace) -> int:
    """``shadowwing plan``: one closed-loop mission; see the module docstring."""
    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as exc:
        return _error(str(exc))
    mu = args.mu
    if mu is not None and (len(mu) != 2 or any(not (math.isfinite(m) and m >= 0) for m in mu)):
        return _error(f"--mu expects two finite weights >= 0, got {mu!r}")
    if args.horizon is not None and args.horizon < 2:
        return _error(f"--horizon must be an integer >= 2, got {args.horizon}")
    try:
        scored = scored_scenario(scenario, mu, args.horizon)
    except SettingsError as exc:
        return _error(str(exc))
    try:
        airframe = Airframe(args.airframe)
    except ValueError:
        return _error(f"--airframe must be one of {', '.join(a.value for a in Airframe)}, "
                      f"got {args.airframe!r}")
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return _error(f"cannot create output directory {out}: {exc}")

    from planner.mission import run_mission

    progress, close = _progress_bar(args.quiet, scenario.slots, f"{scenario.name} {args.scheme}")
    started = time.perf_counter()
    try:
        log = run_mission(scenario, scheme=args.scheme, mu=mu, horizon=args.horizon,
                          airframe=airframe, seed=args.seed, progress=progress)
    except SettingsError as exc:
        return _error(str(exc))
    finally:
        close()
    wall_s = time.perf_counter() - started

    summary = summarize(log, scored, airframe)
    record = {**summary, "scenario": scenario.name, "scenario_source": args.scenario,
              "scheme": args.scheme, "seed_given": args.seed, "wall_time_s": wall_s}
    write_trajectory_csv(out / "trajectory.csv", trajectory_rows(log))
    write_trajectory_meta(out / "trajectory.meta.json")
    write_json(out / "summary.json", record)
    plots = None if args.no_plots else plots_or_warning()
    if plots is not None:
        p = scored.planner
        battery = scored.vehicle.battery
        figures = {
            "trajectory_3d": plots.trajectory_3d({f"monitor ({args.scheme})": log},
                                                 title=f"{scenario.name}: 3-D trajectory"),
            "relative_2d": plots.relative_2d(log, p.d_min_m, p.d_max_m),
            "battery": plots.battery(log, battery.reserve_j, battery.capacity_j),
            "per_slot": plots.per_slot_metrics(log, scored, airframe),
        }
        save_figures(out, figures)
    print(f"{scenario.name} ({args.scheme}, {airframe.value}) in {wall_s:.1f} s -> {out}")
    print(human_summary(summary))
    for note in summary["notes"]:
        print(f"warning: {note}")
    return EXIT_OK


def plots_or_warning() -> Any:
    """service.research.plots, or None with a one-line warning naming the extra."""
    try:
        from service.research import plots
    except MissingExtra as exc:
        print(f"shadowwing: plots skipped: {exc}", file=sys.stderr)
        return None
    return plots


def run_experiments(args: argparse.Namespace) -> int:
    """``shadowwing experiments``: reproduce Section V; writes figures, results, report."""
    try:
        from service.research import experiments
    except MissingExtra as exc:
        return _error(str(exc))

    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return _error(f"cannot create output directory {out}: {exc}")
    try:
        base = {name: load_scenario(name) for name in experiments.SCENARIOS_NEEDED}
    except ScenarioError as exc:
        return _error(str(exc))
    started = time.perf_counter()
    report = experiments.run_all(base, quick=bool(args.quick),
                                 progress=None if getattr(args, "quiet", False) else _say)
    save_figures(out, report.figures)
    write_json(out / "results.json", report.results)
    (out / "report.md").write_text(report.markdown, encoding="utf-8")
    print(f"experiments ({'quick' if args.quick else 'full'}) in "
          f"{time.perf_counter() - started:.0f} s -> {out / 'report.md'}")
    return EXIT_OK


def _say(message: str) -> None:
    print(message, file=sys.stderr, flush=True)
