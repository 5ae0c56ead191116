"""Condensed MPC problem: eqs. (LinearModel), (TightenedSets), (MPCCostFunction), (Constraintall)."""

from __future__ import annotations

import numpy as np
import pytest

from pripg_core.arena import Arena
from pripg_planner_node.config import ReapConfig
from pripg_planner_node.mpc_problem import MpcProblem
from pripg_planner_node.terminal_ingredients import lqr_terminal_weight


@pytest.fixture(scope="module")
def problem() -> MpcProblem:
    return MpcProblem(Arena(), ReapConfig())


def _inside_states(pr: MpcProblem, rng: np.random.Generator, n: int, slack: float = 0.0) -> np.ndarray:
    ar = pr.arena
    cand = rng.uniform([ar.x_min, ar.y_min], [ar.x_max, ar.y_max], size=(20 * n, 2))
    return cand[pr.strictly_inside(cand, slack)][:n]


def test_prediction_is_the_single_integrator(problem: MpcProblem) -> None:
    rng = np.random.default_rng(0)
    z0 = rng.normal(size=(3, 2))
    u = rng.uniform(-0.5, 0.5, size=(3, problem.n_u))
    z = z0.copy()
    pred = problem.predict(z0, u)
    for k in range(problem.N):
        z = z + 0.02 * u[:, 2 * k:2 * k + 2]  # z+ = z + 0.02 u
        np.testing.assert_allclose(pred[:, k], z, atol=1e-12)
    np.testing.assert_allclose(pred.reshape(3, -1), np.tile(z0, (1, problem.N)) + u @ problem.S.T)


def test_condensed_cost_matches_stage_sum(problem: MpcProblem) -> None:
    rng = np.random.default_rng(1)
    z0 = rng.normal(size=(4, 2))
    u1, u2 = rng.normal(size=(2, 4, problem.n_u))
    f = problem.linear_cost(z0)

    def quad(u: np.ndarray) -> np.ndarray:
        return np.einsum("bi,ij,bj->b", u, problem.H, u) + 2 * (f * u).sum(1)

    # J(u) = u^T H u + 2 f^T u + const: differences of the stage sum equal differences here
    np.testing.assert_allclose(problem.cost(z0, u1) - problem.cost(z0, u2), quad(u1) - quad(u2),
                               rtol=1e-10, atol=1e-9)


def test_terminal_weight_is_dare_solution() -> None:
    a, b, q, r = np.eye(2), 0.02 * np.eye(2), np.eye(2), 0.5 * np.eye(2)
    p, k = lqr_terminal_weight(a, b, q, r)
    riccati = a.T @ p @ a - a.T @ p @ b @ np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a) + q
    np.testing.assert_allclose(p, riccati, rtol=1e-9)
    assert np.all(np.abs(np.linalg.eigvals(a + b @ k)) < 1.0)
    pr_q = MpcProblem(Arena(), ReapConfig(terminal_weight="q"))
    np.testing.assert_allclose(pr_q.LN, np.eye(2))
    assert MpcProblem(Arena()).LN[0, 0] > 30.0  # DARE: ~35.9 I


def test_dense_rows_equal_structured_rows_and_are_unit_norm(problem: MpcProblem) -> None:
    rng = np.random.default_rng(2)
    z0 = _inside_states(problem, rng, 8)
    lc = problem.linearize(problem.predict(z0, rng.uniform(-0.5, 0.5, (8, problem.n_u))))
    eta, g = problem.condense(z0, lc)
    assert eta.shape == (8, problem.n_rows, problem.n_u)
    np.testing.assert_allclose(np.linalg.norm(eta, axis=2), 1.0, atol=1e-12)
    assert not (eta[:, ~problem.structural_mask()] != 0).any()
    u = rng.normal(size=(8, problem.n_u))
    np.testing.assert_allclose(problem.constraint_values(z0, u, lc),
                               np.einsum("bij,bj->bi", eta, u) + g, atol=1e-12)


def test_inflation_and_wall_margin_come_from_the_arena() -> None:
    ar = Arena()
    pr = MpcProblem(ar, ReapConfig(obstacle_margin=0.05))
    np.testing.assert_allclose(pr.inflation, ar.obstacle_radius + ar.robot_radius + 0.05)
    assert pr.wall_margin == pytest.approx(ar.robot_radius + 0.05)
    pr2 = MpcProblem(ar, ReapConfig(obstacle_inflation=0.30, wall_margin=0.35))
    np.testing.assert_allclose(pr2.inflation, 0.30)
    assert pr2.wall_margin == 0.35
    moved = Arena(obstacles=((0.5, 0.5),))
    assert MpcProblem(moved).centers.tolist() == [[0.5, 0.5]]


@pytest.mark.parametrize("tie_break", [0.0, 0.35])
def test_halfspaces_are_inner_approximations_containing_their_point(tie_break: float) -> None:
    pr = MpcProblem(Arena(), ReapConfig(tie_break_angle=tie_break))
    rng = np.random.default_rng(3)
    p = _inside_states(pr, rng, 200).reshape(-1, 1, 2)
    p = np.repeat(p, pr.N, axis=1)
    p = p + rng.normal(scale=0.01, size=p.shape)
    p = p[pr.strictly_inside(p.reshape(-1, 2)).reshape(p.shape[:2]).all(1)]
    lc = pr.linearize(p)
    val = (lc.a * p[:, :, None, :]).sum(-1) + lc.b
    assert (val < 0).all()  # each linearization point satisfies its own halfspaces
    # any point in the obstacle halfspace is outside the inflated disc
    q = rng.uniform([-2.2, -2.0], [2.0, 3.5], size=(5000, 2))
    a, b = lc.a[0, 0, :pr.n_obs], lc.b[0, 0, :pr.n_obs]
    inside_half = (q @ a.T + b) <= 0
    dist = np.linalg.norm(q[:, None] - pr.centers, axis=-1)
    assert (dist[inside_half] >= pr.inflation[None].repeat(len(q), 0)[inside_half] - 1e-12).all()


def test_bad_input_raises(problem: MpcProblem) -> None:
    lc = problem.linearize_at_rest(np.zeros((1, 2)))
    with pytest.raises(ValueError):
        problem.condense(np.array([[np.nan, 0.0]]), lc)
    with pytest.raises(ValueError):
        problem.condense(np.zeros((1, 3)), lc)
    with pytest.raises(ValueError):
        MpcProblem(Arena(), ReapConfig(obstacle_margin=10.0))  # goal no longer inside
    with pytest.raises(ValueError):
        ReapConfig(terminal_weight="lqr-set")


def test_flank_blocked_follows_the_geometry() -> None:
    # one cylinder close to the left wall: its left flank (seen towards the goal) is closed
    ar = Arena(obstacles=((-1.7, 0.0), (0.0, 0.0)))
    pr = MpcProblem(ar, ReapConfig())
    assert pr.flank_blocked.tolist() == [[True, False], [False, False]]
