"""Graph tests of `ros2 run pripg_planner_node reap` against a running sim node: a learner-side
client gets plans for a whole batch; missing states give h = 0 instead of blocking. The planner
runs on each of its executors (--executor): a request that waits for its state is answered
from the node's own callbacks on both."""

from __future__ import annotations

import time

import numpy as np
import pytest

from pripg_core import topics
from pripg_ros import codecs, qos

B = 6


def _reset_and_wait(ros, sim):
    from pripg_msgs.msg import ActionBatch, ObservationBatch

    obs = ros.collect(ObservationBatch, topics.OBSERVATION, qos.BATCH_QOS)
    pub = ros.node.create_publisher(ActionBatch, topics.ACTION, qos.BATCH_QOS)
    ros.wait_for_subscriber(pub, timeout=30)
    ros.spin_until(lambda: ros.node.count_publishers(topics.OBSERVATION) > 0, 20, "sim publisher")
    for _ in range(40):
        msg = ActionBatch(step=0, num_envs=B, action_dim=2, reset=True, seed=11)
        msg.action = codecs.f32(np.zeros(2 * B))
        pub.publish(msg)
        try:
            ros.spin_until(lambda: bool(obs), 0.5, "reset answer")
            return pub, obs
        except TimeoutError:
            continue
    raise AssertionError(f"sim did not answer: {sim.output()}")


def _plan(ros, step, num_envs=B):
    from pripg_msgs.srv import Plan

    return ros.call(Plan, topics.PLAN, Plan.Request(step=step, num_envs=num_envs), timeout=30)


@pytest.fixture(params=["events", "single"])
def graph(processes, request):
    sim = processes.ros2_run("pripg_sim_node", "sim", "--backend", "kinematic", "--num-envs", str(B))
    reap = processes.ros2_run("pripg_planner_node", "reap", "--state-timeout", "0.2", "--executor", request.param)
    return sim, reap


def test_learner_client_gets_plans_for_the_batch(graph, ros):
    sim, reap = graph
    pub, obs = _reset_and_wait(ros, sim)
    # the reset answer may reach the planner before its arena subscription: step once more
    for _attempt in range(20):
        step = obs[-1].step
        response = _plan(ros, step)
        if all(response.valid):
            break
        from pripg_msgs.msg import ActionBatch

        obs.clear()
        msg = ActionBatch(step=step, num_envs=B, action_dim=2)
        msg.action = codecs.f32(np.zeros(2 * B))
        pub.publish(msg)
        ros.spin_until(lambda: bool(obs), 10, "next step")
    assert response.num_envs == B and response.step == step
    assert all(response.valid), (response.message, reap.output())
    u = codecs.read_f32(response.u_dagger, (B, 2))
    assert np.isfinite(u).all() and (np.abs(u) <= 0.5 + 1e-6).all()
    # robots spawn facing +y, below the goal: the planner pushes them forward (body v_x > 0)
    assert (u[:, 0] > 0).mean() >= 0.5, u
    assert list(response.iterations) and max(response.iterations) > 0


def test_missing_state_gives_h_zero_quickly(graph, ros):
    sim, reap = graph
    _reset_and_wait(ros, sim)
    # the first call on a new client pays discovery and, with Fast DDS, maybe a resend
    # (RosClient.call; 6.4 s once on a loaded machine): time the second
    assert not any(_plan(ros, step=12344).valid)
    t0 = time.monotonic()
    response = _plan(ros, step=12345)
    waited = time.monotonic() - t0
    assert not any(response.valid) and len(response.valid) == B
    assert np.all(codecs.read_f32(response.u_dagger, (B, 2)) == 0)
    assert "no privileged state" in response.message or "no arena" in response.message
    assert waited < 3.0, waited  # answered by the first send, after its state_timeout
    if "no privileged state" in response.message:  # it waited its state_timeout, then h = 0
        assert waited >= 0.2


def test_planner_without_sim_answers_invalid(processes, ros):
    processes.ros2_run("pripg_planner_node", "reap", "--state-timeout", "0.05")
    response = _plan(ros, step=0, num_envs=3)
    assert list(response.valid) == [False] * 3
    assert "no arena" in response.message


def test_request_before_its_state_is_answered_once_the_state_is_planned(graph, ros):
    """The pipelined learner asks for step k + 1 right after it sends step k's actions, before
    the sim has stepped: the node holds the request, plans the state as soon as it arrives
    and answers with that step's plan (not h = 0 at the state timeout)."""
    from pripg_msgs.msg import ActionBatch
    from pripg_msgs.srv import Plan

    sim, reap = graph
    pub, obs = _reset_and_wait(ros, sim)
    _plan(ros, obs[-1].step)  # matches the client with the service (see RosClient.call)
    client = ros._clients[(Plan, topics.PLAN)]
    for _ in range(10):  # the first states may precede the planner's arena
        step = obs[-1].step
        obs.clear()
        future = client.call_async(Plan.Request(step=step + 1, num_envs=B))
        ros.spin_for(0.05)  # the request waits at the node: the state of step + 1 is not sent
        assert not future.done()
        msg = ActionBatch(step=step, num_envs=B, action_dim=2)
        msg.action = codecs.f32(np.zeros(2 * B))
        pub.publish(msg)
        ros.spin_until(future.done, 10, "the early request's answer")
        response = future.result()
        ros.spin_until(lambda: bool(obs), 10, "the observation")
        if all(response.valid):
            break
    assert response.step == step + 1 and all(response.valid), (response.message, reap.output())
    assert max(response.iterations) > 0 and response.compute_time_s > 0
