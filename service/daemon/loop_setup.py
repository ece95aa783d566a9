"""The control loop's set-up that waits for the autopilot: its flavour and adapter, home,
the envelope in force from its parameters, and the planner the worker builds for them
(``planner_model``: the one place the daemon's planner settings are made).
"""

from __future__ import annotations

import asyncio
import logging
from dataclasses import replace
from typing import Any

from planner.settings import FixedWingSettings, PlannerSettings, VehicleModel
from service.daemon.adapters import make_adapter
from service.daemon.limits import envelope_from, limits_summary, orbit_note, planning_airframe
from service.daemon.vehicle import Envelope
from wire.geodesy import Home
from wire.modes import FLAVORS, Flavor

log = logging.getLogger("shadowwing.loop")

PARAMS_WAIT_S = 10.0  # plan with the configured model alone if the autopilot stays silent
ALT_GATE_TOLERANCE_M = 0.01  # the gate admits heights this far outside [z_min_m, z_max_m]


def planning_settings(settings: PlannerSettings, band_margin_m: float) -> PlannerSettings:
    """The mission's planner settings with the distance band tightened by the tracking
    margin (never past the band's middle)."""
    half = 0.5 * (settings.d_max_m - settings.d_min_m)
    m = min(max(band_margin_m, 0.0), 0.8 * half)
    return replace(settings, d_min_m=settings.d_min_m + m, d_max_m=settings.d_max_m - m)


def planner_model(cfg: Any, envelope: Envelope, home: Home
                  ) -> tuple[PlannerSettings, VehicleModel]:
    """The settings and vehicle model the worker's planner is built from: the daemon's
    config ``cfg`` under the autopilot's ``envelope``, about ``home``."""
    airframe = planning_airframe(cfg.vehicle.airframe, envelope)
    # the harvest model (5) wants the altitude above sea level: z + home AMSL
    vehicle = replace(cfg.vehicle, airframe=airframe, home_alt_m=home.alt_m)
    return planning_settings(cfg.planner, cfg.adapter.band_margin_m), vehicle


class AutopilotSetup:
    """ControlLoop's part that learns the autopilot (mixed into ControlLoop): reads the
    loop's cfg, mav and worker, and sets its message when the planner build fails."""

    def _init_setup(self) -> None:
        self.flavor: str | None = None
        self.home: Home | None = None
        self.envelope: Envelope | None = None
        self.adapter = None
        self._planning_airframe: FixedWingSettings | None = None  # the planner's airframe
        self._params_wait_from: float | None = None
        self._configuring: asyncio.Task | None = None
        self._configured = False

    def _update_identity(self, now: float) -> None:
        if self.flavor is None:
            forced = self.cfg.mavlink.flavor
            detected = forced if forced in FLAVORS else self.mav.flavor
            self.flavor = Flavor.parse(detected) if detected else None
            if self.flavor:
                self.adapter = make_adapter(self.flavor, self._strategy())
                self.predictor.enabled = self.adapter.course_forecast
                log.info("autopilot flavour %s, strategy %s", self.flavor, self.adapter.name)
        if self.home is None:
            h = self.cfg.home
            if h.source == "config":
                self.home = Home(h.lat_deg, h.lon_deg, h.alt_m)
            else:
                self.home = self.mav.home
            if self.home is not None:
                log.info("home %.7f, %.7f, %.1f m AMSL", *self.home.as_tuple())
        if self.flavor and self.envelope is None and self.mav.link_ok:
            if self._params_wait_from is None:
                self._params_wait_from = now
            complete = self.mav.params_complete()
            if complete or now - self._params_wait_from > PARAMS_WAIT_S:
                params = self.mav.params()
                p = self.cfg.planner
                self.envelope = replace(envelope_from(self.flavor, params,
                                                      self.cfg.vehicle.airframe),
                                        up_min_m=p.z_min_m, up_max_m=p.z_max_m)
                if not complete:
                    log.warning("autopilot parameters incomplete after %.0f s: %s",
                                PARAMS_WAIT_S, sorted(params))
                log.info("envelope in force: %s", limits_summary(self.envelope))
                if hasattr(self.mav, "set_envelope"):  # the last gate before the wire
                    self.mav.set_envelope(self.envelope,
                                          up_min_m=p.z_min_m - ALT_GATE_TOLERANCE_M,
                                          up_max_m=p.z_max_m + ALT_GATE_TOLERANCE_M)
        if self.envelope is not None and self.home is not None and self._configuring is None:
            settings, vehicle = planner_model(self.cfg, self.envelope, self.home)
            self._planning_airframe = vehicle.airframe
            log.info("hovering target (envelope in force): %s", orbit_note(
                vehicle.airframe, settings.d_min_m, settings.d_max_m))
            self._configuring = asyncio.ensure_future(self.worker.configure(settings, vehicle))

    def _strategy(self) -> str:
        a = self.cfg.adapter
        return a.ardupilot_strategy if self.flavor == "ardupilot" else a.px4_strategy

    def _check_configured(self) -> None:
        """Note the worker's planner build once it has finished (or failed)."""
        if self._configuring is not None and self._configuring.done() and not self._configured:
            try:
                build_s = self._configuring.result()
                self._configured = True
                log.info("planner built in the worker in %.1f s", build_s)
            except Exception as exc:  # noqa: BLE001
                log.error("planner build failed: %s", exc)
                self.message = f"planner build failed: {exc}"
