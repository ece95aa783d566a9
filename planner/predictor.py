"""Target prediction: filterpy Kalman filters and the paper's noisy forecast models.

Pure computation, no I/O. Frame: x east, y north, z up, metres about home.

Two filters share one step contract::

    result = predictor.update(obs)            # TargetObservation -> UpdateResult
    fc = predictor.forecast(t_s, slot_s, L)   # -> TargetForecast at t_s + k slot_s, k = 1..L

* ``CvKalmanPredictor`` (kind ``cv-kalman``): one constant-velocity Kalman filter.
* ``ImmPredictor`` (kind ``imm``): an ``filterpy.kalman.IMMEstimator`` mixing the
  constant-velocity model with a coordinated-turn model whose turn rate is a state.

Both filters use the state ``[x, y, z, vx, vy, vz, omega]`` (omega: horizontal turn
rate, rad/s, positive counter-clockwise seen from above). The CV model carries omega
unchanged and ignores it; keeping one state layout lets the IMM mix the two models.
Altitude is a plain constant-velocity axis in both models.

Observations are screened before they touch the filter: non-finite or malformed,
duplicate, out-of-order, stale (older than ``max_age_s`` when ``now_s`` is given) and
outlier (innovation beyond a chi-square gate) observations are ignored, and the
``UpdateResult`` says why. The filter is re-initialised from the observation after a
long gap, after ``max_outliers`` consecutive outliers, and whenever its state or
covariance stops being finite (divergence), so a forecast never contains NaN.

``sigma_m[k]`` of a forecast is the 1-sigma horizontal position uncertainty at lead k:
the square root of the largest eigenvalue of the horizontal 2x2 position covariance of
``forecast_covariance`` (the filter's own propagated covariance), made non-decreasing
over the horizon (a later lead is never reported as more certain; with the IMM the
mixed covariance can dip when the mode weights move).

``TargetForecaster`` is the planner-only closed loop's source of forecasts: it wraps
a filter fed with simulated measurements of the true target, or one of the paper's
noise models (``truth-noise``, ``growing-noise``, ``perfect``).
"""

from __future__ import annotations

import copy
import enum
import math
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import IMMEstimator, KalmanFilter
from scipy.stats import chi2

from planner.settings import ForecastSettings, SettingsError
from planner.targets import TargetTrajectory
from planner.types import TargetForecast, TargetObservation

DIM_X = 7
_POS = slice(0, 3)
_VEL = slice(3, 6)
_OMEGA = 6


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


@dataclass(frozen=True)
class FilterTuning:
    """Noise levels and screening thresholds shared by both filters."""

    # Continuous white-noise acceleration spectral densities, m^2/s^3.
    cv_accel_psd_h: float = 1.0  # CV model, per horizontal axis: absorbs turns
    ct_accel_psd_h: float = 0.05  # CT model, per horizontal axis: turns are in the model
    accel_psd_z: float = 0.1  # vertical axis, both models
    turn_rate_psd: float = 3e-3  # CT turn-rate random walk, rad^2/s^3
    cv_turn_rate_psd: float = 1e-4  # the (unused) turn rate carried by the CV model
    # Initial uncertainty of what the first observation does not measure.
    init_velocity_sigma_m_s: float = 10.0
    init_turn_rate_sigma_rad_s: float = math.radians(10.0)
    velocity_sigma_m_s: float = 1.0  # measurement noise of an observed velocity
    min_measurement_sigma_m: float = 0.05  # floor on an observation's sigma_m
    # IMM
    mode_switch_prob: float = 0.05  # per update, probability of changing model
    # Screening
    max_gap_s: float = 5.0  # longer silence: re-initialise from the next observation
    max_age_s: float = 2.0  # with update(obs, now_s): older observations are stale
    duplicate_tol_s: float = 1e-6
    gate_prob: float = 1e-6  # chi-square tail probability of the outlier gate
    max_outliers: int = 5  # consecutive outliers that force a re-initialisation
    # A manoeuvre, confirmed: re-initialise at the confirm_outliers-th consecutive outlier
    # already when their innovations point the same way and grow (a turn or a stop the
    # model did not expect), so a lone bad fix is still ignored; 0 = off (max_outliers
    # alone)
    confirm_outliers: int = 2
    confirm_cos: float = 0.7  # "the same way": cosine between consecutive innovations
    max_variance_m2: float = 1e10  # any larger position variance counts as divergence

    def __post_init__(self) -> None:
        for name in ("cv_accel_psd_h", "ct_accel_psd_h", "accel_psd_z", "turn_rate_psd",
                     "cv_turn_rate_psd", "init_velocity_sigma_m_s",
                     "init_turn_rate_sigma_rad_s", "velocity_sigma_m_s",
                     "min_measurement_sigma_m", "max_gap_s", "max_age_s", "max_variance_m2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise SettingsError(f"predictor.{name} must be a finite number > 0")
        if not 0 < self.mode_switch_prob < 1 or not 0 < self.gate_prob < 1:
            raise SettingsError("predictor.mode_switch_prob and gate_prob must be in (0, 1)")
        if self.max_outliers < 1:
            raise SettingsError("predictor.max_outliers must be >= 1")
        if self.confirm_outliers < 0 or self.confirm_outliers == 1:
            raise SettingsError("predictor.confirm_outliers must be 0 (off) or >= 2")
        if not -1.0 < self.confirm_cos < 1.0:
            raise SettingsError("predictor.confirm_cos must be in (-1, 1)")


# -- motion models -------------------------------------------------------------------

def _white_noise_block(psd: float, dt: float) -> np.ndarray:
    """Position/velocity covariance of continuous white acceleration over dt."""
    return psd * np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]])


class _Model(KalmanFilter):
    """A filterpy KalmanFilter whose predict() uses a (possibly nonlinear) motion model.

    ``dt`` is set before each predict; the IMM calls ``predict()`` without arguments.
    The measurement is linear (position, optionally velocity), so update() is filterpy's.
    """

    def __init__(self, tuning: FilterTuning, accel_psd_h: float, turn_rate_psd: float):
        super().__init__(dim_x=DIM_X, dim_z=3)
        self.tuning = tuning
        self.accel_psd_h = accel_psd_h
        self.turn_rate_psd = turn_rate_psd
        self.dt = 0.0
        self._q_cache: dict[float, np.ndarray] = {}

    def transition(self, x: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def process_noise(self, dt: float) -> np.ndarray:
        dt = max(dt, 0.0)
        cached = self._q_cache.get(dt)
        if cached is not None:
            return cached
        q = np.zeros((DIM_X, DIM_X))
        for axis, psd in ((0, self.accel_psd_h), (1, self.accel_psd_h),
                          (2, self.tuning.accel_psd_z)):
            block = _white_noise_block(psd, dt)
            idx = [axis, axis + 3]
            q[np.ix_(idx, idx)] = block
        q[_OMEGA, _OMEGA] = self.turn_rate_psd * dt
        if len(self._q_cache) > 64:
            self._q_cache.clear()
        self._q_cache[dt] = q
        return q

    def propagate(self, x: np.ndarray, p: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Mean and covariance after dt (dt < 0 moves the mean back, keeps P)."""
        x_new, jac = self.transition(x, dt)
        if dt <= 0:
            return x_new, p
        p_new = jac @ p @ jac.T + self.process_noise(dt)
        return x_new, 0.5 * (p_new + p_new.T)

    def predict(self, u=None, B=None, F=None, Q=None):  # filterpy's signature
        self.x, self.P = self.propagate(self.x, self.P, self.dt)
        self.x_prior = self.x.copy()
        self.P_prior = self.P.copy()


class _ConstantVelocity(_Model):
    def transition(self, x: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        f = np.eye(DIM_X)
        f[0, 3] = f[1, 4] = f[2, 5] = dt
        return f @ x, f


class _CoordinatedTurn(_Model):
    """Horizontal coordinated turn at the estimated rate omega; CV in z."""

    def transition(self, x: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        vx, vy, w = float(x[3, 0]), float(x[4, 0]), float(x[_OMEGA, 0])
        wt = w * dt
        if abs(wt) > 1e-6:
            s, c = math.sin(wt), math.cos(wt)
            a = s / w  # integral of cos over [0, dt]
            b = (1.0 - c) / w  # integral of sin over [0, dt]
            da = (dt * c * w - s) / w**2
            db = (dt * s * w - (1.0 - c)) / w**2
        else:  # series about omega = 0
            s, c = wt, 1.0 - wt**2 / 2.0
            a = dt - w**2 * dt**3 / 6.0
            b = w * dt**2 / 2.0
            da = -w * dt**3 / 3.0
            db = dt**2 / 2.0 - w**2 * dt**4 / 8.0
        f = np.eye(DIM_X)
        f[0, 3], f[0, 4] = a, -b
        f[1, 3], f[1, 4] = b, a
        f[3, 3], f[3, 4] = c, -s
        f[4, 3], f[4, 4] = s, c
        f[2, 5] = dt
        x_new = f @ x
        jac = f.copy()
        jac[0, _OMEGA] = da * vx - db * vy
        jac[1, _OMEGA] = db * vx + da * vy
        jac[3, _OMEGA] = -dt * s * vx - dt * c * vy
        jac[4, _OMEGA] = dt * c * vx - dt * s * vy
        return x_new, jac


# -- the filters ---------------------------------------------------------------------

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
    def models(self) -> list[_Model]:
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
        return x[_POS, 0].copy(), x[_VEL, 0].copy()

    def covariance(self) -> np.ndarray:
        """The (7, 7) covariance of [x, y, z, vx, vy, vz, omega] at ``last_t_s``."""
        self._require_ready()
        _, p = self._combined()
        return np.array(p, dtype=float)

    def forecast_covariance(self, t_s: float, slot_s: float, steps: int) -> np.ndarray:
        """The filter's propagated (mixed) covariance at t_s + k slot_s, k = 1..steps,
        shape (steps, 7, 7): what ``forecast``'s sigma_m is read from."""
        self._require_ready()
        out = self._propagate_all(_forecast_times(t_s, slot_s, steps))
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
        times = _forecast_times(t_s, slot_s, steps)
        assert self._last_t_s is not None
        out = self._propagate_all(times)
        if out is None:  # divergence while forecasting: restart from the estimate's mean
            pos, vel = self._fallback_state()
            self._restart(pos, vel)
            out = self._propagate_all(times)
            if out is None:
                raise PredictorError("forecast is not finite even after a reset")
        position, sigma, _ = out
        return TargetForecast(t_s=times, position_m=position,
                              sigma_m=np.maximum.accumulate(sigma))

    # internals
    def _require_ready(self) -> None:
        if self._last_t_s is None:
            raise PredictorError("no observation accepted yet")

    def _measurement(self, obs: TargetObservation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        sig = max(float(obs.sigma_m), self.tuning.min_measurement_sigma_m)
        pos = np.asarray(obs.position_m, dtype=float).reshape(3, 1)
        if obs.velocity_m_s is None:
            h = np.zeros((3, DIM_X))
            h[:, _POS] = np.eye(3)
            return pos, h, np.eye(3) * sig**2
        vel = np.asarray(obs.velocity_m_s, dtype=float).reshape(3, 1)
        h = np.zeros((6, DIM_X))
        h[:3, _POS] = np.eye(3)
        h[3:, _VEL] = np.eye(3)
        r = np.diag([sig**2] * 3 + [self.tuning.velocity_sigma_m_s**2] * 3)
        return np.vstack([pos, vel]), h, r

    def _initialise(self, obs: TargetObservation) -> None:
        pos = np.asarray(obs.position_m, dtype=float)
        vel = None if obs.velocity_m_s is None else np.asarray(obs.velocity_m_s, dtype=float)
        self._restart(pos, vel, max(float(obs.sigma_m), self.tuning.min_measurement_sigma_m))
        self._last_t_s = float(obs.t_s)

    def _restart(self, pos: np.ndarray, vel: np.ndarray | None, sigma_m: float = 1.0) -> None:
        tun = self.tuning
        self._build()
        self._outliers = 0
        self._innovations = []
        x = np.zeros((DIM_X, 1))
        x[_POS, 0] = pos
        p = np.zeros(DIM_X)
        p[_POS] = sigma_m**2
        if vel is None:
            p[_VEL] = tun.init_velocity_sigma_m_s**2
        else:
            x[_VEL, 0] = vel
            p[_VEL] = tun.velocity_sigma_m_s**2
        p[_OMEGA] = tun.init_turn_rate_sigma_rad_s**2
        for model in self.models:
            model.x = x.copy()
            model.P = np.diag(p)
        self._sync()

    def _sync(self) -> None:
        """Recompute combined estimates after the models' states were set directly."""

    def _fallback_state(self) -> tuple[np.ndarray, np.ndarray | None]:
        x, _ = self._combined()
        pos, vel = x[_POS, 0], x[_VEL, 0]
        if np.all(np.isfinite(pos)) and np.all(np.isfinite(vel)):
            return pos.copy(), vel.copy()
        for model in self.models:
            if np.all(np.isfinite(model.x[_POS, 0])):
                return model.x[_POS, 0].copy(), None
        return np.zeros(3), None

    def _healthy(self) -> bool:
        x, p = self._combined()
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(p))):
            return False
        diag = np.diag(p)
        return bool(np.all(diag >= 0) and np.all(diag[_POS] < self.tuning.max_variance_m2))

    def _propagate_all(self, times: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        assert self._last_t_s is not None
        models = self.models
        weights = self._weights()
        states = [(m.x.copy(), m.P.copy()) for m in models]
        steps = times.shape[0]
        position = np.empty((steps, 3))
        sigma = np.empty(steps)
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
            position[k] = mean[_POS, 0]
            covariance[k] = cov
            horiz = 0.5 * (cov[:2, :2] + cov[:2, :2].T)
            sigma[k] = math.sqrt(max(float(np.linalg.eigvalsh(horiz)[-1]), 0.0))
        if not np.all(np.isfinite(sigma)):
            return None
        return position, sigma, covariance

    def _advance_weights(self, weights: np.ndarray) -> np.ndarray:
        return weights


class CvKalmanPredictor(KalmanPredictor):
    """Constant-velocity Kalman filter (kind ``cv-kalman``)."""

    kind = "cv-kalman"

    def _build(self) -> None:
        tun = self.tuning
        self._kf = _ConstantVelocity(tun, tun.cv_accel_psd_h, tun.cv_turn_rate_psd)

    @property
    def models(self) -> list[_Model]:
        return [self._kf]

    def _predict(self, dt: float) -> None:
        self._kf.dt = dt
        self._kf.predict()

    def _update(self, z: np.ndarray) -> None:
        self._kf.update(z)

    def _combined(self) -> tuple[np.ndarray, np.ndarray]:
        return self._kf.x, self._kf.P


class ImmPredictor(KalmanPredictor):
    """IMM of constant-velocity and coordinated-turn models (kind ``imm``)."""

    kind = "imm"

    def _build(self) -> None:
        tun = self.tuning
        cv = _ConstantVelocity(tun, tun.cv_accel_psd_h, tun.cv_turn_rate_psd)
        ct = _CoordinatedTurn(tun, tun.ct_accel_psd_h, tun.turn_rate_psd)
        p = tun.mode_switch_prob
        self._transition = np.array([[1.0 - p, p], [p, 1.0 - p]])
        self._imm = IMMEstimator([cv, ct], np.array([0.5, 0.5]), self._transition)

    @property
    def models(self) -> list[_Model]:
        return list(self._imm.filters)

    @property
    def mode_probabilities(self) -> dict[str, float]:
        """Current probability of each model, keyed ``cv`` and ``ct``."""
        return {"cv": float(self._imm.mu[0]), "ct": float(self._imm.mu[1])}

    def _weights(self) -> np.ndarray:
        return np.asarray(self._imm.mu, dtype=float).copy()

    def _advance_weights(self, weights: np.ndarray) -> np.ndarray:
        return weights @ self._transition

    def _predict(self, dt: float) -> None:
        for model in self._imm.filters:
            model.dt = dt
        self._imm.predict()

    def _update(self, z: np.ndarray) -> None:
        self._imm.update(z)
        mu = np.asarray(self._imm.mu, dtype=float)
        if not np.all(np.isfinite(mu)):
            raise np.linalg.LinAlgError("mode probabilities are not finite")
        # Keep each mode alive so the IMM can switch back.
        mu = np.clip(mu, 1e-6, None)
        self._set_mode_probabilities(mu / np.sum(mu))

    def _combined(self) -> tuple[np.ndarray, np.ndarray]:
        return self._imm.x, self._imm.P

    def _set_mode_probabilities(self, mu: np.ndarray) -> None:
        """Set the IMM's mode probabilities and the mixing quantities that follow from
        them (cbar = mu M, omega_ij = M_ij mu_i / cbar_j), through the estimator's
        public attributes only."""
        imm = self._imm
        imm.mu = np.asarray(mu, dtype=float)
        imm.cbar = imm.mu @ imm.M
        imm.omega = imm.M * imm.mu[:, None] / imm.cbar[None, :]

    def _sync(self) -> None:
        self._set_mode_probabilities(np.array([0.5, 0.5]))
        imm = self._imm
        x = sum(w * f.x for w, f in zip(imm.mu, imm.filters, strict=True))
        imm.x = np.array(x, dtype=float)
        imm.P = np.array(sum(w * (f.P + (f.x - x) @ (f.x - x).T)
                             for w, f in zip(imm.mu, imm.filters, strict=True)), dtype=float)


def make_predictor(kind: str, tuning: FilterTuning | None = None) -> KalmanPredictor:
    """A filter for ``kind`` ``imm`` or ``cv-kalman``."""
    if kind == "imm":
        return ImmPredictor(tuning)
    if kind == "cv-kalman":
        return CvKalmanPredictor(tuning)
    raise SettingsError(f"no Kalman predictor for forecast kind {kind!r}; "
                        f"use 'imm' or 'cv-kalman'")


# -- helpers -------------------------------------------------------------------------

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
    return ""


def _forecast_times(t_s: float, slot_s: float, steps: int) -> np.ndarray:
    if not (math.isfinite(t_s) and math.isfinite(slot_s) and slot_s > 0):
        raise PredictorError("forecast needs a finite t_s and slot_s > 0")
    if not (isinstance(steps, int | np.integer) and steps >= 1):
        raise PredictorError(f"forecast steps must be an integer >= 1, got {steps!r}")
    return t_s + slot_s * np.arange(1, int(steps) + 1)


# -- the planner-only closed loop's forecast source ------------------------------------

class TargetForecaster:
    """Forecasts of a simulated target for the planner-only closed loop.

    ``imm`` / ``cv-kalman``: before each forecast the filter is fed one measurement per
    slot of the true target (truth + N(0, measurement_sigma_m^2) on each of x, y, z) at
    times on the slot grid up to t_s, then predicts. Feeding starts at
    max(0, t_s - warmup_s) on the first call.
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
                 tuning: FilterTuning | None = None, warmup_s: float = 20.0) -> None:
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
        times = _forecast_times(t_s, slot_s, steps)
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
            result = self.predictor.update(TargetObservation(t_s=t, position_m=noisy,
                                                             sigma_m=sigma))
            if not result.used:
                self.rejected[result.status] = self.rejected.get(result.status, 0) + 1
            self._fed_t_s = t
            t += slot_s
