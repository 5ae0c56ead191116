"""ReapNode's bookkeeping in one process (no graph): a state that comes before any arena is
planned when the arena comes, and a request waiting for it is then answered with that plan
(at start-up the sim's latched arena and its first states race to the planner); the warm starts
of pripg/planner_state: GET those a step was planned from, SET them, and that step, published
again as an episode start, is planned exactly as before."""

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


def _state(step: int, position=((0.0, -1.5), (1.0, -1.5)), start: bool = True):
    from pripg_msgs.msg import PrivilegedStateBatch

    msg = PrivilegedStateBatch(step=step, num_envs=B, state_dim=2)
    msg.position = codecs.f32(np.array(position))
    msg.yaw = codecs.f32(np.zeros(B))
    msg.episode_start = [start] * B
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


def _walk(step: int):
    """Positions of a walk towards the goal: the warm starts carry over from step to step."""
    return ((-0.3 + 0.01 * step, -1.6 + 0.01 * step), (0.9, -1.6 + 0.008 * step))


def test_the_warm_starts_of_a_planned_step_restore_its_plan_exactly(node) -> None:
    from pripg_msgs.srv import PlannerState

    get = lambda step: node.on_planner_state(PlannerState.Request(op=PlannerState.Request.GET, step=step),  # noqa: E731
                                             PlannerState.Response())
    node.on_arena(codecs.arena_to_msg([Arena()], version=0))
    for k in range(6):
        node.on_state(_state(k, _walk(k), start=k == 0))
    expected = node.agent.u_dagger(node.plans[4][0])
    saved = get(4)
    assert saved.ok and saved.step == 4 and saved.num_envs == B and len(saved.state) > 0
    # step 4 again as an episode start (what a sim publishes after its restore): planned cold
    node.on_state(_state(4, _walk(4), start=True))
    assert sorted(node.plans) == [0, 1, 2, 3, 4]  # the sim went back: 5 was of the old history
    assert not np.array_equal(node.agent.u_dagger(node.plans[4][0]), expected)
    answer = node.on_planner_state(PlannerState.Request(op=PlannerState.Request.SET, step=4, state=bytes(saved.state)),
                                   PlannerState.Response())
    assert answer.ok and answer.step == 4 and answer.num_envs == B and not node.plans
    assert get(4).ok  # held until step 4 comes
    node.on_state(_state(4, _walk(4), start=True))  # now planned from the restored warm starts
    np.testing.assert_array_equal(node.agent.u_dagger(node.plans[4][0]), expected)
    missing = get(99)
    assert not missing.ok and missing.message == "no warm starts for step 99: not planned (yet) here; this node holds steps 4..4"
    bad = node.on_planner_state(PlannerState.Request(op=PlannerState.Request.SET, step=4, state=b"junk"),
                                PlannerState.Response())
    assert not bad.ok and bad.message == "not a packed planner state (no .npz archive)"
