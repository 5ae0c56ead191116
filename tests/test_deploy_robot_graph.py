"""Graph tests of the deploy node against the Go2 stand-in as a robot (kinematic backend): the
robot's state and answers, the stand-up step, the lifecycle transitions and one controller.

The stand-in behaves as the Go2's sport service does: it lies damp until StandUp and
BalanceStand (or starts standing with --standing), refuses Move with a non-zero code while it
does not stand, answers only requests that want an answer, and publishes SportModeState; its
/go2_standin/requests topic logs every request as it arrived, with its mode then."""

from __future__ import annotations

import json
import subprocess
import time

import pytest
from graph_harness import ros2_command
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from pripg_deploy_node.demo_policy import write_demo_policy
from unitree_api.msg import Request

RELIABLE = QoSProfile(depth=500, reliability=ReliabilityPolicy.RELIABLE)
MOVE, STOP, STAND_UP, BALANCE_STAND = 1008, 1003, 1004, 1002
NODE = "/pripg_go2_deploy"

pytestmark = pytest.mark.graph


@pytest.fixture
def policy(tmp_path):
    path = tmp_path / "policy.pt"
    write_demo_policy(path)
    return path


class Robot:
    """The stand-in and what it logs: requests as received, its state at 10 Hz."""

    def __init__(self, processes, ros, *args: str, y: float = -1.0) -> None:
        self.ros = ros
        self.requests = ros.collect(String, "/go2_standin/requests", RELIABLE)
        self.states = ros.collect(String, "/go2_standin/state", RELIABLE)
        self.proc = processes.ros2_run("pripg_sim_node", "go2_standin", "--backend", "kinematic", "--empty-arena",
                                       "--x", "0.0", "--y", str(y), *args)
        ros.spin_until(lambda: len(self.states) > 2, 30.0, "the stand-in")

    def log(self) -> list[dict]:
        """{"t" (receive time, wall), "api_id", "id", "parameter", "code", "noreply", "mode"}."""
        return [json.loads(m.data) for m in self.requests]

    def state(self) -> dict:
        return json.loads(self.states[-1].data)


def go2(processes, policy, *args):
    return processes.ros2_run("pripg_deploy_node", "go2", "--policy", str(policy), "--status-period", "0.25", *args)


def wait_exit(ros, proc, timeout: float) -> int:
    ros.spin_until(lambda: not proc.alive(), timeout, "the deploy node to exit")
    ros.spin_for(0.3)
    return proc.popen.returncode


def lifecycle(verb: str, *args: str) -> subprocess.CompletedProcess:
    """`ros2 lifecycle VERB ...` (a fresh participant each: discovery takes seconds on a loaded machine)."""
    return subprocess.run([*ros2_command(), "lifecycle", verb, *args, "--timeout", "30"], capture_output=True,
                          text=True, timeout=120)


def test_a_lying_robot_is_refused_with_one_line_and_no_motion(processes, ros, policy):
    robot = Robot(processes, ros)  # lies damp: mode 7
    start = robot.state()
    proc = go2(processes, policy)
    assert wait_exit(ros, proc, 40.0) == 6, proc.output()[-2000:]
    errors = [ln for ln in proc.output().splitlines() if "[ERROR]" in ln]
    assert len(errors) == 1 and "not standing (mode 7 damping" in errors[0] and "go2 --stand-up" in errors[0], errors
    assert not any(r["api_id"] == MOVE for r in robot.log()), "a Move went to a lying robot"
    end = robot.state()
    assert (end["x"], end["y"]) == pytest.approx((start["x"], start["y"]), abs=1e-6)


def test_stand_up_gets_the_robot_walking_to_the_goal_and_the_final_stop_is_answered(processes, ros, policy):
    robot = Robot(processes, ros, y=1.4)
    proc = go2(processes, policy, "--stand-up")
    assert wait_exit(ros, proc, 60.0) == 0, proc.output()[-2000:]
    log = robot.log()
    apis = [r["api_id"] for r in log]
    assert apis[:2] == [STAND_UP, BALANCE_STAND] and all(r["code"] == 0 for r in log[:2])
    assert all(not r["noreply"] and r["parameter"] == "{}" for r in log[:2])
    moves = [r for r in log if r["api_id"] == MOVE]
    assert len(moves) > 20 and all(r["noreply"] and r["code"] == 0 for r in moves)  # as SportClient sends Move
    assert apis[-1] == STOP and log[-1]["parameter"] == "{}" and not log[-1]["noreply"]
    assert robot.state()["y"] > 2.8 - 0.3 - 0.05  # at the goal
    out = proc.output()
    assert "standing (mode 1 balanceStand): commands flow" in out
    assert "final StopMove answered by the robot (code 0)" in out


def test_a_robot_that_goes_limp_mid_run_stops_the_run(processes, ros, policy):
    robot = Robot(processes, ros, "--standing", "--damp-after", "1.0", y=-1.5)
    proc = go2(processes, policy)
    assert wait_exit(ros, proc, 40.0) == 4, proc.output()[-2000:]
    log = robot.log()
    refused = [r for r in log if r["api_id"] == MOVE and r["code"] != 0]
    walked = [r for r in log if r["api_id"] == MOVE and r["code"] == 0]
    assert len(walked) > 20
    # noticed in the robot's state within refusal_timeout (200 ms): at most that many Moves
    # (50 Hz) reach the limp robot, then StopMove is the last request
    assert len(refused) <= 12, len(refused)
    assert log[-1]["api_id"] == STOP
    if refused:
        assert log[-1]["t"] - refused[0]["t"] < 0.5
    lines = [ln for ln in proc.output().splitlines() if "refuses to walk" in ln]
    assert len(lines) == 1 and "mode 7 damping does not walk" in lines[0] and "(exit 4)" in lines[0], lines


def test_deactivate_stops_within_one_cycle_and_activate_resumes(processes, ros, policy):
    robot = Robot(processes, ros, "--standing", y=-1.5)
    # slow (5 cm/s): the goal stays out of reach while the CLI calls take their seconds
    proc = go2(processes, policy, "--no-autostart", "--max-vx", "0.05", "--max-vy", "0.05")
    ros.spin_until(lambda: "unconfigured [1]" in lifecycle("get", NODE).stdout, 40.0, "the unconfigured node")
    assert "- configure [1]" in lifecycle("list", NODE).stdout
    nodes = subprocess.run([*ros2_command(), "lifecycle", "nodes"], capture_output=True, text=True, timeout=120)
    assert NODE in nodes.stdout.split(), nodes
    assert not robot.log(), "commands before activation"
    set_ = lifecycle("set", NODE, "configure")
    assert set_.returncode == 0 and set_.stdout.strip() == "Transitioning successful", set_
    assert lifecycle("get", NODE).stdout.strip() == "inactive [2]"
    ros.spin_for(1.0)
    assert not robot.log(), "commands while inactive"
    assert lifecycle("set", NODE, "activate").returncode == 0
    ros.spin_until(lambda: sum(r["api_id"] == MOVE for r in robot.log()) > 20, 20.0, "Moves")
    t_call = time.time()
    assert lifecycle("set", NODE, "deactivate").returncode == 0
    t_done = time.time()
    ros.spin_for(1.0)
    log = robot.log()
    # the StopMove goes out in the transition itself, before its answer, and no Move after it
    # (a StopMove before it may be a stale pose's on a loaded machine: the last one counts)
    during = [r for r in log if t_call < r["t"] <= t_done + 0.02]
    assert during and during[-1]["api_id"] == STOP, [r["api_id"] for r in during[-5:]]
    assert not any(r["api_id"] == MOVE for r in log if r["t"] > during[-1]["t"]), "a Move after deactivate"
    assert robot.state()["command"] == [0.0, 0.0, 0.0]
    assert lifecycle("get", NODE).stdout.strip() == "inactive [2]" and proc.alive()
    n = len(log)
    assert lifecycle("set", NODE, "activate").returncode == 0
    ros.spin_until(lambda: sum(r["api_id"] == MOVE for r in robot.log()[n:]) > 10, 20.0, "Moves again")
    bad = lifecycle("set", NODE, "configure")  # not a transition of the active state
    assert bad.returncode == 1 and "Unknown transition requested" in bad.stderr
    assert lifecycle("set", NODE, "shutdown").returncode == 0
    assert wait_exit(ros, proc, 20.0) == 0, proc.output()[-2000:]
    assert robot.log()[-1]["api_id"] == STOP


@pytest.mark.parametrize("when", ["before", "during"])
def test_a_second_publisher_on_the_command_topic_stops_the_node(processes, ros, policy, when):
    robot = Robot(processes, ros, "--standing", y=-1.5)
    other = None
    if when == "before":
        other = ros.node.create_publisher(Request, "/api/sport/request", RELIABLE)
    proc = go2(processes, policy)
    if when == "during":
        ros.spin_until(lambda: sum(r["api_id"] == MOVE for r in robot.log()) > 10, 40.0, "Moves")
        other = ros.node.create_publisher(Request, "/api/sport/request", RELIABLE)
    assert wait_exit(ros, proc, 40.0) == 5, proc.output()[-2000:]
    lines = [ln for ln in proc.output().splitlines() if "another publisher on /api/sport/request" in ln]
    assert len(lines) == 1 and "/pripg_test_client" in lines[0], lines
    log = robot.log()
    if when == "before":
        assert not any(r["api_id"] == MOVE for r in log)
    else:
        assert log[-1]["api_id"] == STOP
    ros.node.destroy_publisher(other)
