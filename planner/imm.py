"""The interacting-multiple-model filter (kind ``imm``): filterpy's ``IMMEstimator``
mixing the constant-velocity model with the coordinated-turn model, on the common
screening and forecasting of planner/kalman.py; and ``make_predictor``, the filters'
factory by kind.
"""

from __future__ import annotations

import numpy as np
from filterpy.kalman import IMMEstimator

from planner.filter_models import ConstantVelocity, CoordinatedTurn, FilterTuning, MotionModel
from planner.kalman import CvKalmanPredictor, KalmanPredictor
from planner.settings import SettingsError


class ImmPredictor(KalmanPredictor):
    """IMM of constant-velocity and coordinated-turn models (kind ``imm``)."""

    kind = "imm"

    def _build(self) -> None:
        tun = self.tuning
        cv = ConstantVelocity(tun, tun.cv_accel_psd_h, tun.cv_turn_rate_psd)
        ct = CoordinatedTurn(tun, tun.ct_accel_psd_h, tun.turn_rate_psd)
        p = tun.mode_switch_prob
        self._transition = np.array([[1.0 - p, p], [p, 1.0 - p]])
        self._imm = IMMEstimator([cv, ct], np.array([0.5, 0.5]), self._transition)

    @property
    def models(self) -> list[MotionModel]:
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

