"""The sim node's pripg/sim_state service (pripg_msgs/SimState) on loopback: GET the current state
or the one before the last step, SET restores it and publishes that step again, and requests it
cannot serve are refused with one line."""

from __future__ import annotations

import numpy as np
import pytest

from pripg_core import topics
from pripg_msgs.msg import ActionBatch, ObservationBatch
from pripg_msgs.srv import SimState
from pripg_ros import codecs, qos

pytestmark = pytest.mark.graph


def test_get_and_set_the_envs_state(processes, ros):
    processes.ros2_run("pripg_sim_node", "sim", "--backend", "kinematic", "--num-envs", "3")
    observations = ros.collect(ObservationBatch, "/" + topics.OBSERVATION, qos.BATCH_QOS)
    actions = ros.node.create_publisher(ActionBatch, "/" + topics.ACTION, qos.BATCH_QOS)
    service = "/" + topics.SIM_STATE
    get = lambda step: ros.call(SimState, service, SimState.Request(op=SimState.Request.GET, step=step))  # noqa: E731
    first = get(-1)
    assert first.ok and first.step == 0 and first.num_envs == 3 and len(first.state) > 0
    ros.wait_for_subscriber(actions)
    for k in range(4):
        msg = ActionBatch(step=k, num_envs=3, action_dim=2)
        msg.action = codecs.f32(np.full((3, 2), 0.5, np.float32))
        actions.publish(msg)
        ros.spin_until(lambda k=k: any(o.step == k + 1 for o in observations), 10.0, f"step {k + 1}")
    at3, at4 = get(3), get(4)
    assert at3.ok and at3.step == 3 and at4.ok and at4.step == 4
    assert bytes(at3.state) != bytes(at4.state)
    old = get(2)
    assert not old.ok and "no state for step 2: the sim is at step 4" in old.message
    obs4 = next(o for o in observations if o.step == 4)
    back = ros.call(SimState, service, SimState.Request(op=SimState.Request.SET, step=3, state=bytes(at3.state)))
    assert back.ok and back.step == 3
    ros.spin_until(lambda: observations[-1].step == 3, 10.0, "step 3 published again")
    obs3 = next(o for o in observations if o.step == 3)
    np.testing.assert_array_equal(codecs.read_f32(observations[-1].observation, (3, 4)),
                                  codecs.read_f32(obs3.observation, (3, 4)))
    msg = ActionBatch(step=3, num_envs=3, action_dim=2)  # the same action again: the same step 4
    msg.action = codecs.f32(np.full((3, 2), 0.5, np.float32))
    actions.publish(msg)
    ros.spin_until(lambda: observations[-1].step == 4, 10.0, "step 4 again")
    np.testing.assert_array_equal(codecs.read_f32(observations[-1].observation, (3, 4)),
                                  codecs.read_f32(obs4.observation, (3, 4)))
    bad = ros.call(SimState, service, SimState.Request(op=SimState.Request.SET, step=3, state=b"junk"))
    assert not bad.ok and bad.message == "not a packed env state (no .npz archive)"
