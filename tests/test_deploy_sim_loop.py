"""Sim-in-the-loop: the deploy node drives the Go2 stand-in to the goal.

test_trained_policy_...: the policy is the shipped one, policies/p2p_sac_go2_cpu/policy_best.pt,
the best checkpoint of `make train` (P2P-SAC on the MuJoCo arena, the CPU protocol, 300k steps;
its MODEL_CARD.md beside it). It drives the MuJoCo Go2 stand-in in real time from a lower-half
spawn, through the cylinders, to the goal.

test_deploy_node_drives_...: the hand-built goal-seeking TEST policy (demo_policy.py; not
trained) on the kinematic stand-in with noisy poses, dropouts and a heading error the yaw hold
must remove. Same course on the MuJoCo Go2:

    ros2 run pripg_sim_node go2_standin --backend mujoco --x 0.6 --y 1.7 --yaw 1.82 &
    python -m pripg_deploy_node.demo_policy /tmp/demo.pt
    ros2 run pripg_deploy_node go2 --policy /tmp/demo.pt      # exits 0 at the goal
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from pripg_deploy_node.demo_policy import write_demo_policy

RELIABLE = QoSProfile(depth=500, reliability=ReliabilityPolicy.RELIABLE)
TRAINED_POLICY = Path(__file__).resolve().parents[1] / "policies" / "p2p_sac_go2_cpu" / "policy_best.pt"


def test_trained_policy_drives_the_mujoco_standin_from_the_lower_half_to_the_goal(processes, ros):
    states = ros.collect(String, "/go2_standin/state", RELIABLE)
    logged = ros.collect(String, "/go2_standin/requests", RELIABLE)
    standin = processes.ros2_run("pripg_sim_node", "go2_standin", "--backend", "mujoco",
                                 "--x", "0.6", "--y", "-1.0", "--noise", "0.002", "--seed", "2")
    ros.spin_until(lambda: bool(states), 40.0, "the MuJoCo stand-in")
    start = json.loads(states[-1].data)
    assert start["y"] < 0.0  # the lower half, below the first row of cylinders
    deploy = processes.ros2_run("pripg_deploy_node", "go2", "--policy", str(TRAINED_POLICY))
    ros.spin_until(lambda: not deploy.alive(), 60.0, "the deploy node to reach the goal")
    ros.spin_for(1.0)
    assert deploy.popen.returncode == 0, deploy.output()[-2000:]
    assert "goal" in deploy.output()
    assert standin.alive()
    trace = [json.loads(m.data) for m in states]
    final = trace[-1]
    assert math.hypot(final["x"], final["y"] - 2.8) < 0.3 + 0.05, final
    assert not any(t["collided"] for t in trace), "touched a cylinder or a wall"
    assert not any(t["fallen"] for t in trace)
    assert max(t["y"] for t in trace) > 2.4 and min(t["y"] for t in trace) < 0.0
    reqs = [json.loads(m.data) for m in logged]
    assert sum(r["api_id"] == 1008 for r in reqs) > 100  # >= 2 s of 50 Hz Move commands
    assert reqs[-1]["api_id"] == 1003  # StopMove was the last request the robot got


def test_deploy_node_drives_the_standin_to_the_goal(processes, ros, tmp_path):
    policy = tmp_path / "demo.pt"
    write_demo_policy(policy)
    yaw0 = math.pi / 2 + 0.25
    states = ros.collect(String, "/go2_standin/state", RELIABLE)
    logged = ros.collect(String, "/go2_standin/requests", RELIABLE)
    standin = processes.ros2_run("pripg_sim_node", "go2_standin", "--backend", "kinematic",
                                 "--x", "0.6", "--y", "1.7", "--yaw", str(yaw0),
                                 "--noise", "0.002", "--dropout", "0.05", "--seed", "1")
    ros.spin_until(lambda: bool(states), 25.0, "the stand-in")
    deploy = processes.ros2_run("pripg_deploy_node", "go2", "--policy", str(policy),
                                "--goal", "0.0", "2.8")
    ros.spin_until(lambda: not deploy.alive(), 30.0, "the deploy node to reach the goal")
    ros.spin_for(1.0)
    assert deploy.popen.returncode == 0, deploy.output()[-2000:]
    assert standin.alive()
    final = json.loads(states[-1].data)
    dist = math.hypot(final["x"] - 0.0, final["y"] - 2.8)
    assert dist < 0.3 + 0.05, final  # goal radius, plus the coasting after StopMove
    assert abs(final["yaw"] - math.pi / 2) < 0.15, final  # yaw hold removed most of 0.25 rad
    assert final["command"] == [0.0, 0.0, 0.0]
    assert not any(json.loads(m.data)["collided"] for m in states), "touched a cylinder or a wall"
    reqs = [json.loads(m.data) for m in logged]
    assert sum(r["api_id"] == 1008 for r in reqs) > 20
    assert reqs[-1]["api_id"] == 1003  # StopMove was the last request the robot got
    assert "goal" in deploy.output()
