"""The Kalman filters' common logic: screening of observations, the outlier gate and
its confirmed restart, re-initialisation, and the forecast with its propagated covariance
(``KalmanPredictor``), and the constant-velocity filter (``CvKalmanPredictor``,
kind ``cv-kalman``). Pure computation, no I/O.
"""

from __future__ import annotations

import copy
import enum
import math
from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from planner.filter_models import (
    DIM_X,
    OMEGA,
    POS,
    VEL,
    ConstantVelocity,
    FilterTuning,
    MotionModel,
)
from planner.forecast_spread import spread_sigma_m, turn_spread
from planner.types import TargetForecast, TargetObservation


class PredictorError(RuntimeError):
    """The predictor cannot answer (no observation accepted yet, bad forecast request)."""


class UpdateStatus(enum.Enum):
    ACCEPTED = "accepted"  # fused into the filter
    INITIALISED = "initialised"  # first observation: the filter starts from it
    RESET = "reset"  # filter re-initialised from this observation (gap, divergence, outliers)
    INVALID = "invalid"  # non-finite or malformed values; ignored
    DUPLICATE = "duplicate"  # same time as the last accepted observation; ignored
    OUT_OF_ORDER = "out_of_order"  # older than the last accepted observation; ignored
    STALE = "stale"  # older than max_age_s relative to now_s; ignored
    OUTLIER = "outlier"  # innovation outside the gate; ignored

    @property
    def used(self) -> bool:
        return self in (UpdateStatus.ACCEPTED, UpdateStatus.INITIALISED, UpdateStatus.RESET)


@dataclass(frozen=True)
class UpdateResult:
    status: UpdateStatus
    reason: str = ""

    @property
    def used(self) -> bool:
        """True when the observation now informs the filter."""
        return self.status.used



class KalmanPredictor:
    """Common screening, reset and forecasting logic; subclasses choose the models."""

    kind = ""

    def __init__(self, tuning: FilterTuning | None = None) -> None:
        self.tuning = tuning or FilterTuning()
        self._gate = {dim: float(chi2.ppf(1.0 - self.tuning.gate_prob, dim)) for dim in (3, 6)}
        self._last_t_s: float | None = None
        self._outliers = 0
        self._innovations: list[np.ndarray] = []  # of the current run of outliers
        self._build()

    # subclass hooks
    def _build(self) -> None:
        raise NotImplementedError

    @property
    def models(self) -> list[MotionModel]:
        raise NotImplementedError

    def _weights(self) -> np.ndarray:
        return np.ones(1)

    def _predict(self, dt: float) -> None:
        raise NotImplementedError

    def _update(self, z: np.ndarray) -> None:
        raise NotImplementedError

    def _combined(self) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    # public state
    @property
    def ready(self) -> bool:
        """True once an observation has been accepted."""
        return self._last_t_s is not None

    @property
    def last_t_s(self) -> float | None:
        return self._last_t_s

    def estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """(position_m, velocity_m_s) at ``last_t_s``."""
        self._require_ready()
        x, _ = self._combined()
        return x[POS, 0].copy(), x[VEL, 0].copy()

    def covariance(self) -> np.ndarray:
        """The (7, 7) covariance of [x, y, z, vx, vy, vz, omega] at ``last_t_s``."""
        self._require_ready()
        _, p = self._combined()
        return np.array(p, dtype=float)

    def forecast_covariance(self, t_s: float, slot_s: float, steps: int) -> np.ndarray:
        """The filter's propagated (mixed) covariance at t_s + k slot_s, k = 1..steps,
        shape (steps, 7, 7): what ``forecast``'s sigma_m is read from."""
        self._require_ready()
        out = self._propagate_all(forecast_times(t_s, slot_s, steps))
        if out is None:
            raise PredictorError("forecast covariance is not finite")
        return out[2]

    def reset(self) -> None:
        """Forget everything; the next valid observation initialises the filter."""
        self._last_t_s = None
        self._outliers = 0
        self._innovations = []
        self._build()

    # step contract
    def update(self, obs: TargetObservation, now_s: float | None = None) -> UpdateResult:
        """Fuse one observation, or ignore it with a reason (see ``UpdateStatus``)."""
        problem = _invalid(obs)
        if problem:
            return UpdateResult(UpdateStatus.INVALID, problem)
        t = float(obs.t_s)
        tun = self.tuning
        if now_s is not None and now_s - t > tun.max_age_s:
            return UpdateResult(UpdateStatus.STALE,
                                f"observation is {now_s - t:.3f} s old (max {tun.max_age_s} s)")
        if self._last_t_s is None:
            self._initialise(obs)
            return UpdateResult(UpdateStatus.INITIALISED, "first observation")
        dt = t - self._last_t_s
        if abs(dt) <= tun.duplicate_tol_s:
            return UpdateResult(UpdateStatus.DUPLICATE, f"same time as the last one ({t:.6f} s)")
        if dt < 0:
            return UpdateResult(UpdateStatus.OUT_OF_ORDER,
                                f"{-dt:.3f} s older than the last accepted observation")
        if dt > tun.max_gap_s:
            self._initialise(obs)
            return UpdateResult(UpdateStatus.RESET, f"gap of {dt:.3f} s > {tun.max_gap_s} s")

        z, h, r = self._measurement(obs)
        snapshot = copy.deepcopy(self.__dict__)
        try:
            self._predict(dt)
            x, p = self._combined()
            innovation = z - h @ x
            s = h @ p @ h.T + r
            nis = float((innovation.T @ np.linalg.solve(s, innovation)).item())
            if not math.isfinite(nis):
                raise np.linalg.LinAlgError("non-finite innovation")
            if nis > self._gate[z.shape[0]]:
                run = [*self._innovations, innovation[:3, 0].copy()]
                self.__dict__.update(snapshot)
                self._outliers += 1
                self._innovations = run
                if self._outliers >= tun.max_outliers:
                    self._initialise(obs)
                    return UpdateResult(UpdateStatus.RESET,
                                        f"{tun.max_outliers} consecutive outliers")
                if self._confirmed(run):
                    self._initialise(obs)
                    return UpdateResult(UpdateStatus.RESET,
                                        f"manoeuvre: {len(run)} consecutive outliers growing "
                                        f"the same way")
                return UpdateResult(UpdateStatus.OUTLIER,
                                    f"normalised innovation {nis:.1f} > gate "
                                    f"{self._gate[z.shape[0]]:.1f}")
            for model in self.models:
                model.dim_z, model.H, model.R = z.shape[0], h, r
            self._update(z)
            if not self._healthy():
                raise np.linalg.LinAlgError("state or covariance diverged")
        except (np.linalg.LinAlgError, ValueError, FloatingPointError) as exc:
            self.__dict__.update(snapshot)
            self._initialise(obs)
            return UpdateResult(UpdateStatus.RESET, f"filter diverged ({exc})")
        self._last_t_s = t
        self._outliers = 0
        self._innovations = []
        return UpdateResult(UpdateStatus.ACCEPTED)

    def _confirmed(self, run: list[np.ndarray]) -> bool:
        """The last ``confirm_outliers`` position innovations point the same way and do
        not shrink (by more than the noise, 20 %): the target is where the filter did not
        expect it, and stays there or moves further off."""
        n = self.tuning.confirm_outliers
        if n < 2 or len(run) < n:
            return False
        last = run[-n:]
        for a, b in zip(last, last[1:], strict=False):
            na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
            if na <= 0.0 or nb < 0.8 * na or float(a @ b) < self.tuning.confirm_cos * na * nb:
                return False
        return True

    def forecast(self, t_s: float, slot_s: float, steps: int) -> TargetForecast:
        """Positions at t_s + k slot_s, k = 1..steps, with growing horizontal sigma."""
        self._require_ready()
        times = forecast_times(t_s, slot_s, steps)
        assert self._last_t_s is not None
        out = self._propagate_all(times)
        if out is None:  # divergence while forecasting: restart from the estimate's mean
            pos, vel = self._fallback_state()
            self._restart(pos, vel)
            out = self._propagate_all(times)
            if out is None:
                raise PredictorError("forecast is not finite even after a reset")
        position, sigma, cov = out
        if not self.tuning.forecast_spread:
            return TargetForecast(t_s=times, position_m=position,
                                  sigma_m=np.maximum.accumulate(sigma))
        x, _ = self._combined()
        turn_mean, turn_cov = turn_spread(x[POS, 0], x[VEL, 0], float(x[OMEGA, 0]),
                                          self.tuning.forecast_turn_rate_sigma_rad_s,
                                          times - self._last_t_s)
        # the filter's mean stays the forecast; the turn points' own spread about their
        # mean plus the offset of that mean from the forecast make the added covariance
        offset = (turn_mean - position)[:, :2]
        total = cov[:, :2, :2] + turn_cov + offset[:, :, None] * offset[:, None, :]
        return TargetForecast(t_s=times, position_m=position,
                              sigma_m=np.maximum.accumulate(sigma),
                              spread_m=spread_sigma_m(total), covariance_m2=total,
                              turn_mean_m=turn_mean)

    # internals
    def _require_ready(self) -> None:
        if self._last_t_s is None:
            raise PredictorError("no observation accepted yet")

    def _measurement(self, obs: TargetObservation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        sig = max(float(obs.sigma_m), self.tuning.min_measurement_sigma_m)
        pos = np.asarray(obs.position_m, dtype=float).reshape(3, 1)
        if obs.velocity_m_s is None or not self.tuning.use_velocity:
            h = np.zeros((3, DIM_X))
            h[:, POS] = np.eye(3)
            return pos, h, np.eye(3) * sig**2
        vel = np.asarray(obs.velocity_m_s, dtype=float).reshape(3, 1)
        h = np.zeros((6, DIM_X))
        h[:3, POS] = np.eye(3)
        h[3:, VEL] = np.eye(3)
        r = np.diag([sig**2] * 3 + [self._velocity_sigma(obs)**2] * 3)
        return np.vstack([pos, vel]), h, r

    def _velocity_sigma(self, obs: TargetObservation) -> float:
        if obs.velocity_sigma_m_s is None:
            return self.tuning.velocity_sigma_m_s
        return max(float(obs.velocity_sigma_m_s), self.tuning.min_velocity_sigma_m_s)

    def _initialise(self, obs: TargetObservation) -> None:
        pos = np.asarray(obs.position_m, dtype=float)
        vel = None
        if obs.velocity_m_s is not None and self.tuning.use_velocity:
            vel = np.asarray(obs.velocity_m_s, dtype=float)
        self._restart(pos, vel, max(float(obs.sigma_m), self.tuning.min_measurement_sigma_m),
                      self._velocity_sigma(obs))
        self._last_t_s = float(obs.t_s)

    def _restart(self, pos: np.ndarray, vel: np.ndarray | None, sigma_m: float = 1.0,
                 velocity_sigma_m_s: float | None = None) -> None:
        tun = self.tuning
        self._build()
        self._outliers = 0
        self._innovations = []
        x = np.zeros((DIM_X, 1))
        x[POS, 0] = pos
        p = np.zeros(DIM_X)
        p[POS] = sigma_m**2
        if vel is None:
            p[VEL] = tun.init_velocity_sigma_m_s**2
        else:
            x[VEL, 0] = vel
            p[VEL] = (velocity_sigma_m_s or tun.velocity_sigma_m_s)**2
        p[OMEGA] = tun.init_turn_rate_sigma_rad_s**2
        for model in self.models:
            model.x = x.copy()
            model.P = np.diag(p)
        self._sync()

    def _sync(self) -> None:
        """Recompute combined estimates after the models' states were set directly."""

    def _fallback_state(self) -> tuple[np.ndarray, np.ndarray | None]:
        x, _ = self._combined()
        pos, vel = x[POS, 0], x[VEL, 0]
        if np.all(np.isfinite(pos)) and np.all(np.isfinite(vel)):
            return pos.copy(), vel.copy()
        for model in self.models:
            if np.all(np.isfinite(model.x[POS, 0])):
                return model.x[POS, 0].copy(), None
        return np.zeros(3), None

    def _healthy(self) -> bool:
        x, p = self._combined()
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(p))):
            return False
        diag = np.diag(p)
        return bool(np.all(diag >= 0) and np.all(diag[POS] < self.tuning.max_variance_m2))

    def _propagate_all(self, times: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        assert self._last_t_s is not None
        models = self.models
        weights = self._weights()
        states = [(m.x.copy(), m.P.copy()) for m in models]
        steps = times.shape[0]
        if len(models) == 1:
            return self._propagate_one(models[0], states[0], times)
        position = np.empty((steps, 3))
        covariance = np.empty((steps, DIM_X, DIM_X))
        t_prev = self._last_t_s
        for k, t in enumerate(times):
            dt = float(t - t_prev)
            t_prev = float(t)
            states = [m.propagate(x, p, dt) for m, (x, p) in zip(models, states, strict=True)]
            weights = self._advance_weights(weights)
            mean = sum(w * x for w, (x, _) in zip(weights, states, strict=True))
            cov = sum(w * (p + (x - mean) @ (x - mean).T)
                      for w, (x, p) in zip(weights, states, strict=True))
            if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(cov))):
                return None
            position[k] = mean[POS, 0]
            covariance[k] = cov
        sigma = _horizontal_sigma(covariance)
        return None if sigma is None else (position, sigma, covariance)

    def _propagate_one(self, model, state: tuple[np.ndarray, np.ndarray], times: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """``_propagate_all`` for one model (mean and covariance are the model's own), with
        the sigmas from one stacked eigvalsh: a sixth of the cost at 100 steps."""
        assert self._last_t_s is not None
        x, p = state
        steps = times.shape[0]
        position = np.empty((steps, 3))
        covariance = np.empty((steps, DIM_X, DIM_X))
        t_prev = self._last_t_s
        for k, t in enumerate(times):
            x, p = model.propagate(x, p, float(t - t_prev))
            t_prev = float(t)
            position[k] = x[POS, 0]
            covariance[k] = p
        if not (np.all(np.isfinite(position)) and np.all(np.isfinite(covariance))):
            return None
        sigma = _horizontal_sigma(covariance)
        return None if sigma is None else (position, sigma, covariance)

    def _advance_weights(self, weights: np.ndarray) -> np.ndarray:
        return weights


def _horizontal_sigma(covariance: np.ndarray) -> np.ndarray | None:
    """The largest horizontal standard deviation of each (DIM_X, DIM_X) covariance of a
    stack, from one stacked eigvalsh; None if any is not finite."""
    horiz = 0.5 * (covariance[:, :2, :2] + np.swapaxes(covariance[:, :2, :2], 1, 2))
    sigma = np.sqrt(np.maximum(np.linalg.eigvalsh(horiz)[:, -1], 0.0))
    return sigma if np.all(np.isfinite(sigma)) else None


class CvKalmanPredictor(KalmanPredictor):
    """Constant-velocity Kalman filter (kind ``cv-kalman``)."""

    kind = "cv-kalman"

    def _build(self) -> None:
        tun = self.tuning
        self._kf = ConstantVelocity(tun, tun.cv_accel_psd_h, tun.cv_turn_rate_psd)

    @property
    def models(self) -> list[MotionModel]:
        return [self._kf]

    def _predict(self, dt: float) -> None:
        self._kf.dt = dt
        self._kf.predict()

    def _update(self, z: np.ndarray) -> None:
        self._kf.update(z)

    def _combined(self) -> tuple[np.ndarray, np.ndarray]:
        return self._kf.x, self._kf.P



def _invalid(obs: TargetObservation) -> str:
    try:
        t = float(obs.t_s)
        pos = np.asarray(obs.position_m, dtype=float)
        sig = float(obs.sigma_m)
        vel = None if obs.velocity_m_s is None else np.asarray(obs.velocity_m_s, dtype=float)
    except (TypeError, ValueError) as exc:
        return f"not numeric: {exc}"
    if not math.isfinite(t):
        return "t_s is not finite"
    if pos.shape != (3,) or not np.all(np.isfinite(pos)):
        return "position_m must be 3 finite numbers"
    if not (math.isfinite(sig) and sig >= 0):
        return "sigma_m must be finite and >= 0"
    if vel is not None and (vel.shape != (3,) or not np.all(np.isfinite(vel))):
        return "velocity_m_s must be 3 finite numbers or None"
    vsig = obs.velocity_sigma_m_s
    if vsig is not None and not (math.isfinite(float(vsig)) and float(vsig) >= 0):
        return "velocity_sigma_m_s must be finite and >= 0, or None"
    return ""


def forecast_times(t_s: float, slot_s: float, steps: int) -> np.ndarray:
    if not (math.isfinite(t_s) and math.isfinite(slot_s) and slot_s > 0):
        raise PredictorError("forecast needs a finite t_s and slot_s > 0")
    if not (isinstance(steps, int | np.integer) and steps >= 1):
        raise PredictorError(f"forecast steps must be an integer >= 1, got {steps!r}")
    return t_s + slot_s * np.arange(1, int(steps) + 1)
