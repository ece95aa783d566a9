"""``shadowwing bench`` end to end on a tiny configuration; its JSON is checked
against the schema documented in docs/bench.md (the fenced json block)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import jsonschema
import pytest

from service import cli
from service.bench import command, common, gates, grid, per_slot, sweep
from service.outputs import EXIT_BAD_INPUT

DOC = Path(__file__).resolve().parents[2] / "docs" / "bench.md"


def documented_schema() -> dict:
    text = DOC.read_text(encoding="utf-8")
    section = text.split("## JSON schema", 1)[1]
    block = re.search(r"```json\n(.*?)```", section, re.S)
    assert block, "docs/bench.md must hold the schema in a ```json block"
    schema = json.loads(block.group(1))
    jsonschema.Draft202012Validator.check_schema(schema)
    return schema


def test_bench_end_to_end_writes_documented_json(tmp_path, capsys):
    out = tmp_path / "bench.json"
    rc = cli.main(["bench", "--horizons", "8,12", "--slots", "4", "--json", str(out),
                   "--quiet"])
    assert rc == 0
    report = json.loads(out.read_text(encoding="utf-8"))
    jsonschema.validate(report, documented_schema())
    assert report["schema_version"] == command.SCHEMA_VERSION
    assert [e["horizon"] for e in report["horizons"]] == [8, 12]
    for entry in report["horizons"]:
        assert entry["slots"] == 4
        lat = entry["latency_ms"]
        assert 0 < lat["min"] <= lat["median"] <= lat["p95"] <= lat["max"]
        ref = entry["reference"]
        for key, gap in ref["gap"].items():
            expected = (entry["quality"][key] - ref["quality"][key]) / abs(ref["quality"][key])
            assert gap == pytest.approx(expected)
        assert ref["sca_tol"] == common.REFERENCE_TOL
    assert isinstance(report["scaling_exponent"], float)
    table = capsys.readouterr().out
    assert "p95 ms" in table and "L^" in table


def test_bench_without_reference_and_with_overrides(tmp_path):
    out = tmp_path / "bench.json"
    rc = cli.main(["bench", "--horizons", "8", "--slots", "3", "--no-reference",
                   "--max-iter", "2", "--time-budget", "0.5", "--json", str(out), "--quiet"])
    assert rc == 0
    report = json.loads(out.read_text(encoding="utf-8"))
    jsonschema.validate(report, documented_schema())
    assert report["horizons"][0]["reference"] is None
    assert report["settings"]["sca_max_iter"] == 2
    assert report["settings"]["time_budget_s"] == 0.5
    assert report["horizons"][0]["sca_iterations"]["max"] <= 2
    assert report["scaling_exponent"] is None  # one horizon: nothing to fit


def test_scaling_exponent_fit():
    entries = [{"horizon": h, "per_iteration_ms": 0.3 * h} for h in (50, 100, 200, 400)]
    assert sweep.scaling_exponent(entries) == pytest.approx(1.0)
    entries = [{"horizon": h, "per_iteration_ms": 1e-3 * h**2} for h in (50, 100)]
    assert sweep.scaling_exponent(entries) == pytest.approx(2.0)


@pytest.mark.slow
def test_soak_memory_does_not_grow(tmp_path):
    """10 minutes of slots (3,000) at L = 100: RSS flat after warm-up."""
    out = tmp_path / "soak.json"
    rc = cli.main(["bench", "--horizons", "20", "--slots", "2", "--no-reference",
                   "--soak", "3000", "--soak-horizon", "100", "--json", str(out), "--quiet"])
    assert rc == 0
    report = json.loads(out.read_text(encoding="utf-8"))
    jsonschema.validate(report, documented_schema())
    soak = report["soak"]
    assert soak["slots"] == 3000
    assert abs(soak["rss_growth_mb"]) < 5.0  # measured: +0.0 MB (docs/bench.md)


def test_per_slot_gap_is_never_negative():
    """From the same state and warm start, SCA run to convergence can only improve on
    its first iterate (the objective never increases), so the per-slot gap is >= 0."""
    from service.scenario_files import load_scenario

    scenario = common.realtime_scenario(load_scenario("paper-linear"), None, None, None, True)
    row = per_slot.per_slot_gaps(scenario, horizon=10, slots=7, every=2)
    assert row["samples"] == 3
    gap = row["objective_gap"]
    assert gap["min"] <= gap["median"] <= gap["p95"] <= gap["max"]
    assert gap["min"] >= -1e-6  # every sample, not only the median


def test_per_slot_nlp_planner_against_nlp_reference():
    """The NLP planner with the tracking warm start, per slot, against IPOPT converged
    from the same warm start: every executed plan keeps the hard bounds, and the gap
    is small (both solve the same exact problem; the planner's run is warm-started)."""
    pytest.importorskip("casadi")
    from service.scenario_files import load_scenario

    scenario = common.realtime_scenario(load_scenario("paper-linear"), None, None, None, True)
    row = per_slot.per_slot_gaps(scenario, horizon=12, slots=5, every=2, method="nlp",
                              warm_start="track", reference="nlp", restart_floor=True)
    assert row["samples"] == 2 and row["infeasible_plans"] == 0
    assert row["method"] == "nlp" and row["warm_start"] == "track"
    assert abs(row["objective_gap"]["median"]) < 0.05
    assert row["latency_ms"]["median"] > 0 and row["iterations"]["max"] >= 1
    # the interior point restarted at the slot's own optimum still iterates (it keeps no
    # multipliers and starts its barrier afresh): the floor docs/bench.md measures
    floor = row["restart_floor"]
    assert floor["samples"] == 2 and floor["iterations"]["median"] >= 1, floor


def test_per_slot_main_rejects_bad_flags(capsys):
    assert gates.main(["--horizon", "1"]) == EXIT_BAD_INPUT
    assert "--horizon >= 2" in capsys.readouterr().err
    assert gates.main(["--restart-floor"]) == EXIT_BAD_INPUT
    assert "--restart-floor needs --method nlp" in capsys.readouterr().err


def test_grid_planners_are_the_settings_they_name():
    from service.scenario_files import load_scenario

    sc = load_scenario("paper-linear")
    uni = grid.grid_planner(sc, "uniform").planner
    gra = grid.grid_planner(sc, "graded").planner
    ref = grid.grid_planner(sc, "reference", reference_iter=7).planner
    assert (uni.grid, gra.grid, ref.grid) == ("uniform", "graded", "uniform")
    assert uni.sca_max_iter == gra.sca_max_iter == 1 and uni.time_budget_s == 0.15
    assert uni.shed_levels == 0 and gra.shed_levels > 0
    assert grid.grid_planner(sc, "graded", budget=False).planner.time_budget_s is None
    assert ref.sca_max_iter == 7 and ref.time_budget_s is None and ref.shed_levels == 0
    with pytest.raises(ValueError):
        grid.grid_planner(sc, "coarse")


def test_grid_missions_report_quality_and_table(tmp_path):
    rows = [grid.grid_missions("paper-linear", p, seeds=2, slots=4)
            for p in ("graded", "reference")]
    for row in rows:
        assert len(row["per_seed"]) == 2
        for seed in row["per_seed"]:
            assert 0.0 <= seed["in_band_share"] <= 1.0 and seed["energy_used_J"] > 0
        assert row["objective_J"]["std"] >= 0
    table = grid.grid_table(rows).splitlines()
    assert len(table) == 4 and "| paper-linear | graded | 2 x 4 |" in table[2]
    assert table[2].count("%") == 1 and table[3].split("|")[8].strip() == "-"


def test_grid_latency_reports_both_planners_and_the_ratio():
    row = grid.grid_latency("paper-linear", 3)
    uni, gra = row["planners"]["uniform"], row["planners"]["graded"]
    assert (uni["stages"], gra["stages"]) == (100, 33)
    assert uni["p95_share"] == 1.0
    assert gra["p95_share"] == pytest.approx(gra["wall_ms"]["p95"] / uni["wall_ms"]["p95"])
