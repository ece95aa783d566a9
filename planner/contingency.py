"""Contingency (scenario) MPC against a target that manoeuvres without warning: the
main plan of subproblem (19) plus one branch plan per manoeuvre the forecast cannot know
yet, each keeping the band about its own target path (docs/manoeuvres.md, *What is there*).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from planner.settings import PlannerSettings
from planner.subproblem_data import EDGE
from planner.taylor import distance_tangent, norm_tangent

MOVING_TURNS_DEG = (90.0, -90.0, 135.0, -135.0, 180.0)  # plus a stop
HOVER_TURNS_DEG = (0.0, 90.0, -90.0, 180.0, 135.0, -135.0)
BRANCH_COUNT = 6
HOVER_SPEED_M_S = 1.0  # below this the target is taken to hover
# how late the branches assume a manoeuvre shows in the forecast: they share the main
# plan's accelerations over this time. Optimistic for a turn at speed (the forecast
# follows one 0.6-1.4 s late, measured), and kept so: see HOVER_SET_OFF_LEAD_S
DETECTION_DELAY_S = 0.4
# A hovering target's set-off branches start this far into the set-off: with the shared
# slots, the set-off known 1.0 s late, the measured median. Turns keep 0.4 s, since a sharp
# turn known late cannot be recovered inside the band (docs/manoeuvres.md).
HOVER_SET_OFF_LEAD_S = 0.6
# the branches' band: [d_min, BRANCH_REACH d_max], its far slack at BRANCH_PENALTY_SHARE
# of the main band's penalty (the main band comes first). 1.0: a branch keeps the band
# itself, so the monitor waits closer to a hovering target (docs/manoeuvres.md).
BRANCH_REACH = 1.0
BRANCH_PENALTY_SHARE = 0.25
# ... and its slack under d_min at BRANCH_CLOSE_PENALTY_SHARE: too close to a target that
# turned towards the monitor is a collision risk, not a lost view (docs/manoeuvres.md).
BRANCH_CLOSE_PENALTY_SHARE = 4.0
BRANCH_STEP_SLOTS = 2  # a branch's acceleration is held this many slots after the shared ones
# At its end a branch should fly its target's velocity (within BRANCH_MATCH_TOL_M_S;
# a stopped target: within the monitor's v_min + BRANCH_MATCH_TOL_M_S, a loiter), so it
# ends where the monitor can stay rather than at the band's edge still drifting out;
# each m/s beyond is penalised BRANCH_MATCH_PENALTY_J_PER_M_S.
# The main plan's band over the branches' span weighs this much more (so a branch that
# cannot keep its band never pulls the plan the monitor flies out of the band)
MAIN_NEAR_EXTRA = 4.0
BRANCH_MATCH_TOL_M_S = 1.0
BRANCH_MATCH_PENALTY_J_PER_M_S = 50.0


def branch_slots(settings: PlannerSettings, horizon: int) -> int:
    """Length of each branch, slots (robust_lead_s, at least 2, at most the horizon)."""
    return max(2, min(horizon, int(math.floor(settings.robust_lead_s / settings.slot_s
                                              + 1e-9))))


def shared_slots(settings: PlannerSettings, branch_len: int,
                 delay_s: float = DETECTION_DELAY_S) -> int:
    """Accelerations every branch shares with the main plan (at least the first)."""
    n = int(math.ceil(delay_s / settings.slot_s - 1e-9))
    return max(1, min(branch_len - 1, n))


def _rotate(v: np.ndarray, deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def branch_targets(target_m: np.ndarray, slot_s: float, branch_len: int,
                   last_velocity_m_s: np.ndarray | None = None,
                   lead_slots: np.ndarray | None = None,
                   cruise_speed_m_s: float = 0.0,
                   hover_lead_s: float = HOVER_SET_OFF_LEAD_S) -> tuple[np.ndarray, np.ndarray]:
    """Target positions (BRANCH_COUNT, rows, 3) of the branches at leads 1..branch_len
    (or at ``lead_slots``, in slots), and the horizontal velocity the forecast gives now
    (for the caller's memory of the last heading and the cruise speed).

    ``target_m`` is the forecast b_1..b_L (L >= 2). The present position p0 is b_1
    extrapolated back one slot; altitudes follow the forecast. A branch flies at the
    larger of the present speed and ``cruise_speed_m_s`` (a slowing or hovering target
    may set off again at the speed it flew). A hovering target's heading is that of
    ``last_velocity_m_s``, whose speed also counts as a cruise speed; its branches are
    ``hover_lead_s`` into their set-off already (a set-off shows late in the forecast)."""
    b = np.asarray(target_m, dtype=float)
    v = (b[1, :2] - b[0, :2]) / slot_s
    p0 = b[0, :2] - v * slot_s
    leads = (np.arange(1, branch_len + 1) if lead_slots is None
             else np.asarray(lead_slots, dtype=int))
    tau = slot_s * leads
    z = b[np.clip(leads - 1, 0, b.shape[0] - 1), 2]
    out = np.empty((BRANCH_COUNT, leads.size, 3))
    out[:, :, 2] = z
    speed = float(np.linalg.norm(v))
    if speed >= HOVER_SPEED_M_S:
        turns, heading = MOVING_TURNS_DEG, v / speed
    else:
        turns, heading = HOVER_TURNS_DEG, np.zeros(2)
        tau = tau + float(hover_lead_s)
        if last_velocity_m_s is not None:
            last = np.asarray(last_velocity_m_s, dtype=float)[:2]
            norm = float(np.linalg.norm(last))
            if norm > 0.0:
                heading = last / norm
                cruise_speed_m_s = max(cruise_speed_m_s, norm)
    cruise = max(speed, float(cruise_speed_m_s))
    for j, deg in enumerate(turns):
        out[j, :, :2] = p0 + tau[:, None] * (cruise * _rotate(heading, deg))[None, :]
    if len(turns) < BRANCH_COUNT:
        out[len(turns), :, :2] = p0  # stops on the spot
    return out, v


@dataclass
class _Branch:
    A: cp.Variable  # coarse accelerations after the shared slots
    V: cp.Variable  # velocities at the coarse nodes
    Q: cp.Variable  # positions at the coarse nodes (relative to q0)
    s: cp.Variable  # slack over d_max: the shared slots, then the coarse nodes
    s_lo: cp.Variable  # slack under d_min, same rows
    B: cp.Parameter  # the branch's target at the shared slots and the coarse nodes
    N: cp.Parameter  # lower-edge tangent normals, same rows
    nb: cp.Parameter
    U: cp.Parameter | None  # unit vectors of the reference velocities (fixed wing)
    v_end: cp.Parameter  # the branch target's velocity at the branch's end
    tol: cp.Parameter  # how far from it the end velocity may be without a penalty


class Branches:
    """The branch variables, constraints and parameters inside one SubProblem.

    A branch starts from the main plan's state after the ``n_shared`` shared slots
    (so its first accelerations are the main plan's: non-anticipativity), then flies
    ``n_coarse`` steps of BRANCH_STEP_SLOTS slots each with one acceleration per step
    (a coarser grid keeps the program small; piecewise-constant accelerations on it
    are a subset of what the monitor can fly, so a branch is never optimistic)."""

    def __init__(self, sub, cons: list, a_max: float, v_max: float) -> None:
        st = sub.settings
        self.settings = st
        self.H = H = branch_slots(st, sub.L)
        self.n_shared = n_s = shared_slots(st, H, DETECTION_DELAY_S)
        m = max(1, int(BRANCH_STEP_SLOTS))
        self.n_coarse = n_c = max(1, int(math.ceil((H - n_s) / m)))
        self.fixed_wing = sub.airframe == "fixed-wing"
        af = sub.vehicle.airframe
        dt = sub._dt
        self.dt, self.dtc = dt, m * dt
        # leads (slots) of the branch rows: the shared slots, then the coarse nodes
        self.lead_slots = np.concatenate([np.arange(1, n_s + 1),
                                          n_s + m * np.arange(1, n_c + 1)])
        rows = n_s + n_c
        dtc = self.dtc
        q_s = cp.reshape(sub.Q[n_s - 1], (1, 3), order="C")  # main plan after n_s slots
        v_s = cp.reshape(sub.V[n_s - 1], (1, 3), order="C")
        self.branches: list[_Branch] = []
        slack_terms, close_terms, match_terms = [], [], []
        d_hi = BRANCH_REACH * st.d_max_m - EDGE
        for j in range(BRANCH_COUNT):
            A = cp.Variable((n_c, 3), name=f"br{j}_a")
            V = cp.Variable((n_c, 3), name=f"br{j}_v")
            Q = cp.Variable((n_c, 3), name=f"br{j}_q")
            s = cp.Variable(rows, nonneg=True, name=f"br{j}_s")
            s_lo = cp.Variable(rows, nonneg=True, name=f"br{j}_slo")
            B = cp.Parameter((rows, 3), name=f"br{j}_b")
            N = cp.Parameter((rows, 3), name=f"br{j}_n")
            nb = cp.Parameter(rows, name=f"br{j}_nb")
            v_prev = cp.vstack([v_s, V[:-1]]) if n_c > 1 else v_s
            q_prev = cp.vstack([q_s, Q[:-1]]) if n_c > 1 else q_s
            pos = cp.vstack([sub.Q[:n_s], Q])  # every row of the branch
            cons += [V == v_prev + dtc * A, Q == q_prev + dtc * v_prev + 0.5 * dtc**2 * A,
                     cp.norm(A, 2, axis=1) <= a_max - 0.1 * EDGE,
                     cp.norm(V, 2, axis=1) <= v_max - EDGE,
                     cp.norm(pos - B, 2, axis=1) <= d_hi + s,
                     cp.sum(cp.multiply(N, pos), axis=1) - nb >= st.d_min_m + EDGE - s_lo,
                     Q[:, 2] >= sub.zmin, Q[:, 2] <= sub.zmax]
            U = None
            if self.fixed_wing:
                U = cp.Parameter((n_c, 3), name=f"br{j}_u")
                gamma = cp.sum(cp.multiply(U, V), axis=1)  # <= |v|: (15a)
                cons += [gamma >= af.v_min_m_s + EDGE,
                         V[:, 2] <= (af.sin_climb_max - 0.1 * EDGE) * gamma,
                         -V[:, 2] <= (af.sin_dive_max - 0.1 * EDGE) * gamma]
            v_end = cp.Parameter(3, name=f"br{j}_vend")
            tol = cp.Parameter(nonneg=True, name=f"br{j}_tol")
            self.branches.append(_Branch(A, V, Q, s, s_lo, B, N, nb, U, v_end, tol))
            slack_terms.append(cp.sum(s))
            close_terms.append(cp.sum(s_lo))
            match_terms.append(cp.pos(cp.norm(V[-1] - v_end, 2) - tol))
        self.v_min = af.v_min_m_s if self.fixed_wing else 0.0
        # in objective units (J) once multiplied by the band's slack penalty (problem.py)
        self.slack_sum = (BRANCH_PENALTY_SHARE * cp.sum(cp.hstack(slack_terms))
                          + BRANCH_CLOSE_PENALTY_SHARE * cp.sum(cp.hstack(close_terms))
                          + MAIN_NEAR_EXTRA * cp.sum(sub.s_d[:H])
                          + (BRANCH_MATCH_PENALTY_J_PER_M_S / st.slack_penalty_dist_per_m)
                          * cp.sum(cp.hstack(match_terms)))
        self._ref_accel: np.ndarray | None = None  # (BRANCH_COUNT, n_coarse, 3) last solve
        self._last_moving_v: np.ndarray | None = None
        self._cruise_m_s = 0.0  # the largest target speed seen (reset() forgets it)
        self.targets_m: np.ndarray | None = None  # absolute, rows as lead_slots

    def set(self, q0: np.ndarray, v0: np.ndarray, target_abs_m: np.ndarray,
            ref_position_m: np.ndarray, ref_velocity_m_s: np.ndarray) -> None:
        """Parameter values for one solve. ``ref_*`` are the main plan's reference
        (rows 0..L, absolute); positions go in relative to q0."""
        n_s, n_c, dtc = self.n_shared, self.n_coarse, self.dtc
        targets, v_now = branch_targets(target_abs_m, self.dt, 0, self._last_moving_v,
                                        lead_slots=self.lead_slots,
                                        cruise_speed_m_s=self._cruise_m_s)
        speed = float(np.linalg.norm(v_now))
        if speed >= HOVER_SPEED_M_S:
            self._last_moving_v = v_now
        self._cruise_m_s = max(self._cruise_m_s, speed)
        self.targets_m = targets
        ref = self._ref_accel
        if ref is None:
            ref = np.zeros((BRANCH_COUNT, n_c, 3))
        q_start = np.asarray(ref_position_m[n_s], float) - q0
        v_start = np.asarray(ref_velocity_m_s[n_s], float)
        q_shared = np.asarray(ref_position_m[1:n_s + 1], float) - q0
        for j, br in enumerate(self.branches):
            q, v = q_start.copy(), v_start.copy()
            qs, vs = np.empty((n_c, 3)), np.empty((n_c, 3))
            for k in range(n_c):
                q = q + v * dtc + 0.5 * ref[j, k] * dtc**2
                v = v + ref[j, k] * dtc
                qs[k], vs[k] = q, v
            b = targets[j] - q0
            br.B.value = b
            n, minus_nb = distance_tangent(np.vstack([q_shared, qs]), b)
            br.N.value, br.nb.value = n, -minus_nb
            if br.U is not None:
                br.U.value = norm_tangent(vs)[0]
            lead = self.lead_slots
            v_end = np.zeros(3)
            v_end[:2] = (targets[j, -1, :2] - targets[j, -2, :2]) / (
                self.dt * (lead[-1] - lead[-2]))
            br.v_end.value = v_end
            stopped = float(np.linalg.norm(v_end)) < HOVER_SPEED_M_S
            br.tol.value = BRANCH_MATCH_TOL_M_S + (self.v_min if stopped else 0.0)

    def store(self, accel: list[np.ndarray] | np.ndarray | None) -> None:
        """Keep the solved branch accelerations as the next reference (the next slot
        starts one slot later on the same coarse steps: close enough for a tangent)."""
        self._ref_accel = None if accel is None else np.array(accel, dtype=float)

    def reference(self) -> np.ndarray | None:
        """The branch accelerations the next solve linearises at (for ``store``)."""
        return None if self._ref_accel is None else self._ref_accel.copy()

    def reset(self) -> None:
        self._ref_accel = None
        self._last_moving_v = None
        self._cruise_m_s = 0.0


def recovery_displacement_m(turn_deg: float, speed_m_s: float, a_max_m_s2: float,
                            delay_s: float = 0.0) -> float:
    """The least distance the monitor's position relative to the target moves after the
    target turns by ``turn_deg`` at ``speed_m_s`` (0 m/s after: a stop, use
    ``turn_deg = None`` via ``stop_displacement_m``), the monitor flying the target's
    velocity before it and reacting ``delay_s`` late with at most ``a_max_m_s2``.

    In the target's new frame the turn gives the monitor a relative velocity
    dv = 2 U sin(turn / 2); it drifts dv * delay_s, then cancelling dv with |a| <= a_max
    moves it at least dv^2 / (2 a_max) further along dv (the acceleration along dv is at
    most a_max). The monitor can keep the band only if this fits in the band."""
    dv = 2.0 * speed_m_s * abs(math.sin(math.radians(turn_deg) / 2.0))
    return dv * delay_s + dv * dv / (2.0 * a_max_m_s2)


def stop_displacement_m(speed_m_s: float, a_max_m_s2: float, delay_s: float = 0.0) -> float:
    """``recovery_displacement_m`` for a target that stops dead (dv = U)."""
    return speed_m_s * delay_s + speed_m_s**2 / (2.0 * a_max_m_s2)


def longest_chord_m(d_min_m: float, d_max_m: float, reach_m: float | None = None) -> float:
    """The longest straight segment inside the distance band's outer sphere (radius
    ``reach_m``, default d_max) that keeps d_min from its centre: 2 sqrt(R^2 - d_min^2).
    A recovery displacement longer than this leaves the band whatever the start."""
    r = d_max_m if reach_m is None else reach_m
    return 2.0 * math.sqrt(max(r * r - d_min_m * d_min_m, 0.0))


# Re-planning on a manoeuvre: when the forecast's present velocity changes by more
# than MANOEUVRE_DV_M_S from one slot to the next (a turn, a stop or a restart of the
# filter), the planner runs up to MANOEUVRE_SCA_ITER SCA iterations per slot (still
# within its time budget) for MANOEUVRE_HOLD_SLOTS slots: one real-time iteration from
# a plan made for the old heading is far from the new optimum.
MANOEUVRE_DV_M_S = 2.0
MANOEUVRE_SCA_ITER = 4
MANOEUVRE_HOLD_SLOTS = 5


class ManoeuvreDetector:
    """Flags the slots after a jump of the forecast's present velocity."""

    def __init__(self, slot_s: float) -> None:
        self.slot_s = float(slot_s)
        self._v: np.ndarray | None = None
        self._hold = 0

    def update(self, target_m: np.ndarray) -> bool:
        """Feed one slot's forecast (L, 3); True while re-planning harder."""
        b = np.asarray(target_m, dtype=float)
        v = (b[1, :2] - b[0, :2]) / self.slot_s
        if self._v is not None and float(np.linalg.norm(v - self._v)) > MANOEUVRE_DV_M_S:
            self._hold = MANOEUVRE_HOLD_SLOTS
        elif self._hold > 0:
            self._hold -= 1
        self._v = v
        return self._hold > 0

    def reset(self) -> None:
        self._v = None
        self._hold = 0
