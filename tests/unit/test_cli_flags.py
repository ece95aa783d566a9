"""Numeric command-line flags: a non-finite or out-of-range value is exit 2 with one line
on stderr naming the flag (argparse type functions in service/cli.py), and the values at
the edge of each range are accepted."""

from __future__ import annotations

import subprocess
import sys

import pytest

from service import cli
from wire.geodesy import Home

SIM = ["sim", "--mavlink", "udpout:127.0.0.1:9"]
DEMO = ["demo"]
PLAN = ["plan", "--out", "unused"]

BAD = [
    (PLAN + ["--mu", "nan,0.1"], "--mu"),
    (PLAN + ["--mu", "0.1,inf"], "--mu"),
    (PLAN + ["--mu", "-1,0"], "--mu"),
    (PLAN + ["--horizon", "1"], "--horizon"),
    (PLAN + ["--seed", "-3"], "--seed"),
    (PLAN + ["--seed", "1.5"], "--seed"),
    (SIM + ["--speedup", "nan"], "--speedup"),
    (SIM + ["--speedup", "inf"], "--speedup"),
    (SIM + ["--speedup", "0"], "--speedup"),
    (SIM + ["--speedup", "100.5"], "--speedup"),
    (SIM + ["--home", "nan,149,584"], "--home"),
    (SIM + ["--home", "-35,181,584"], "--home"),
    (SIM + ["--home", "-35,149"], "--home"),
    (SIM + ["--home", "-35,149,inf"], "--home"),
    (SIM + ["--seed", "-1"], "--seed"),
    (SIM + ["--fault-seed", "x"], "--fault-seed"),
    (SIM + ["--param", "TRIM_ARSPD_CM=nan"], "--param"),
    (DEMO + ["--duration", "nan"], "--duration"),
    (DEMO + ["--duration", "-5"], "--duration"),
    (DEMO + ["--duration", "inf"], "--duration"),
    (DEMO + ["--speedup", "nan"], "--speedup"),
    (DEMO + ["--speedup", "1000"], "--speedup"),
    (["dashboard", "--stale-after", "nan"], "--stale-after"),
]


@pytest.mark.parametrize(("argv", "flag"), BAD, ids=[" ".join(a[1:]) for a, _ in BAD])
def test_bad_number_exits_2_naming_the_flag(capsys, argv, flag):
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err
    assert f"argument {flag}" in err and err.startswith(f"shadowwing {argv[0]}: error:")


def test_edge_values_are_accepted():
    parser = cli.build_parser()
    args = parser.parse_args(SIM + ["--speedup", "100", "--seed", "0", "--fault-seed", "0",
                                    "--home", "47.397742,8.545594,488"])
    assert args.speedup == 100.0 and args.seed == 0 and args.fault_seed == 0
    assert args.home == Home(47.397742, 8.545594, 488.0)
    args = parser.parse_args(DEMO + ["--duration", "0.5", "--speedup", "0.25"])
    assert (args.duration, args.speedup) == (0.5, 0.25)
    args = parser.parse_args(PLAN + ["--mu", "0,0", "--horizon", "2"])
    assert args.mu == (0.0, 0.0) and args.horizon == 2


def test_sim_default_home_is_left_to_the_runner():
    args = cli.build_parser().parse_args(SIM)
    assert args.home is None  # sim_bridge.runner uses wire.geodesy.DEFAULT_HOME


@pytest.mark.parametrize("argv", [SIM + ["--speedup", "nan"], DEMO + ["--duration", "inf"]])
def test_bad_flag_as_typed_by_a_user(argv):
    proc = subprocess.run([sys.executable, "-m", "service.cli", *argv], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and ("--speedup" in lines[0] or "--duration" in lines[0])
    assert proc.stdout == ""


def test_one_default_home_for_the_sim_and_its_target():
    from planner.scenarios import Scenario
    from sim_bridge import runner
    from wire.geodesy import DEFAULT_HOME

    options = runner.options_from_args(cli.build_parser().parse_args(SIM), Scenario())
    assert options.home == DEFAULT_HOME and runner.SimOptions().home == DEFAULT_HOME
    # a (lat, lon, alt) tuple is still taken, a bad one is a SimError naming --home
    assert runner.SimOptions(home=(47.4, 8.5, 488.0)).home == Home(47.4, 8.5, 488.0)
    with pytest.raises(runner.SimError, match="--home"):
        runner.SimOptions(home=(47.4, 8.5, float("nan")))


def test_target_publisher_cli_rejects_a_bad_home(capsys):
    from sim_bridge import target

    with pytest.raises(SystemExit) as exc:
        target.main(["--home", "47.4,8.5"])
    assert exc.value.code == 2 and "--home" in capsys.readouterr().err


def test_flavor_is_parsed_once_into_the_enum() -> None:
    from sim_bridge.runner import SimError, SimOptions
    from wire.modes import Flavor

    assert SimOptions(flavor="px4").flavor is Flavor.PX4
    assert Flavor.PX4 == "px4"  # a StrEnum: the code's string comparisons keep working
    with pytest.raises(SimError, match="--flavor must be one of ardupilot, px4"):
        SimOptions(flavor="inav")
