"""The condensed MPC problem of eq. (OptimizationProblemMain) for the navigation task.

Instantiation (paper Section VI-A): 2-D single integrator z+ = z + dt u (eq. LinearModel with
A = I, B = dt I), horizon N, goal z_d from the Arena with u_d = 0 (a steady state of A = I).

Tightened sets (eq. TightenedSets), for every predicted state z_k, k = 1..N:
* one halfspace per cylinder, tangent to the cylinder inflated by
  obstacle_radius + arena.robot_radius + margin and linearized at the robot's predicted state
  (the warm-start prediction, re-linearized at every call). For a point p outside the
  inflated disc the tangent halfspace at its own direction is the loosest tangent halfspace
  containing p, so a predicted trajectory that avoids the discs satisfies the halfspaces
  linearized around itself (the warm start stays feasible after re-linearization);
* the four walls, shifted inwards by the wall margin;
* the input box |u_i| <= u_max for every u_k.
The terminal set Omega is the stage-N state constraint set (see terminal_ingredients).

Condensing (eq. Constraintall): substituting z_k = z_0 + dt sum_{j<k} u_j gives the rows
eta_i^T u + g_i <= 0 over the stacked u in R^{pN}. Every row is scaled to ||eta_i|| = 1,
so constraint values are in m/s and the 1/omega tightening of eq. (BarrierFunction) has the
same meaning for every row. Row order: the N x n_s state rows (stage-major; per stage first
the obstacles in Arena order, then the walls), then the N x 4 input rows
(per stage +u_x, -u_x, +u_y, -u_y).

Cost (eq. MPCCostFunction): J(u) = u^T H u + 2 f(z_0)^T u + const, with H independent of the
state (L_x = q I for stages 1..N-1, L_N at stage N, L_u = r I).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pripg_core.arena import Arena

from .config import ReapConfig
from .terminal_ingredients import lqr_terminal_weight


@dataclass
class LinearizedConstraints:
    """State halfspaces a^T z_k + b <= 0 of eq. (TightenedSets), per env and stage.

    a: (B, N, n_s, 2) unit normals, b: (B, N, n_s) offsets, for predicted states z_1..z_N.
    """

    a: np.ndarray
    b: np.ndarray

    def take(self, idx: np.ndarray) -> LinearizedConstraints:
        return LinearizedConstraints(self.a[idx], self.b[idx])


def _as_positions(z0: np.ndarray) -> np.ndarray:
    z = np.asarray(z0, dtype=np.float64)
    if z.ndim == 1:
        z = z[None]
    if z.ndim != 2 or z.shape[1] != 2:
        raise ValueError(f"positions must have shape (B, 2), got {np.shape(z0)}")
    if not np.all(np.isfinite(z)):
        raise ValueError("positions contain NaN or inf")
    return z


class MpcProblem:
    """Builds eq. (OptimizationProblemMain) in condensed form for a batch of B envs."""

    def __init__(self, arena: Arena, config: ReapConfig | None = None) -> None:
        self.arena = arena
        self.config = config = ReapConfig() if config is None else config
        n, dt = config.horizon, config.dt
        self.N = n
        self.dt = dt
        self.n_u = 2 * n
        # eq. (TightenedSets): inflated cylinders and walls from the Arena.
        self.centers = arena.obstacle_centers()
        if config.obstacle_inflation is not None:
            self.inflation = np.full(len(self.centers), float(config.obstacle_inflation))
        else:
            self.inflation = arena.obstacle_radii() + arena.robot_radius + config.obstacle_margin
        self.wall_margin = (arena.robot_radius + config.obstacle_margin
                            if config.wall_margin is None else float(config.wall_margin))
        self.wall_a, self.wall_b = arena.wall_halfspaces(self.wall_margin)
        self.n_obs = len(self.centers)
        self.n_s = self.n_obs + len(self.wall_b)
        self.n_rows = n * self.n_s + 4 * n
        self.goal = arena.goal_array()
        if not self.strictly_inside(self.goal[None])[0]:
            raise ValueError("the goal is not inside the tightened set: check margins")
        # eq. (MPCCostFunction) weights.
        eye = np.eye(2)
        self.Lx = config.q_weight * eye
        self.Lu = config.r_weight * eye
        if config.terminal_weight == "dare":
            self.LN, self.K = lqr_terminal_weight(eye, dt * eye, self.Lx, self.Lu)
        else:
            self.LN, self.K = self.Lx.copy(), None
        # Prediction matrix: z_k = z_0 + S_k u, S (2N, 2N) block lower-triangular dt I.
        self.S = np.kron(np.tril(np.ones((n, n))), dt * eye)
        qbar = np.kron(np.diag(np.r_[np.ones(n - 1), 0.0]), self.Lx)
        qbar[-2:, -2:] = self.LN
        self.Qbar = qbar
        self.H = self.S.T @ qbar @ self.S + np.kron(np.eye(n), self.Lu)
        self.H = 0.5 * (self.H + self.H.T)
        self.SQ = self.S.T @ qbar  # f = S^T Qbar (1 (x) (z0 - z_d))
        # Row scaling to unit norm: state row at stage k has ||eta|| = dt sqrt(k).
        self.stage_scale = 1.0 / (dt * np.sqrt(np.arange(1, n + 1)))
        self._maxjl = np.maximum.outer(np.arange(n), np.arange(n))
        # Tie-break geometry: goal axis of each cylinder and which flank is closed (the
        # inflated disc touches a wall margin or another inflated disc on that side).
        gdir = self.goal - self.centers
        self._gdir = gdir / np.maximum(np.linalg.norm(gdir, axis=-1, keepdims=True), 1e-12)
        perp = np.stack([-self._gdir[:, 1], self._gdir[:, 0]], axis=-1)  # left of goal axis
        off = (self.inflation + 0.02)[:, None] * perp
        self.flank_blocked = np.stack([~self.strictly_inside(self.centers + off),
                                       ~self.strictly_inside(self.centers - off)], axis=-1)

    # ------------------------------------------------------------------ model / cost
    def predict(self, z0: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Predicted states z_1..z_N, shape (B, N, 2), of eq. (modelConstratins)."""
        b = u.shape[0]
        return z0[:, None, :] + self.dt * np.cumsum(u.reshape(b, self.N, 2), axis=1)

    def linear_cost(self, z0: np.ndarray) -> np.ndarray:
        """f (B, 2N) of J(u) = u^T H u + 2 f^T u + const."""
        e = np.tile(z0 - self.goal, (1, self.N))
        return e @ self.SQ.T

    def cost(self, z0: np.ndarray, u: np.ndarray) -> np.ndarray:
        """J of eq. (MPCCostFunction), shape (B,), including the constant terms."""
        z = self.predict(z0, u) - self.goal
        stage = np.einsum("bki,ij,bkj->b", z[:, :-1], self.Lx, z[:, :-1])
        term = np.einsum("bi,ij,bj->b", z[:, -1], self.LN, z[:, -1])
        z0e = z0 - self.goal
        first = np.einsum("bi,ij,bj->b", z0e, self.Lx, z0e)
        uu = u.reshape(u.shape[0], self.N, 2)
        inp = np.einsum("bki,ij,bkj->b", uu, self.Lu, uu)
        return first + stage + term + inp

    # ------------------------------------------------------------------ constraints
    def linearize(self, z_lin: np.ndarray) -> LinearizedConstraints:
        """Halfspaces of eq. (TightenedSets) linearized at predicted states z_lin (B, N, 2).

        Cylinder halfspace: n^T (z - c) >= r_inf with n the unit direction from the centre c
        to the linearization point (the tangent halfspace there). Tie-break: when the point
        lies in a cone behind the cylinder as seen from the goal, n is rotated by up to
        tie_break_angle towards the side the point is on (+x side when exactly on the
        centre line), capped so that the point itself stays strictly feasible. If the point's
        flank is closed (the inflated disc meets a wall margin or another disc there: a
        concave dead end) and the other flank is open, the rotation instead points to the
        open flank, acts over the wider cone tie_break_blocked_cone and may reach
        tie_break_blocked_angle (in practice the feasibility cap: the halfspace then passes
        through the point, which follows the tangent towards the open flank).
        """
        cfg = self.config
        z_lin = np.asarray(z_lin, dtype=np.float64)
        c = self.centers  # (K, 2)
        r = self.inflation  # (K,)
        v = z_lin[:, :, None, :] - c  # (B, N, K, 2)
        d = np.linalg.norm(v, axis=-1)
        gdir = self._gdir
        safe_d = np.maximum(d, 1e-12)[..., None]
        nrm = np.where(d[..., None] > 1e-9, v / safe_d, -gdir)
        if cfg.tie_break_angle > 0.0:
            cos_behind = -(nrm * gdir).sum(-1)  # 1 when straight behind the cylinder
            cross = gdir[..., 0] * nrm[..., 1] - gdir[..., 1] * nrm[..., 0]
            left = cross > 1e-12  # the point is on the left flank (seen along the goal axis)
            own_blocked = np.where(left, self.flank_blocked[:, 0], self.flank_blocked[:, 1])
            other_blocked = np.where(left, self.flank_blocked[:, 1], self.flank_blocked[:, 0])
            redirect = own_blocked & ~other_blocked
            cos_cone = np.where(redirect, np.cos(cfg.tie_break_blocked_cone),
                                np.cos(cfg.tie_break_cone))
            w = np.clip((cos_behind - cos_cone) / np.maximum(1.0 - cos_cone, 1e-12), 0.0, 1.0)
            # Rotation sense: towards the side of the point (counter-clockwise for the
            # right-hand side seen from behind); exactly on the line: counter-clockwise (+x);
            # towards the open flank when the point's own flank is closed.
            sense = np.where(left, -1.0, 1.0)
            sense = np.where(redirect, -sense, sense)
            # Cap keeps |p - c| cos(delta) >= r + 1e-3, i.e. p strictly inside its halfspace.
            cap = np.arccos(np.clip((r + 1e-3) / np.maximum(d, 1e-12), -1.0, 1.0))
            angle = np.where(redirect, cfg.tie_break_blocked_angle, cfg.tie_break_angle)
            delta = sense * np.minimum(angle * w, cap)
            cd, sd = np.cos(delta), np.sin(delta)
            nrm = np.stack([cd * nrm[..., 0] - sd * nrm[..., 1],
                            sd * nrm[..., 0] + cd * nrm[..., 1]], axis=-1)
        # n^T (z - c) >= r  <=>  (-n)^T z + (n^T c + r) <= 0
        a_obs = -nrm
        b_obs = (nrm * c).sum(-1) + r
        bsz, n = z_lin.shape[:2]
        a_w = np.broadcast_to(self.wall_a, (bsz, n) + self.wall_a.shape)
        b_w = np.broadcast_to(self.wall_b, (bsz, n) + self.wall_b.shape)
        return LinearizedConstraints(np.concatenate([a_obs, a_w], axis=2),
                                     np.concatenate([b_obs, b_w], axis=2))

    def linearize_at_rest(self, z0: np.ndarray) -> LinearizedConstraints:
        """Linearization around u = 0 (every predicted state equals z_0)."""
        return self.linearize(np.repeat(z0[:, None, :], self.N, axis=1))

    def constraint_values(self, z0: np.ndarray, u: np.ndarray, lc: LinearizedConstraints
                          ) -> np.ndarray:
        """eta_i^T u + g_i of eq. (Constraintall), shape (B, n_rows), structured evaluation."""
        z = self.predict(z0, u)
        cs = (lc.a[..., 0] * z[:, :, None, 0] + lc.a[..., 1] * z[:, :, None, 1] + lc.b) \
            * self.stage_scale[None, :, None]
        uu = u.reshape(u.shape[0], self.N, 2)
        um = self.config.u_max
        cu = np.stack([uu[..., 0] - um, -uu[..., 0] - um, uu[..., 1] - um, -uu[..., 1] - um],
                      axis=-1)
        return np.concatenate([cs.reshape(u.shape[0], -1), cu.reshape(u.shape[0], -1)], axis=1)

    def condense(self, z0: np.ndarray, lc: LinearizedConstraints
                 ) -> tuple[np.ndarray, np.ndarray]:
        """Dense (eta (B, n_rows, 2N), g (B, n_rows)) of eq. (Constraintall)."""
        z0 = _as_positions(z0)
        bsz, n, ns = lc.b.shape
        sc = self.stage_scale[None, :, None]
        # state rows: eta_{k,i} = dt scale_k [a, ..., a (k blocks), 0, ...]
        blocks = self.dt * lc.a * sc[..., None]  # (B, N, ns, 2)
        mask = np.tril(np.ones((n, n)))  # (k, j): j <= k  (k index 0 <-> z_1)
        eta_s = blocks[:, :, :, None, :] * mask[None, :, None, :, None]  # (B,N,ns,N,2)
        eta_s = eta_s.reshape(bsz, n * ns, 2 * n)
        g_s = (((lc.a * z0[:, None, None, :]).sum(-1) + lc.b) * sc).reshape(bsz, -1)
        um = self.config.u_max
        eta_u = np.zeros((n, 4, 2 * n))
        for j in range(n):
            eta_u[j, 0, 2 * j] = 1.0
            eta_u[j, 1, 2 * j] = -1.0
            eta_u[j, 2, 2 * j + 1] = 1.0
            eta_u[j, 3, 2 * j + 1] = -1.0
        eta_u = np.broadcast_to(eta_u.reshape(4 * n, 2 * n), (bsz, 4 * n, 2 * n))
        g_u = np.full((bsz, 4 * n), -um)
        return np.concatenate([eta_s, eta_u], axis=1), np.concatenate([g_s, g_u], axis=1)

    def structural_mask(self) -> np.ndarray:
        """(n_rows, 2N) bool: entries of eta that can be nonzero (for a fixed sparse pattern)."""
        n, ns = self.N, self.n_s
        m_s = np.repeat(np.kron(np.tril(np.ones((n, n))), np.ones((1, 2))), ns, axis=0)
        m_u = np.zeros((4 * n, 2 * n))
        for j in range(n):
            m_u[4 * j:4 * j + 2, 2 * j] = 1.0
            m_u[4 * j + 2:4 * j + 4, 2 * j + 1] = 1.0
        return np.concatenate([m_s, m_u]).astype(bool)

    def strictly_inside(self, z: np.ndarray, slack: float = 0.0) -> np.ndarray:
        """True where position z (B, 2) is strictly inside the tightened set Z~ by `slack` m."""
        z = np.asarray(z, dtype=np.float64)
        d = np.linalg.norm(z[:, None, :] - self.centers, axis=-1) - self.inflation
        w = -(z @ self.wall_a.T + self.wall_b)
        return (d > slack).all(-1) & (w > slack).all(-1)
