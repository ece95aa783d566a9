"""The Markdown of the Section V report: how its numbers are written, and the claims and
missions tables."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from planner.settings import BatterySettings, PlannerSettings
from service.research.catalogue import (
    NONBINDING_BATTERY_FACTOR,
    OFFLINE_MAX_ITER,
    OFFLINE_TOL,
    PAPER_SCA,
    Sizes,
)
from service.research.metrics import Flown
from service.research.verdicts import Claim


def fmt(x: float | None, digits: int = 0) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x:,.{digits}f}"


def pct(x: float) -> str:
    return f"{100 * x:.0f} %"


def binding_text(rows: Iterable[Mapping[str, Any]]) -> str:
    fr = [r["plan_terms"]["reserve_binding_fraction"] for r in rows]
    sh = [r["plan_terms"]["penalty_share"] for r in rows]
    if not fr:
        return ""
    return (f"reserve slack used in {pct(min(fr))}-{pct(max(fr))} of plans, reserve "
            f"penalty {pct(min(sh))}-{pct(max(sh))} of the planned objective")


def mean_std(values: Sequence[float]) -> str:
    v = np.asarray(values, dtype=float)
    std = float(np.std(v, ddof=1)) if v.size > 1 else 0.0
    return f"{fmt(float(np.mean(v)))} ± {fmt(std)}"


def render_markdown(claims: Sequence[Claim], plan: Sizes, quick: bool,
                    missions: Mapping[str, Flown], wall_s: float) -> str:
    first = min((f.spec.scenario for f in missions.values()), default=None,
                key=lambda scn: scn.vehicle.battery.capacity_j)
    st = first.planner if first else PlannerSettings()
    battery = first.vehicle.battery if first else BatterySettings()
    dflt = PlannerSettings()
    lines = [
        "# Section V reproduced",
        "",
        f"Mode: {'quick (shortened; not the paper sizes)' if quick else 'full'}; "
        f"T = {plan.duration_s:g} s, horizons {plan.horizons} (the paper's 50/100/150), "
        f"Pareto T = {plan.pareto_duration_s:g} s with mu1 in {plan.pareto_mu1}, battery "
        f"run T = {plan.battery_duration_s:g} s. {len(missions)} missions, "
        f"{wall_s:.0f} s wall time.",
        "",
        "All figures are measured on the true target with the exact power model "
        "(max(0, F V), the solar model (5)), whatever the planner assumed. The disguise "
        "measure is the sum of f_t of (3) over the slots; the objective is (11a), "
        "sum (P - f) delta.",
        "",
        "Settings: every online mission runs the SCA with at most "
        f"{PAPER_SCA['sca_max_iter']} iterations per slot, tolerance "
        f"{PAPER_SCA['sca_tol']:g} (relative objective change), no deadline (`shadowwing "
        f"plan` defaults: {dflt.sca_max_iter} iteration(s) per slot within a "
        f"{dflt.time_budget_s:g} s budget); the first slot and "
        f"the offline program start cold (offline: cap {OFFLINE_MAX_ITER}, tolerance "
        f"{OFFLINE_TOL:g}). Distance-band margin: {st.margin_sigmas:g} sigma of the forecast, "
        f"at most {st.margin_max_m:g} m (offline: none, perfect knowledge). Elastic "
        f"penalties: {st.slack_penalty_dist_per_m:g} J per m of band slack, "
        f"{st.slack_penalty_energy_per_j:g} J per J of reserve slack. Setup \"as "
        f"configured\": the scenario's battery (E0 = {battery.capacity_j:g} J, reserve "
        f"{battery.reserve_j:g} J; the missions table says in how many plans it binds); "
        f"\"reserve non-binding\": the same missions with E0 x {NONBINDING_BATTERY_FACTOR:g} "
        "(same eta0), so the energy-disguise trade-off is what is compared. Energies "
        "'net' subtract the mechanical energy (potential + kinetic) left at the end "
        "relative to the start.",
        "",
        "| Figure | Paper's claim (our words) | Our measurement | Verdict | Why | Setup |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for c in claims:
        cells = [c.figure, c.claim, c.measured, c.verdict, c.why, c.setup]
        lines.append("| " + " | ".join(x.replace("|", "/") for x in cells) + " |")
    lines += ["", "## Missions", "",
              "| Mission | slots | energy (J) | net energy (J) | disguise mu=(0.4,0.6) (m^2) | "
              "battery min (J) | distance (m) | fallbacks | slack slots | reserve binds | "
              "median iters | wall (s) |",
              "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for key, f in missions.items():
        s = f.summary
        lines.append(
            f"| {key} | {s['slots']} | {fmt(s['energy_used_J'])} | "
            f"{fmt(s['energy_used_J'] - s['mechanical_energy_change_J'])} | "
            f"{fmt(f.paper_summary['disguise_m2'])} | {fmt(s['battery_min_J'])} | "
            f"{fmt(s['dist3d_min_m'], 1)}..{fmt(s['dist3d_max_m'], 1)} | "
            f"{s['fallback_slots']} | {s['slack_used']['slots']} | "
            f"{pct(s['plan_terms']['reserve_binding_fraction'])} | "
            f"{fmt(s['sca_iterations']['median'], 0)} | {f.wall_s:.0f} |")
    notes = sorted({n for f in missions.values() for n in f.summary["notes"]})
    if notes:
        lines += ["", "## Warnings raised by the missions", ""] + [f"- {n}" for n in notes]
    return "\n".join(lines) + "\n"
