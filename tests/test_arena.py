"""Arena rules (paper Section VI-B): geometry, spawns, goal, collision, randomization."""

import numpy as np
import pytest

from pripg_core.arena import PAPER_OBSTACLES, Arena
from pripg_core.frames import body_to_world, world_to_body


def test_paper_geometry():
    a = Arena()
    assert (a.x_min, a.x_max, a.y_min, a.y_max) == (-2.2, 2.0, -2.0, 3.5)
    assert a.obstacle_centers().shape == (6, 2)
    assert a.obstacle_radius == 0.23
    assert a.goal == (0.0, 2.8)
    np.testing.assert_allclose(a.spawn_yaw, np.pi / 2)
    assert set(PAPER_OBSTACLES) == set(a.obstacles)


def test_spawns_lower_half_and_clear():
    a = Arena()
    xy = a.sample_spawns(np.random.default_rng(0), 2000)
    assert xy.shape == (2000, 2)
    assert (xy[:, 1] <= a.spawn_y_max).all()
    assert not a.in_collision(xy).any()
    clear = a.robot_radius + a.spawn_clearance
    assert (a.obstacle_distances(xy) > clear).all() and (a.wall_distances(xy) > clear).all()
    # rejection sampling covers the region: both sides of the entry cylinder are used
    assert (xy[:, 0] < -1.0).any() and (xy[:, 0] > 1.0).any() and (xy[:, 1] < -1.0).any()


def test_spawns_deterministic_by_seed():
    a = Arena()
    s1 = a.sample_spawns(np.random.default_rng(3), 50)
    s2 = a.sample_spawns(np.random.default_rng(3), 50)
    s3 = a.sample_spawns(np.random.default_rng(4), 50)
    np.testing.assert_array_equal(s1, s2)
    assert not np.allclose(s1, s3)


def test_empty_spawn_region_raises():
    a = Arena(spawn_y_max=-1.95)
    with pytest.raises(RuntimeError):
        a.sample_spawns(np.random.default_rng(0), 1)


def test_goal_and_collision_predicates():
    a = Arena()
    assert a.at_goal(np.array([[0.0, 2.8], [0.0, 2.55], [0.0, 2.45]])).tolist() == [True, True, False]
    r = a.robot_radius + a.obstacle_radius
    pts = np.array([[0.0, 1.45 - r + 0.01], [0.0, 1.45 - r - 0.01], [a.x_max - 0.1, 2.0],
                    [0.5, 2.0]])
    assert a.in_collision(pts).tolist() == [True, False, True, False]


def test_wall_halfspaces_match_distances():
    a = Arena()
    A, b = a.wall_halfspaces(0.3)
    pts = np.random.default_rng(1).uniform([-3, -3], [3, 4], size=(500, 2))
    inside = (pts @ A.T + b <= 0).all(axis=1)
    np.testing.assert_array_equal(inside, (a.wall_distances(pts) >= 0.3).all(axis=1))


def test_randomized_moves_obstacles_within_jitter():
    a = Arena()
    b = a.randomized(np.random.default_rng(0), 0.2)
    d = b.obstacle_centers() - a.obstacle_centers()
    assert np.abs(d).max() <= 0.2 and np.abs(d).max() > 0.0
    assert b.goal == a.goal and b.obstacle_radius == a.obstacle_radius


def test_frames_paper_map_at_plus_90():
    u_world = np.array([[0.3, -0.2], [0.0, 0.5]])
    u_body = world_to_body(u_world, np.pi / 2)
    np.testing.assert_allclose(u_body, np.stack([u_world[:, 1], -u_world[:, 0]], 1), atol=1e-12)
    np.testing.assert_allclose(body_to_world(u_body, np.pi / 2), u_world, atol=1e-12)


def test_yaw_hold_scalar_equals_the_batched_hold():
    """The per-robot float form of the heading hold (MuJoCo hot path) gives the numpy form's
    numbers, across the +-pi wrap and the rate clip."""
    import math

    from pripg_core.task import TaskConfig

    cfg = TaskConfig()
    yaws = np.linspace(-3 * math.pi, 3 * math.pi, 97)
    for ref in (math.pi / 2, -math.pi + 1e-3, math.pi, 0.0):
        want = cfg.yaw_hold(yaws, np.full_like(yaws, ref))
        got = np.array([cfg.yaw_hold_scalar(float(y), ref) for y in yaws])
        np.testing.assert_array_equal(got, want)
    assert abs(cfg.yaw_hold_scalar(math.pi / 2 - 0.1, math.pi / 2) - 0.15) < 1e-12
    assert cfg.yaw_hold_scalar(0.0, math.pi / 2) == cfg.yaw_rate_limit
