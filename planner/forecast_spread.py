"""The forecast's spread under an unknown turn: the target's present state flown at turn
rates drawn about the filter's estimate (Gauss-Hermite points, coordinated turns), added
to the filter's own propagated covariance; and how far into the horizon a forecast can be
trusted against a tolerance (``trusted_slots``). Pure computation.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.polynomial.hermite_e import hermegauss

from planner.types import TargetForecast

# Five points integrate a polynomial in omega of degree 9 exactly: the spread of a turn
# of up to about two radians over the lead (beyond, it is an estimate, still symmetric).
_NODES, _WEIGHTS = hermegauss(5)
_WEIGHTS = _WEIGHTS / np.sum(_WEIGHTS)


def turn_points(position_m: np.ndarray, velocity_m_s: np.ndarray, omega_rad_s: float,
                turn_rate_sigma_rad_s: float, lead_s: np.ndarray) -> np.ndarray:
    """Positions (n_points, L, 3) of the target flying coordinated turns at the rates
    omega + sigma * node from ``position_m`` with ``velocity_m_s`` (CV in z)."""
    lead = np.asarray(lead_s, dtype=float).reshape(1, -1)
    w = (float(omega_rad_s) + float(turn_rate_sigma_rad_s) * _NODES).reshape(-1, 1)
    wt = w * lead
    small = np.abs(wt) < 1e-6
    w_safe = np.where(np.abs(w) < 1e-12, 1.0, w)
    a = np.where(small, lead * (1.0 - wt**2 / 6.0), np.sin(wt) / w_safe)  # int cos
    b = np.where(small, lead * wt / 2.0, (1.0 - np.cos(wt)) / w_safe)  # int sin
    vx, vy, vz = (float(c) for c in velocity_m_s)
    out = np.empty((w.shape[0], lead.shape[1], 3))
    out[..., 0] = position_m[0] + a * vx - b * vy
    out[..., 1] = position_m[1] + b * vx + a * vy
    out[..., 2] = position_m[2] + lead * vz
    return out


def turn_spread(position_m: np.ndarray, velocity_m_s: np.ndarray, omega_rad_s: float,
                turn_rate_sigma_rad_s: float, lead_s: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """(mean_m (L, 3), covariance_m2 (L, 2, 2)): the turn-averaged position and the
    horizontal covariance of the positions over the turn-rate distribution."""
    pts = turn_points(position_m, velocity_m_s, omega_rad_s, turn_rate_sigma_rad_s, lead_s)
    mean = np.tensordot(_WEIGHTS, pts, axes=1)
    d = pts[..., :2] - mean[None, :, :2]
    cov = np.einsum("j,jli,jlk->lik", _WEIGHTS, d, d)
    return mean, cov


def spread_sigma_m(covariance_m2: np.ndarray) -> np.ndarray:
    """1-sigma along the widest axis of each (2, 2) covariance, made non-decreasing."""
    cov = 0.5 * (covariance_m2 + np.swapaxes(covariance_m2, -1, -2))
    top = np.linalg.eigvalsh(cov)[..., -1]
    return np.maximum.accumulate(np.sqrt(np.maximum(top, 0.0)))


def trusted_slots(forecast: TargetForecast, tolerance_m: float, sigmas: float = 2.0) -> int:
    """The number of leads, from the first, whose ``sigmas``-sigma spread stays within
    ``tolerance_m`` (the whole horizon when the forecast states no spread): how far the
    plan can rely on the forecast against, say, the band's slack."""
    if not (math.isfinite(tolerance_m) and tolerance_m >= 0 and sigmas >= 0):
        raise ValueError("trusted_slots: tolerance_m and sigmas must be finite and >= 0")
    spread = forecast.spread_m if forecast.spread_m is not None else forecast.sigma_m
    over = np.nonzero(sigmas * np.asarray(spread, dtype=float) > tolerance_m)[0]
    return int(over[0]) if over.size else int(len(forecast.t_s))


def band_trust_weights(forecast: TargetForecast, tolerance_m: float, sigmas: float = 2.0,
                       floor: float = 0.05) -> np.ndarray:
    """Per lead, the share (floor..1) of the band's slack penalty a plan should pay
    there: 1 while the ``sigmas``-sigma spread is within ``tolerance_m``, then
    (tolerance / spread)^2, so the plan does not commit to where the forecast is a guess."""
    if not 0.0 <= floor <= 1.0:
        raise ValueError("band_trust_weights: floor must be in [0, 1]")
    spread = forecast.spread_m if forecast.spread_m is not None else forecast.sigma_m
    wide = sigmas * np.asarray(spread, dtype=float)
    trusted_slots(forecast, tolerance_m, sigmas)  # the same argument checks
    with np.errstate(divide="ignore"):
        ratio = np.where(wide > tolerance_m, tolerance_m / np.maximum(wide, 1e-12), 1.0)
    return np.clip(ratio**2, floor, 1.0)
