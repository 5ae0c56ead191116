"""REAP's compiled kernel (fast/reap_kernel.py, csrc/reap.c) against the numpy reference path.

Each plan() call is compared from the same inputs (state, warm start, lag-compensation
history): the iterates of eq. (REAP) agree to float64 rounding. Closed-loop trajectories are
not compared: warm-started REAP carries any rounding difference into the next call, and a
1e-15 m change of the position alone separates two numpy runs by centimetres/s within a few
hundred steps, so agreement per call is what "the same iterates" can mean.
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
import pytest

from pripg_core.arena import Arena
from pripg_planner_node import reap
from pripg_planner_node.config import ReapConfig
from pripg_planner_node.fast import reap_kernel
from pripg_planner_node.reap import ReapPlanner

ARENA = Arena()
U_TOL = 2e-9  # m/s: the compiled kernel against the NumPy path over these cases (the duals reach 1e6)


def test_library_loads() -> None:
    # `make test` builds it (scripts/setup.sh): a missing build is a failure, not a skip.
    assert reap_kernel.load() is not None, reap_kernel.load_error()
    assert ReapPlanner(ARENA, ReapConfig(kernel="auto")).kernel is not None
    assert ReapPlanner(ARENA, ReapConfig(kernel="python")).kernel is None


def _mixed_states(pl: ReapPlanner, rng: np.random.Generator, n: int) -> np.ndarray:
    """Feasible states, states near a cylinder (behind it as seen from the goal, where the
    tie-break rotates, and inside its margin: recovery), inside a wall margin, in collision."""
    pr = pl.problem
    cand = rng.uniform([ARENA.x_min, ARENA.y_min], [ARENA.x_max, ARENA.y_max], size=(20 * n, 2))
    free = cand[pr.strictly_inside(cand)][: n // 2]
    k = rng.integers(0, pr.n_obs, size=n - len(free))
    behind = -pr._gdir[k]  # straight behind the cylinder, turned by up to +-1 rad
    ang = rng.uniform(-1.0, 1.0, size=len(k))
    ca, sa = np.cos(ang), np.sin(ang)
    direction = np.stack([ca * behind[:, 0] - sa * behind[:, 1],
                          sa * behind[:, 0] + ca * behind[:, 1]], axis=1)
    radius = pr.inflation[k] + rng.uniform(-0.12, 0.05, size=len(k))  # some in the margin
    near = pr.centers[k] + radius[:, None] * direction
    wall = np.array([[ARENA.x_min + pr.wall_margin - 0.02, -1.0],
                     [0.3, ARENA.y_min + ARENA.robot_radius + 0.01]])
    z = np.concatenate([free, near, wall])
    inside = (z[:, 0] > ARENA.x_min) & (z[:, 0] < ARENA.x_max) & \
             (z[:, 1] > ARENA.y_min) & (z[:, 1] < ARENA.y_max)
    return z[inside]


def _copy_state(src: ReapPlanner, dst: ReapPlanner) -> None:
    """dst starts its next call from exactly src's warm start and lag history."""
    for name in ("_u_warm", "_lam_warm", "_has_warm"):
        value = getattr(src, name)
        setattr(dst, name, None if value is None else value.copy())
    if src.lag is not None:
        dst.lag._z = None if src.lag._z is None else src.lag._z.copy()
        dst.lag._v = None if src.lag._v is None else src.lag._v.copy()


CONFIGS = {
    "default": ReapConfig(),
    "paper_plain": ReapConfig(lag_lookahead=0.0, terminal_weight="q"),
    "push_out": ReapConfig(recovery="push_out"),
    "relax": ReapConfig(recovery="relax", warm_start_duals=False),
    "none_zero": ReapConfig(recovery="none", unsafe_action="zero", dual_predictor=False),
    "slow_flow": ReapConfig(zeta=0.7, zeta_dual=0.5, max_backtracks=3, tie_break_angle=0.0),
    # overshooting steps and a strict sufficient decrease: the Armijo backtracking rejects
    # (in the default config the first candidate nearly always passes)
    "backtracking": ReapConfig(zeta=1.9, armijo=0.45, backtrack=0.6, max_backtracks=6),
}


@pytest.mark.parametrize("name", list(CONFIGS))
def test_plan_agrees_with_numpy_path_call_by_call(name: str) -> None:
    cfg = CONFIGS[name]
    ref = ReapPlanner(ARENA, dataclasses.replace(cfg, kernel="python"))
    fast = ReapPlanner(ARENA, dataclasses.replace(cfg, kernel="compiled"))
    rng = np.random.default_rng(7)
    z = _mixed_states(ref, rng, 24)
    yaw = rng.uniform(-np.pi, np.pi, size=len(z))
    seen = {"invalid": 0, "recovering": 0, "iterations": 0}
    for step in range(6):  # cold, then warm-started calls (the warm start infeasible for some)
        budget = [10, 3, 25, 0, 10, 1][step]
        _copy_state(ref, fast)
        a = ref.plan(z, yaw, budget=budget)
        b = fast.plan(z, yaw, budget=budget)
        np.testing.assert_array_equal(a.valid, b.valid)
        # an env stops once its step and dual change are below tol = 1e-10: rounding can move
        # that test by one iteration (the iterates then differ by about tol)
        assert np.abs(a.iterations - b.iterations).max() <= 1
        np.testing.assert_allclose(b.u_sequence, a.u_sequence, rtol=0, atol=U_TOL)
        np.testing.assert_allclose(b.u_world, a.u_world, rtol=0, atol=U_TOL)
        np.testing.assert_allclose(b.u_body, a.u_body, rtol=0, atol=U_TOL)
        np.testing.assert_allclose(fast._lam_warm, ref._lam_warm, rtol=1e-6, atol=1e-12)
        seen["invalid"] += int((~a.valid).sum())
        seen["iterations"] += int(a.iterations.sum())
        recovering = ~ref.problem.strictly_inside(z) & ~ARENA.in_collision(z)
        seen["recovering"] += int(recovering.sum())
        z = np.where(ARENA.in_collision(z)[:, None], z, z + cfg.dt * a.u_world)
    # the cases were exercised: iterations ran, some states were unsafe or recovering
    assert seen["iterations"] > 0 and seen["recovering"] > 0
    if cfg.recovery == "none":
        assert seen["invalid"] > 0


def test_primitives_agree_with_mpc_problem() -> None:
    pl = ReapPlanner(ARENA, ReapConfig(kernel="compiled"))
    pr, kern = pl.problem, pl.kernel
    rng = np.random.default_rng(3)
    z = _mixed_states(pl, rng, 40)
    z = np.concatenate([z, pr.centers[:2]])  # exactly at a centre: the normal is -goal direction
    z_lin = z[:, None, :] + rng.normal(0.0, 0.1, size=(len(z), pr.N, 2))
    z_lin[-2:] = pr.centers[:2, None, :]
    lc_ref, lc = pr.linearize(z_lin), kern.linearize(z_lin)
    np.testing.assert_allclose(lc.a, lc_ref.a, rtol=0, atol=1e-14)
    np.testing.assert_allclose(lc.b, lc_ref.b, rtol=0, atol=1e-14)
    u = rng.uniform(-0.6, 0.6, size=(len(z), pr.n_u))
    np.testing.assert_allclose(kern.constraint_values(z, u, lc_ref),
                               pr.constraint_values(z, u, lc_ref), rtol=0, atol=1e-14)
    # the in-place changes of the problem's geometry reach the kernel (tests rely on it)
    pr.flank_blocked[:] = ~pr.flank_blocked
    np.testing.assert_allclose(kern.linearize(z_lin).a, pr.linearize(z_lin).a, rtol=0, atol=1e-14)


def test_recovery_push_agrees_with_numpy_path() -> None:
    """_recovery_push and its check on states in and near the margins, down to contact
    (where the check refuses pushes that would not increase the clearance)."""
    ref = ReapPlanner(ARENA, ReapConfig(kernel="python"))
    kern = ReapPlanner(ARENA, ReapConfig(kernel="compiled")).kernel
    pr, rng = ref.problem, np.random.default_rng(13)
    k = rng.integers(0, pr.n_obs, size=400)
    ang = rng.uniform(0.0, 2 * np.pi, size=400)
    radius = ARENA.obstacle_radius + ARENA.robot_radius + rng.uniform(-0.01, 0.2, size=400)
    z = pr.centers[k] + radius[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    z = np.concatenate([z, [[ARENA.x_min + ARENA.robot_radius + 0.005, 1.0],
                            [0.4, ARENA.y_max - pr.wall_margin + 0.03]]])
    u_plan = rng.uniform(-0.5, 0.5, size=z.shape)
    a, b = ref._recovery_push(z, u_plan), kern.recovery_push(z, u_plan)
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-12)
    assert (a == u_plan).all(axis=1).any() and (a != u_plan).any(axis=1).any()  # both outcomes


def test_every_compiled_iterate_is_strictly_feasible() -> None:
    """The callback sees every iterate of the compiled path (one kernel call per iteration);
    each satisfies eq. (Constraintall) strictly, checked with the dense rows."""
    pl = ReapPlanner(ARENA, ReapConfig(kernel="compiled"))
    rng = np.random.default_rng(11)
    worst, count = -np.inf, 0

    def check(k, u, z0, lc, idx) -> None:
        nonlocal worst, count
        eta, g = pl.problem.condense(z0, lc)
        worst = max(worst, float((np.einsum("bij,bj->bi", eta, u) + g).max()))
        count += 1

    for _ in range(5):
        pl.reset()
        z = _mixed_states(pl, rng, 32)
        for budget in (int(rng.integers(1, 30)), int(rng.integers(0, 30))):
            res = pl.plan(z, np.zeros(len(z)), budget=budget, callback=check)
            z = np.where(ARENA.in_collision(z)[:, None], z, z + pl.config.dt * res.u_world)
    assert count > 20
    assert worst < 0.0


def test_budget_in_time_stops_the_compiled_iterations() -> None:
    z = _mixed_states(ReapPlanner(ARENA), np.random.default_rng(5), 16)
    # tol = 0: no env stops by convergence (10,000 iterations take ~1.5 s here), so only the
    # deadline can end the call early; 20 ms leaves room for a preemption on a loaded machine
    fast = ReapPlanner(ARENA, ReapConfig(kernel="compiled", recovery="none", tol=0.0))
    res = fast.plan(z, np.zeros(len(z)), budget=10_000, t_cpu=0.0)
    assert (res.iterations == 0).all()
    res = fast.plan(z, np.zeros(len(z)), budget=10_000, t_cpu=0.02)  # stops at the deadline
    assert 0 < res.iterations.max() < 10_000 and res.compute_time_s < 0.5


def test_kernel_choice_and_fallback(monkeypatch, caplog) -> None:
    with pytest.raises(ValueError, match="kernel"):
        ReapConfig(kernel="fortran")
    monkeypatch.setenv("PRIPG_REAP_KERNEL", "python")
    assert ReapConfig().kernel == "python"
    monkeypatch.setattr(reap_kernel, "load", lambda: None)
    monkeypatch.setattr(reap_kernel, "load_error", lambda: "not built (test)")
    with pytest.raises(RuntimeError, match="not built"):
        ReapPlanner(ARENA, ReapConfig(kernel="compiled"))
    monkeypatch.setattr(reap, "_fallback_logged", False)
    with caplog.at_level(logging.WARNING):
        pl = ReapPlanner(ARENA, ReapConfig(kernel="auto"))
    assert pl.kernel is None and "numpy path" in caplog.text
    assert pl.plan(np.array([[0.5, -1.0]]), 0.0).valid.all()
