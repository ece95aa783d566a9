"""The simulator's altitude and airspeed channels against a real ArduPlane SITL: six
recorded flights (tests/data/arduplane-sitl/) replayed through sim_bridge.replay, every
metric within 30 % of the real one or a documented exception (replay.EXCEPTIONS)."""

from __future__ import annotations

from pathlib import Path

import pytest

from sim_bridge import replay

DATA = Path(__file__).resolve().parents[1] / "data" / "arduplane-sitl"
TRACES = sorted(DATA.glob("sitl-*.csv"))


@pytest.fixture(scope="module")
def comparison():
    return replay.compare(TRACES)


def test_all_six_traces_replay(comparison):
    assert len(TRACES) == 6 and len(comparison[1]) == 6


@pytest.mark.parametrize("key", [k for k in replay.METRIC_LABELS if k not in replay.EXCEPTIONS])
def test_metric_within_30_percent_of_the_real_sitl(comparison, key):
    s = comparison[0][key]
    assert s["within"], (f"{key}: real {s['real']:.3f}, sim {s['sim']:.3f}, "
                         f"ratio {s['ratio']:.2f} (outside 1 +- {replay.TOLERANCE})")


@pytest.mark.parametrize("key", sorted(replay.EXCEPTIONS))
def test_exceptions_are_what_the_missing_oscillation_explains(comparison, key):
    """The unmodelled 0.85 Hz pitch oscillation only adds vertical-speed variance: the
    simulator's figure is below the real one, and not absurdly so."""
    s = comparison[0][key]
    assert 0.3 * s["real"] < s["sim"] < s["real"], (key, s)


def test_ground_speed_excess_is_the_sitl_pitot_in_every_flight(comparison):
    """EAS2TAS applied twice at 684 m AMSL: 6.8 % (ISA), with no wind."""
    for name, v in comparison[1].items():
        real, sim = v["real"]["groundspeed_excess_pct"], v["sim"]["groundspeed_excess_pct"]
        assert abs(sim - real) < 1.0, (name, real, sim)


def test_markdown_table_is_computed(comparison):
    summary, per = comparison
    text = replay.markdown(summary, per)
    for key, label in replay.METRIC_LABELS.items():
        row = next(line for line in text.splitlines() if line.startswith(f"| {label} |"))
        assert row.rstrip(" |").split("| ")[-1].startswith(
            "yes" if summary[key]["within"] else "no")


def test_bad_trace_is_a_one_line_error(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,x_m\n0.0,1.0\n")
    with pytest.raises(replay.TraceError, match="missing columns"):
        replay.load_trace(bad)
    assert replay.main([str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err
    assert replay.main([str(tmp_path / "absent.csv")]) == 2


def test_docs_show_the_tools_current_table(comparison):
    """docs/simulator.md carries the generated table, not a typed-in one."""
    summary, per = comparison
    doc = (Path(__file__).resolve().parents[2] / "docs" / "simulator.md").read_text()
    begin, end = "<!-- replay-table:begin -->\n", "\n<!-- replay-table:end -->"
    shown = doc[doc.index(begin) + len(begin): doc.index(end)]
    assert shown == replay.markdown(summary, per), (
        "regenerate: python -m sim_bridge.replay tests/data/arduplane-sitl/sitl-*.csv "
        "--markdown, between the replay-table markers of docs/simulator.md")
