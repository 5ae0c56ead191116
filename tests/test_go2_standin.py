"""Graph tests of the Go2 stand-in (`ros2 run pripg_sim_node go2_standin`): it lies damp and
refuses Move until StandUp and BalanceStand, publishes SportModeState, executes sport Move /
StopMove requests, holds a Move for move_timeout (1.0 s), answers only requests that want an
answer, and streams its pose like vrpn_mocap."""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from std_msgs.msg import String

from unitree_api.msg import Request, Response
from unitree_go.msg import SportModeState

POSE_TOPIC = "/vrpn_mocap/go2/pose"
RELIABLE = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)


class StandinClient:
    def __init__(self, ros) -> None:
        self.ros = ros
        self.poses: list[tuple[float, PoseStamped]] = []
        ros.node.create_subscription(PoseStamped, POSE_TOPIC,
                                     lambda m: self.poses.append((time.monotonic(), m)),
                                     qos_profile_sensor_data)
        self.logged = ros.collect(String, "/go2_standin/requests", RELIABLE)
        self.responses = ros.collect(Response, "/api/sport/response", RELIABLE)
        self.pub = ros.node.create_publisher(Request, "/api/sport/request", RELIABLE)

    def wait_ready(self, proc, timeout: float = 25.0) -> None:
        def ready():
            assert proc.alive(), proc.output()[-2000:]
            return bool(self.poses) and self.pub.get_subscription_count() > 0
        self.ros.spin_until(ready, timeout, "the stand-in")

    def request(self, api_id: int, parameter: str = "{}", rid: int = 0, noreply: bool = False) -> None:
        msg = Request()
        msg.header.identity.api_id, msg.header.identity.id = api_id, rid
        msg.header.policy.noreply = noreply
        msg.parameter = parameter
        self.pub.publish(msg)

    def move(self, seconds: float, vx: float, vy: float = 0.0, wz: float = 0.0, rate: float = 50.0) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.request(1008, json.dumps({"x": vx, "y": vy, "z": wz}))
            self.ros.spin_for(1.0 / rate)

    def xy(self) -> np.ndarray:
        p = self.poses[-1][1].pose.position
        return np.array([p.x, p.y])

    def yaw(self) -> float:
        o = self.poses[-1][1].pose.orientation
        return math.atan2(2 * (o.w * o.z + o.x * o.y), 1 - 2 * (o.y * o.y + o.z * o.z))


@pytest.fixture
def standin(processes, ros):
    proc = processes.ros2_run("pripg_sim_node", "go2_standin", "--backend", "kinematic", "--standing",
                              "--x", "0.5", "--y", "-1.0", "--yaw", str(math.pi / 2))
    client = StandinClient(ros)
    client.wait_ready(proc)
    return proc, client


def test_pose_stream_is_like_vrpn_mocap(standin, ros):
    _, c = standin
    n0, t0 = len(c.poses), time.monotonic()
    ros.spin_for(1.0)
    rate = (len(c.poses) - n0) / (time.monotonic() - t0)
    assert 80 < rate < 140, rate  # 120 Hz nominal, on a shared machine
    msg = c.poses[-1][1]
    assert msg.header.frame_id == "world"
    assert c.xy() == pytest.approx([0.5, -1.0]) and c.yaw() == pytest.approx(math.pi / 2)
    stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for _, m in c.poses[n0:]]
    assert all(b > a for a, b in zip(stamps, stamps[1:]))


def test_move_then_stop_move(standin, ros):
    proc, c = standin
    c.move(1.5, 0.4)  # forward at heading +90 deg: along +y
    moved = c.xy() - np.array([0.5, -1.0])
    assert moved[1] > 0.3 and abs(moved[0]) < 0.02, moved
    c.request(1003, rid=77)
    ros.spin_for(1.0)  # first-order lag (tau 0.25 s) settles
    p_stop = c.xy()
    ros.spin_for(0.5)
    assert np.linalg.norm(c.xy() - p_stop) < 0.005, "still moving after StopMove"
    ros.spin_until(lambda: any(r.header.identity.id == 77 for r in c.responses), 3.0, "response")
    logged = [json.loads(m.data) for m in c.logged]
    assert logged[-1]["api_id"] == 1003 and logged[-1]["id"] == 77
    assert sum(e["api_id"] == 1008 for e in logged) > 20
    # a turn command turns it
    yaw0 = c.yaw()
    c.move(1.0, 0.0, wz=0.5)
    assert c.yaw() - yaw0 > 0.3


def test_old_move_means_stop(standin, ros):
    _, c = standin
    c.request(1008, json.dumps({"x": 0.5, "y": 0.0, "z": 0.0}))  # one Move, then silence
    ros.spin_for(0.8)
    assert c.xy()[1] - (-1.0) > 0.2  # still walking 0.8 s after the single Move: it is held 1 s
    ros.spin_for(1.4)  # the hold runs out, then the lag
    p = c.xy()
    ros.spin_for(0.5)
    assert np.linalg.norm(c.xy() - p) < 0.005  # and stopped by itself
    c.request(1008, "{not json")
    c.request(1009)  # an api id the sport service does not have: an error code, robot stays put
    ros.spin_until(lambda: len(c.responses) >= 3, 3.0, "responses")
    assert [r.header.status.code for r in c.responses[-2:]] == [1, 2]


def test_lying_robot_refuses_move_until_it_stands_and_reports_its_mode(processes, ros):
    proc = processes.ros2_run("pripg_sim_node", "go2_standin", "--backend", "kinematic", "--x", "0.5", "--y", "-1.0")
    c = StandinClient(ros)
    states = ros.collect(SportModeState, "/sportmodestate", qos_profile_sensor_data)
    c.wait_ready(proc)
    ros.spin_until(lambda: len(states) > 5, 10.0, "SportModeState")
    assert states[-1].mode == 7  # damping: it lies
    t0, n0 = time.monotonic(), len(states)
    ros.spin_for(0.5)
    assert 40 < (len(states) - n0) / (time.monotonic() - t0) < 140  # 100 Hz nominal
    c.request(1008, json.dumps({"x": 0.5, "y": 0.0, "z": 0.0}), rid=1)
    c.move(0.5, 0.5)  # noreply Moves, as SportClient sends them, are refused silently
    ros.spin_until(lambda: any(r.header.identity.id == 1 for r in c.responses), 3.0, "the refusal")
    assert [r.header.status.code for r in c.responses if r.header.identity.id == 1] == [3]
    assert np.linalg.norm(c.xy() - [0.5, -1.0]) < 0.005, "a lying robot walked"
    c.request(1004, rid=2)
    c.request(1002, rid=3)
    ros.spin_until(lambda: {2, 3} <= {r.header.identity.id for r in c.responses}, 3.0, "the stand-up answers")
    assert all(r.header.status.code == 0 for r in c.responses if r.header.identity.id in (2, 3))
    ros.spin_until(lambda: states[-1].mode == 1, 3.0, "balanceStand")
    for _ in range(25):
        c.request(1008, json.dumps({"x": 0.5, "y": 0.0, "z": 0.0}), rid=4, noreply=True)
        ros.spin_for(0.02)
    assert states[-1].mode == 3 and states[-1].velocity[1] > 0.2  # locomotion, walking along +y
    assert c.xy()[1] > -0.95
    assert not any(r.header.identity.id == 4 for r in c.responses)  # noreply: no answer


def test_mujoco_backend_walks_on_move_and_stops(processes, ros):
    proc = processes.ros2_run("pripg_sim_node", "go2_standin", "--backend", "mujoco", "--standing",
                              "--x", "0.6", "--y", "1.7", "--yaw", str(math.pi / 2))
    c = StandinClient(ros)
    c.wait_ready(proc, timeout=40.0)
    start = c.xy()
    c.move(2.0, 0.4)  # the MuJoCo Go2 under its walking policy, forward = +y
    moved = c.xy() - start
    assert moved[1] > 0.4 and abs(moved[0]) < 0.15, moved
    c.request(1003)
    ros.spin_for(1.0)
    p_stop = c.xy()
    ros.spin_for(1.0)
    assert np.linalg.norm(c.xy() - p_stop) < 0.05, "still walking after StopMove"
    assert c.poses[-1][1].pose.position.z > 0.2  # standing, not fallen
