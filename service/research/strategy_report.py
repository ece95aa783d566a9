"""The adapter-strategy comparison: one demo flight per command strategy, tabulated,
and the strategy the numbers pick per flavour (docs/daemon.md).

    python -m service.research.strategy_report ROOT [ROOT ...]"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any


def load_runs(root: Path) -> list[dict[str, Any]]:
    runs = []
    for path in sorted(root.glob("*/summary.json")):
        doc = json.loads(path.read_text())
        flavor, _, strategy = path.parent.name.partition("_")
        dist = doc.get("engaged_dist3d_m") or {}
        runs.append({"flavor": doc.get("flavor", flavor), "strategy": strategy,
                     "in_band": doc.get("in_band_fraction"), "median": dist.get("median"),
                     "p95": dist.get("p95"), "max": dist.get("max"),
                     "engaged_s": doc.get("engaged_s"),
                     "deadline_misses": doc.get("deadline_misses"),
                     "setpoints": doc.get("setpoints_sent"), "ok": doc.get("ok")})
    return runs


def choose(runs: list[dict[str, Any]], *more: list[dict[str, Any]]) -> dict[str, str]:
    """Per flavour, over the scenarios given (one run list each): the best worst-case
    in-band share, ties broken by the lower worst-case p95 distance."""
    scenarios = [runs, *more]
    keys: dict[tuple[str, str], list[tuple[float, float]]] = {}
    for scenario in scenarios:
        for r in scenario:
            if r["in_band"] is None or r["p95"] is None or not r["ok"]:
                continue
            keys.setdefault((r["flavor"], r["strategy"]), []).append((r["in_band"], r["p95"]))
    best: dict[str, tuple[tuple[float, float], str]] = {}
    for (flavor, strategy), values in keys.items():
        if len(values) < len(scenarios):
            continue  # not flown (or not well) in every scenario
        key = (min(v[0] for v in values), -max(v[1] for v in values))
        if flavor not in best or key > best[flavor][0]:
            best[flavor] = (key, strategy)
    return {flavor: strategy for flavor, (_, strategy) in best.items()}


def table(runs: list[dict[str, Any]]) -> str:
    def f(x: Any, fmt: str = ".1f") -> str:
        return "-" if x is None else format(x, fmt)

    lines = ["| flavour | strategy | in band | distance median / p95 / max, m | engaged s "
             "| deadline misses | setpoints |", "|---|---|---|---|---|---|---|"]
    for r in runs:
        lines.append(f"| {r['flavor']} | {r['strategy']} | {f(r['in_band'], '.3f')} | "
                     f"{f(r['median'])} / {f(r['p95'])} / {f(r['max'])} | "
                     f"{f(r['engaged_s'])} | {r['deadline_misses']} | {r['setpoints']} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if not args:
        print("usage: python -m service.research.strategy_report ROOT [ROOT ...]",
              file=sys.stderr)
        return 2
    all_runs = []
    for root in args:
        runs = load_runs(Path(root))
        if not runs:
            print(f"no */summary.json under {root}", file=sys.stderr)
            return 2
        print(f"{root}:\n\n{table(runs)}\n")
        all_runs.append(runs)
    for flavor, strategy in sorted(choose(*all_runs).items()):
        print(f"chosen for {flavor}: {strategy}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
