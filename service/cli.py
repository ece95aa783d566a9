"""The ``shadowwing`` command line. Each subcommand's work lives in its own module;
this file only declares arguments and dispatches (imports are lazy so that
``shadowwing --help`` stays fast)."""

from __future__ import annotations

import argparse
import math
import sys

from wire.modes import FLAVORS


def _mu(text: str) -> tuple[float, float]:
    try:
        a, b = (float(p) for p in text.split(","))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"--mu expects A,B (two numbers), got {text!r}") from exc
    if not (math.isfinite(a) and math.isfinite(b) and a >= 0 and b >= 0):
        raise argparse.ArgumentTypeError(f"--mu weights must be finite and >= 0, got {text!r}")
    return a, b


def _horizons(text: str) -> list[int]:
    try:
        values = [int(p) for p in text.split(",") if p]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"--horizons expects integers, got {text!r}") from exc
    if not values or min(values) < 2:
        raise argparse.ArgumentTypeError("--horizons needs integers >= 2")
    return values


def _param(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    try:
        number = float(value)
    except ValueError:
        number = math.nan
    if not sep or not name or not math.isfinite(number):
        raise argparse.ArgumentTypeError(f"--param expects NAME=NUMBER, got {text!r}")
    return name.strip(), number


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from exc
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return value


# The simulator's speed-up range (sim_bridge.runner.SimOptions checks the same bound).
MAX_SPEEDUP = 100.0


def _speedup(text: str) -> float:
    value = _positive(text)
    if value > MAX_SPEEDUP:
        raise argparse.ArgumentTypeError(f"expected a number in (0, {MAX_SPEEDUP:g}], "
                                         f"got {text!r}")
    return value


def _int_at_least(low: int):
    """An argparse type: an integer >= ``low`` (named in the message)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from exc
        if value < low:
            raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {text!r}")
        return value
    parse.__name__ = f"integer >= {low}"
    return parse


_seed = _int_at_least(0)  # numpy's default_rng takes seeds >= 0


def _home(text: str):
    """``LAT,LON,ALT_AMSL`` as a wire.geodesy.Home (finite, in range)."""
    from wire.geodesy import GeodesyError, Home

    try:
        return Home.parse(text)
    except GeodesyError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (``PROG: error: argument --flag: why``), exit 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _fault_schedule(args: argparse.Namespace):
    """The sim's fault schedule from --fault-file and --fault (None without faults)."""
    from sim_bridge.faults import FaultError, FaultSchedule, parse_fault, schedule_from_mapping

    if not (args.fault or args.fault_file):
        return None
    base = FaultSchedule()
    if args.fault_file:
        import json
        import tomllib

        try:
            text = open(args.fault_file, encoding="utf-8").read()
            data = json.loads(text) if args.fault_file.endswith(".json") else \
                tomllib.loads(text)
        except (OSError, ValueError) as exc:
            raise FaultError(f"--fault-file {args.fault_file}: {exc}") from None
        base = schedule_from_mapping(data, f"--fault-file {args.fault_file}")
    extra = tuple(parse_fault(spec) for spec in (args.fault or []))
    return FaultSchedule(base.faults + extra, anchor=args.fault_anchor or base.anchor,
                         seed=base.seed if args.fault_seed is None else args.fault_seed)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="shadowwing", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    plan = sub.add_parser("plan", help="run the planner-only closed-loop mission (no I/O)")
    plan.add_argument("--scenario", default="paper-linear", help="built-in NAME or a TOML FILE")
    plan.add_argument("--scheme", choices=("proposed", "no-disguise", "offline"),
                      default="proposed")
    plan.add_argument("--mu", type=_mu, default=None, help="disguise weights mu1,mu2")
    plan.add_argument("--horizon", type=_int_at_least(2), default=None,
                      help="planning horizon L (slots)")
    plan.add_argument("--airframe", choices=("fixed-wing", "rotary-wing"), default="fixed-wing")
    plan.add_argument("--seed", type=_seed, default=None)
    plan.add_argument("--out", required=True, help="output directory")
    plan.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    plan.add_argument("--quiet", action="store_true", help="no progress bar")

    exp = sub.add_parser("experiments", help="reproduce the paper's Section V experiments")
    exp.add_argument("--out", required=True)
    exp.add_argument("--quick", action="store_true",
                     help="short missions and horizons (minutes instead of an hour)")

    bench = sub.add_parser("bench", help="benchmark per-slot planning latency")
    bench.add_argument("--horizons", type=_horizons, default=[50, 100, 150, 200, 400])
    bench.add_argument("--slots", type=int, default=None,
                       help="slots per horizon (default: a full paper-linear mission)")
    bench.add_argument("--scenario", default="paper-linear")
    bench.add_argument("--json", default=None, help="write the results to FILE")
    bench.add_argument("--no-reference", action="store_true",
                       help="skip the fully converged reference run (no quality gap)")
    bench.add_argument("--max-iter", type=int, default=None,
                       help="SCA iterations per slot (default: PlannerSettings.sca_max_iter)")
    bench.add_argument("--sca-tol", type=float, default=None,
                       help="SCA relative tolerance (default: PlannerSettings.sca_tol)")
    bench.add_argument("--time-budget", type=float, default=None,
                       help="per-slot SCA budget, s (default: PlannerSettings.time_budget_s)")
    bench.add_argument("--no-budget", action="store_true", help="run without a time budget")
    bench.add_argument("--per-slot", type=int, default=None, metavar="EVERY",
                       help="also compare, every EVERY slots, the real-time plan with the "
                            "plan converged from the same state (the gate per slot)")
    bench.add_argument("--soak", type=int, default=None, metavar="SLOTS",
                       help="also fly a SLOTS-long mission and sample RSS (3000 = 10 min)")
    bench.add_argument("--soak-horizon", type=int, default=100)
    bench.add_argument("--quiet", action="store_true", help="no per-horizon progress lines")

    sim = sub.add_parser("sim", help="run the simulated autopilot (MAVLink) and target (Zenoh)")
    sim.add_argument("--flavor", choices=FLAVORS, default="ardupilot")
    sim.add_argument("--mavlink", action="append", required=True,
                     help="pymavlink connection string; repeat for several endpoints")
    sim.add_argument("--scenario", default="paper-linear")
    sim.add_argument("--zenoh-config", default=None, help="Zenoh JSON5 config file")
    sim.add_argument("--zenoh-listen", default=None,
                     help="explicit Zenoh listen endpoint, e.g. tcp/127.0.0.1:7447")
    sim.add_argument("--zenoh-connect", default=None, help="explicit Zenoh connect endpoint")
    sim.add_argument("--speedup", type=_speedup, default=1.0)
    sim.add_argument("--airborne", action="store_true", help="start flying at the scenario start")
    sim.add_argument("--airframe", choices=("small-uav", "paper"), default="small-uav",
                     help="simulated airframe preset (sim_bridge/airframes.py)")
    sim.add_argument("--home", type=_home, default=None,
                     help="home LAT,LON,ALT_AMSL (degrees, metres; default: "
                          "wire.geodesy.DEFAULT_HOME, ArduPilot SITL's CMAC field)")
    sim.add_argument("--signing-key", default=None, help="file holding the MAVLink 2 signing key")
    sim.add_argument("--seed", type=_seed, default=None)
    sim.add_argument("--param", type=_param, action="append", default=None, metavar="NAME=VALUE",
                     help="autopilot parameter override; repeat for several")
    sim.add_argument("--start-mode", default=None,
                     help="with --airborne: start in this mode instead of LOITER")
    sim.add_argument("--truth-log", default=None, metavar="FILE",
                     help="write the true plant and target state (CSV, 10 Hz)")
    sim.add_argument("--fault", action="append", default=None, metavar="KIND@AT[+FOR][:k=v]",
                     help="inject a fault (sim_bridge/faults.py, docs/reliability.md); "
                          "repeatable")
    sim.add_argument("--fault-file", default=None, metavar="FILE",
                     help="a fault schedule (TOML or JSON: anchor, seed, [[fault]] tables)")
    sim.add_argument("--fault-anchor", choices=("start", "command-mode"), default=None,
                     help="fault times count from the sim start (default) or from the "
                          "autopilot's first GUIDED / OFFBOARD")
    sim.add_argument("--fault-seed", type=_seed, default=None, help="seed of the fault draws")
    sim.add_argument("--fault-log", default=None, metavar="FILE",
                     help="write the faults injected (events, counts) as JSON at stop")

    run = sub.add_parser("run", help="the flight daemon (Zenoh tracks in, MAVLink setpoints out)")
    run.add_argument("--config", required=True, help="daemon TOML config (see docs/deploy.md)")
    run.add_argument("--record", default=None, metavar="DIR",
                     help="append the flight record to DIR (overrides [record] dir)")
    run.add_argument("--log-json", action="store_true", help="log JSON lines")

    check = sub.add_parser("check-config", help="validate a daemon config; exit 2 on error")
    check.add_argument("file", nargs="?", help="the daemon TOML config")
    check.add_argument("--explain", action="store_true",
                       help="print every config key (type, default, allowed values, meaning) "
                            "as docs/deploy.md lists them, then check FILE if given")

    demo = sub.add_parser("demo", help="the built-in simulator flown end to end through the "
                                       "daemon over loopback MAVLink and Zenoh")
    demo.add_argument("--flavor", choices=FLAVORS, default="ardupilot")
    demo.add_argument("--scenario", default="demo", help="built-in NAME or a TOML FILE")
    demo.add_argument("--duration", type=_positive, default=60.0,
                      help="seconds of engaged flight")
    demo.add_argument("--zenoh-config", default=None,
                      help="Zenoh JSON5 config of the demo's own endpoint (a dashboard joins)")
    demo.add_argument("--speedup", type=_speedup, default=1.0,
                      help="sim speed-up (the daemon runs on real time: keep 1 for in-band "
                           "figures that mean anything)")
    demo.add_argument("--strategy", default=None,
                      help="adapter strategy (ardupilot: attitude|heading|far-carrot|carrot; "
                           "px4: position|attitude)")
    demo.add_argument("--set", action="append", default=None, metavar="SECTION.KEY=VALUE",
                      help="set a daemon config key for this flight (repeatable)")
    demo.add_argument("--fault", action="append", default=None, metavar="KIND@AT[+FOR][:k=v]",
                      help="inject a fault in the simulator, AT s after the daemon engaged "
                           "(docs/reliability.md); repeatable")
    demo.add_argument("--fault-file", default=None, metavar="FILE",
                      help="a fault schedule for the simulator (TOML or JSON: anchor, seed, "
                           "[[fault]] tables)")
    demo.add_argument("--airframe", choices=("small-uav", "paper"), default=None,
                      help="simulator airframe preset (default: paper, Table I)")
    demo.add_argument("--load", type=_int_at_least(0), default=0, metavar="N",
                      help="N busy processes competing for the CPU during the flight (the "
                           "video pipeline's stand-in); the deadline figures are printed")
    demo.add_argument("--sched", choices=("default", "unit"), default="default",
                      help="unit: run the daemon with systemd/shadowwing.service's Nice= "
                           "(and CPUSchedulingPolicy=, if set); needs root or CAP_SYS_NICE")
    demo.add_argument("--out", default="out/demo", help="output directory")
    demo.add_argument("--no-plots", action="store_true")
    demo.add_argument("--quiet", action="store_true", help="no progress display")
    demo.add_argument("--dashboard", nargs="?", const="127.0.0.1:8080", default=None,
                      metavar="HOST:PORT", help="also start `shadowwing dashboard` on the "
                      "flight (default 127.0.0.1:8080) and print its URL")
    dash = sub.add_parser("dashboard", help="live page of the flights on the Zenoh bus "
                                            "(see docs/dashboard.md)")
    dash.add_argument("--zenoh-config", default=None, metavar="FILE",
                      help="Zenoh JSON5 config (default: a peer, scouting off, connecting to "
                           "tcp/127.0.0.1:7447)")
    dash.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                      help="Zenoh endpoint to connect to (overrides the file's); repeatable")
    dash.add_argument("--listen", default="127.0.0.1:8080", metavar="HOST:PORT",
                      help="HTTP address of the page (port 0: any free port)")
    dash.add_argument("--vehicle", default=None, metavar="ID",
                      help="vehicle preselected on the page (default: all)")
    dash.add_argument("--stale-after", type=_positive, default=2.0, metavar="S",
                      help="seconds without a status before a vehicle shows as stale")

    export = sub.add_parser("export", help="a flight record as a Rerun (.rrd) or MCAP file "
                                           "(pip install 'shadowwing[viz]')")
    export.add_argument("record", help="flight record: record.jsonl or its directory")
    export.add_argument("--format", choices=("rerun", "mcap"), required=True)
    export.add_argument("--out", default=None, metavar="FILE",
                        help="output file (default: beside the record, .rrd or .mcap)")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command in ("plan", "experiments"):
        from service import outputs

        return outputs.run_plan(args) if args.command == "plan" else outputs.run_experiments(args)
    if args.command == "bench":
        from service.bench import command as bench

        return bench.run(args)
    if args.command == "sim":
        from service.scenario_files import ScenarioError, load_scenario
        from sim_bridge import runner

        try:
            scenario = load_scenario(args.scenario)
        except ScenarioError as exc:
            print(f"shadowwing sim: {exc}", file=sys.stderr)
            return 2
        try:
            args.fault_schedule = _fault_schedule(args)
        except ValueError as exc:
            print(f"shadowwing sim: {exc}", file=sys.stderr)
            return 2
        return runner.main(args, scenario)
    if args.command == "check-config":
        from service.daemon.config import check_config_main, explain

        if args.explain:
            print(explain(), end="")
        elif args.file is None:
            print("shadowwing check-config: error: give a config FILE, or --explain (see "
                  "shadowwing check-config --help)", file=sys.stderr)
            return 2
        return 0 if args.file is None else check_config_main(args.file)
    if args.command == "run":
        from service.daemon.config import ConfigError, check_paths, load_config

        try:
            cfg = load_config(args.config)
            check_paths(cfg, args.config)
        except ConfigError as exc:
            print(str(exc), file=sys.stderr)
            return 2
        from service.daemon import app

        return app.main(cfg, record_dir=args.record, log_json=args.log_json)
    if args.command == "dashboard":
        from service.extras import MissingExtra

        try:
            from service.dashboard import gateway
        except MissingExtra as exc:
            print(f"shadowwing dashboard: {exc}", file=sys.stderr)
            return 2
        return gateway.main(args)
    if args.command == "export":
        from service import export

        return export.main(args)
    if args.command == "demo":
        from service.demo import command as demo

        return demo.main(args)
    raise AssertionError(args.command)


if __name__ == "__main__":
    sys.exit(main())
