"""OSQP reference solution u* of eq. (OptimizationProblemMain) (Definition AnytimePlanner).

The same condensed QP as the REAP planner (mpc_problem.MpcProblem), solved with OSQP:
    min 1/2 u^T (2H) u + (2f)^T u   s.t.   eta u <= -g   (eq. Constraintall).
The solver is set up once with a fixed sparsity pattern and updated in place
(update(q=..., u=..., Ax=...)) and warm-started per env from that env's last solution. It
gives the suboptimality gap Delta = ||u_dagger - u*|| of REAP.
"""

from __future__ import annotations

import logging

import numpy as np
import osqp
import scipy.sparse as sp

from .mpc_problem import LinearizedConstraints, MpcProblem

log = logging.getLogger(__name__)

# Accurate settings for the reference u*; polishing gives the exact active-set solution.
REFERENCE_SETTINGS = dict(eps_abs=1e-9, eps_rel=1e-9, max_iter=20000, polishing=True,
                          polish_refine_iter=5, verbose=False)
# OSQP's own defaults (eps 1e-3), as an application would run it.
DEFAULT_SETTINGS = dict(verbose=False)


class OsqpReference:
    """One OSQP problem object for a family of condensed QPs, updated in place."""

    def __init__(self, problem: MpcProblem, settings: dict | None = None) -> None:
        self.problem = problem
        self.settings = dict(REFERENCE_SETTINGS if settings is None else settings)
        mask = problem.structural_mask()
        # CSC data order: column-major, rows ascending within a column.
        cols, rows = np.nonzero(mask.T)
        self._rows, self._cols = rows, cols
        indptr = np.r_[0, np.cumsum(mask.sum(axis=0))]
        z0 = problem.goal[None]
        lc = problem.linearize_at_rest(z0)
        eta, g = problem.condense(z0, lc)
        a = sp.csc_matrix((eta[0][rows, cols], rows, indptr), shape=mask.shape)
        p = sp.csc_matrix(np.triu(2.0 * problem.H))
        self._l = np.full(problem.n_rows, -np.inf)
        self.solver = osqp.OSQP()
        self.solver.setup(p, 2.0 * problem.linear_cost(z0)[0], a, self._l, -g[0],
                          **self.settings)
        self._warm: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.last_status: list[str] = []
        self.last_y: np.ndarray | None = None  # duals of the rows, (B, n_rows)

    def reset(self) -> None:
        """Forget every per-env warm start."""
        self._warm.clear()

    def solve(self, z0: np.ndarray, lc: LinearizedConstraints, warm_start: bool = True
              ) -> np.ndarray:
        """u* (B, 2N) for every env; NaN rows where OSQP does not report 'solved'."""
        pr = self.problem
        z0 = np.asarray(z0, dtype=np.float64)
        eta, g = pr.condense(z0, lc)
        q = 2.0 * pr.linear_cost(z0)
        out = np.full((z0.shape[0], pr.n_u), np.nan)
        self.last_status = []
        self.last_y = np.full((z0.shape[0], pr.n_rows), np.nan)
        for i in range(z0.shape[0]):
            self.solver.update(q=q[i], u=-g[i], Ax=eta[i][self._rows, self._cols])
            if warm_start and i in self._warm:
                x, y = self._warm[i]
                self.solver.warm_start(x=x, y=y)
            elif not warm_start:
                self.solver.warm_start(x=np.zeros(pr.n_u), y=np.zeros(pr.n_rows))
            res = self.solver.solve(raise_error=False)
            status = res.info.status
            self.last_status.append(status)
            if status in ("solved", "solved inaccurate") and np.all(np.isfinite(res.x)):
                out[i] = res.x
                self.last_y[i] = res.y
                self._warm[i] = (res.x.copy(), res.y.copy())
            else:
                log.warning("OSQP status %r for env %d", status, i)
        return out
