"""The planner's time grid: the stages subproblem (19) plans on, and the exact maps
between its stages and the uniform slot grid of the returned plan (docs/planner.md)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def graded_stage_slots(horizon: int, fine_slots: int, coarse_slots: int) -> np.ndarray:
    """Slots per stage of the graded grid over ``horizon`` slots (the last stage is cut
    to end on the horizon)."""
    if horizon < 1 or fine_slots < 1 or coarse_slots < 1:
        raise ValueError("horizon, fine_slots and coarse_slots must be >= 1")
    out = []
    start = 0
    while start < horizon:
        n = min(coarse_slots, 1 + start // fine_slots, horizon - start)
        out.append(n)
        start += n
    return np.asarray(out, dtype=int)


@dataclass(frozen=True)
class Grid:
    """Stages of ``slots[k]`` slots of ``slot_s`` each; ``slots`` sums to the horizon."""

    slot_s: float
    slots: np.ndarray  # (N,) int >= 1, slots[0] == 1 (the executed slot stays one slot)

    def __post_init__(self) -> None:
        n = np.asarray(self.slots, dtype=int)
        if n.ndim != 1 or n.size < 2 or np.any(n < 1) or n[0] != 1:
            raise ValueError("a grid needs >= 2 stages of >= 1 slot, the first of one slot")
        object.__setattr__(self, "slots", n)

    @classmethod
    def uniform(cls, horizon: int, slot_s: float) -> Grid:
        return cls(slot_s, np.ones(int(horizon), dtype=int))

    @classmethod
    def graded(cls, horizon: int, slot_s: float, fine_slots: int, coarse_slots: int) -> Grid:
        return cls(slot_s, graded_stage_slots(int(horizon), fine_slots, coarse_slots))

    @property
    def stages(self) -> int:
        return int(self.slots.size)

    @property
    def horizon(self) -> int:
        return int(self.slots.sum())

    @property
    def is_uniform(self) -> bool:
        return bool(np.all(self.slots == 1))

    @property
    def duration_s(self) -> np.ndarray:
        """(N,) stage lengths, s."""
        return self.slot_s * self.slots.astype(float)

    @property
    def end_slot(self) -> np.ndarray:
        """(N,) the uniform state index (1..L) at each stage's end."""
        return np.cumsum(self.slots)

    @property
    def stage_of_slot(self) -> np.ndarray:
        """(L,) the stage each uniform slot 0..L-1 belongs to."""
        return np.repeat(np.arange(self.stages), self.slots)

    @property
    def offset_of_slot(self) -> np.ndarray:
        """(L,) j = 0..n_k - 1: how many slots of its stage precede each uniform slot."""
        starts = self.end_slot - self.slots
        return np.arange(self.horizon) - np.repeat(starts, self.slots)

    def to_stages(self, accel_m_s2: np.ndarray) -> np.ndarray:
        """Uniform accelerations (L, 3) as one per stage (N, 3): the mean over the stage's
        slots, which keeps every stage-end velocity of the uniform rollout."""
        a = np.asarray(accel_m_s2, dtype=float)
        sums = np.add.reduceat(a, self.end_slot - self.slots, axis=0)
        return sums / self.slots[:, None]

    def to_uniform(self, accel_m_s2: np.ndarray) -> np.ndarray:
        """Stage accelerations (N, 3) repeated on their slots (L, 3)."""
        return np.repeat(np.asarray(accel_m_s2, dtype=float), self.slots, axis=0)

    def rollout(self, q0: np.ndarray, v0: np.ndarray, accel_m_s2: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """Stage-point positions and velocities (N + 1, 3) under constant acceleration per
        stage: the exact integration of (1a)-(1b) over each stage's length."""
        h = self.duration_s[:, None]
        a = np.asarray(accel_m_s2, dtype=float)
        vel = np.cumsum(np.vstack([np.asarray(v0, float)[None], a * h]), axis=0)
        pos = np.cumsum(np.vstack([np.asarray(q0, float)[None],
                                   vel[:-1] * h + 0.5 * a * h**2]), axis=0)
        return pos, vel

    def expand(self, pos_m: np.ndarray, vel_m_s: np.ndarray, accel_m_s2: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
        """Uniform-slot states 0..L (L + 1, 3) of a stage trajectory (stage points
        ``pos_m``, ``vel_m_s`` (N + 1, 3), accelerations (N, 3)): exact within a stage."""
        k = self.stage_of_slot
        tau = self.slot_s * self.offset_of_slot[:, None]
        a = np.asarray(accel_m_s2, dtype=float)[k]
        p = pos_m[k] + vel_m_s[k] * tau + 0.5 * a * tau**2
        v = vel_m_s[k] + a * tau
        return np.vstack([p, pos_m[-1]]), np.vstack([v, vel_m_s[-1]])


@dataclass(frozen=True)
class StagePads:
    """Margins at the stage points (stage k's end, k = 0..N-1) by which the linear bounds
    there are tightened so that they also hold at every slot point inside the coarse
    stages beside them (``stage_point_pads``)."""

    altitude_m: np.ndarray  # floor and ceiling
    speed_m_s: np.ndarray  # speed floor, on the tangent Gamma1
    climb_m_s: np.ndarray  # climb limit
    dive_m_s: np.ndarray  # dive limit


def stage_point_pads(grid: Grid, airframe, a_max_m_s2: float, envelope=None) -> StagePads:
    """Inside a stage of length h the acceleration a is constant (|a| <= ``a_max_m_s2``,
    or the envelope's corner if smaller): the altitude is a parabola within |a| h^2 / 8
    of its chord, the velocity a segment of length l = |a| h. Its speed stays above
    v_min if both ends are above sqrt(v_min^2 + l^2 / 4), and v_z / |v| below a limit s
    if both ends are s l^2 / (8 v_min) inside it (the norm's curvature is at most
    1 / v_min). Fine stages (one slot) need no pad; the first stage is always fine."""
    a = float(a_max_m_s2) if envelope is None else min(float(a_max_m_s2),
                                                       envelope.magnitude_max)
    h = np.where(grid.slots > 1, grid.duration_s, 0.0)
    span = np.maximum(h, np.append(h[1:], 0.0))  # stage point k ends stage k, starts k + 1
    ell = a * span
    v_min = max(float(airframe.v_min_m_s), 1e-6)
    curve = ell**2 / (8.0 * v_min)
    return StagePads(altitude_m=a * span**2 / 8.0,
                     speed_m_s=np.sqrt(v_min**2 + ell**2 / 4.0) - v_min,
                     climb_m_s=airframe.sin_climb_max * curve,
                     dive_m_s=airframe.sin_dive_max * curve)


def shed_grids(horizon: int, slot_s: float, fine_slots: int, coarse_slots: int,
               uniform: bool, levels: int) -> list[Grid]:
    """The grid in force and ``levels`` coarser ones for load shedding: each level halves
    the fine part and doubles the longest stage (a uniform grid sheds to the graded one
    first)."""
    grids = [Grid.uniform(horizon, slot_s) if uniform
             else Grid.graded(horizon, slot_s, fine_slots, coarse_slots)]
    f, c = (fine_slots, coarse_slots) if uniform else (max(1, fine_slots // 2),
                                                       2 * coarse_slots)
    for _ in range(levels):
        g = Grid.graded(horizon, slot_s, f, c)
        if g.stages < grids[-1].stages and g.stages >= 2:
            grids.append(g)
        f, c = max(1, f // 2), 2 * c
    return grids


def _put(param, value) -> None:
    """``param.value = value`` without cvxpy's per-assignment attribute check (an
    ``allclose`` against the projection, ~0.1 ms a parameter, 27 parameters a solve);
    the shape is still checked, and every value here is finite by construction."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != param.shape:
        raise ValueError(f"parameter {param.name()} needs shape {param.shape}, got {arr.shape}")
    param.save_value(arr)


def set_graded_linearisation(sub, lin) -> None:
    """The parameter values of a graded-grid ``SubProblem`` (planner/problem.py) at
    ``lin``, whose reference is on the stage points and whose forecast and margins are
    on the slot points; the counterpart of ``SubProblem.set_linearisation``."""
    from planner.power import projection_lambda
    from planner.reachable import trail_band
    from planner.settings import RobustBand
    from planner.subproblem_data import EDGE, K_E
    from planner.taylor import distance_tangent, norm_tangent

    st, af, gr = sub.settings, sub.vehicle.airframe, sub.grid
    L, dt, m, g = sub.L, sub._dt, sub._m, sub._g
    mu1, mu2 = sub.mu
    q0, v0 = lin.q0, lin.v0
    vr, ar = lin.ref_velocity_m_s, lin.ref_accel_m_s2
    qf, vf = gr.expand(lin.ref_position_m, vr, ar)  # the reference at every slot point
    qr = lin.ref_position_m - q0
    qf = qf - q0
    ends = gr.end_slot - 1  # slot-point rows (0-based, point i = row i - 1) of stage ends
    inner = sub._inner
    b = lin.target_m - q0  # (slots, 3)
    margin = np.minimum(lin.margin_m, 0.45 * (st.d_max_m - st.d_min_m))
    centre, dmax, dmin = b.copy(), st.d_max_m - margin - EDGE, st.d_min_m + margin + EDGE
    if st.robust_band is RobustBand.TRAIL:
        centre, active, radius, _ = trail_band(st, b)
        dmax = np.where(active, radius - EDGE, dmax)
        dmin = np.where(active, -1.0, dmin)
    _put(sub.v0, v0)
    _put(sub.e0, lin.battery_above_reserve_j / K_E)
    _put(sub.B, centre[ends])
    n, minus_nb = distance_tangent(qr[1:], centre[ends])  # (15c) at the stage points
    _put(sub.Nrm, n)
    _put(sub.nb, -minus_nb)
    _put(sub.dmax, dmax[ends])
    _put(sub.dmin, dmin[ends])
    n, minus_nb = distance_tangent(qf[1:][inner], centre[inner])
    _put(sub.Nrm_i, n)
    _put(sub.nb_i, -minus_nb)
    _put(sub.dmin_i, dmin[inner])
    _put(sub.zmin, st.z_min_m + EDGE - q0[2])
    _put(sub.zmax, st.z_max_m - q0[2])
    _put(sub.sol_slope, lin.solar_slope_w_m)
    _put(sub.sol_int, lin.solar_intercept_w + lin.solar_slope_w_m * q0[2])
    # disguise tangent at every slot point (f as the uniform grid scores it)
    ch = qf[1:, :2] - b[:, :2]
    dz = np.diff(qf[:, 2])
    _put(sub.Fh, 2 * mu1 * ch)
    _put(sub.Fz, 2 * mu2 * dz)
    f_const = np.sum(mu1 * np.sum(ch * ch, axis=1) - 2 * mu1 * np.sum(ch * qf[1:, :2], axis=1)
                     - mu2 * dz**2)
    obj_const = -dt * f_const
    if hasattr(sub, "lin_vL"):
        _put(sub.lin_vL, -m * vr[L])
        obj_const += 0.5 * m * float(vr[L] @ vr[L])
    _put(sub.obj_const, obj_const)
    h = sub.stage_s
    _put(sub.lin_a, -m * dt * ar)  # -m delta/2 |a|^2 per second of every stage
    pconst = 0.5 * m * dt * np.sum(ar * ar, axis=1)
    _put(sub.U, norm_tangent(vr[1:])[0])
    s0 = max(float(np.linalg.norm(v0)), 1e-6)
    _put(sub.s0, s0)
    vs = vr[1:L]
    _put(sub.lin_v, -(m / h[1:, None]) * vs)
    pconst[1:] += (m / (2 * h[1:])) * np.sum(vs * vs, axis=1)
    pconst[0] += af.c1_kg_m * s0**3 + m * g * v0[2] - (m / (2 * h[0])) * float(v0 @ v0)
    w = np.vstack([v0, vs + sub._w_coef * ar[1:]])  # power velocities w_0..w_{L-1}
    _put(sub.Uw, norm_tangent(w[1:])[0])
    lam = projection_lambda(w, ar, g)
    _put(sub.c0, np.array([0.0, 0.0, g]) - lam[0] * v0)
    _put(sub.Lam, np.repeat(lam[1:, None], 3, axis=1))
    _put(sub.pconst, pconst)
