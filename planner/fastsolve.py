"""The direct Clarabel path for subproblem (19): cvxpy compiles the problem once, each
solve maps the parameters to the conic data by one sparse product and updates a Clarabel
solver kept alive between solves (docs/planner.md, *The direct Clarabel path*).
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import clarabel
import cvxpy as cp
import numpy as np
import scipy.sparse as sp
from cvxpy.reductions.solvers.conic_solvers.clarabel_conif import dims_to_solver_cones

from planner.subproblem_data import K_E, Linearisation, SolveOutput, SolveStatus

if TYPE_CHECKING:  # the builder passes itself in; fastsolve never imports planner.problem
    SubProblem = Any

_STATUS = {
    "Solved": SolveStatus.OPTIMAL, "AlmostSolved": SolveStatus.OPTIMAL_INACCURATE,
    "MaxTime": SolveStatus.TIME_LIMIT, "MaxIterations": SolveStatus.MAX_ITERATIONS,
    "PrimalInfeasible": SolveStatus.INFEASIBLE, "DualInfeasible": SolveStatus.INFEASIBLE,
    "AlmostPrimalInfeasible": SolveStatus.INFEASIBLE,
    "AlmostDualInfeasible": SolveStatus.INFEASIBLE,
}


# A reused Clarabel 0.11 solver counts leftover time from earlier updates into its MaxTime
# check (https://github.com/oxfordcontrol/Clarabel.rs/issues/233; docs/reliability.md), so
# its limit is widened by that leftover and the solver is rebuilt once it passes this.
PHANTOM_REBUILD_S = 0.010


def clarabel_status(name: str) -> SolveStatus:
    """Clarabel's SolverStatus name as a SolveStatus (anything else is numerical)."""
    return _STATUS.get(name, SolveStatus.NUMERICAL_ERROR)


@dataclass(frozen=True)
class ClarabelOptions:
    """Clarabel settings of the fast path (see docs/bench.md for the measurements).

    ``tol`` sets tol_gap_abs, tol_gap_rel and tol_feas (``gap_rel_tol``, when set,
    the relative gap alone). Iterative refinement is loosened, never disabled (without
    it Clarabel stalls at InsufficientProgress).
    ``reuse``: update one solver in place rather than building one per solve.
    ``retry_strict``: after a numerical failure, solve once more with Clarabel's
    default (strict) refinement and the relative gap relaxed to ``retry_gap_rel_tol``.
    ``reuse_guard``: see PHANTOM_REBUILD_S.
    """

    tol: float = 1e-6
    refinement_reltol: float = 1e-10
    refinement_abstol: float = 1e-10
    refinement_max_iter: int = 10
    max_iter: int = 100
    gap_rel_tol: float | None = None
    reuse: bool = True
    retry_strict: bool = True
    # The subproblems' objective reaches 1e4 J with coefficients up to 2e4 (the
    # elastic penalties), and a relative duality gap of 1e-6 is then near what double
    # precision resolves: on the manoeuvre built-ins with 3 SCA iterations per slot
    # Clarabel stalls at InsufficientProgress or NumericalError after 23-30 iterations.
    # Of 48 failed solves captured on stop-and-go (seed 1), a fresh solver with strict
    # refinement at 1e-6 solves 12; with the gap at 1e-5 too, 34 in 17-20 iterations
    # (the other 14: 8 primal infeasible, 6 stalled) (docs/manoeuvres.md).
    retry_gap_rel_tol: float = 1e-5
    # widen a reused solver's time limit by its leftover time and rebuild it past
    # PHANTOM_REBUILD_S (False: Clarabel's own accounting, for the measurement only)
    reuse_guard: bool = True

    def __post_init__(self) -> None:
        if not (self.tol > 0 and self.refinement_reltol > 0 and self.refinement_abstol > 0
                and self.retry_gap_rel_tol > 0
                and (self.gap_rel_tol is None or self.gap_rel_tol > 0)):
            raise ValueError("ClarabelOptions tolerances must be > 0")
        if self.max_iter < 1 or self.refinement_max_iter < 1:
            raise ValueError("ClarabelOptions.max_iter and refinement_max_iter must be >= 1")

    def retry(self) -> ClarabelOptions:
        """The options of the one retry after a numerical failure: Clarabel's default
        (strict) refinement, the relative gap relaxed to ``retry_gap_rel_tol``."""
        gap = self.tol if self.gap_rel_tol is None else self.gap_rel_tol
        return dataclasses.replace(self, refinement_reltol=1e-13, refinement_abstol=1e-12,
                                   gap_rel_tol=max(gap, self.retry_gap_rel_tol))

    def settings(self, time_limit_s: float | None = None) -> clarabel.DefaultSettings:
        s = clarabel.DefaultSettings()
        s.verbose = False
        s.tol_gap_abs = s.tol_gap_rel = s.tol_feas = self.tol
        if self.gap_rel_tol is not None:
            s.tol_gap_rel = self.gap_rel_tol
        s.iterative_refinement_reltol = self.refinement_reltol
        s.iterative_refinement_abstol = self.refinement_abstol
        s.iterative_refinement_max_iter = self.refinement_max_iter
        s.max_iter = self.max_iter
        s.presolve_enable = False  # keeps data updates allowed (b has no infinite rows)
        s.time_limit = float("inf") if time_limit_s is None else max(time_limit_s, 1e-4)
        return s


class DirectSolver:
    """Solves a ``SubProblem``'s compiled program with Clarabel directly.

    Built by ``build()`` or lazily on the first ``solve`` (cvxpy needs parameter
    values to compile).
    ``modelling_time_s`` and ``solver_time_s`` of the last solve split the wall time
    between the parameter mapping / bookkeeping and Clarabel itself.
    """

    def __init__(self, sub: SubProblem, options: ClarabelOptions | None = None) -> None:
        self.sub = sub
        self.options = options or ClarabelOptions(tol=sub.settings.solver_tol)
        self._built = False
        self._solver: clarabel.DefaultSolver | None = None
        self.phantom_s = 0.0  # Clarabel's reported solve time minus the wall time, last solve
        self.rebuilds = 0  # solvers dropped for a grown phantom time
        self.last_iterations = 0
        self.modelling_time_s = 0.0
        self.solver_time_s = 0.0

    # ---- one-off compilation --------------------------------------------------------
    def build(self) -> None:
        """Compile once (needs every parameter to hold a value)."""
        if self._built:
            return
        sub = self.sub
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "Defaulting to the SCIPY backend"
            data, _chain, inverse = sub.problem.get_problem_data(cp.CLARABEL)
        prog = data["param_prob"]
        prog.reduced_A.cache(keep_zeros=True)
        self._prog = prog
        self._n = n = prog.x.size
        self._cones = dims_to_solver_cones(data["dims"])
        self._params = [(prog.id_to_param[pid], col, prog.param_id_to_size[pid])
                        for pid, col in prog.param_id_to_col.items()
                        if pid in prog.id_to_param]
        self._theta = np.zeros(prog.total_param_size + 1)
        self._theta[-1] = 1.0  # the constant column
        self._r = sp.csr_matrix(prog.reduced_A.reduced_mat)
        self._q = sp.csr_matrix(prog.q)
        indices, indptr, shape = prog.reduced_A.problem_data_index
        self._a_end = int(indptr[n])  # values [0, a_end) are A's, the rest b's
        self._a_indices = np.asarray(indices[:self._a_end])
        self._a_indptr = np.asarray(indptr[:n + 1])
        self._b_rows = np.asarray(indices[self._a_end:])
        self._m = int(shape[0])
        self._P = sp.csc_matrix((n, n))
        # columns of the variables we read back; nonneg variables were replaced by
        # free copies (CvxAttr2Constr), whose columns we follow
        renamed = {}
        for item in inverse:
            if isinstance(item, tuple) and item and isinstance(item[0], dict):
                renamed = {k: v.id for k, v in item[0].items()}
                break

        def cols(var: cp.Variable) -> slice:
            start = prog.var_id_to_col[renamed.get(var.id, var.id)]
            return slice(start, start + var.size)

        self._col = cols  # for value()
        self._cols_a, self._cols_p = cols(sub.A), cols(sub.p)
        self._cols_sd, self._cols_se = cols(sub.s_d), cols(sub.s_e)
        self._built = True

    def value(self, var: cp.Variable) -> np.ndarray:
        """``var``'s value in the last successful solve (its shape, like cvxpy's)."""
        return self.last_x[self._col(var)].reshape(var.shape, order="F")

    # ---- per solve ------------------------------------------------------------------
    def _clarabel(self, c: np.ndarray, a_vals: np.ndarray, b: np.ndarray,
                  options: ClarabelOptions, time_limit_s: float | None):
        solver = self._solver if options.reuse else None
        guard = options.reuse_guard
        if solver is not None and guard and self.phantom_s > PHANTOM_REBUILD_S:
            solver, self._solver = None, None
            self.rebuilds += 1
        t0 = time.perf_counter()
        try:
            if solver is not None and solver.is_data_update_allowed():
                limit = time_limit_s
                if limit is not None and guard:
                    limit += self.phantom_s
                solver.update(q=c, A=a_vals, b=b, settings=options.settings(limit))
            else:
                a = sp.csc_matrix((a_vals, self._a_indices, self._a_indptr),
                                  shape=(self._m, self._n))
                solver = clarabel.DefaultSolver(self._P, c, a, b, self._cones,
                                                options.settings(time_limit_s))
                self._solver = solver if options.reuse else None
            sol = solver.solve()
            self.phantom_s = max(0.0, float(sol.solve_time) - (time.perf_counter() - t0))
            return sol, str(sol.status).split(".")[-1]
        except Exception as exc:  # noqa: BLE001 - a numerical failure is a status
            self._solver = None
            return None, f"solver_error: {exc}"

    def _data(self) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
        theta = self._theta
        for param, col, size in self._params:
            theta[col:col + size] = np.asarray(param.value, dtype=float).ravel(order="F")
        vals = self._r @ theta
        cd = self._q @ theta
        b = np.zeros(self._m)
        np.add.at(b, self._b_rows, vals[self._a_end:])
        return cd[:-1], float(cd[-1]), -vals[:self._a_end], b

    def solve(self, lin: Linearisation, time_limit_s: float | None = None) -> SolveOutput:
        t0 = time.perf_counter()
        self.sub.set_linearisation(lin)
        self.build()
        c, d, a_vals, b = self._data()
        t1 = time.perf_counter()
        sol, detail = self._clarabel(c, a_vals, b, self.options, time_limit_s)
        status = clarabel_status(detail)
        if status is SolveStatus.NUMERICAL_ERROR and self.options.retry_strict:
            # NumericalError / InsufficientProgress: once more, within the time left,
            # with Clarabel's default (strict) refinement, the relative gap relaxed and
            # a solver built afresh (an updated one keeps the equilibration of earlier
            # data: 8 of the 48 captured failures solve in a fresh one as they are)
            left = None if time_limit_s is None else time_limit_s - (time.perf_counter() - t1)
            if left is None or left > 0:
                self._solver = None
                sol, detail = self._clarabel(c, a_vals, b, self.options.retry(), left)
                status = clarabel_status(detail)
        t2 = time.perf_counter()
        self.solver_time_s = t2 - t1
        ok = sol is not None and status.ok
        x = np.asarray(sol.x) if ok else None
        if ok and not np.all(np.isfinite(x[self._cols_a])):
            ok, status, detail = False, SolveStatus.NUMERICAL_ERROR, "non-finite solution"
        self.last_iterations = int(sol.iterations) if sol is not None else 0
        if not ok:
            self.modelling_time_s = time.perf_counter() - t0 - self.solver_time_s
            return SolveOutput(False, status, None, np.nan, np.nan, 0.0, 0.0,
                               time.perf_counter() - t0, self.solver_time_s, detail)
        self.last_x = x
        L = self.sub.L
        accel = x[self._cols_a].reshape((L, 3), order="F")
        objective = float(c @ x + d)
        energy = float(np.sum(self.sub.stage_s * x[self._cols_p]))
        slack_d = float(np.max(np.maximum(x[self._cols_sd], 0.0)))
        slack_e = float(max(x[self._cols_se][0], 0.0)) * K_E
        wall = time.perf_counter() - t0
        self.modelling_time_s = wall - self.solver_time_s
        return SolveOutput(True, status, accel, objective, energy, slack_d, slack_e,
                           wall, self.solver_time_s, detail)
