"""ReapNode's bookkeeping in one process (no graph): a state that comes before any arena is
planned when the arena comes, and a request waiting for it is then answered with that plan
(at start-up the sim's latched arena and its first states race to the planner)."""

from __future__ import annotations

import numpy as np
import pytest

from pripg_core.arena import Arena
from pripg_ros import codecs

B = 2


@pytest.fixture
def node():
    import rclpy

    from pripg_planner_node.reap_node import ReapNode, build_parser

    rclpy.init(args=[])  # the default context (the graph tests' clients have their own)
    flags = build_parser().parse_args(["--stats-period", "0", "--viz-rate", "0", "--state-timeout", "5"])
    reap = ReapNode(flags)
    yield reap
    reap.destroy_node()
    rclpy.try_shutdown()


def _state(step: int):
    from pripg_msgs.msg import PrivilegedStateBatch

    msg = PrivilegedStateBatch(step=step, num_envs=B, state_dim=2)
    msg.position = codecs.f32(np.array([[0.0, -1.5], [1.0, -1.5]]))
    msg.yaw = codecs.f32(np.zeros(B))
    msg.episode_start = [True] * B
    msg.full_state = codecs.f32(np.zeros(2 * B))
    return msg


def test_a_state_before_the_arena_is_planned_when_the_arena_comes(node) -> None:
    from pripg_msgs.srv import Plan

    sent = []
    node._send_response = lambda response, header: sent.append((response, header))
    node.on_state(_state(0))
    node.on_state(_state(1))
    assert not node.plans and list(node.early_states) == [0, 1]
    waiting = node.on_plan(Plan.Request(step=1, num_envs=B), Plan.Response())
    node.plan_service.send_response(waiting, "header-1")  # what the executor does with it
    assert not sent and 1 in node.waiting
    node.on_arena(codecs.arena_to_msg([Arena()], version=0))
    assert sorted(node.plans) == [0, 1] and not node.early_states
    assert len(sent) == 1 and sent[0][1] == "header-1"
    response = sent[0][0]
    assert response.step == 1 and all(response.valid) and max(response.iterations) > 0
    assert not node.waiting
