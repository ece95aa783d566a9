"""Target prediction, the public face: filterpy Kalman filters, the IMM, and the paper's
noisy forecast models. Pure computation, no I/O. Frame: x east, y north, z up, metres.
The code lives by job in planner/filter_models.py (state, tuning, motion models),
planner/kalman.py (screening, gate, forecast; ``cv-kalman``), planner/imm.py (``imm``)
and planner/forecasters.py (the planner-only closed loop's forecasts).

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

``spread_m`` / ``covariance_m2`` / ``turn_mean_m`` of a filter's forecast add the spread
under an unknown turn to that covariance (planner/forecast_spread.py); ``sigma_m`` does
not include it. An observation's velocity is fused with its position when it carries
one (its own ``velocity_sigma_m_s`` or the tuning's), unless ``use_velocity`` is off.

``TargetForecaster`` is the planner-only closed loop's source of forecasts: it wraps
a filter fed with simulated measurements of the true target, or one of the paper's
noise models (``truth-noise``, ``growing-noise``, ``perfect``).
"""

from planner.filter_models import FilterTuning
from planner.forecasters import TargetForecaster
from planner.imm import ImmPredictor, make_predictor
from planner.kalman import (
    CvKalmanPredictor,
    KalmanPredictor,
    PredictorError,
    UpdateResult,
    UpdateStatus,
)

__all__ = [
    "CvKalmanPredictor", "FilterTuning", "ImmPredictor", "KalmanPredictor", "PredictorError",
    "TargetForecaster", "UpdateResult", "UpdateStatus", "make_predictor",
]
