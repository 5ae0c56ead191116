"""Graph tests of the deploy node (`ros2 run pripg_deploy_node go2`) against poses published by
the test and a listener on /api/sport/request: loading errors, signals, dry run, twist output
(the safety stops are in test_deploy_safety_graph.py, which reuses the helpers here).

The policy is the hand-built goal-seeking TEST policy (pripg_deploy_node.demo_policy), so that
every RUN cycle produces a non-zero Move."""

from __future__ import annotations

import json
import math
import os
import signal
import time

import pytest
import torch
from geometry_msgs.msg import PoseStamped, Twist
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from std_msgs.msg import String

from pripg_deploy_node.demo_policy import goal_seeking_actor, write_demo_policy
from unitree_api.msg import Request

POSE_TOPIC = "/vrpn_mocap/go2/pose"
RELIABLE = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
MOVE, STOP = 1008, 1003


@pytest.fixture
def policy(tmp_path):
    path = tmp_path / "policy.pt"
    write_demo_policy(path)
    return path


class Rig:
    """The test's side of the graph: a pose publisher and listeners with receive times."""

    def __init__(self, ros, output: str = "sport") -> None:
        self.ros = ros
        self.pose_pub = ros.node.create_publisher(PoseStamped, POSE_TOPIC, qos_profile_sensor_data)
        self.commands: list[tuple[float, object]] = []
        # each command's publication sequence number (counted per publisher: the node's run in
        # the hundreds by its last Move, the stop guard's own publisher starts at 1)
        self.command_seq: list[int | None] = []
        msg_type, topic = (Request, "/api/sport/request") if output == "sport" else (Twist, "cmd_vel")
        self.topic = topic
        ros.node.create_subscription(msg_type, topic, self._on_command, RELIABLE)
        self.status: list[dict] = []
        self.k = 0  # poses published so far (callables of stream() get it)
        self.frame_id = "world"  # of the poses published
        ros.node.create_subscription(String, "/pripg/deploy/status",
                                     lambda m: self.status.append(json.loads(m.data)), RELIABLE)

    def _on_command(self, msg, info) -> None:
        self.commands.append((time.monotonic(), msg))
        self.command_seq.append(info.get("publication_sequence_number"))

    def publish(self, x: float, y: float, yaw: float = math.pi / 2) -> float:
        msg = PoseStamped()
        msg.header.stamp = self.ros.node.get_clock().now().to_msg()
        msg.header.frame_id = self.frame_id
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = float(x), float(y), 0.3
        msg.pose.orientation.z, msg.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
        self.pose_pub.publish(msg)
        return time.monotonic()

    def stream(self, seconds: float, x, y=0.0, rate: float = 50.0) -> float:
        """Publish poses for `seconds`; x, y may be callables of the pose count self.k.
        Returns the time of the last pose."""
        t_last, start, k = 0.0, time.monotonic(), 0
        while time.monotonic() < start + seconds:
            t_last = self.publish(x(self.k) if callable(x) else x, y(self.k) if callable(y) else y)
            self.k += 1
            k += 1
            self.ros.spin_for(start + k / rate - time.monotonic())  # paced: a steady rate
        return t_last

    def wait_ready(self, proc, timeout: float = 25.0) -> None:
        """Until the node listens to poses and publishes commands (or died)."""
        def ready():
            if not proc.alive():
                raise AssertionError(f"deploy node exited early: {proc.output()[-2000:]}")
            return (self.ros.node.count_subscribers(POSE_TOPIC) > 0
                    and self.ros.node.count_publishers(self.topic) > 0)
        self.ros.spin_until(ready, timeout, "the deploy node")

    def moves_until_running(self, x=0.0, y=0.0, timeout: float = 10.0) -> None:
        """Stream poses until Move commands arrive."""
        end = time.monotonic() + timeout
        while not any(is_move(m) for _, m in self.commands):
            assert time.monotonic() < end, "no Move command arrived"
            self.stream(0.1, x, y)

    def wait_exit(self, proc, timeout: float = 15.0, x=None, y=0.0) -> int:
        end = time.monotonic() + timeout
        while proc.alive():
            assert time.monotonic() < end, f"deploy node did not exit: {proc.output()[-2000:]}"
            if x is None:
                self.ros.spin_for(0.05)
            else:
                self.stream(0.05, x, y)
        self.ros.spin_for(0.5)  # anything still in flight
        return proc.popen.returncode


def is_move(m) -> bool:
    if isinstance(m, Twist):
        return (m.linear.x, m.linear.y, m.angular.z) != (0.0, 0.0, 0.0)
    return m.header.identity.api_id == MOVE


def is_stop(m) -> bool:
    if isinstance(m, Twist):
        return not is_move(m)
    return m.header.identity.api_id == STOP


def deploy(processes, policy, *args):
    """The node against the test's rig, which is no robot: no SportModeState (--state-topic "")."""
    return processes.ros2_run("pripg_deploy_node", "go2", "--policy", str(policy), "--state-topic", "", *args)


# ------------------------------------------------------------------------- loading errors
def _wrong_dims(path):
    actor = goal_seeking_actor(hidden_sizes=(8, 8))
    state = actor.state_dict()
    torch.save({"format": "pripg-policy-v1", "actor": state, "obs_dim": 4, "action_dim": 3,
                "action_low": [-0.7] * 3, "action_high": [0.7] * 3, "hidden_sizes": [8, 8],
                "activation": "relu", "algo": "x", "env_steps": 0, "config": {}}, path)


@pytest.mark.parametrize("problem", ["missing", "corrupt", "wrong_dims"])
def test_bad_policy_exits_nonzero_with_one_line_and_sends_nothing(processes, ros, tmp_path, problem):
    path = tmp_path / "bad.pt"
    if problem == "corrupt":
        path.write_bytes(b"PK\x03\x04 definitely not a checkpoint")
    elif problem == "wrong_dims":
        _wrong_dims(path)
    rig = Rig(ros)
    proc = deploy(processes, path)
    rc = rig.wait_exit(proc, timeout=25.0, x=0.0)  # poses flow all the time: a command would follow
    lines = [ln for ln in proc.output().splitlines() if ln.strip()]
    assert rc == 2, proc.output()
    assert len(lines) == 1 and lines[0].startswith("go2: error:"), lines
    assert rig.commands == []


@pytest.mark.parametrize("sig,output", [(signal.SIGINT, "sport"), (signal.SIGTERM, "sport"),
                                        (signal.SIGINT, "twist")])
def test_signal_makes_stop_the_last_message(processes, ros, policy, sig, output):
    rig = Rig(ros, output)
    proc = deploy(processes, policy, "--output", output)
    rig.wait_ready(proc)
    rig.moves_until_running()
    rig.stream(0.3, 0.0)
    proc.popen.send_signal(sig)  # the node itself, not the `ros2 run` group
    rc = rig.wait_exit(proc, timeout=10.0, x=0.0)  # poses keep coming: no Move may follow
    assert rc == 0, proc.output()[-1500:]
    assert is_move(rig.commands[-2][1]) or is_stop(rig.commands[-2][1])
    assert is_stop(rig.commands[-1][1]), "the last message is not a stop"
    assert sum(is_move(m) for _, m in rig.commands) > 5


def _group_gone(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return True
    return False


@pytest.mark.parametrize("output", ["sport", "twist"])
def test_sigkill_leaves_the_stop_to_the_guard(processes, ros, policy, output):
    """A node killed with SIGKILL cannot stop the robot itself: its stop guard does, on the
    wire, after the last Move; the guard then exits by itself."""
    rig = Rig(ros, output)
    proc = deploy(processes, policy, "--output", output, "--status-period", "0.25")
    rig.wait_ready(proc)
    rig.moves_until_running()
    rig.stream(0.3, 0.0)
    assert rig.status and rig.status[-1]["stop_guard"] == "armed", rig.status[-1:]
    proc.popen.send_signal(signal.SIGKILL)  # the node itself (the pip route's ros2 run execs)
    rc = rig.wait_exit(proc, timeout=10.0, x=0.0)  # poses keep coming: no Move may follow
    assert rc == -signal.SIGKILL
    ros.spin_until(lambda: rig.commands and is_stop(rig.commands[-1][1]), 5.0, "the guard's stop")
    t_last_move = next(t for t, m in reversed(rig.commands) if is_move(m))
    rig.stream(0.5, 0.0)
    assert sum(is_move(m) for _, m in rig.commands) > 5
    after = [m for t, m in rig.commands if t > t_last_move]
    assert after and all(is_stop(m) for m in after), "a Move came after the guard's stop"
    ros.spin_until(lambda: _group_gone(proc.popen.pid), 10.0, "the stop guard to exit")
    assert "died without stopping: StopMove sent" in proc.output(), proc.output()[-1500:]


def test_a_frozen_control_loop_gets_the_guards_stop_and_moves_again_after(processes, ros, policy):
    """SIGSTOP freezes the node (it cannot handle it): its heartbeat stops, and the guard sends
    StopMove after --hang-timeout; after SIGCONT the node's own commands take over again."""
    rig = Rig(ros)
    proc = deploy(processes, policy, "--hang-timeout", "0.3")
    rig.wait_ready(proc)
    rig.moves_until_running()
    rig.stream(0.3, 0.0)
    # freeze a node that is moving: on a loaded machine a stall of the test's own pose stream can
    # make the node stop itself first, and the guard then has nothing to stop
    end = time.monotonic() + 5.0
    while not is_move(rig.commands[-1][1]):
        assert time.monotonic() < end, "the node did not move again"
        rig.stream(0.05, 0.0)
    t_freeze = time.monotonic()
    proc.popen.send_signal(signal.SIGSTOP)
    rig.stream(1.0, 0.0)  # poses keep coming
    stops = [t for t, m in rig.commands if t > t_freeze and is_stop(m)]
    assert stops, ("no StopMove from the guard while the node was frozen",
                   [(round(t - t_freeze, 3), m.header.identity.api_id) for t, m in rig.commands[-30:]])
    assert 0.25 < stops[0] - t_freeze < 0.3 + 0.25, stops[0] - t_freeze
    assert not any(is_move(m) for t, m in rig.commands if t > stops[0])
    n = len(rig.commands)
    proc.popen.send_signal(signal.SIGCONT)
    rig.stream(1.0, 0.0)
    assert any(is_move(m) for _, m in rig.commands[n:]), "did not move again after SIGCONT"
    assert "control loop has not run for" in proc.output()
    assert proc.alive()


def test_clean_exit_releases_the_guard_without_a_second_stop(processes, ros, policy):
    rig = Rig(ros)
    proc = deploy(processes, policy)
    rig.wait_ready(proc)
    rig.moves_until_running()
    proc.popen.send_signal(signal.SIGINT)
    assert rig.wait_exit(proc, timeout=10.0, x=0.0) == 0
    ros.spin_until(lambda: _group_gone(proc.popen.pid), 10.0, "the stop guard to exit")
    rig.ros.spin_for(0.5)
    last_move = max(k for k, (_, m) in enumerate(rig.commands) if is_move(m))
    after = list(zip(rig.commands[last_move + 1:], rig.command_seq[last_move + 1:]))
    assert after and all(is_stop(m) for (_, m), _ in after), "the node's final stop"
    # all from the node's publisher (its sequence goes on past its last Move's), none from the
    # guard's: on a loaded machine the node may stop once more itself, for a pose sent late
    assert all(seq > rig.command_seq[last_move] for _, seq in after), (rig.command_seq[last_move], after)
    assert "died without stopping" not in proc.output()


def _process_state(pid: int) -> str:
    with open(f"/proc/{pid}/stat") as f:
        return f.read().rsplit(")", 1)[1].split()[0]


def test_ctrl_z_stops_the_robot_before_suspending_and_resumes_on_fresh_poses(processes, ros, policy):
    rig = Rig(ros)
    proc = deploy(processes, policy)
    rig.wait_ready(proc)
    rig.moves_until_running()
    t_signal = time.monotonic()
    proc.popen.send_signal(signal.SIGTSTP)
    rig.stream(1.0, 0.0)  # the poses keep coming while it is suspended
    assert _process_state(proc.popen.pid) == "T", "the node did not suspend itself"
    stops = [t for t, m in rig.commands if t > t_signal and is_stop(m)]
    assert stops and stops[0] - t_signal < 0.3, "no StopMove before the suspension"
    assert not any(is_move(m) for t, m in rig.commands if t > stops[0]), "moved while suspended"
    n = len(rig.commands)
    proc.popen.send_signal(signal.SIGCONT)
    rig.stream(1.0, 0.0)
    assert any(is_move(m) for _, m in rig.commands[n:]), "did not resume with fresh poses"
    assert proc.alive() and "resumed" in proc.output()


def test_dry_run_sends_nothing_but_reports(processes, ros, policy):
    rig = Rig(ros)
    proc = deploy(processes, policy, "--dry-run", "--status-period", "0.25")
    ros.spin_until(lambda: ros.node.count_subscribers(POSE_TOPIC) > 0, 25.0, "the deploy node")
    rig.stream(1.5, 0.0)
    assert rig.status and rig.status[-1]["state"] == "run"
    assert rig.status[-1]["last_command"][0] > 0.1
    assert rig.commands == [] and proc.alive()


def test_ros_parameters_configure_the_node_like_the_flags(processes, ros, policy):
    """`--ros-args -p name:=value` sets what the flags set (here: no flag at all)."""
    rig = Rig(ros, "twist")
    proc = processes.ros2_run("pripg_deploy_node", "go2", "--ros-args", "-p", f"policy:={policy}",
                              "-p", "output:=twist", "-p", "status_period:=0.25",
                              "-p", "pose_frame:=world", "-p", "goal:=[0.0, 2.0]", "-p", "stop_guard:=false")
    rig.wait_ready(proc)
    rig.moves_until_running()
    rig.stream(0.5, 0.0)
    status = rig.status[-1]
    assert status["stop_guard"] == "off" and status["state"] == "run", status
    assert "goal (0.0, 2.0)" in proc.output()
    rig.frame_id = "map"
    rig.stream(0.5, 0.0)
    ros.spin_for(0.3)
    assert rig.status[-1]["poses_rejected"]["frame"] > 10
