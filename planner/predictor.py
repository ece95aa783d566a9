"""Target prediction, the public face: the Kalman filters (``cv-kalman``, ``imm``) and the
paper's noise forecasts, re-exported from the modules that hold them by job
(docs/manoeuvres.md, *The target filters*).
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
