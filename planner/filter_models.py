"""The Kalman filters' state layout, tuning and motion models (constant velocity,
coordinated turn), as filterpy ``KalmanFilter`` subclasses whose predict() integrates
the model over the ``dt`` set before it. Pure computation. Frame: x east, y north, z up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import KalmanFilter

from planner.settings import SettingsError

# State [x, y, z, vx, vy, vz, omega]; omega: horizontal turn rate, rad/s, positive
# counter-clockwise seen from above (the CV model carries it unchanged).
DIM_X = 7
POS = slice(0, 3)
VEL = slice(3, 6)
OMEGA = 6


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
    velocity_sigma_m_s: float = 1.0  # noise of an observed velocity that states none
    min_velocity_sigma_m_s: float = 0.05  # floor on an observation's velocity_sigma_m_s
    use_velocity: bool = True  # fuse an observation's velocity; False: its position only
    min_measurement_sigma_m: float = 0.05  # floor on an observation's sigma_m
    # The forecast's spread under an unknown turn (planner/forecast_spread.py): 1-sigma of
    # the turn rate about the filter's estimate, rad/s; it widens spread_m, not sigma_m
    forecast_turn_rate_sigma_rad_s: float = 0.15
    forecast_spread: bool = True  # compute spread_m and covariance_m2 (False: a caller
    # that never reads them, such as the daemon's loop, skips their cost each slot)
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
                     "init_turn_rate_sigma_rad_s", "velocity_sigma_m_s", "min_velocity_sigma_m_s",
                     "min_measurement_sigma_m", "max_gap_s", "max_age_s", "max_variance_m2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise SettingsError(f"predictor.{name} must be a finite number > 0")
        rate = self.forecast_turn_rate_sigma_rad_s
        if not (math.isfinite(rate) and rate >= 0):
            raise SettingsError("predictor.forecast_turn_rate_sigma_rad_s must be finite "
                                "and >= 0")
        if not 0 < self.mode_switch_prob < 1 or not 0 < self.gate_prob < 1:
            raise SettingsError("predictor.mode_switch_prob and gate_prob must be in (0, 1)")
        if self.max_outliers < 1:
            raise SettingsError("predictor.max_outliers must be >= 1")
        if self.confirm_outliers < 0 or self.confirm_outliers == 1:
            raise SettingsError("predictor.confirm_outliers must be 0 (off) or >= 2")
        if not -1.0 < self.confirm_cos < 1.0:
            raise SettingsError("predictor.confirm_cos must be in (-1, 1)")



def _white_noise_block(psd: float, dt: float) -> np.ndarray:
    """Position/velocity covariance of continuous white acceleration over dt."""
    return psd * np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]])


class MotionModel(KalmanFilter):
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
        q[OMEGA, OMEGA] = self.turn_rate_psd * dt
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


class ConstantVelocity(MotionModel):
    def transition(self, x: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        f = np.eye(DIM_X)
        f[0, 3] = f[1, 4] = f[2, 5] = dt
        return f @ x, f


class CoordinatedTurn(MotionModel):
    """Horizontal coordinated turn at the estimated rate omega; CV in z."""

    def transition(self, x: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        vx, vy, w = float(x[3, 0]), float(x[4, 0]), float(x[OMEGA, 0])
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
        jac[0, OMEGA] = da * vx - db * vy
        jac[1, OMEGA] = db * vx + da * vy
        jac[3, OMEGA] = -dt * s * vx - dt * c * vy
        jac[4, OMEGA] = dt * c * vx - dt * s * vy
        return x_new, jac

