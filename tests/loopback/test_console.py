"""The README's commands as a user types them: the installed ``shadowwing`` console
script (not ``python -m``), and ``shadowwing experiments --quick`` with its output files.

Measured 2026-12-15 on 2 shared cores (AMD EPYC, other jobs running):
``shadowwing experiments --quick --out DIR`` took 99.7 s wall, 225 MB peak RSS
(``/usr/bin/time -v``). That run is the slow test below; the default suite runs the
same command path in-process with tiny mission sizes (tests/unit/test_experiments.py TINY: 1 s
missions, the manoeuvre built-ins at L = 8).
"""

from __future__ import annotations

import json
import subprocess
import sys
from importlib import resources
from pathlib import Path

import pytest
from support.sizes import TINY

from service import cli
from service.research import experiments as ex

SCRIPT = Path(sys.executable).with_name("shadowwing")


def _script(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    assert SCRIPT.is_file(), f"the console script is not installed next to {sys.executable}"
    return subprocess.run([str(SCRIPT), *args], capture_output=True, text=True,
                          timeout=timeout)


def _short_toml(tmp_path: Path) -> Path:
    text = resources.files("service.scenarios").joinpath("paper-linear.toml").read_text()
    for old, new in (("duration_s = 30.0", "duration_s = 1.0"), ("horizon = 100", "horizon = 8"),
                     ('name = "paper-linear"', 'name = "console"')):
        assert old in text
        text = text.replace(old, new, 1)
    path = tmp_path / "console.toml"
    path.write_text(text)
    return path


def test_console_script_runs_plan_and_reports_bad_input(tmp_path):
    help_ = _script("--help", timeout=60)
    assert help_.returncode == 0 and "plan" in help_.stdout and "experiments" in help_.stdout
    out = tmp_path / "out"
    proc = _script("plan", "--scenario", str(_short_toml(tmp_path)), "--out", str(out),
                   "--quiet", "--no-plots")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scenario"] == "console" and summary["slots"] == 5
    assert (out / "trajectory.csv").stat().st_size > 0
    assert json.loads((out / "trajectory.meta.json").read_text())["schema_version"] == 1
    for argv in (("plan", "--scenario", "no-such", "--out", str(tmp_path / "x")),
                 ("bench", "--scenario", "no-such", "--horizons", "8", "--slots", "2")):
        bad = _script(*argv, timeout=120)
        assert bad.returncode == 2, bad.stderr
        assert "no-such" in bad.stderr and "Traceback" not in bad.stderr
        assert len(bad.stderr.strip().splitlines()) == 1


def _check_experiment_outputs(out: Path, quick_plan: ex.Sizes) -> None:
    results = json.loads((out / "results.json").read_text())
    assert results["quick"] is True
    assert results["plan"]["duration_s"] == quick_plan.duration_s
    assert set(ex.EXPERIMENTS) <= set(results)
    assert results["claims"] and all(c["verdict"] in ("agree", "disagree", "partly",
                                                      "not tested") for c in results["claims"])
    report = (out / "report.md").read_text()
    assert "| Figure |" in report and "quick" in report
    pngs = sorted(out.glob("*.png"))
    assert len(pngs) >= 14
    for png in pngs:
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 1000


def test_experiments_quick_command_writes_its_files(tmp_path, monkeypatch, capsys):
    """``shadowwing experiments --quick`` through cli.main, with the quick sizes shrunk
    to 1 s missions so that the default suite stays short."""
    monkeypatch.setattr(ex, "QUICK", TINY)
    out = tmp_path / "exp"
    assert cli.main(["experiments", "--quick", "--out", str(out)]) == 0
    _check_experiment_outputs(out, TINY)
    assert "report.md" in capsys.readouterr().out


@pytest.mark.slow
def test_console_script_experiments_quick_end_to_end(tmp_path):
    out = tmp_path / "exp"
    proc = _script("experiments", "--quick", "--out", str(out), timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    _check_experiment_outputs(out, ex.QUICK)
