"""``shadowwing sim``: the plant, the autopilot, the MAVLink endpoint(s) and the target
publisher on one worker thread, against a monotonic clock scaled by ``--speedup``
(in-process use: docs/simulator.md, *Running it*)."""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass, field, replace

from planner.scenarios import Scenario
from planner.targets import TargetTrajectory
from sim_bridge.airframes import AIRFRAMES, DEFAULT_AIRFRAME, airframe
from sim_bridge.autopilot import Autopilot
from sim_bridge.faults import FaultInjector, FaultSchedule
from sim_bridge.plant import FixedWingPlant, PlantSettings, PlantState
from wire.geodesy import DEFAULT_HOME, GeodesyError, Home
from wire.modes import Flavor

log = logging.getLogger(__name__)
TRUTH_PERIOD_S = 0.1
TRUTH_HEADER = ("t_s,unix_s,x_m,y_m,z_m,air_vx_m_s,air_vy_m_s,air_vz_m_s,vx_m_s,vy_m_s,vz_m_s,"
                "roll_rad,battery_j,power_w,harvest_w,target_x_m,target_y_m,target_z_m,mode")


class SimError(RuntimeError):
    """The simulator could not be configured or started."""


@dataclass(frozen=True)
class SimOptions:
    flavor: Flavor = Flavor.ARDUPILOT
    mavlink: tuple[str, ...] | list[str] = ("udpout:127.0.0.1:14550",)
    scenario: Scenario = field(default_factory=Scenario)  # loaded by the caller (the CLI)
    home: Home = DEFAULT_HOME  # a (lat_deg, lon_deg, alt_m) sequence is taken too
    speedup: float = 1.0
    airborne: bool = False
    signing_key_file: str | None = None
    zenoh_config: str | None = None
    zenoh_listen: str | None = None
    zenoh_connect: str | None = None
    target: bool = True  # start the Zenoh target publisher if sim_bridge.target exists
    seed: int | None = None
    params: dict[str, float] = field(default_factory=dict)  # autopilot parameter overrides
    start_mode: str | None = None  # airborne start: this mode instead of LOITER
    truth_log: str | None = None  # CSV of the true plant and target state at 10 Hz
    airframe: str = DEFAULT_AIRFRAME  # sim_bridge.airframes preset: small-uav | paper
    faults: FaultSchedule | None = None  # sim_bridge.faults: injected faults
    fault_log: str | None = None  # JSON of the faults injected (events and counts) at stop
    physics_step_s: float = 0.05  # autopilot/guidance period in sim time
    loop_period_s: float = 0.01  # worker loop period in wall time

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "home", Home.of(self.home))
        except GeodesyError as exc:
            raise SimError(f"--home: {exc}") from None
        try:
            object.__setattr__(self, "flavor", Flavor.parse(self.flavor, "--flavor"))
        except ValueError as exc:
            raise SimError(str(exc)) from None
        if not (math.isfinite(self.speedup) and 0 < self.speedup <= 100):
            raise SimError(f"--speedup must be in (0, 100], got {self.speedup!r}")
        if not self.mavlink:
            raise SimError("at least one --mavlink endpoint is needed")
        if self.airframe not in AIRFRAMES:
            raise SimError(f"--airframe must be one of {', '.join(sorted(AIRFRAMES))}, "
                           f"got {self.airframe!r}")


class SimHandle:
    """A running (or runnable) simulator. Thread-safe read accessors; ``stop()`` is
    idempotent."""

    def __init__(self, options: SimOptions) -> None:
        from sim_bridge.mavlink_endpoint import MavlinkEndpoint, load_signing_key

        self.options = options
        self.scenario = options.scenario
        sc = self.scenario
        seed = sc.seed if options.seed is None else options.seed
        # The simulated aircraft is the airframe preset with its own battery; the
        # scenario's airframe and 4000 J battery stay the planner's.
        settings = PlantSettings(airframe=airframe(options.airframe), solar=sc.vehicle.solar,
                                 power_mode=sc.planner.power_mode, seed=seed,
                                 home_alt_m=options.home.alt_m,
                                 # the ArduPlane flavour stands in for ArduPilot's SITL,
                                 # airspeed sensor model included (sim_bridge/plant.py)
                                 pitot_model="sitl" if options.flavor == "ardupilot"
                                 else "eas")
        if options.airborne:
            st = sc.start
            self.plant = FixedWingPlant(settings, (st.x_m, st.y_m, st.z_m),
                                        (st.vx_m_s, st.vy_m_s, st.vz_m_s), on_ground=False)
        else:
            heading = sc.target.heading_deg
            self.plant = FixedWingPlant(settings, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                                        on_ground=True, heading_deg=heading)
        self.autopilot = Autopilot(options.flavor, settings.airframe, settings.battery,
                                   dict(options.params))
        self.autopilot.home_alt_amsl_m = options.home.alt_m
        if self.autopilot.battery.capacity_j != settings.battery.capacity_j:
            self.plant.set_battery_capacity_j(self.autopilot.battery.capacity_j)
        self.autopilot.battery_capacity_request_j = None
        if options.airborne:
            self.autopilot.armed = True
            loiter = "LOITER" if options.flavor == "ardupilot" else "AUTO.LOITER"
            mode = options.start_mode or loiter
            if mode not in self.autopilot.modes:
                raise SimError(f"--start-mode {mode!r} is not a {options.flavor} mode; "
                               f"allowed: {', '.join(self.autopilot.modes)}")
            self.autopilot.custom_mode = self.autopilot.modes[mode]
        key = load_signing_key(options.signing_key_file) if options.signing_key_file else None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._wall0 = time.monotonic()
        self._t_s = 0.0
        self.faults = FaultInjector(options.faults) if options.faults else None
        self._fault_events_logged = 0
        self.endpoint = MavlinkEndpoint(list(options.mavlink), self.autopilot, options.home,
                                        key, faults=self.faults)
        self.target_publisher = None
        self.trajectory = TargetTrajectory(sc.target, sc.duration_s)
        self._truth = None
        self._truth_next_s = 0.0
        if options.truth_log:
            self._truth = open(options.truth_log, "w", encoding="utf-8")  # noqa: SIM115
            self._truth.write(TRUTH_HEADER + "\n")
        if options.target:
            try:
                self._start_target(sc, seed)
            except Exception as exc:
                self.endpoint.close()
                raise SimError(f"cannot start the target publisher: {exc}") from exc

    # -- target ---------------------------------------------------------------------
    def _start_target(self, sc: Scenario, seed: int) -> None:
        try:
            from sim_bridge.target import TargetPublisher
        except ImportError as exc:
            log.error("sim_bridge.target is not available (%s): running WITHOUT the Zenoh "
                      "target publisher", exc)
            return
        o = self.options
        trajectory = self.trajectory
        self.target_publisher = TargetPublisher(
            trajectory, o.home, o.zenoh_config, o.zenoh_listen, o.zenoh_connect,
            target_id="target-1", seed=seed, clock=self.sim_clock,
            faults=self.faults)

    # -- clock and accessors ----------------------------------------------------------
    def sim_clock(self) -> float:
        """Sim time now, s: the monotonic clock scaled by the speedup."""
        return (time.monotonic() - self._wall0) * self.options.speedup

    @property
    def sim_time_s(self) -> float:
        with self._lock:
            return self._t_s

    @property
    def state(self) -> PlantState:
        with self._lock:
            return self.plant.state

    @property
    def mode_name(self) -> str:
        with self._lock:
            return self.autopilot.mode_name

    @property
    def armed(self) -> bool:
        with self._lock:
            return self.autopilot.armed

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # -- lifecycle ------------------------------------------------------------------
    def start(self) -> SimHandle:
        if self._thread is not None:
            return self
        self._wall0 = time.monotonic()
        if self.target_publisher is not None:
            try:
                self.target_publisher.start()
            except Exception as exc:
                self.target_publisher = None
                self.stop()
                raise SimError(f"cannot start the target publisher: {exc}") from exc
        self._thread = threading.Thread(target=self._run, name="shadowwing-sim", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
        if self.target_publisher is not None:
            try:
                self.target_publisher.stop()
            except Exception:  # noqa: BLE001 - shut the rest down anyway
                log.exception("stopping the target publisher failed")
            self.target_publisher = None
        self.endpoint.close()
        self._write_fault_log()
        if self._truth is not None:
            with self._lock:
                self._truth.close()
                self._truth = None

    def __enter__(self) -> SimHandle:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def _run(self) -> None:
        step = self.options.physics_step_s
        while not self._stop.is_set():
            try:
                self._iterate(step)
            except Exception:  # noqa: BLE001 - log and keep flying
                log.exception("sim iteration failed")
            self._stop.wait(self.options.loop_period_s)

    def _iterate(self, step: float) -> None:
        with self._lock:
            self.endpoint.poll(self._t_s)
            request = self.autopilot.battery_capacity_request_j
            if request is not None:
                self.plant.set_battery_capacity_j(request)
                self.autopilot.battery_capacity_request_j = None
            target = self.sim_clock()
            if target - self._t_s > 2.0:  # overloaded: drop the backlog, stay live
                log.warning("sim fell %.1f s behind; skipping ahead", target - self._t_s)
                self._t_s = target - step
            while self._t_s < target - 1e-9:
                dt = min(step, target - self._t_s)
                command = self.autopilot.tick(self._t_s, self.plant.state)
                self.plant.step(command, dt)
                self._t_s += dt
            state = self.plant.state
            if self.faults is not None:
                state = self._apply_faults(state)
            self.endpoint.send_due(self._t_s, state)
            if self._truth is not None and self._t_s >= self._truth_next_s:
                self._log_truth()

    def _apply_faults(self, state: PlantState) -> PlantState:
        """The sim loop's faults: instant ones (pilot mode change, battery sag) act on
        the autopilot and the plant; a GPS glitch offsets the reported position only."""
        f = self.faults
        f.observe_mode(self._t_s, self.autopilot.mode_name)
        for fault in f.due_instant(self._t_s):
            if fault.kind == "mode-change":
                mode = fault.params["mode"]
                if mode in self.autopilot.modes:
                    self.autopilot.set_mode(self._t_s, self.autopilot.modes[mode])
                else:
                    log.error("fault mode-change: %r is not a %s mode", mode,
                              self.autopilot.flavor)
            elif fault.kind == "battery-sag":
                self.plant.set_battery_j(fault.params["remaining"]
                                         * self.autopilot.battery.capacity_j)
            log.warning("fault injected: %s", fault.spec())
        if len(f.events) != self._fault_events_logged:  # keep the log current (rare)
            self._fault_events_logged = len(f.events)
            self._write_fault_log()
        de, dn, du = f.gps_offset_m(self._t_s)
        if de or dn or du:
            state = replace(state, gps_east_m=state.gps_east_m + de,
                            gps_north_m=state.gps_north_m + dn, gps_up_m=state.gps_up_m + du)
        return state

    def _write_fault_log(self) -> None:
        if self.faults is None or not self.options.fault_log:
            return
        doc = {"schedule": [f.spec() for f in self.faults.schedule.faults],
               "anchor": self.faults.schedule.anchor, "seed": self.faults.schedule.seed,
               "anchor_s": self.faults.anchor_s, "counts": self.faults.counts(),
               "events": self.faults.events}
        # written beside and renamed over: a reader (a test, an operator's tail) never sees
        # a half-written file (a test read an empty one while the sim rewrote it)
        path = str(self.options.fault_log)
        tmp = f"{path}.tmp"
        try:
            with open(tmp, "w", encoding="utf-8") as fh:
                json.dump(doc, fh, indent=1)
            os.replace(tmp, path)
        except OSError as exc:
            log.error("cannot write the fault log %s: %s", self.options.fault_log, exc)

    def _log_truth(self) -> None:
        """One CSV row of the true state: the plant (not its GPS) and the true target."""
        s = self.plant.state
        t = self._t_s
        self._truth_next_s = t + TRUTH_PERIOD_S
        epoch = (self.target_publisher.epoch_s if self.target_publisher is not None
                 else time.time() - t)
        target = self.trajectory.position_m(t)
        row = [t, epoch + t, s.east_m, s.north_m, s.up_m, s.air_vel_east_m_s,
               s.air_vel_north_m_s, s.air_vel_up_m_s, s.ground_vel_east_m_s,
               s.ground_vel_north_m_s, s.ground_vel_up_m_s, s.roll_rad, s.battery_j,
               s.propulsion_power_w, s.harvest_w, float(target[0]), float(target[1]),
               float(target[2])]
        self._truth.write(",".join(f"{x:.6f}" for x in row) + f",{self.autopilot.mode_name}\n")
        self._truth.flush()


def run_sim(options: SimOptions) -> SimHandle:
    """Build and start a simulator; use as a context manager or call ``stop()``."""
    return SimHandle(options).start()


def options_from_args(args: argparse.Namespace, scenario: Scenario) -> SimOptions:
    home = args.home if args.home is not None else DEFAULT_HOME
    if isinstance(home, str):
        try:
            home = Home.parse(home)
        except GeodesyError as exc:
            raise SimError(f"--home: {exc}") from None
    return SimOptions(flavor=args.flavor, mavlink=tuple(args.mavlink), scenario=scenario,
                      home=home,
                      speedup=args.speedup, airborne=args.airborne,
                      params=dict(getattr(args, "param", None) or {}),
                      start_mode=getattr(args, "start_mode", None),
                      truth_log=getattr(args, "truth_log", None),
                      airframe=getattr(args, "airframe", None) or DEFAULT_AIRFRAME,
                      signing_key_file=args.signing_key, zenoh_config=args.zenoh_config,
                      zenoh_listen=getattr(args, "zenoh_listen", None),
                      zenoh_connect=getattr(args, "zenoh_connect", None), seed=args.seed,
                      faults=getattr(args, "fault_schedule", None),
                      fault_log=getattr(args, "fault_log", None))


def main(args: argparse.Namespace, scenario: Scenario) -> int:
    """``shadowwing sim``: ``scenario`` is loaded by the caller (sim_bridge reads no files)."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    try:
        sim = SimHandle(options_from_args(args, scenario))
    except (SimError, OSError, ValueError) as exc:
        print(f"shadowwing sim: {exc}", file=sys.stderr)
        return 2
    done = threading.Event()

    def _on_signal(_signum, _frame) -> None:
        done.set()

    previous = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            sim.start()
        except SimError as exc:
            print(f"shadowwing sim: {exc}", file=sys.stderr)
            return 2
        print(f"shadowwing sim: ready flavor={args.flavor} mavlink={','.join(args.mavlink)} "
              f"speedup={args.speedup} airborne={args.airborne}", flush=True)
        while not done.wait(0.2):
            if not sim.running:
                print("shadowwing sim: worker stopped unexpectedly", file=sys.stderr)
                return 1
    finally:
        sim.stop()
        for s, handler in previous.items():
            signal.signal(s, handler)
    print("shadowwing sim: stopped", flush=True)
    return 0
