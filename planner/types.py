"""Plain typed values passed between the planner's blocks.

Frame: the paper's local frame, x east, y north, z up, metres about the home origin.
Arrays of 3-vectors are (x_m, y_m, z_m) rows.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class MonitorState:
    """The monitor at the start of a slot."""

    t_s: float
    position_m: np.ndarray  # (3,)
    velocity_m_s: np.ndarray  # (3,)
    battery_j: float


@dataclass(frozen=True)
class TargetObservation:
    """One measurement of the target's position (and optionally velocity)."""

    t_s: float
    position_m: np.ndarray  # (3,)
    sigma_m: float = 1.0
    velocity_m_s: np.ndarray | None = None
    # 1-sigma of each velocity component, m/s; None: the filter's velocity_sigma_m_s
    velocity_sigma_m_s: float | None = None


@dataclass(frozen=True)
class TargetForecast:
    """Predicted target positions at the ends of the next L slots."""

    t_s: np.ndarray  # (L,)
    position_m: np.ndarray  # (L, 3)
    sigma_m: np.ndarray  # (L,) 1-sigma horizontal position uncertainty
    # The filter's forecasts also state the spread under an unknown turn (planner/
    # forecast_spread.py); None where the source states none (the noise models):
    # (L,) 1-sigma, widest horizontal axis, the filter's and the turn-rate's together
    spread_m: np.ndarray | None = None
    covariance_m2: np.ndarray | None = None  # (L, 2, 2) horizontal covariance of spread_m
    turn_mean_m: np.ndarray | None = None  # (L, 3) the position averaged over turn rates


@dataclass(frozen=True)
class Plan:
    """A planned trajectory over the horizon: states 0..L (0 = now), accelerations 0..L-1."""

    position_m: np.ndarray  # (L + 1, 3)
    velocity_m_s: np.ndarray  # (L + 1, 3)
    accel_m_s2: np.ndarray  # (L, 3)

    @property
    def horizon(self) -> int:
        return int(self.accel_m_s2.shape[0])


class PlanStatus(enum.Enum):
    """Outcome of one slot's SCA. Every status but FALLBACK and REJOIN returns an iterate
    that a subproblem solved (feasible for that convex inner approximation)."""

    CONVERGED = "converged"  # SCA met its tolerance
    MAX_ITER = "max_iter"  # iteration cap reached; best iterate returned
    DEADLINE = "deadline"  # time budget spent; best iterate returned
    SOLVER_FAILED = "solver_failed"  # a later subproblem failed; the best iterate returned
    FALLBACK = "fallback"  # no solve succeeded; shifted previous plan returned
    REJOIN = "rejoin"  # far outside the band: the guidance plan of planner/rejoin.py


@dataclass(frozen=True)
class PlanResult:
    status: PlanStatus
    plan: Plan
    objective_j: float  # surrogate objective of the returned iterate (19)
    energy_j: float  # planned propulsion energy over the horizon (surrogate)
    disguise_m2: float  # sum of f_t over the horizon (exact (3))
    iterations: int
    solve_time_s: float  # wall time of the whole SCA loop, modelling included
    solver_time_s: float  # of which inside the conic solver
    slack_dist_m: float  # max elastic slack used on the distance band
    slack_energy_j: float  # elastic slack used on the reserve constraint
    objective_history: tuple[float, ...] = field(default_factory=tuple)
    message: str = ""
    grid_stages: int = 0  # stages of the grid the slot was planned on (0: not the SCA's)
    shed_level: int = 0  # load-shedding level: 0 = the grid in force, > 0 = coarser

    @property
    def ok(self) -> bool:
        return self.status is not PlanStatus.FALLBACK


@dataclass
class MissionLog:
    """A closed-loop mission, one row per slot plus the end state (row K).

    Row k is the state at the start of slot k (t_s = k * slot_s); accel_m_s2[k] is
    the acceleration applied during slot k; the last row is the end state, whose
    acceleration is zero and for which no energy is counted.
    """

    slot_s: float
    t_s: np.ndarray  # (K + 1,)
    position_m: np.ndarray  # (K + 1, 3)
    velocity_m_s: np.ndarray  # (K + 1, 3)
    accel_m_s2: np.ndarray  # (K + 1, 3)
    target_m: np.ndarray  # (K + 1, 3) TRUE target position
    battery_j: np.ndarray  # (K + 1,) from the exact model
    battery_no_harvest_j: np.ndarray  # (K + 1,) same flight, no harvesting
    power_w: np.ndarray  # (K,) exact propulsion power per slot
    harvest_w: np.ndarray  # (K,) exact harvest per slot
    results: list[PlanResult] = field(default_factory=list)  # (K,)
    notes: list[str] = field(default_factory=list)  # warnings, for people
    # True when the reserve could not be kept: the outlook estimate said so, or a plan
    # needed reserve slack (the notes say why, in words)
    reserve_unreachable: bool = False
    seed: int | None = None  # the forecast seed the mission used
    # The state the slot loop itself integrated (planner.mission.advance, one slot at a
    # time), rows 0..K: the independent record summary.model_check compares the
    # vectorised booking above against. None when the log was not flown slot by slot.
    position_loop_m: np.ndarray | None = None  # (K + 1, 3)
    battery_loop_j: np.ndarray | None = None  # (K + 1,)

    @property
    def slots(self) -> int:
        return int(self.power_w.shape[0])
