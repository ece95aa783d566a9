"""What the daemon tells dashboards: the status (5 Hz) and every new plan, built from
the control loop's state and published through zenoh_io in the formats of
wire/telemetry.py (JSON Schemas in wire/schemas/)."""

from __future__ import annotations

import logging
import math
import time
from typing import Any

from service.daemon.limits import limits_summary
from wire import telemetry as wire_telemetry

log = logging.getLogger("shadowwing.telemetry")


def _num(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


class Telemetry:
    def __init__(self, zen: Any, vehicle_id: str, target_id: str,
                 wall_clock=time.time) -> None:
        self.zen = zen
        self.vehicle_id = vehicle_id
        self.target_id = target_id
        self.wall = wall_clock
        self.published_status = 0
        self.published_plans = 0

    def status(self, loop: Any) -> dict[str, Any]:
        now = loop.now()
        v = loop.vehicle
        st = loop.stats
        plan = loop.plan
        doc: dict[str, Any] = {
            "stamp_s": self.wall(),
            "vehicle_id": self.vehicle_id,
            "state": loop.state.value,
            "target_id": self.target_id,
            "track_age_s": _num(loop.track_age_s(now)),
            "dist3d_m": _num(loop.dist3d_m(now)),
            "plan_latency_ms": _num(st.last_latency_ms),
            "solve_status": plan.status.value if plan is not None else None,
            "planner_shed_level": plan.shed_level if plan is not None else None,
            "deadline_misses": int(st.deadline_misses),
            "battery_J": _num(v.battery_j) if v is not None else None,
            "setpoints_sent": int(st.setpoints_sent),
            "link_ok": bool(loop.mav.link_ok),
            "flavor": loop.flavor,
            "mode": v.mode_name if v is not None else None,
            "strategy": loop.adapter.name if loop.adapter is not None else None,
            "tracks_received": int(loop.zen.tracks_received),
            "tracks_rejected": dict(loop.zen.tracks_rejected()),
            "engaged_s": round(st.engaged_s, 3),
            "reserve_breach_projected": bool(plan is not None and plan.ok
                                             and plan.slack_energy_j > 1.0),
            "message": "; ".join(m for m in (
                loop.decision.reason, loop.message,
                "the last run stopped while engaged: waiting for an engage command"
                if loop.restarted_while_engaged and not loop.machine.enabled else "") if m),
        }
        if loop.envelope is not None:
            lim = limits_summary(loop.envelope)
            lim.pop("params", None)
            doc["limits"] = lim
        return doc

    def publish_status(self, loop: Any) -> None:
        try:
            self.zen.publish_status(wire_telemetry.encode_status(self.status(loop)))
            self.published_status += 1
        except Exception as exc:  # noqa: BLE001 - telemetry never stops the loop
            log.warning("status not published: %s", exc)

    def publish_plan(self, loop: Any, result: Any, t0_s: float) -> None:
        try:
            fc = loop.forecast.position_m if loop.forecast is not None else None
            payload = wire_telemetry.encode_plan(
                self.vehicle_id, self.wall(), t0_s, loop.slot_s, result.status.value,
                result.plan.position_m, loop.home, forecast_enu=fc,
                objective_j=result.objective_j, iterations=result.iterations)
            self.zen.publish_plan(payload)
            self.published_plans += 1
        except Exception as exc:  # noqa: BLE001
            log.warning("plan not published: %s", exc)
