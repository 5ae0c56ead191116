"""Your own room, end to end (docs/own-room.md): one arena file from training to the robot.

A policy is trained (the smoke protocol, kinematic backend, through the node graph: the sim
node built from the arena's parameters, the planner from the latched arena topic) in a room that
is not the paper's (tests/data/arena_small_room.yaml: other walls, four cylinders of three radii
elsewhere, another goal); its policy file records that room; `evaluate` runs in it by default and
says so when told to run in another; `go2` with that policy on the Go2 stand-in built from the
same file, with no --goal or --geofence, drives to that room's goal and its markers draw that
room. And mocap4r2 RigidBodies, in a mocap frame rotated by 7 degrees and calibrated, drive the
node on the stand-in (with the hand-built goal-seeking TEST policy of demo_policy.py).
"""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest
from graph_harness import ros2_command

from pripg_core import topics
from pripg_core.arena import Arena, arena_to_dict, load_arena

REPO = Path(__file__).resolve().parents[1]
ROOM_FILE = REPO / "tests" / "data" / "arena_small_room.yaml"
PAPER_FILE = REPO / "config" / "arena_paper.yaml"


def _run(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([*ros2_command(), "run", *args], capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    """A smoke run in the small room, sim and planner nodes started by train: its folder."""
    run = tmp_path_factory.mktemp("own_room") / "run"
    proc = _run("pripg_learner_node", "train", "--config", "smoke", "--backend", "kinematic",
                "--arena", str(ROOM_FILE), "--no-progress", "--out", str(run), timeout=400)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return run


def test_training_in_another_room_records_it_in_the_policy(trained):
    from pripg_learner_node.modules.policy_file import load_policy, policy_arena

    room = load_arena(ROOM_FILE)
    config = json.loads((trained / "config.json").read_text())
    assert config["task"]["arena"]["goal"] == [1.0, 1.9]
    # the sim node took the room from its parameters, the planner from the arena topic
    assert "4 cylinders" in (trained / "nodes" / "reap-default.log").read_text()
    params = (trained / "nodes" / "task.params.yaml").read_text()
    assert "cylinder_radii: [0.25, 0.2, 0.3, 0.2]" in params
    for name in ("policy_last.pt", "policy_best.pt"):
        _, meta = load_policy(trained / "checkpoints" / name)
        assert policy_arena(meta) == room and meta["goal"] == [1.0, 1.9], name


def test_evaluate_runs_in_the_policys_room_and_says_when_it_does_not(trained, tmp_path):
    policy = str(trained / "checkpoints" / "policy_last.pt")
    common = ["--backend", "kinematic", "--episodes", "4", "--num-envs", "4", "--t-max", "300", "--no-progress"]
    own = _run("pripg_learner_node", "evaluate", "--policy", policy, *common, "--out", str(tmp_path / "own"))
    assert own.returncode == 0, own.stderr
    metrics = json.loads((tmp_path / "own" / "metrics.json").read_text())
    assert metrics["arena"] == arena_to_dict(load_arena(ROOM_FILE)) and metrics["methods"][0]["own_arena"]
    assert all(y <= -0.3 for _, y in metrics["spawns"])  # the room's spawn band
    other = _run("pripg_learner_node", "evaluate", "--policy", policy, *common, "--arena", str(PAPER_FILE),
                 "--out", str(tmp_path / "other"))
    assert other.returncode == 0, other.stderr
    metrics = json.loads((tmp_path / "other" / "metrics.json").read_text())
    assert metrics["arena"] == arena_to_dict(Arena()) and not metrics["methods"][0]["own_arena"]
    assert any("goal" in d for d in metrics["methods"][0]["arena_differs"])
    assert "not the arena it was trained in" in other.stdout and "other than the one it was trained in" in other.stderr
    strict = _run("pripg_learner_node", "evaluate", "--policy", policy, *common, "--arena", str(PAPER_FILE),
                  "--strict-arena", "--out", str(tmp_path / "strict"))
    lines = strict.stderr.strip().splitlines()
    assert strict.returncode == 2 and len(lines) == 1 and lines[0].endswith("(--strict-arena)"), strict.stderr


def test_go2_on_the_standin_of_the_same_room_drives_to_its_goal_and_draws_it(trained, processes, ros, tmp_path):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String
    from visualization_msgs.msg import MarkerArray

    from pripg_ros.live_viz import MARKER_QOS

    room = load_arena(ROOM_FILE)
    policy = trained / "checkpoints" / "policy_best.pt"
    reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    states = ros.collect(String, "/go2_standin/state", reliable)
    status = ros.collect(String, "/" + topics.DEPLOY_STATUS, reliable)
    arrays = ros.collect(MarkerArray, "/" + topics.VIZ, MARKER_QOS)
    processes.ros2_run("pripg_sim_node", "go2_standin", "--backend", "kinematic", "--arena", str(ROOM_FILE),
                       "--x", "1.0", "--y", "-0.6", "--standing")
    ros.spin_until(lambda: bool(states), 25.0, "the stand-in")
    deploy = processes.ros2_run("pripg_deploy_node", "go2", "--policy", str(policy), "--viz-rate", "10",
                                "--status-period", "0.25")
    ros.spin_until(lambda: not deploy.alive(), 40.0, "the deploy node to reach the room's goal")
    ros.spin_for(0.5)
    assert deploy.popen.returncode == 0, deploy.output()[-2000:]
    assert "goal (1.0, 1.9), arena policy (4 cylinders), geofence [-1.0, 3.0, -1.5, 2.5]" in deploy.output()
    final = json.loads(states[-1].data)
    assert math.hypot(final["x"] - 1.0, final["y"] - 1.9) < 0.3 + 0.05, final
    assert not any(json.loads(m.data)["collided"] for m in states), "touched a cylinder or a wall of the room"
    report = json.loads(status[-1].data)
    assert report["goal"] == [1.0, 1.9] and report["arena"] == "policy" and report["arena_warnings"] == []
    groups: dict[str, list] = {}
    for m in arrays[-1].markers:
        groups.setdefault(m.ns, []).append(m)
    cylinders = sorted(groups["cylinders"], key=lambda m: m.id)
    np.testing.assert_allclose([(m.pose.position.x, m.pose.position.y) for m in cylinders], room.obstacle_centers())
    np.testing.assert_allclose([m.scale.x / 2 for m in cylinders], room.obstacle_radii())
    (goal,) = groups["goal"]
    assert (goal.pose.position.x, goal.pose.position.y) == pytest.approx((1.0, 1.9))
    (fence,) = groups["geofence"]
    assert {(round(p.x, 6), round(p.y, 6)) for p in fence.points} == {(-1.0, -1.5), (3.0, -1.5), (3.0, 2.5),
                                                                      (-1.0, 2.5)}
    assert len(groups["walls"]) == 4


def test_mocap4r2_rigid_bodies_in_a_rotated_calibrated_frame_drive_the_node(processes, ros, tmp_path):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    from pripg_deploy_node.calibration import PointPair, fit, save_calibration
    from pripg_deploy_node.demo_policy import write_demo_policy

    rot, t = math.radians(7.0), np.array([0.83, -1.27])
    c, s = math.cos(rot), math.sin(rot)
    arena_points = np.array([[-1.5, -1.5], [1.5, -1.5], [1.5, 2.5], [-1.5, 2.5], [0.0, 0.6]])
    mocap_points = (arena_points - t) @ np.array([[c, -s], [s, c]])  # mocap = R^T (arena - t)
    cal, residuals = fit([PointPair(tuple(a), tuple(m)) for a, m in zip(arena_points, mocap_points)])
    save_calibration(tmp_path / "cal.yaml", cal, residuals)
    policy = tmp_path / "seeker.pt"
    write_demo_policy(policy)  # the paper's room
    reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    states = ros.collect(String, "/go2_standin/state", reliable)
    processes.ros2_run("pripg_sim_node", "go2_standin", "--backend", "kinematic", "--x", "0.6", "--y", "1.7",
                       "--pose-source", "mocap4r2", "--rigid-body", "7", "--mocap-frame", "7.0", "0.83", "-1.27",
                       "--standing")
    ros.spin_until(lambda: bool(states), 25.0, "the stand-in")
    deploy = processes.ros2_run("pripg_deploy_node", "go2", "--policy", str(policy), "--pose-source", "mocap4r2",
                                "--rigid-body", "7", "--pose-frame", "map", "--calibration", str(tmp_path / "cal.yaml"))
    ros.spin_until(lambda: not deploy.alive(), 30.0, "the deploy node to reach the goal")
    ros.spin_for(0.5)
    assert deploy.popen.returncode == 0, deploy.output()[-2000:]
    assert "pose rigid_bodies (mocap4r2)" in deploy.output()
    final = json.loads(states[-1].data)
    assert math.hypot(final["x"] - 0.0, final["y"] - 2.8) < 0.3 + 0.05, final
    assert abs(final["yaw"] - math.pi / 2) < 0.15, final  # the heading came through the calibration


def test_go2_with_a_goal_not_the_policys_warns_in_the_log_and_the_status(processes, ros, tmp_path):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    from pripg_deploy_node.demo_policy import write_demo_policy

    policy = tmp_path / "seeker.pt"
    write_demo_policy(policy, arena=load_arena(ROOM_FILE))
    status = ros.collect(String, "/" + topics.DEPLOY_STATUS, QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    deploy = processes.ros2_run("pripg_deploy_node", "go2", "--policy", str(policy), "--dry-run", "--no-stop-guard",
                                "--goal", "0.0", "2.8", "--status-period", "0.25")
    ros.spin_until(lambda: bool(status), 30.0, "the deploy node's status")
    report = json.loads(status[-1].data)
    assert report["goal"] == [0.0, 2.8]
    assert report["arena_warnings"] == ["--goal (0.0, 2.8) is not the goal the policy was trained for (1.0, 1.9)"]
    assert "WARN" in deploy.output() and "is not the goal the policy was trained for" in deploy.output()
