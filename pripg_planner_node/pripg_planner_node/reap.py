"""REAP, the anytime-feasible planner agent (paper Section III, Definition AnytimePlanner).

The primal-dual flow of eq. (REAP) on the modified barrier of eq. (BarrierFunction),
    B(u, lambda) = J(u) - sum_i lambda_i log(-beta (eta_i^T u + g_i + 1/omega) + 1),
for the condensed MPC problem of mpc_problem.MpcProblem (eq. Constraintall), batched over
the envs in one numpy computation. Every iterate is strictly feasible:
* Primal: an Euler step of du/drho = -zeta M^{-1} grad_u B (M the barrier Hessian), capped by
  a fraction-to-boundary rule and backtracked until the Armijo condition holds; a step that
  finds no candidate leaves the iterate where it was.
* Dual: an Euler step of d lambda/drho = zeta_dual (grad_lambda B + Psi) in log-coordinates,
  with the projection Psi onto [lambda_min, lambda_max] (optionally at the primal target:
  dual_predictor). Fixed points are those of eq. (REAP); omega >= beta, so the barrier's
  domain holds the feasible set and u_dagger -> u* as omega grows.
* Feasible start: the warm start (shifted, zero appended: the terminal law of Omega)
  re-linearized at its prediction, else u = 0; with neither, the env is unsafe (valid = False)
  and gets a checked push-out or zero.
The first input of the last iterate is u_dagger. These numpy methods are the readable
reference; fast/reap_kernel.py computes the same iterations in C (ReapConfig.kernel).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pripg_core.arena import Arena
from pripg_core.frames import world_to_body

from .config import ReapConfig
from .lag_compensation import LagCompensator
from .mpc_problem import LinearizedConstraints, MpcProblem, _as_positions

log = logging.getLogger(__name__)
_fallback_logged = False

# Every iterate keeps eta_i^T u + g_i <= -STRICT_MARGIN (m/s), so that rounding differences
# between evaluations of eq. (Constraintall) can never make a reported iterate infeasible.
STRICT_MARGIN = 1e-10

# callback(iteration, u (b, 2N), z0 (b, 2), constraints, env_index (b,)) on every iterate,
# including the feasible start (iteration 0); b counts only the envs with a feasible start.
IterateCallback = Callable[[int, np.ndarray, np.ndarray, LinearizedConstraints, np.ndarray], None]


@dataclass
class PlanResult:
    """Output of ReapPlanner.plan (u_dagger and h_t per env), plus the full sequence."""

    u_world: np.ndarray  # (B, 2) first input u_dagger, world frame
    u_body: np.ndarray  # (B, 2) world_to_body(u_world, yaw)
    valid: np.ndarray  # (B,) bool: a feasible start existed (h_t)
    iterations: np.ndarray  # (B,) int: iterations performed for each env
    compute_time_s: float
    u_sequence: np.ndarray  # (B, 2N) last iterate (zeros for invalid envs)


class ReapPlanner:
    """Batched REAP planner: plan(position, yaw) -> PlanResult, with per-env warm starts."""

    def __init__(self, arena: Arena, config: ReapConfig | None = None) -> None:
        config = ReapConfig() if config is None else config
        self.config = config
        self.arena = arena
        self.problem = MpcProblem(arena, config)
        self.kernel = _compiled_kernel(self.problem, config)  # None: the numpy reference
        self._linearize = self.problem.linearize if self.kernel is None else self.kernel.linearize
        self._u_warm: np.ndarray | None = None
        self._lam_warm: np.ndarray | None = None
        self._has_warm: np.ndarray | None = None
        self.lag = (LagCompensator(config.lag_lookahead, config.lag_smoothing, config.lag_jump,
                                   config.dt, 2.0 * config.u_max)
                    if config.lag_lookahead > 0 else None)

    # ------------------------------------------------------------------ warm start
    def reset(self, mask: np.ndarray | None = None) -> None:
        """Drop warm starts and the lag compensator's history (all, or where mask is True)."""
        if self.lag is not None:
            self.lag.reset(mask)
        if mask is None or self._has_warm is None:
            self._u_warm = self._lam_warm = self._has_warm = None
            return
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != self._has_warm.shape:
            raise ValueError(f"reset mask must have shape {self._has_warm.shape}")
        self._has_warm[mask] = False

    def keep(self, mask: np.ndarray) -> None:
        """Keep only the warm starts of the envs where mask is True (the batch shrinks to
        mask.sum() envs, in the same order), e.g. to drop finished episodes."""
        if self._has_warm is None:
            return
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != self._has_warm.shape:
            raise ValueError(f"keep mask must have shape {self._has_warm.shape}")
        if self.lag is not None:
            self.lag.keep(mask)
        self._u_warm = self._u_warm[mask]
        self._lam_warm = self._lam_warm[mask]
        self._has_warm = self._has_warm[mask]

    def warm_start(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(shifted u (B, 2N), has_warm (B,)) that the next call starts from, or None."""
        if self._u_warm is None:
            return None
        return self._u_warm.copy(), self._has_warm.copy()

    def state(self) -> dict:
        """What the next plan() starts from besides its input, as copies: the warm starts (u, lam,
        has_warm; None before the first call) and the lag compensator's history. set_state() puts
        it back, so a restored planner plans exactly as this one would."""
        warm = None if self._u_warm is None else {
            "u": self._u_warm.copy(), "lam": self._lam_warm.copy(), "has_warm": self._has_warm.copy()}
        return {"warm": warm, "lag": None if self.lag is None else self.lag.state()}

    def set_state(self, state: dict) -> None:
        """Put a state() back (of a planner with the same configuration); ValueError where it
        does not fit this planner's problem (shapes) or lag compensation."""
        warm, lag = state.get("warm"), state.get("lag")
        if (lag is None) != (self.lag is None):
            raise ValueError("planner state and planner differ in lag compensation (lag_lookahead)")
        if warm is None:
            u = lam = has = None
        else:
            try:
                u = np.array(warm["u"], dtype=np.float64)
                lam = np.array(warm["lam"], dtype=np.float64)
                has = np.array(warm["has_warm"], dtype=bool)
            except (KeyError, TypeError, ValueError) as exc:
                raise ValueError(f"planner state: bad warm start ({exc})") from None
            b, pr = len(has), self.problem
            if has.shape != (b,) or u.shape != (b, pr.n_u) or lam.shape != (b, pr.n_rows):
                raise ValueError(f"planner state: warm start u {u.shape}, lam {lam.shape}, has_warm {has.shape}; "
                                 f"this planner needs (B, {pr.n_u}), (B, {pr.n_rows}), (B,)")
        if self.lag is not None:
            self.lag.set_state(lag)
        self._u_warm, self._lam_warm, self._has_warm = u, lam, has

    def _store_warm(self, u: np.ndarray, lam: np.ndarray, ok: np.ndarray) -> None:
        """Shift + append (eq. Tconstraints terminal law u = 0) for the next call."""
        pr = self.problem
        bsz = u.shape[0]
        us = np.zeros_like(u)
        us[:, :-2] = u[:, 2:]
        ls = lam.copy()
        nsr = pr.N * pr.n_s
        lam_s = lam[:, :nsr].reshape(bsz, pr.N, pr.n_s)
        lam_u = lam[:, nsr:].reshape(bsz, pr.N, 4)
        lam_s = np.concatenate([lam_s[:, 1:], lam_s[:, -1:]], axis=1)
        lam_u = np.concatenate([lam_u[:, 1:], np.full_like(lam_u[:, -1:], self.config.lambda_init)],
                               axis=1)
        ls[:, :nsr] = lam_s.reshape(bsz, -1)
        ls[:, nsr:] = lam_u.reshape(bsz, -1)
        self._u_warm, self._lam_warm, self._has_warm = us, ls, ok.copy()

    # ------------------------------------------------------------------ structured rows
    def _g_mul(self, d: np.ndarray, lc: LinearizedConstraints) -> np.ndarray:
        """eta d for every row, shape (b, n_rows)."""
        pr = self.problem
        b = d.shape[0]
        dd = d.reshape(b, pr.N, 2)
        dz = pr.dt * np.cumsum(dd, axis=1)
        cs = (lc.a[..., 0] * dz[:, :, None, 0] + lc.a[..., 1] * dz[:, :, None, 1]) \
            * pr.stage_scale[None, :, None]
        cu = np.stack([dd[..., 0], -dd[..., 0], dd[..., 1], -dd[..., 1]], axis=-1)
        return np.concatenate([cs.reshape(b, -1), cu.reshape(b, -1)], axis=1)

    def _gt_mul(self, v: np.ndarray, lc: LinearizedConstraints) -> np.ndarray:
        """eta^T v, shape (b, 2N)."""
        pr = self.problem
        b = v.shape[0]
        nsr = pr.N * pr.n_s
        vs = v[:, :nsr].reshape(b, pr.N, pr.n_s)
        vu = v[:, nsr:].reshape(b, pr.N, 4)
        w = (vs[..., None] * lc.a).sum(axis=2) * (pr.dt * pr.stage_scale)[None, :, None]
        w = np.cumsum(w[:, ::-1], axis=1)[:, ::-1]  # u_j collects stages k >= j
        w = w + np.stack([vu[..., 0] - vu[..., 1], vu[..., 2] - vu[..., 3]], axis=-1)
        return w.reshape(b, -1)

    def _gt_w_g(self, wt: np.ndarray, lc: LinearizedConstraints) -> np.ndarray:
        """eta^T diag(wt) eta, shape (b, 2N, 2N)."""
        pr = self.problem
        b = wt.shape[0]
        n = pr.N
        nsr = n * pr.n_s
        ws = wt[:, :nsr].reshape(b, n, pr.n_s)
        wu = wt[:, nsr:].reshape(b, n, 4)
        a0, a1 = lc.a[..., 0], lc.a[..., 1]
        wa0, wa1 = ws * a0, ws * a1
        s00, s01, s11 = (wa0 * a0).sum(2), (wa0 * a1).sum(2), (wa1 * a1).sum(2)
        sk = np.stack([np.stack([s00, s01], -1), np.stack([s01, s11], -1)], -2)
        sk *= ((pr.dt * pr.stage_scale) ** 2)[None, :, None, None]
        ck = np.cumsum(sk[:, ::-1], axis=1)[:, ::-1]
        m = ck[:, pr._maxjl]  # (b, N, N, 2, 2): block (j, l) = sum_{k >= max(j, l)}
        m = m.transpose(0, 1, 3, 2, 4).reshape(b, 2 * n, 2 * n)
        diag = np.stack([wu[..., 0] + wu[..., 1], wu[..., 2] + wu[..., 3]], axis=-1).reshape(b, -1)
        idx = np.arange(2 * n)
        m[:, idx, idx] += diag
        return m

    # ------------------------------------------------------------------ eq. (REAP)
    def _iterate(self, z0: np.ndarray, u: np.ndarray, lam: np.ndarray,
                 lc: LinearizedConstraints, max_iter: int, deadline: float | None,
                 env_index: np.ndarray, callback: IterateCallback | None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        cfg, pr = self.config, self.problem
        beta, tau = cfg.beta, cfg.fraction_to_boundary
        b = u.shape[0]
        h2 = 2.0 * pr.H
        f = pr.linear_cost(z0)
        c = pr.constraint_values(z0, u, lc)
        iters = np.zeros(b, dtype=np.int64)
        active = np.ones(b, dtype=bool)
        inv_omega = 1.0 / cfg.omega
        if callback is not None:
            callback(0, u, z0, lc, env_index)
        for k in range(max_iter):
            if deadline is not None and time.perf_counter() >= deadline:
                break
            s = 1.0 - beta * (c + inv_omega)
            grad_j = u @ h2 + 2.0 * f  # H symmetric
            grad = grad_j + self._gt_mul(lam * beta / s, lc)
            m = self._gt_w_g(lam * beta * beta / (s * s), lc) + h2
            d = -cfg.zeta * np.linalg.solve(m, grad[..., None])[..., 0]
            gd = self._g_mul(d, lc)
            # (1) fraction-to-boundary: c + alpha gd <= (1 - tau) c < 0
            with np.errstate(divide="ignore", invalid="ignore"):
                ratio = np.where(gd > 0.0, -(c + STRICT_MARGIN) / gd, np.inf)
            alpha_max = np.minimum(1.0, tau * ratio.min(axis=1))
            # (2) Armijo backtracking on B(., lambda); only envs still failing are re-tried
            dhd = ((d @ pr.H) * d).sum(1)
            gjd = (grad_j * d).sum(1)
            gbd = (grad * d).sum(1)
            log_s = np.log(s)
            alpha = np.zeros(b)
            pend = np.arange(b)
            trial = alpha_max.copy()
            for _ in range(cfg.max_backtracks + 1):
                at = trial[pend]
                sc = 1.0 - beta * (c[pend] + at[:, None] * gd[pend] + inv_omega)
                okd = (sc > 0.0).all(axis=1)
                with np.errstate(divide="ignore", invalid="ignore"):
                    dbar = -(lam[pend] * (np.log(np.where(sc > 0.0, sc, 1.0)) - log_s[pend])).sum(1)
                dphi = at * gjd[pend] + at * at * dhd[pend] + dbar
                ok = okd & (dphi <= cfg.armijo * at * gbd[pend])
                alpha[pend[ok]] = at[ok]
                pend = pend[~ok]
                if pend.size == 0:
                    break
                trial[pend] *= cfg.backtrack
            alpha = np.where(active, alpha, 0.0)
            u_try = u + alpha[:, None] * d
            c_try = pr.constraint_values(z0, u_try, lc)  # exact rows: strictness guard
            keep = (c_try >= -STRICT_MARGIN).any(axis=1)
            alpha = np.where(keep, 0.0, alpha)
            step = alpha[:, None] * d
            u = np.where(keep[:, None], u, u_try)
            c = np.where(keep[:, None], c, c_try)
            # dual: Euler step of eq. (REAP) in log-coordinates, projection Psi = clip
            if cfg.dual_predictor:  # dual gradient at the primal flow's target u + d
                s_new = 1.0 - beta * (c - alpha[:, None] * gd + gd + inv_omega)
            else:
                s_new = 1.0 - beta * (c + inv_omega)
            s_new = np.maximum(s_new, 1.0 / cfg.dual_growth_max)
            lam_new = np.clip(lam * s_new ** (-cfg.zeta_dual), cfg.lambda_min, cfg.lambda_max)
            lam_new = np.where(active[:, None], lam_new, lam)
            dlam = np.abs(lam_new - lam).max(axis=1) * beta
            lam = lam_new
            iters += active
            converged = (np.abs(step).max(axis=1) < cfg.tol) & (dlam < cfg.tol)
            active &= ~converged
            if callback is not None:
                callback(k + 1, u, z0, lc, env_index)
            if not active.any():
                break
        return u, lam, iters

    def _iterate_compiled(self, z0: np.ndarray, u: np.ndarray, lam: np.ndarray,
                          lc: LinearizedConstraints, max_iter: int, deadline: float | None,
                          env_index: np.ndarray, callback: IterateCallback | None
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """_iterate through the compiled kernel: the whole budget in one call, or one call per
        iteration when a callback watches the iterates."""
        b = u.shape[0]
        u = np.array(u, dtype=np.float64, order="C")
        lam = np.array(lam, dtype=np.float64, order="C")
        f = self.problem.linear_cost(z0)
        iters = np.zeros(b, dtype=np.int64)
        active = np.ones(b, dtype=bool)
        if callback is None:
            self.kernel.iterate(z0, f, u, lam, lc, max_iter, deadline, iters, active)
            return u, lam, iters
        callback(0, u.copy(), z0, lc, env_index)
        for k in range(max_iter):
            if self.kernel.iterate(z0, f, u, lam, lc, 1, deadline, iters, active) == 0:
                break  # the deadline
            callback(k + 1, u.copy(), z0, lc, env_index)
            if not active.any():
                break
        return u, lam, iters

    # ------------------------------------------------------------------ feasible start
    def _feasible_start(self, z0: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray, LinearizedConstraints, np.ndarray,
                                   np.ndarray]:
        """(u, lam, rows, feasible, recovering) that plan() iterates from (module docstring)."""
        cfg, pr = self.config, self.problem
        bsz = len(z0)
        # feasible start: warm start re-linearized around its own prediction ...
        u = np.where(self._has_warm[:, None], self._u_warm, 0.0)
        lam = np.where(self._has_warm[:, None] & cfg.warm_start_duals, self._lam_warm,
                       cfg.lambda_init)
        lc = pr.linearize(pr.predict(z0, u))
        feasible = pr.constraint_values(z0, u, lc).max(axis=1) < -STRICT_MARGIN
        # ... else u = 0 linearized at z_0
        cold = ~feasible
        if cold.any():
            u[cold] = 0.0
            lam[cold] = cfg.lambda_init
            lc0 = pr.linearize_at_rest(z0[cold])
            lc.a[cold], lc.b[cold] = lc0.a, lc0.b
            feasible[cold] = pr.constraint_values(z0[cold], u[cold], lc0).max(axis=1) < -STRICT_MARGIN
        # ... else, inside a tightened margin but physically clear (model mismatch: the real
        # robot lags the single integrator): recovery start, see _relax_violated
        recovering = np.zeros(bsz, dtype=bool)
        if cfg.recovery in ("relax", "relax_push") and (~feasible).any():
            rec = np.nonzero(~feasible & ~self.arena.in_collision(z0))[0]
            if rec.size:
                lc.b[rec] = self._relax_violated(z0[rec], lc.a[rec], lc.b[rec])
                u[rec] = 0.0
                lam[rec] = cfg.lambda_init
                ok = pr.constraint_values(z0[rec], u[rec], lc.take(rec)).max(axis=1) < 0.0
                feasible[rec] = ok
                recovering[rec] = ok
        return u, lam, lc, feasible, recovering

    # ------------------------------------------------------------------ recovery
    def _relax_violated(self, z0: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Offsets b' of the halfspaces a^T z + b <= 0 (linearized at rest, every z_k = z_0)
        where every row that z_0 violates (or nearly) is moved to pass recovery_slack beyond
        z_0: a^T (z - z_0) <= recovery_slack. u = 0 is then strictly feasible, and REAP's plan
        never goes deeper into a violated margin than now (plus the slack) while it is free
        to slide along it or leave it; rows z_0 satisfies are unchanged."""
        slack = self.config.recovery_slack
        at_z0 = (a * z0[:, None, None, :]).sum(-1)  # (b, N, n_s)
        violated = at_z0 + b > -slack
        return np.where(violated, -at_z0 - slack, b)

    def _recovery_push(self, z0: np.ndarray, u_plan: np.ndarray) -> np.ndarray:
        """relax_push: the relaxed plan's first input plus an outward velocity proportional to
        the depth in each tightened margin, recovery_gain * sum_i depth_i n_i, clipped to the
        input box. Depths are geometric, not those of the (tie-break rotated) linearization:
        for a cylinder depth = inflation - |z_0 - c| along the radial n = (z_0 - c) / |z_0 - c|,
        for a wall its margin halfspace's violation along its inward normal. Checked like the
        push-out: kept only if the one-step prediction violates no linearized margin that z_0
        satisfies and does not move into (or deeper into) a collision; else the relaxed plan.
        """
        pr, cfg = self.problem, self.config
        v = z0[:, None, :] - pr.centers  # (b, K, 2)
        dist = np.linalg.norm(v, axis=-1)
        radial = v / np.maximum(dist, 1e-9)[..., None]
        push = (radial * np.maximum(pr.inflation - dist, 0.0)[..., None]).sum(1)
        wall_depth = z0 @ pr.wall_a.T + pr.wall_b  # (b, walls), > 0 inside a wall margin
        push -= np.maximum(wall_depth, 0.0) @ pr.wall_a
        u = np.clip(u_plan + cfg.recovery_gain * push, -cfg.u_max, cfg.u_max)
        lc = pr.linearize(z0[:, None, :])  # at rest, first stage: z_1 linearized at z_0
        ok = self._step_is_checked(z0, u, lc.a[:, 0], lc.b[:, 0])
        return np.where(ok[:, None], u, u_plan)

    def _step_is_checked(self, z0: np.ndarray, u: np.ndarray, a: np.ndarray,
                         bb: np.ndarray) -> np.ndarray:
        """The check of a recovery or push-out input u (B, 2): its one-step prediction violates
        no margin a^T z + b <= 0 (rows linearized at rest at z_0) that z_0 satisfies, and does
        not move into a collision, or when already colliding increases the clearance."""
        z1 = z0 + self.problem.dt * u
        satisfied = (a * z0[:, None, :]).sum(-1) + bb < 0.0
        newly_violated = (satisfied & ((a * z1[:, None, :]).sum(-1) + bb >= 0.0)).any(axis=1)
        # physical clearance (min over cylinders and walls) must not shrink while colliding
        ar = self.arena
        dist0 = np.minimum(ar.obstacle_distances(z0).min(-1), ar.wall_distances(z0).min(-1))
        dist1 = np.minimum(ar.obstacle_distances(z1).min(-1), ar.wall_distances(z1).min(-1))
        return ~newly_violated & (~ar.in_collision(z1) | (dist1 > dist0))

    # ------------------------------------------------------------------ unsafe action
    def _push_out(self, z0: np.ndarray) -> np.ndarray:
        """One-step move away from the violated tightened constraints, checked; else zero."""
        cfg = self.config
        lc = self._linearize(z0[:, None, :])  # at rest, first stage: z_1 linearized at z_0
        a, bb = lc.a[:, 0], lc.b[:, 0]  # (b, n_s, 2), (b, n_s): unrotated enough at z0
        val = (a * z0[:, None, :]).sum(-1) + bb
        viol = val >= 0.0
        direction = -(a * viol[..., None]).sum(1)
        if cfg.unsafe_action == "zero":
            return np.zeros_like(z0)
        nrm = np.abs(direction).max(axis=1, keepdims=True)
        u = np.where(nrm > 1e-12, cfg.u_max * direction / np.maximum(nrm, 1e-12), 0.0)
        ok = self._step_is_checked(z0, u, a, bb)
        return np.where(ok[:, None], u, 0.0)

    # ------------------------------------------------------------------ public API
    def plan(self, position: np.ndarray, yaw: np.ndarray | float, budget: int | None = None,
             t_cpu: float | None = None, callback: IterateCallback | None = None) -> PlanResult:
        """Planner agent action u_dagger for B envs.

        Args:
            position: (B, 2) world positions z_t (eq. zObs).
            yaw: (B,) headings (rad), only for the body-frame output.
            budget: iteration budget (default config.max_iterations).
            t_cpu: wall-clock budget in seconds for the whole call (default config.t_cpu);
                iteration stops at whichever budget ends first.
            callback: called with every iterate (for feasibility checks).
        """
        t0 = time.perf_counter()
        cfg, pr = self.config, self.problem
        z0 = _as_positions(position)
        if self.lag is not None:  # plan from where the input takes effect (lag_compensation)
            z_pred = self.lag.predict(z0)
            z0 = np.where(self.arena.in_collision(z_pred)[:, None], z0, z_pred)
        bsz = z0.shape[0]
        yaw = np.broadcast_to(np.asarray(yaw, dtype=np.float64), (bsz,))
        if not np.all(np.isfinite(yaw)):
            raise ValueError("yaw contains NaN or inf")
        max_iter = cfg.max_iterations if budget is None else int(budget)
        if max_iter < 0:
            raise ValueError("budget must be >= 0")
        t_cpu = cfg.t_cpu if t_cpu is None else float(t_cpu)
        deadline = None if t_cpu is None else t0 + t_cpu
        if self._has_warm is None or self._has_warm.shape[0] != bsz:
            self._u_warm = np.zeros((bsz, pr.n_u))
            self._lam_warm = np.full((bsz, pr.n_rows), cfg.lambda_init)
            self._has_warm = np.zeros(bsz, dtype=bool)
        if self.kernel is None:
            u, lam, lc, feasible, recovering = self._feasible_start(z0)
        else:
            clear = (~self.arena.in_collision(z0) if cfg.recovery in ("relax", "relax_push")
                     else np.zeros(bsz, dtype=bool))
            u, lam, lc, feasible, recovering = self.kernel.feasible_start(
                z0, self._u_warm, self._lam_warm, self._has_warm, clear)
        idx = np.nonzero(feasible)[0]
        iters = np.zeros(bsz, dtype=np.int64)
        u_out = np.zeros((bsz, pr.n_u))
        lam_out = np.full((bsz, pr.n_rows), cfg.lambda_init)
        if idx.size:
            iterate = self._iterate if self.kernel is None else self._iterate_compiled
            uv, lv, it = iterate(z0[idx], u[idx], lam[idx], lc.take(idx), max_iter, deadline,
                                 idx, callback)
            u_out[idx], lam_out[idx], iters[idx] = uv, lv, it
        u_world = u_out[:, :2].copy()
        if cfg.recovery == "relax_push" and recovering.any():
            push = self._recovery_push if self.kernel is None else self.kernel.recovery_push
            u_world[recovering] = push(z0[recovering], u_world[recovering])
        bad = ~feasible
        valid = feasible.copy()
        if bad.any():
            log.debug("REAP: %d env(s) without a feasible start", int(bad.sum()))
            u_world[bad] = self._push_out(z0[bad])
            if cfg.recovery == "push_out":  # a checked push-out of a clear robot is a valid answer
                valid[bad] = ~self.arena.in_collision(z0[bad]) & (np.abs(u_world[bad]).max(axis=1) > 0)
        self._store_warm(u_out, lam_out, feasible)
        if not np.all(np.isfinite(u_world)):  # defensive: never hand out NaN
            nan = ~np.isfinite(u_world).all(axis=1)
            u_world[nan] = 0.0
            valid = valid & ~nan
        return PlanResult(u_world=u_world, u_body=world_to_body(u_world, yaw), valid=valid,
                          iterations=iters, compute_time_s=time.perf_counter() - t0,
                          u_sequence=u_out)


def _compiled_kernel(problem: MpcProblem, config: ReapConfig):
    """fast/reap_kernel.ReapKernel as config.kernel asks, or None for the numpy primitives."""
    global _fallback_logged
    if config.kernel == "python":
        return None
    from .fast import reap_kernel

    lib, why = reap_kernel.load(), reap_kernel.load_error()
    if lib is not None:
        try:
            return reap_kernel.ReapKernel(lib, problem, config)
        except ValueError as exc:  # a problem the kernel does not take
            why = str(exc)
    if config.kernel == "compiled":
        raise RuntimeError(f"the compiled REAP kernel: {why}")
    if not _fallback_logged:
        _fallback_logged = True
        log.warning("compiled REAP kernel unavailable (%s); REAP runs its numpy path", why)
    return None
