"""The planner-only closed loop's source of forecasts (``TargetForecaster``): a Kalman
filter fed with simulated measurements of the true target, or one of the paper's noise
models (``truth-noise``, ``growing-noise``, ``perfect``). Deterministic for a seed.
"""

from __future__ import annotations

import math

import numpy as np

from planner.filter_models import FilterTuning
from planner.imm import make_predictor
from planner.kalman import KalmanPredictor, UpdateStatus, forecast_times
from planner.settings import ForecastSettings
from planner.targets import TargetTrajectory
from planner.types import TargetForecast, TargetObservation


class TargetForecaster:
    """Forecasts of a simulated target for the planner-only closed loop.

    ``imm`` / ``cv-kalman``: before each forecast the filter is fed one measurement per
    slot of the true target (truth + N(0, measurement_sigma_m^2) on each of x, y, z) at
    times on the slot grid up to t_s, then predicts. Feeding starts at
    max(0, t_s - warmup_s) on the first call. With ``velocity_sigma_m_s`` each measurement
    also carries the true velocity (as the sim's track does) + N(0, velocity_noise_m_s^2)
    per axis (default: velocity_sigma_m_s), stated with velocity_sigma_m_s; the position
    noise is drawn from its own stream, so the same seed with and without the velocity
    sees the same position fixes.
    ``truth-noise``: truth + N(0, noise_sigma_m^2) on x and y, independently per step;
    sigma_m = noise_sigma_m.
    ``growing-noise``: truth + 0.5 * t * eps on x and y, eps ~ N(0, noise_sigma_m^2), with
    t the LEAD time in seconds (k slot_s). The paper writes "0.5 t eps_t" without stating
    the unit of t; seconds keeps the error independent of the slot length.
    sigma_m = 0.5 t noise_sigma_m.
    ``perfect``: the truth, sigma_m = 0.
    Altitude is the truth in the noise models. Deterministic for a seed and call sequence.
    """

    def __init__(self, settings: ForecastSettings, trajectory: TargetTrajectory, seed: int,
                 tuning: FilterTuning | None = None, warmup_s: float = 20.0,
                 velocity_sigma_m_s: float | None = None,
                 velocity_noise_m_s: float | None = None) -> None:
        for name, value in (("velocity_sigma_m_s", velocity_sigma_m_s),
                            ("velocity_noise_m_s", velocity_noise_m_s)):
            if value is not None and not (math.isfinite(value) and value >= 0):
                raise ValueError(f"TargetForecaster: {name} must be finite and >= 0")
        self.velocity_sigma_m_s = velocity_sigma_m_s
        self.velocity_noise_m_s = (velocity_sigma_m_s if velocity_noise_m_s is None
                                   else velocity_noise_m_s)
        self._velocity_rng = np.random.default_rng([int(seed), 3])
        self.settings = settings
        self.trajectory = trajectory
        self.seed = int(seed)
        self.warmup_s = float(warmup_s)
        self._measure_rng = np.random.default_rng([self.seed, 1])
        self._noise_rng = np.random.default_rng([self.seed, 2])
        self.predictor: KalmanPredictor | None = None
        if settings.kind in ("imm", "cv-kalman"):
            self.predictor = make_predictor(settings.kind, tuning)
        self._fed_t_s: float | None = None
        # how many simulated measurements the filter did not use, by status (bounded:
        # a counter, not a list of every rejection)
        self.rejected: dict[UpdateStatus, int] = {}

    def forecast(self, t_s: float, slot_s: float, steps: int) -> TargetForecast:
        times = forecast_times(t_s, slot_s, steps)
        kind = self.settings.kind
        if self.predictor is not None:
            self._feed(t_s, slot_s)
            return self.predictor.forecast(t_s, slot_s, steps)
        truth = np.asarray(self.trajectory.position_m(times), dtype=float).reshape(-1, 3)
        if kind == "perfect":
            return TargetForecast(t_s=times, position_m=truth, sigma_m=np.zeros(steps))
        sigma = self.settings.noise_sigma_m
        eps = self._noise_rng.normal(0.0, 1.0, size=(steps, 2)) * sigma
        if kind == "truth-noise":
            scale = np.ones(steps)
        else:  # growing-noise
            scale = 0.5 * (times - t_s)
        position = truth.copy()
        position[:, :2] += scale[:, None] * eps
        return TargetForecast(t_s=times, position_m=position, sigma_m=scale * sigma)

    def _feed(self, t_s: float, slot_s: float) -> None:
        assert self.predictor is not None
        tol = 1e-9 * max(1.0, abs(t_s))
        if self._fed_t_s is None:
            n0 = max(0, math.ceil((t_s - self.warmup_s) / slot_s - 1e-9))
            t = n0 * slot_s
        else:
            t = self._fed_t_s + slot_s
        sigma = self.settings.measurement_sigma_m
        while t <= t_s + tol:
            truth = np.asarray(self.trajectory.position_m(t), dtype=float)
            noisy = truth + self._measure_rng.normal(0.0, 1.0, size=3) * sigma
            vel = None
            if self.velocity_sigma_m_s is not None:
                vel = (np.asarray(self.trajectory.velocity_m_s(t), dtype=float)
                       + self._velocity_rng.normal(0.0, 1.0, size=3) * self.velocity_noise_m_s)
            result = self.predictor.update(TargetObservation(
                t_s=t, position_m=noisy, sigma_m=sigma, velocity_m_s=vel,
                velocity_sigma_m_s=self.velocity_sigma_m_s))
            if not result.used:
                self.rejected[result.status] = self.rejected.get(result.status, 0) + 1
            self._fed_t_s = t
            t += slot_s
