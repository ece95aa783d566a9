"""The strategy comparison picks from the numbers (and can pick any strategy)."""

from __future__ import annotations

import json
from pathlib import Path

from service.research.strategy_report import choose, load_runs, table


def _run(root: Path, name: str, in_band: float, p95: float, ok: bool = True) -> None:
    d = root / name
    d.mkdir()
    flavor = name.split("_")[0]
    (d / "summary.json").write_text(json.dumps({
        "flavor": flavor, "ok": ok, "in_band_fraction": in_band, "engaged_s": 60.0,
        "engaged_dist3d_m": {"median": p95 / 2, "p95": p95, "max": p95 + 1},
        "deadline_misses": 0, "setpoints_sent": 600}))


def test_choice_follows_in_band_then_p95(tmp_path: Path) -> None:
    _run(tmp_path, "ardupilot_attitude", 0.99, 18.0)
    _run(tmp_path, "ardupilot_heading", 0.99, 12.0)
    _run(tmp_path, "ardupilot_carrot", 0.10, 90.0)
    _run(tmp_path, "px4_position", 0.50, 30.0)
    _run(tmp_path, "px4_attitude", 0.97, 9.0, ok=False)  # a run that misbehaved never wins
    runs = load_runs(tmp_path)
    assert choose(runs) == {"ardupilot": "heading", "px4": "position"}
    text = table(runs)
    assert text.count("\n") == len(runs) + 1 and "| px4 | attitude | 0.970 |" in text


def test_a_better_attitude_run_wins(tmp_path: Path) -> None:
    _run(tmp_path, "ardupilot_attitude", 1.0, 18.0)
    _run(tmp_path, "ardupilot_heading", 0.99, 12.0)
    assert choose(load_runs(tmp_path)) == {"ardupilot": "attitude"}


def test_the_worst_scenario_decides(tmp_path: Path) -> None:
    straight, weave = tmp_path / "straight", tmp_path / "weave"
    straight.mkdir()
    weave.mkdir()
    _run(straight, "ardupilot_attitude", 1.0, 16.3)
    _run(straight, "ardupilot_heading", 1.0, 15.5)  # better on the straight target ...
    _run(weave, "ardupilot_attitude", 0.99, 18.0)
    _run(weave, "ardupilot_heading", 0.90, 24.0)  # ... worse where it turns
    _run(straight, "px4_position", 1.0, 19.0)  # not flown on the weave: no candidate
    assert choose(load_runs(straight), load_runs(weave)) == {"ardupilot": "attitude"}
    assert choose(load_runs(straight)) == {"ardupilot": "heading", "px4": "position"}
