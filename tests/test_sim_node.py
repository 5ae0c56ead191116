"""Graph tests of `ros2 run pripg_sim_node sim`: lock-step stepping, resets, bad batches, and
the separation of public and privileged topics."""

from __future__ import annotations

import numpy as np
import pytest

from pripg_core import topics
from pripg_ros import codecs, qos

B = 4


@pytest.fixture
def sim(processes):
    return processes.ros2_run("pripg_sim_node", "sim", "--backend", "kinematic", "--num-envs", str(B), "--seed", "3")


def _action(step: int, actions=None, reset: bool = False, seed: int = -1, num_envs: int = B):
    from pripg_msgs.msg import ActionBatch

    msg = ActionBatch(step=step, num_envs=num_envs, action_dim=2, reset=reset, seed=seed)
    msg.action = codecs.f32(np.zeros((num_envs, 2)) if actions is None else actions)
    return msg


def _connect(ros, sim):
    from pripg_msgs.msg import ActionBatch, ObservationBatch, PrivilegedStateBatch

    obs = ros.collect(ObservationBatch, topics.OBSERVATION, qos.BATCH_QOS)
    states = ros.collect(PrivilegedStateBatch, topics.PRIVILEGED_STATE, qos.BATCH_QOS)
    pub = ros.node.create_publisher(ActionBatch, topics.ACTION, qos.BATCH_QOS)
    ros.wait_for_subscriber(pub, timeout=30)
    ros.spin_until(lambda: ros.node.count_publishers(topics.OBSERVATION) > 0, 20, "sim publisher")
    for _ in range(40):  # our subscription may be matched a little after the sim's
        pub.publish(_action(0, reset=True, seed=7))
        try:
            ros.spin_until(lambda: bool(obs) and bool(states), 0.5, "reset answer")
            break
        except TimeoutError:
            continue
    assert obs, sim.output()
    obs.clear(), states.clear()  # what arrived may be the sim's own start-up reset: reset once more
    pub.publish(_action(0, reset=True, seed=7))
    ros.spin_until(lambda: bool(obs) and bool(states), 10, "reset answer")
    return pub, obs, states


def _stepped(msgs: list) -> list:
    """The messages of steps > 0 (not answers to a reset)."""
    return [m for m in msgs if m.step > 0]


def test_lockstep_steps_publish_public_and_privileged_batches(sim, ros):
    pub, obs, states = _connect(ros, sim)
    first = obs[-1]
    assert first.step == 0 and first.num_envs == B and first.obs_dim == 4
    s0 = codecs.read_f32(first.observation, (B, 4))
    np.testing.assert_allclose(s0[:, 2:], [[0.0, 2.8]] * B)  # s_t = [x, y, x_goal, y_goal]
    state0 = states[-1]
    z0 = codecs.read_f32(state0.position, (B, 2))
    np.testing.assert_allclose(z0, s0[:, :2], atol=1e-6)
    assert all(state0.episode_start)

    obs.clear(), states.clear()
    pub.publish(_action(0, np.tile([0.5, 0.0], (B, 1))))  # forward in the body frame = +y
    # (a late answer to one of _connect's resets, step 0, may still arrive first)
    ros.spin_until(lambda: _stepped(obs) and _stepped(states), 10, "step 1")
    (one,) = _stepped(obs)
    assert one.step == 1 and [m.step for m in _stepped(states)] == [1]
    s1 = codecs.read_f32(one.observation, (B, 4))
    assert (s1[:, 1] > s0[:, 1]).all(), "robots facing +y must move towards +y"
    np.testing.assert_allclose(codecs.read_f32(one.reward, (B,)), -1 - 0.02 * 0.25, rtol=1e-5)


def test_reset_with_seed_is_deterministic(sim, ros):
    pub, obs, _ = _connect(ros, sim)
    a = codecs.read_f32(obs[-1].observation, (B, 4)).copy()
    obs.clear()
    pub.publish(_action(0, reset=True, seed=7))
    ros.spin_until(lambda: bool(obs), 10, "second reset")
    np.testing.assert_array_equal(codecs.read_f32(obs[-1].observation, (B, 4)), a)


@pytest.mark.parametrize("bad", ["nan", "size", "step"])
def test_bad_action_batches_are_logged_and_do_not_step(sim, ros, bad):
    pub, obs, _ = _connect(ros, sim)
    obs.clear()
    if bad == "nan":
        msg = _action(0, np.full((B, 2), np.nan))
    elif bad == "size":
        msg = _action(0, num_envs=B + 1)
    else:
        msg = _action(5)
    pub.publish(msg)
    ros.spin_for(1.0)
    assert not _stepped(obs), "a bad batch must not step the envs"
    assert "bad action batch ignored" in sim.output()
    pub.publish(_action(0))  # and the sim still steps on a good one
    ros.spin_until(lambda: bool(_stepped(obs)), 10, "step after a bad batch")
    assert [m.step for m in _stepped(obs)] == [1]


def test_arena_is_latched_on_the_privileged_topic_only(sim, ros):
    from pripg_msgs.msg import ArenaGeometry

    _connect(ros, sim)
    arena_msg = ros.wait_for_message(ArenaGeometry, topics.PRIVILEGED_ARENA, qos=qos.LATCHED_QOS, timeout=10)
    (arena,) = codecs.arenas_from_msg(arena_msg)
    from pripg_core.arena import Arena

    np.testing.assert_allclose(arena.obstacle_centers(), Arena().obstacle_centers(), atol=1e-6)
    assert arena.goal == pytest.approx((0.0, 2.8))
    graph = dict(ros.node.get_topic_names_and_types())
    assert graph["/" + topics.OBSERVATION] == ["pripg_msgs/msg/ObservationBatch"]
    # the public observation type carries no geometry and no heading
    from pripg_msgs.msg import ObservationBatch

    fields = set(ObservationBatch.get_fields_and_field_types())
    assert not fields & {"position", "yaw", "full_state", "obstacle_xy"}


def test_tick_default_follows_its_environment_variable(monkeypatch):
    """PRIPG_GO2_TICK overrides the default tick of the sim node and of Go2Config alike."""
    from pripg_sim_node import go2_mujoco, sim_node

    assert sim_node.TICK_ENV == go2_mujoco.TICK_ENV
    monkeypatch.setenv(sim_node.TICK_ENV, "python")
    assert sim_node.build_parser().parse_args([]).tick == "python" == go2_mujoco.Go2Config().tick
    monkeypatch.delenv(sim_node.TICK_ENV)
    assert sim_node.build_parser().parse_args([]).tick == "auto" == go2_mujoco.Go2Config().tick
