"""The baselines as the paper defines them (Section VI-C): Accelerated SAC executes its own
actions unless behaviour substitution is asked for, and REAP's evaluation row starts the
planner cold at every episode, as training does."""

from __future__ import annotations

import numpy as np

from pripg_learner_node.algorithms.accel_sac import AccelSACAgent
from pripg_learner_node.config import RunConfig
from pripg_learner_node.evaluation.evaluation import evaluate_planner


def _accel(substitute: bool) -> AccelSACAgent:
    cfg = RunConfig(algo="accel_sac")
    cfg.accel.substitute_during_plateau = substitute
    return AccelSACAgent(4, 2, [-0.7, -0.7], [0.7, 0.7], cfg, "cpu", seed=0)


def test_accel_sac_does_not_substitute_by_default():
    assert RunConfig(algo="accel_sac").accel.substitute_during_plateau is False
    pi = np.zeros((3, 2), np.float32)
    u_dagger = np.full((3, 2), 0.5, np.float32)
    h = np.array([1, 0, 1], bool)
    np.testing.assert_array_equal(_accel(False).substitute(pi, u_dagger, h), pi)
    # the variant: the planner's action where h = 1, during the plateau only
    agent = _accel(True)
    np.testing.assert_array_equal(agent.substitute(pi, u_dagger, h)[:, 0], [0.5, 0.0, 0.5])
    agent.schedule.advance(agent.accel.schedule.plateau_steps + 1)
    np.testing.assert_array_equal(agent.substitute(pi, u_dagger, h), pi)


class _RecordingPlanner:
    """A planner that steers straight at the goal and records its resets."""

    def __init__(self, env) -> None:
        self.env, self.resets = env, []

    def plan(self, position, yaw):
        from pripg_core.frames import world_to_body

        goal = np.asarray(self.env.arena.goal)
        d = goal - position
        u = 0.5 * d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
        return type("Plan", (), {"u_body": world_to_body(u, yaw)})()

    def reset(self, mask=None):
        self.resets.append(None if mask is None else np.asarray(mask).copy())


def test_planner_evaluation_resets_the_planner_at_every_episode():
    from pripg_learner_node.train_node import make_arena_env

    env = make_arena_env("kinematic", 2, seed=0)
    planner = _RecordingPlanner(env)
    result = evaluate_planner(planner, env, num_episodes=4, seed=0, max_steps=3000)
    assert planner.resets[0] is None  # cold at the start
    ended = sum(int(m.sum()) for m in planner.resets[1:])
    assert result.episodes == 4 and ended >= 4  # and again for every env whose episode ended
