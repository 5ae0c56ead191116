"""Terminal ingredients L_N and Omega of eq. (OptimizationProblemMain).

The paper defers L_N and Omega to Section 3.6 of REAP-T (amiri2025reap). What is implemented:

* Terminal weight L_N (eq. MPCCostFunction): the solution of the discrete algebraic Riccati
  equation of (A, B, L_x, L_u), with the LQR gain K = -(L_u + B^T P B)^{-1} B^T P A (REAP-T).
  For the single integrator (A = I, B = 0.02 I, L_x = I, L_u = 0.5 I) this is P ~ 35.9 I.
  The authors' code uses L_N = L_x instead (option terminal_weight = "q").
* Terminal set Omega (eq. Tconstraints): Omega = {z_N in Z~}, with Z~ the tightened set of
  eq. (TightenedSets) linearized at the predicted terminal state. For A = I every state is a
  steady state of the terminal law u = u_d = 0, which lies in Int(U~); hence Omega is
  positively invariant and constraint-admissible under that law for the (fixed) halfspaces,
  and the shifted sequence [u_1, ..., u_{N-1}, 0] is feasible again (recursive feasibility,
  also after re-linearization around it, see mpc_problem.MpcProblem.linearize). REAP-T's
  LQR-law set {z: u_d + K(z - z_d) keeps all constraints} would instead require z_N within
  ~0.35 m of the goal, which a 0.3 s horizon cannot reach from a 3-5 m spawn, so it is not
  used for this instantiation.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_discrete_are


def lqr_terminal_weight(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray]:
    """(P, K): DARE solution P (= L_N) and LQR gain K (u = K z) of (A, B, L_x, L_u)."""
    p = solve_discrete_are(a, b, q, r)
    p = 0.5 * (p + p.T)
    k = -np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
    if not np.all(np.isfinite(p)) or np.min(np.linalg.eigvalsh(p)) <= 0:
        raise ValueError("lqr_terminal_weight: DARE has no positive definite solution")
    return p, k
