"""Configuration of the REAP-based planner agent (paper Sections II-C, II-D, III, VI-A).

Defaults are the paper's values where the paper gives them (single integrator at 50 Hz,
N = 15, beta = 100, u_low = u_high = 0.5 m/s, goal from the Arena) and the REAP-T / authors'
code values where the paper is silent (Q = I, R = 0.5 I, P = Q in the authors' code).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field


@dataclass(frozen=True)
class ReapConfig:
    """Parameters of eqs. (LinearModel), (TightenedSets), (OptimizationProblemMain),
    (BarrierFunction) and (REAP).

    Model and cost (eq. LinearModel, eq. MPCCostFunction):
        dt: sampling period of the single integrator z+ = z + dt u (A = I, B = dt I).
        horizon: prediction horizon N.
        q_weight, r_weight: L_x = q_weight I, L_u = r_weight I.
        terminal_weight: "dare" (default, REAP-T: L_N from the discrete algebraic Riccati
            equation of (A, B, L_x, L_u)) or "q" (the authors' code: L_N = L_x).
    Tightened sets (eq. TightenedSets):
        u_max: box input limit |u_i| <= u_max per world axis (paper: 0.5 m/s).
        obstacle_margin: extra clearance (m): inflation = obstacle_radius + arena.robot_radius
            + obstacle_margin (0.70 m in all by default; docs/results.md gives the sweep).
        obstacle_inflation: if not None, the total inflation radius used instead (the
            authors' code uses 0.30 m, which is less than the physical collision distance
            0.23 + robot_radius of the Arena; use only to reproduce their planner).
        wall_margin: if None, arena.robot_radius + obstacle_margin (consistent with the
            Arena's collision test); the authors' code uses 0.35 m.
        tie_break_angle: rotation (rad) of an obstacle halfspace normal when the robot is
            (nearly) straight behind the obstacle as seen from the goal; breaks the symmetric
            deadlock towards a deterministic side (+x when exactly on the centre line).
        tie_break_cone: half-angle (rad) of the cone behind an obstacle where the rotation
            acts (linearly faded to zero at the cone's edge).
        tie_break_blocked_cone: the wider cone used when the point's own flank of the
            cylinder is closed by a wall margin or another cylinder (a concave dead end);
            the rotation then points to the open flank.
        tie_break_blocked_angle: the largest rotation (rad) in that case (capped by
            feasibility of the linearization point).
    Barrier and flow (eq. BarrierFunction, eq. REAP):
        beta: barrier sharpness (paper: 100).
        omega: tightening omega of eq. (BarrierFunction): the flow converges to the problem
            with every (unit-norm) constraint tightened by 1/omega m/s; omega >= beta.
        zeta: primal flow speed (Euler step length before the step rule; 1 = full
            Newton-preconditioned step).
        zeta_dual: dual flow speed (Euler step in log-coordinates of lambda).
        dual_predictor: evaluate the dual gradient of eq. (REAP) at the primal flow's target
            u + d (an extragradient-type discretization) instead of at the feasible iterate;
            same fixed points, much faster dual convergence when the primal is stopped by the
            fraction-to-boundary rule.
        dual_growth_max: per-iteration bound on lambda_new / lambda (part of Psi).
        lambda_init, lambda_min, lambda_max: initial dual value and the box of the dual
            projection Psi.
        fraction_to_boundary: every iterate keeps c_i(u) <= (1 - tau) c_i(u_prev) < 0.
        armijo: sufficient-decrease constant of the backtracking on the barrier function.
        backtrack: step shrink factor of the backtracking.
        max_backtracks: how many step lengths the backtracking tries at most.
        warm_start_duals: also shift the duals lambda of the previous call (else restart
            them at lambda_init; the primal warm start is always used when feasible).
    Budget:
        max_iterations: default iteration budget per plan() call.
        t_cpu: default wall-clock budget (s) per call, or None for iterations only.
        tol: an env stops iterating when its primal step and dual change are below tol.
        kernel: "auto" (compiled C where it loads, else numpy), "compiled" or "python"
            (reap.py's numpy reference); the same iterates to float64 rounding. The
            environment variable PRIPG_REAP_KERNEL overrides the default.
    Recovery (inside a tightened margin but physically clear, Arena.in_collision false: the
    real robot lags the single integrator and overshoots into the margin):
        recovery: "relax_push" (relax the violated rows, plan, add an outward velocity
            recovery_gain * depth), "push_out" (the checked push-out move), "relax" (relax
            only, for robots that track the model) or "none" (such states are unsafe).
        recovery_slack: how far (m) a "relax"/"relax_push" plan may go deeper into a
            violated margin.
        recovery_gain: relax_push's outward speed per metre of depth in a margin (1/s).
    Lag compensation (lag_compensation.LagCompensator; beyond the paper):
        lag_lookahead: REAP plans from z_t + lag_lookahead * v_hat_t, the robot's position when
            the new input takes effect (the Go2's velocity lag is ~0.2 s); 0 plans from z_t
            as in the paper.
        lag_smoothing: exponential smoothing factor (per step) of the finite-difference
            velocity estimate v_hat.
        lag_jump: a position step larger than this (m) restarts the estimate (a reset).
    Unsafe handling (physically in collision, or no feasible start):
        unsafe_action: "push_out" (a one-step move away from the violated constraints,
            used only if it keeps every satisfied constraint satisfied and is collision-free;
            zero otherwise) or "zero".
    """

    dt: float = 0.02
    horizon: int = 15
    q_weight: float = 1.0
    r_weight: float = 0.5
    terminal_weight: str = "dare"
    u_max: float = 0.5
    obstacle_margin: float = 0.15
    obstacle_inflation: float | None = None
    wall_margin: float | None = None
    tie_break_angle: float = 0.35
    tie_break_cone: float = 0.35
    tie_break_blocked_cone: float = 1.5707963267948966
    tie_break_blocked_angle: float = 1.0
    beta: float = 100.0
    omega: float = 1.0e5
    zeta: float = 1.0
    zeta_dual: float = 1.0
    dual_predictor: bool = True
    dual_growth_max: float = 3.0
    lambda_init: float = 1.0e-2
    lambda_min: float = 1.0e-6
    lambda_max: float = 1.0e6
    fraction_to_boundary: float = 0.99
    armijo: float = 1.0e-4
    backtrack: float = 0.5
    max_backtracks: int = 12
    warm_start_duals: bool = True
    max_iterations: int = 10
    t_cpu: float | None = None
    tol: float = 1.0e-10
    kernel: str = field(default_factory=lambda: os.environ.get("PRIPG_REAP_KERNEL", "auto"))
    recovery: str = "relax_push"
    recovery_slack: float = 1.0e-3
    recovery_gain: float = 6.0
    lag_lookahead: float = 0.2
    lag_smoothing: float = 0.3
    lag_jump: float = 0.1
    unsafe_action: str = "push_out"

    def __post_init__(self) -> None:
        if self.dt <= 0 or self.horizon < 1:
            raise ValueError("ReapConfig: dt must be > 0 and horizon >= 1")
        if self.q_weight < 0 or self.r_weight <= 0:
            raise ValueError("ReapConfig: need q_weight >= 0 and r_weight > 0 (L_u > 0)")
        if self.terminal_weight not in ("dare", "q"):
            raise ValueError("ReapConfig: terminal_weight must be 'dare' or 'q'")
        if self.u_max <= 0:
            raise ValueError("ReapConfig: u_max must be > 0")
        if self.beta <= 0 or self.omega < self.beta:
            raise ValueError("ReapConfig: need beta > 0 and omega >= beta")
        if self.zeta <= 0 or self.zeta_dual <= 0 or self.dual_growth_max <= 1:
            raise ValueError("ReapConfig: need zeta, zeta_dual > 0 and dual_growth_max > 1")
        if not 0.0 < self.fraction_to_boundary < 1.0:
            raise ValueError("ReapConfig: fraction_to_boundary must be in (0, 1)")
        if not 0.0 < self.backtrack < 1.0 or self.max_backtracks < 0:
            raise ValueError("ReapConfig: backtrack must be in (0, 1), max_backtracks >= 0")
        if not 0.0 < self.lambda_min <= self.lambda_init <= self.lambda_max:
            raise ValueError("ReapConfig: need 0 < lambda_min <= lambda_init <= lambda_max")
        if self.max_iterations < 0:
            raise ValueError("ReapConfig: max_iterations must be >= 0")
        if self.t_cpu is not None and self.t_cpu < 0:
            raise ValueError("ReapConfig: t_cpu must be >= 0 or None")
        if self.recovery not in ("push_out", "relax", "relax_push", "none") \
                or not self.recovery_slack >= 0.0 or not self.recovery_gain >= 0.0:
            raise ValueError("ReapConfig: recovery must be push_out, relax, relax_push or none; "
                             "recovery_slack >= 0, recovery_gain >= 0")
        if self.lag_lookahead < 0 or not 0.0 < self.lag_smoothing <= 1.0 or self.lag_jump <= 0:
            raise ValueError("ReapConfig: need lag_lookahead >= 0, 0 < lag_smoothing <= 1, "
                             "lag_jump > 0")
        if self.kernel not in ("auto", "compiled", "python"):
            raise ValueError(f"ReapConfig: kernel must be auto, compiled or python, got "
                             f"{self.kernel!r}")
        if self.unsafe_action not in ("push_out", "zero"):
            raise ValueError("ReapConfig: unsafe_action must be 'push_out' or 'zero'")
