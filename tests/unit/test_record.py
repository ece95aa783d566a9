"""The flight record: append-only JSON lines, NaN as null, a torn last line tolerated,
and readable by the planner's summary and plotting code."""

from __future__ import annotations

import math

import numpy as np
import pytest

from service.daemon.record import FlightRecord, read_record, record_to_mission_log
from service.research import plots


def _fly(directory, slots: int = 20):
    rec = FlightRecord(directory)
    rec.write("header", {"config": {"planner": {"slot_s": 0.2}}})
    for k in range(slots):
        t = 1000.0 + 0.2 * k
        rec.write("slot", {"t_s": t, "state": "engaged" if k >= 2 else "planning",
                           "vehicle": {"x_m": 14.0 * 0.2 * k - 10.0, "y_m": 0.0, "z_m": 102.0,
                                       "vx_m_s": 14.0, "vy_m_s": 0.0, "vz_m_s": 0.0,
                                       "battery_j": math.nan if k == 5 else 3.9e5 - k},
                           "track": {"x_m": 14.0 * 0.2 * k, "y_m": 0.0, "z_m": 100.0},
                           "commands": []})
    return rec


def test_lines_are_flushed_as_written_and_nan_is_null(tmp_path) -> None:
    rec = _fly(tmp_path, 5)
    lines = read_record(tmp_path)  # without close(): every line is already on disk
    assert [ln["kind"] for ln in lines] == ["header"] + ["slot"] * 5
    assert lines[6 - 1]["vehicle"]["battery_j"] == pytest.approx(3.9e5 - 4)
    rec.close()
    text = (tmp_path / "record.jsonl").read_text()
    assert "NaN" not in text and "Infinity" not in text


def test_a_torn_last_line_is_skipped(tmp_path) -> None:
    rec = _fly(tmp_path, 4)
    rec.close()
    with open(tmp_path / "record.jsonl", "a") as f:
        f.write('{"kind": "slot", "t_s": 12')  # a crash mid-write
    lines = read_record(tmp_path / "record.jsonl")
    assert len(lines) == 5 and lines[-1]["kind"] == "slot"


def test_record_reads_as_a_mission_log_for_summary_and_plots(tmp_path) -> None:
    rec = _fly(tmp_path, 20)
    rec.close()
    log = record_to_mission_log(read_record(tmp_path), 0.2)
    assert log.position_m.shape == (18, 3) and log.slots == 17  # the engaged slots only
    dist = np.linalg.norm(log.position_m - log.target_m, axis=1)
    assert np.allclose(dist, math.hypot(10.0, 2.0))
    assert np.allclose(log.accel_m_s2, 0.0)
    assert math.isnan(log.battery_j[3])  # slot k = 5: not reported, not guessed
    fig = plots.relative_2d(log, 3.0, 20.0)
    assert fig.axes
    fig = plots.trajectory_3d({"monitor": log})
    assert fig.axes


def test_too_few_slots_is_a_clear_error(tmp_path) -> None:
    rec = _fly(tmp_path, 3)
    rec.close()
    with pytest.raises(ValueError, match="fewer than two"):
        record_to_mission_log(read_record(tmp_path), 0.2)
