"""`train --record` and `go2 --record` write complete rosbag2 MCAP bags of their graphs."""

from __future__ import annotations

import math

import numpy as np

from pripg_bag.bag_io import BagReader
from pripg_deploy_node.demo_policy import write_demo_policy
from pripg_ros import codecs


def _counts(bag) -> dict[str, tuple[str, int]]:
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        return {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}


def test_train_records_public_and_privileged_topics(processes, tmp_path):
    run = tmp_path / "run"
    train = processes.ros2_run("pripg_learner_node", "train", "--backend", "kinematic", "--num-envs", "3",
                               "--steps", "300", "--eval-every", "0", "--no-progress",
                               "--discovery-timeout", "1", "--out", str(run), "--record")
    train.popen.wait(timeout=120)
    assert train.popen.returncode == 0, train.output()[-3000:]
    counts = _counts(run / "bag")
    assert counts["/pripg/action"][0] == "pripg_msgs/msg/ActionBatch"
    assert counts["/pripg/observation"][0] == "pripg_msgs/msg/ObservationBatch"
    assert counts["/pripg/privileged/state"][0] == "pripg_msgs/msg/PrivilegedStateBatch"
    assert counts["/pripg/privileged/arena"][0] == "pripg_msgs/msg/ArenaGeometry"
    # every step of the 100 (300 env steps of 3 envs) is in the bag: the action, the observation
    # it produced, and the privileged state of the same step, equal to the observed position
    from rclpy.serialization import deserialize_message

    from pripg_msgs.msg import ActionBatch, ObservationBatch, PrivilegedStateBatch

    msgs = {"obs": {}, "state": {}, "action": set()}
    with BagReader(run / "bag") as reader:
        for topic, _type, _t, raw in reader.messages():
            if topic == "/pripg/observation":
                m = deserialize_message(raw, ObservationBatch)
                msgs["obs"][m.step] = codecs.read_f32(m.observation, (3, 4))
            elif topic == "/pripg/privileged/state":
                m = deserialize_message(raw, PrivilegedStateBatch)
                msgs["state"][m.step] = codecs.read_f32(m.position, (3, 2))
            elif topic == "/pripg/action":
                m = deserialize_message(raw, ActionBatch)
                if not m.reset:
                    msgs["action"].add(m.step)
    assert msgs["action"] == set(range(100))
    assert set(msgs["obs"]) == set(msgs["state"]) == set(range(101))
    for step in (1, 50, 100):
        np.testing.assert_allclose(msgs["obs"][step][:, :2], msgs["state"][step], atol=1e-6)


def test_go2_records_poses_and_commands_up_to_the_final_stop(processes, ros, tmp_path):
    policy = tmp_path / "demo.pt"
    write_demo_policy(policy)
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    states = ros.collect(String, "/go2_standin/state", QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    processes.ros2_run("pripg_sim_node", "go2_standin", "--backend", "kinematic", "--standing", "--x", "0.6", "--y", "1.9",
                       "--yaw", str(math.pi / 2))
    ros.spin_until(lambda: bool(states), 25.0, "the stand-in")
    bag = tmp_path / "go2bag"
    deploy = processes.ros2_run("pripg_deploy_node", "go2", "--policy", str(policy), "--record", str(bag))
    deploy.popen.wait(timeout=60)
    assert deploy.popen.returncode == 0, deploy.output()[-3000:]
    counts = _counts(bag)
    assert counts["/vrpn_mocap/go2/pose"][0] == "geometry_msgs/msg/PoseStamped"
    assert counts["/api/sport/request"][0] == "unitree_api/msg/Request"
    from rclpy.serialization import deserialize_message

    from unitree_api.msg import Request

    with BagReader(bag) as reader:
        api_ids = [deserialize_message(raw, Request).header.identity.api_id
                   for topic, _type, _t, raw in reader.messages() if topic == "/api/sport/request"]
    assert api_ids.count(1008) > 10 and api_ids[-1] == 1003, api_ids[-5:]
