"""REAP's delay compensation: velocity estimate from positions, prediction, resets."""

from __future__ import annotations

import numpy as np
import pytest

from pripg_core.arena import Arena
from pripg_planner_node.config import ReapConfig
from pripg_planner_node.lag_compensation import LagCompensator
from pripg_planner_node.reap import ReapPlanner

ARENA = Arena()


def _lag(**kw) -> LagCompensator:
    args = dict(lookahead=0.2, smoothing=0.3, jump=0.1, dt=0.02, max_speed=1.0)
    args.update(kw)
    return LagCompensator(**args)


def test_estimate_converges_to_the_velocity_and_predicts_ahead() -> None:
    lag = _lag()
    v = np.array([[0.4, -0.2], [0.0, 0.5]])
    z = np.array([[0.0, 0.0], [1.0, -1.0]])
    for _ in range(40):
        pred = lag.predict(z)
        z = z + 0.02 * v
    np.testing.assert_allclose(lag.velocity(), v, atol=1e-4)
    np.testing.assert_allclose(pred, z - 0.02 * v + 0.2 * v, atol=1e-4)


def test_jump_nan_and_reset_restart_the_estimate() -> None:
    lag = _lag()
    z = np.zeros((3, 2))
    for _ in range(20):
        lag.update(z)
        z = z + 0.02 * np.array([0.5, 0.0])
    z_next = z.copy()
    z_next[0] += [1.0, 1.0]  # env 0 was reset elsewhere: a jump
    v = lag.update(z_next)
    np.testing.assert_array_equal(v[0], 0.0)
    assert v[1, 0] > 0.4 and v[2, 0] > 0.4
    lag.reset(np.array([False, True, False]))
    v = lag.update(z_next + 0.01)
    np.testing.assert_array_equal(v[1], 0.0)  # fresh history: no velocity from one point
    assert v[2, 0] > 0.4
    lag.keep(np.array([False, False, True]))
    assert lag.velocity().shape == (1, 2)
    # the speed is capped (a plausible robot), whatever the steps
    fast = _lag(jump=10.0, max_speed=1.0)
    fast.update(np.zeros((1, 2)))
    assert np.linalg.norm(fast.update(np.array([[0.09, 0.0]]))) <= 1.0 + 1e-12
    with pytest.raises(ValueError):
        _lag(smoothing=0.0)


def test_planner_brakes_earlier_when_it_accounts_for_the_lag() -> None:
    """A robot heading at 0.5 m/s towards the entry cylinder's margin: planning from where it
    will be, REAP commands less velocity into the cylinder than planning from where it is;
    for a robot at rest both plans are the same."""
    c = ARENA.obstacle_centers()[0]
    comp = ReapPlanner(ARENA, ReapConfig())
    plain = ReapPlanner(ARENA, ReapConfig(lag_lookahead=0.0))
    r_inf = comp.problem.inflation[0]
    z = np.array([c + [0.05, -(r_inf + 0.12)]])
    approach = np.array([0.0, 0.5])
    for k in range(15):
        comp.plan(z - (15 - k) * 0.02 * approach, np.zeros(1))
    u_comp = comp.plan(z, np.zeros(1)).u_world[0]
    u_plain = plain.plan(z, np.zeros(1)).u_world[0]
    toward = (c - z[0]) / np.linalg.norm(c - z[0])
    assert u_comp @ toward < u_plain @ toward - 0.05
    rest_comp = ReapPlanner(ARENA, ReapConfig())
    rest_plain = ReapPlanner(ARENA, ReapConfig(lag_lookahead=0.0))
    for _ in range(3):  # same calls, same warm starts
        np.testing.assert_array_equal(rest_comp.plan(z, np.zeros(1)).u_world,
                                      rest_plain.plan(z, np.zeros(1)).u_world)


def test_prediction_into_a_collision_falls_back_to_the_measured_position() -> None:
    c = ARENA.obstacle_centers()[0]
    r_phys = ARENA.obstacle_radius + ARENA.robot_radius
    z = np.array([c + [0.0, -(r_phys + 0.05)]])  # 5 cm clear, heading at the cylinder
    lag = ReapPlanner(ARENA, ReapConfig(lag_lookahead=1.0, lag_jump=1.0))
    for k in range(10):
        lag.plan(z - (10 - k) * 0.02 * np.array([0.0, 0.5]), np.zeros(1))
    res = lag.plan(z, np.zeros(1))  # predicted 0.5 m ahead: inside the cylinder
    ref = ReapPlanner(ARENA, ReapConfig(lag_lookahead=0.0)).plan(z, np.zeros(1))
    np.testing.assert_allclose(res.u_world, ref.u_world, atol=0.05)
    assert np.isfinite(res.u_world).all()
