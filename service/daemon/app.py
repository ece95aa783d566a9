"""``shadowwing run``: assemble the daemon's components, run them, shut them down
(start and stop order: docs/daemon.md, *Lifecycle*)."""

from __future__ import annotations

import asyncio
import json
import logging
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

from service.daemon import systemd_notify
from service.daemon.config import DaemonConfig, config_to_dict, signing_key_bytes
from service.daemon.control_loop import ControlLoop
from service.daemon.limits import limits_summary
from service.daemon.loop_stats import unix_monotonic
from service.daemon.mavlink import MavlinkIO
from service.daemon.planner_worker import PlannerWorker, worker_nice
from service.daemon.record import FlightRecord, dumps
from service.daemon.telemetry import Telemetry
from service.daemon.track_gate import TrackGateSettings
from service.daemon.zenoh_io import ZenohIO
from wire.geodesy import Home
from wire.zenoh_config import make_config

log = logging.getLogger("shadowwing")


class JsonFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        doc = {"t": round(record.created, 3), "level": record.levelname.lower(),
               "logger": record.name, "msg": record.getMessage()}
        if record.exc_info:
            doc["exc"] = self.formatException(record.exc_info)
        return json.dumps(doc)


def setup_logging(level: str = "info", json_lines: bool = False) -> None:
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(JsonFormatter() if json_lines else logging.Formatter(
        "%(asctime)s %(levelname)s %(name)s: %(message)s"))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level.upper())


def _signing_key(path: str) -> bytes | None:
    """The key check-config validated (config.signing_key_bytes: one parser)."""
    if not path:
        return None
    key = signing_key_bytes(Path(path).read_bytes())
    if key is None:
        raise ValueError(f"{path}: a MAVLink signing key is 32 bytes (or 64 hex digits)")
    return key


def summary(loop: ControlLoop, zen: ZenohIO, mav: MavlinkIO) -> dict[str, Any]:
    st = loop.stats
    lat, cpu = st.latency_ms, st.plan_cpu_ms
    return {
        "slots": st.slots, "deadline_misses": st.deadline_misses,
        "setpoints_sent": st.setpoints_sent, "commands_refused": st.commands_refused,
        "plans": st.plans, "plan_failures": st.plan_failures,
        "solve_status": dict(st.solve_status), "engaged_s": round(st.engaged_s, 3),
        "states": {k: round(v, 3) for k, v in st.state_s.items()},
        "transitions": [{"t_s": t, "from": a, "to": b, "why": w}
                        for t, a, b, w in loop.machine.transitions],
        "plan_latency_ms": {"median": lat.quantile(0.5), "p95": lat.quantile(0.95),
                            "max": lat.max_ms if lat.n else None},
        "plan_cpu_ms": {"median": cpu.quantile(0.5), "p95": cpu.quantile(0.95),
                        "max": cpu.max_ms if cpu.n else None},
        "tracks_received": zen.tracks_received, "tracks_rejected": zen.tracks_rejected(),
        "limits": limits_summary(loop.envelope) if loop.envelope is not None else None,
        "flavor": loop.flavor, "strategy": loop.adapter.name if loop.adapter else None,
        "mavlink": mav.stats(),
    }


async def run_daemon(cfg: DaemonConfig, record_dir: str | None = None,
                     stop: asyncio.Event | None = None) -> dict[str, Any]:
    """Run until ``stop`` is set (or SIGTERM / SIGINT); returns the run summary."""
    stop = stop or asyncio.Event()
    aio = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        try:
            aio.add_signal_handler(sig, stop.set)
        except (NotImplementedError, RuntimeError):  # not the main thread
            pass
    clock = unix_monotonic()
    components: list[tuple[str, Any]] = []
    worker = PlannerWorker()
    worker.start()
    components.append(("planner worker", worker.stop))
    loop_nice = os.getpriority(os.PRIO_PROCESS, 0)
    log.info("scheduling: control loop nice %d, planner worker nice %d (docs/deploy.md, "
             "CPU scheduling)", loop_nice, worker_nice(loop_nice))
    record = None
    directory = record_dir or cfg.record.dir
    if directory:
        record = FlightRecord(directory)
        record.write("header", {"config": config_to_dict(cfg), "started_unix_s": time.time()})
    m = cfg.mavlink
    h = cfg.home
    home = Home(h.lat_deg, h.lon_deg, h.alt_m) if h.source == "config" else None
    capacity = m.battery_capacity_j or cfg.vehicle.battery.capacity_j
    mav = MavlinkIO(m.url, baud=m.baud, source_system=m.source_system,
                    source_component=m.source_component, target_system=m.target_system,
                    target_component=m.target_component, flavor=m.flavor, home=home,
                    signing_key=_signing_key(m.signing_key_file),
                    link_timeout_s=m.link_timeout_s, telemetry_rate_hz=m.telemetry_rate_hz,
                    battery_capacity_j=capacity, clock=clock)
    z = cfg.zenoh
    zconf = make_config(z.config_file or None, listen=list(z.listen) or None,
                        connect=list(z.connect) or None)
    t = cfg.tracks
    gate = TrackGateSettings(min_alt_m=t.min_alt_m, max_alt_m=t.max_alt_m,
                             max_age_s=t.max_age_s, max_future_s=t.max_future_s,
                             max_speed_m_s=t.max_speed_m_s)
    zen = ZenohIO(zconf, cfg.ids.vehicle_id, cfg.ids.target_id, gate,
                  config_provider=lambda: config_to_dict(cfg))
    telemetry = Telemetry(zen, cfg.ids.vehicle_id, cfg.ids.target_id)
    marker = cfg.engagement.marker_file or (str(Path(directory) / "engaged.marker")
                                            if directory else "")
    loop = ControlLoop(cfg, mav, zen, worker, record=record, clock=clock,
                       watchdog=systemd_notify.watchdog, telemetry=telemetry, marker=marker)
    result: dict[str, Any] = {}
    try:
        mav.start()
        components.append(("mavlink", mav.stop))
        zen.start()
        components.append(("zenoh", zen.stop))
        systemd_notify.ready()
        systemd_notify.status("running")
        log.info("shadowwing running: vehicle %s, target %s, mavlink %s", cfg.ids.vehicle_id,
                 cfg.ids.target_id, m.url)
        await loop.run(stop)
    finally:
        systemd_notify.stopping()
        t_stop = time.monotonic()
        for cmd in (loop.adapter.stop(loop.now()) if loop.adapter and loop._commanding else []):
            try:
                mav.send(cmd)
            except Exception:  # noqa: BLE001
                log.exception("final adapter command failed")
        try:
            result = summary(loop, zen, mav)
        except Exception:  # noqa: BLE001
            log.exception("summary failed")
        for name, stopper in reversed(components):
            try:
                stopper()
            except Exception:  # noqa: BLE001 - shut the rest down anyway
                log.exception("stopping %s failed", name)
        if record is not None:
            try:
                record.write("footer", {"summary": result, "stopped_unix_s": time.time()})
                record.close()
                (Path(directory) / "daemon_summary.json").write_text(dumps(result) + "\n")
            except Exception:  # noqa: BLE001
                log.exception("closing the flight record failed")
        log.info("shadowwing stopped in %.2f s: %s", time.monotonic() - t_stop,
                 json.dumps({k: result.get(k) for k in ("slots", "deadline_misses",
                                                         "setpoints_sent", "engaged_s")}))
    return result


def main(cfg: DaemonConfig, record_dir: str | None = None, log_json: bool = False) -> int:
    setup_logging(cfg.log.level, log_json or cfg.log.json)
    try:
        asyncio.run(run_daemon(cfg, record_dir))
    except (OSError, ValueError) as exc:
        log.error("shadowwing run: %s", exc)
        return 1
    return 0
