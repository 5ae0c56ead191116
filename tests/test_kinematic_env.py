"""Kinematic vector env: spaces, reward, termination, same-step autoreset, seeding."""

import numpy as np
import pytest

from pripg_core.privileged import PrivilegedState
from pripg_core.task import Outcome, TaskConfig
from pripg_sim_node.kinematic import KinematicBackend, KinematicFit
from pripg_sim_node.vector_env import make_vector_env


def _toward_goal(env, obs):
    """Body-frame command toward the goal (0.5 m/s), assuming yaw +90 deg."""
    d = obs[:, 2:] - obs[:, :2]
    d = d / np.linalg.norm(d, axis=1, keepdims=True) * 0.5
    return np.stack([d[:, 1], -d[:, 0]], 1).astype(np.float32)


def test_spaces_and_reset():
    env = make_vector_env("kinematic", num_envs=8, seed=0)
    assert env.single_observation_space.shape == (4,)
    assert env.single_action_space.shape == (2,)
    np.testing.assert_allclose(env.single_action_space.low, -0.7)
    np.testing.assert_allclose(env.single_action_space.high, 0.7)
    obs, info = env.reset(seed=0)
    assert obs.shape == (8, 4) and obs.dtype == np.float32
    np.testing.assert_allclose(obs[:, 2:], np.tile([0.0, 2.8], (8, 1)))
    assert (obs[:, 1] <= 0).all()
    p = env.privileged()
    assert isinstance(p, PrivilegedState)
    np.testing.assert_allclose(p.position, obs[:, :2], atol=1e-6)
    np.testing.assert_allclose(p.yaw, np.pi / 2)


def test_step_reward_is_paper_reward():
    env = make_vector_env("kinematic", num_envs=4, seed=1)
    env.reset(seed=1)
    u = np.array([[0.1, 0.0], [0.0, 0.0], [0.3, 0.4], [-0.2, 0.1]], np.float32)
    _, r, term, trunc, info = env.step(u)
    assert not term.any() and not trunc.any()
    expected = -1.0 - 0.02 * (u.astype(np.float64) ** 2).sum(1)
    np.testing.assert_allclose(r, expected, rtol=1e-6)


def test_velocity_lag_and_motion():
    cfg = TaskConfig()
    fit = KinematicFit(tau=0.2, yaw_bias_std=0.0, yaw_noise_std=0.0)
    be = KinematicBackend(1, cfg, fit)
    be.reset_envs(np.array([0]), np.array([[0.0, -1.0]]), np.array([np.pi / 2]),
                  np.random.default_rng(0))
    v = []
    for _ in range(50):
        be.step(np.array([[0.5, 0.0]]))
        v.append(be.full_state()[0, 0])
    t = 0.02 * np.arange(1, 51)
    np.testing.assert_allclose(v, 0.5 * (1 - np.exp(-t / 0.2)), rtol=1e-9)
    # forward at yaw +90 deg moves +y in the world
    p = be.position()[0]
    assert p[1] > -1.0 + 0.3 and abs(p[0]) < 1e-9


def test_fit_first_order_tau_recovers_tau():
    from pripg_sim_node.kinematic import fit_first_order_tau

    t = 0.02 * np.arange(1, 151)
    for tau in (0.1, 0.3):
        noisy = 1 - np.exp(-t / tau) + 0.02 * np.sin(2 * np.pi * t / 0.1)
        assert abs(fit_first_order_tau(t, noisy) - tau) < 0.011
    with pytest.raises(ValueError):
        fit_first_order_tau(t[:5], t[:5])


def test_success_collision_timeout_and_autoreset():
    cfg = TaskConfig(t_max=300)
    env = make_vector_env("kinematic", num_envs=16, seed=2, config=cfg)
    obs, _ = env.reset(seed=2)
    seen = set()
    for _ in range(400):
        act = _toward_goal(env, obs)
        act[:4] = 0.0  # these four stand still until timeout
        obs, r, term, trunc, info = env.step(act)
        ended = term | trunc
        out = info["outcome"]
        assert out.dtype == np.int8
        np.testing.assert_array_equal(ended, out != Outcome.RUNNING)
        if ended.any():
            seen.update(out[ended].tolist())
            fo = info["final_obs"]
            # final_obs of ended envs is s_{t+1}, obs is the new episode's first observation
            assert (obs[ended, 1] <= 0).all()
            np.testing.assert_array_equal(fo[~ended], obs[~ended])
            for i in np.flatnonzero(ended):
                if out[i] == Outcome.SUCCESS:
                    assert np.linalg.norm(fo[i, :2] - [0.0, 2.8]) < 0.3
                    assert r[i] > 90
                if out[i] == Outcome.COLLISION:
                    assert env.arena.in_collision(fo[i, :2].astype(np.float64))
                    assert r[i] < -190
                if out[i] == Outcome.TIMEOUT:
                    assert trunc[i] and not term[i] and info["episode_length"][i] == 300
            assert np.isfinite(info["episode_return"][ended]).all()
            assert np.isfinite(info["spawn"][ended]).all()
            assert (info["path_length"][ended] >= 0).all()
    # straight toward the goal hits the entry/centre cylinders for most spawns
    assert {Outcome.COLLISION, Outcome.TIMEOUT} <= seen


def test_success_with_planner_like_detour():
    # a fixed spawn and a two-waypoint route clear of every cylinder reaches the goal
    cfg = TaskConfig()
    env = make_vector_env("kinematic", num_envs=1, seed=0, config=cfg)
    env.reset(seed=0)
    env.backend.reset_envs(np.array([0]), np.array([[-0.65, -1.0]]), np.array([np.pi / 2]),
                           np.random.default_rng(0))
    env._pos = env.backend.position()
    env._spawn[0] = [-0.65, -1.0]
    waypoints = [np.array([-0.65, 2.2]), np.array([0.0, 2.8])]
    k = 0
    for _ in range(2000):
        p = env.privileged()
        d = waypoints[k] - p.position[0]
        if np.linalg.norm(d) < 0.1 and k == 0:
            k = 1
        w = d / max(np.linalg.norm(d), 1e-9) * 0.5
        yaw = p.yaw[0]
        u = np.array([[np.cos(yaw) * w[0] + np.sin(yaw) * w[1],
                       -np.sin(yaw) * w[0] + np.cos(yaw) * w[1]]], np.float32)
        _, r, term, trunc, info = env.step(u)
        if term[0] or trunc[0]:
            break
    assert info["outcome"][0] == Outcome.SUCCESS
    np.testing.assert_allclose(info["spawn"][0], [-0.65, -1.0])
    assert info["path_length"][0] > np.hypot(0.65, 3.8) * 0.95


def test_same_seed_identical_trajectories():
    def run(seed):
        env = make_vector_env("kinematic", num_envs=8, seed=seed,
                              config=TaskConfig(randomize_obstacles=True, t_max=200))
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(123)
        traj = [obs]
        for _ in range(400):
            obs, r, *_ = env.step(rng.uniform(-0.7, 0.7, (8, 2)).astype(np.float32))
            traj.append(obs)
        return np.array(traj), [a.obstacles for a in env.arenas]

    a, arenas_a = run(5)
    b, arenas_b = run(5)
    c, _ = run(6)
    np.testing.assert_array_equal(a, b)
    assert arenas_a == arenas_b
    assert not np.array_equal(a, c)


def test_randomized_collision_matches_arena():
    cfg = TaskConfig(randomize_obstacles=True, obstacle_jitter=0.3)
    env = make_vector_env("kinematic", num_envs=64, seed=0, config=cfg)
    env.reset(seed=0)
    assert len({a.obstacles for a in env.arenas}) == 64
    rng = np.random.default_rng(0)
    pts = rng.uniform([-2.2, -2.0], [2.0, 3.5], (64, 2))
    env.backend._p[:] = pts
    expected = np.array([a.in_collision(p) for a, p in zip(env.arenas, pts)])
    np.testing.assert_array_equal(env.backend.collided(), expected)


def test_bad_input_raises():
    env = make_vector_env("kinematic", num_envs=2, seed=0)
    with pytest.raises(RuntimeError):
        env.step(np.zeros((2, 2), np.float32))
    env.reset()
    with pytest.raises(ValueError):
        env.step(np.zeros((3, 2), np.float32))
    with pytest.raises(ValueError):
        env.step(np.array([[np.nan, 0.0], [0.0, 0.0]], np.float32))
    with pytest.raises(ValueError):
        make_vector_env("bullet", num_envs=2)
    with pytest.raises(ValueError):
        make_vector_env("kinematic", num_envs=0)


def test_actions_are_clipped_to_bounds():
    env = make_vector_env("kinematic", num_envs=1, seed=0)
    env.reset(seed=0)
    _, r, *_ = env.step(np.array([[5.0, 0.0]], np.float32))
    np.testing.assert_allclose(r[0], -1.0 - 0.02 * 0.49, rtol=1e-6)


def test_plot_episodes_writes_png(tmp_path):
    from pripg_learner_node.evaluation.plotting import plot_episodes

    env = make_vector_env("kinematic", num_envs=3, seed=0)
    obs, _ = env.reset(seed=0)
    trajs = [[o[:2].copy()] for o in obs]
    for _ in range(50):
        obs, *_ = env.step(np.tile([0.5, 0.0], (3, 1)).astype(np.float32))
        for i in range(3):
            trajs[i].append(obs[i, :2].copy())
    out = plot_episodes(env.arena, [np.array(t) for t in trajs], tmp_path / "ep.png",
                        outcomes=[0, 1, 2], title="t")
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    with pytest.raises(ValueError):
        plot_episodes(env.arena, [np.zeros((2, 2))], tmp_path / "x.png", outcomes=[0, 1])
