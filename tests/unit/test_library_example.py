"""The planner as a library: ``from planner import ...`` and examples/library_example.py,
the code the README shows, run as it stands."""

from __future__ import annotations

import importlib
import runpy
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import planner
from planner.grid import graded_stage_slots
from planner.types import PlanStatus

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "library_example.py"
EXTRAS = ("matplotlib", "tqdm", "aiohttp")  # what a flight computer's install goes without
POOLS = ("multiprocessing.pool", "concurrent.futures.process")  # the experiments' runner


@pytest.mark.parametrize(("statement", "absent"), [
    ("import planner", EXTRAS + POOLS),
    ("from planner import MpcPlanner, PlannerSettings, make_predictor", EXTRAS + POOLS),
    ("import service.daemon.app", EXTRAS),  # its planner worker is a process of its own
])
def test_the_planner_and_the_daemon_import_no_optional_extra(statement, absent):
    check = (f"{statement}\nimport sys\n"
             f"print(','.join(m for m in {absent!r} if m in sys.modules))")
    proc = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "", f"{statement} imported {proc.stdout.strip()}"


def test_every_public_name_is_its_home_modules_object():
    assert "MpcPlanner" in planner.__all__ and "FilterTuning" in planner.__all__
    for name in planner.__all__:
        home = importlib.import_module(planner._MODULE_OF[name])
        assert getattr(planner, name) is getattr(home, name), name
    assert set(planner.__all__) <= set(dir(planner))
    with pytest.raises(AttributeError, match="no_such_name"):
        planner.no_such_name  # noqa: B018 - the attribute look-up is the test


def test_the_library_example_plans_a_slot_inside_the_band(capsys):
    scope = runpy.run_path(str(EXAMPLE), run_name="__main__")
    result, state, forecast = scope["result"], scope["state"], scope["forecast"]
    settings = scope["settings"]
    printed = capsys.readouterr().out.strip()
    assert printed == f"{result.status.value} {result.plan.position_m[1].round(2)}"
    # a cold start runs to convergence (no time budget before the first plan)
    assert result.status is PlanStatus.CONVERGED
    assert result.plan.horizon == settings.horizon
    np.testing.assert_allclose(result.plan.position_m[0], state.position_m)
    # the first slot flies about 10 m/s x 0.2 s east, and the plan keeps the band
    step_m = result.plan.position_m[1] - state.position_m
    assert 1.0 < step_m[0] < 3.0 and abs(step_m[1]) < 0.5
    dist_m = np.linalg.norm(result.plan.position_m[1:] - forecast.position_m, axis=1)
    assert result.slack_dist_m == pytest.approx(0.0, abs=1e-6)
    # the graded grid holds the band's upper edge at its stage points; between them the
    # exact scoring charges any excursion as slack (docs/planner.md)
    ends = np.cumsum(graded_stage_slots(settings.horizon, settings.grid_fine_slots,
                                        settings.grid_coarse_slots)) - 1
    assert settings.d_min_m - 1e-3 <= dist_m.min()
    assert dist_m[ends].max() <= settings.d_max_m + 1e-3
    assert dist_m.max() <= settings.d_max_m + 0.1
    assert np.all(result.plan.position_m[:, 2] >= settings.z_min_m - 1e-3)


def test_the_readme_shows_the_example_as_it_runs():
    readme = (EXAMPLE.parents[1] / "README.md").read_text(encoding="utf-8")
    code = EXAMPLE.read_text(encoding="utf-8")
    body = code[code.index("import numpy"):].strip()
    assert f"```python\n{body}\n```" in readme
