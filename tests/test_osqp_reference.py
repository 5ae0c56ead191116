"""OSQP reference u* of eq. (OptimizationProblemMain): the same condensed QP, updated in place."""

from __future__ import annotations

import numpy as np
import pytest

from pripg_core.arena import Arena
from pripg_planner_node.config import ReapConfig
from pripg_planner_node.mpc_problem import MpcProblem
from pripg_planner_node.osqp_reference import OsqpReference


@pytest.fixture(scope="module")
def problem() -> MpcProblem:
    return MpcProblem(Arena(), ReapConfig())


def _states(pr: MpcProblem, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    ar = pr.arena
    cand = rng.uniform([ar.x_min, ar.y_min], [ar.x_max, ar.y_max], size=(20 * n, 2))
    return cand[pr.strictly_inside(cand, 0.01)][:n]


def test_solution_satisfies_kkt(problem: MpcProblem) -> None:
    z0 = _states(problem, 12, 0)
    lc = problem.linearize_at_rest(z0)
    ref = OsqpReference(problem)
    u = ref.solve(z0, lc)
    y = ref.last_y
    eta, g = problem.condense(z0, lc)
    c = np.einsum("bij,bj->bi", eta, u) + g
    assert np.isfinite(u).all()
    assert c.max() <= 1e-7  # primal feasible
    assert y.min() >= -1e-7  # dual feasible (only upper bounds)
    grad = 2 * u @ problem.H + 2 * problem.linear_cost(z0) + np.einsum("bij,bi->bj", eta, y)
    assert np.abs(grad).max() <= 1e-6  # stationarity
    assert np.abs(y * c).max() <= 1e-7  # complementarity
    assert (np.abs(u) > 0.49).any()  # the input box is active somewhere: a real QP


def test_in_place_update_equals_fresh_setup(problem: MpcProblem) -> None:
    z0 = _states(problem, 6, 1)
    lc = problem.linearize(problem.predict(z0, np.full((6, problem.n_u), 0.1)))
    shared = OsqpReference(problem)
    shared.solve(_states(problem, 6, 2), problem.linearize_at_rest(_states(problem, 6, 2)))
    u_shared = shared.solve(z0, lc)
    for i in range(6):
        fresh = OsqpReference(problem).solve(z0[i:i + 1], lc.take(np.array([i])))
        np.testing.assert_allclose(u_shared[i], fresh[0], atol=1e-6)


def test_unconstrained_near_goal_is_the_lqr_like_solution(problem: MpcProblem) -> None:
    z0 = problem.goal[None] + np.array([[0.01, -0.02]])
    u = OsqpReference(problem).solve(z0, problem.linearize_at_rest(z0))
    u_free = -np.linalg.solve(problem.H, problem.linear_cost(z0)[0])
    np.testing.assert_allclose(u[0], u_free, atol=1e-7)
