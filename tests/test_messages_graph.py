"""Graph test: every custom message type crosses between two processes intact, and the plan
service answers a round trip. Runs a real echo node process on an isolated ROS domain."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from msg_fill import fill, message_class, to_plain
from rclpy.qos import QoSProfile, ReliabilityPolicy

HELPERS = Path(__file__).parent / "graph_helpers"
TYPES = [
    "pripg_msgs/msg/ObservationBatch",
    "pripg_msgs/msg/ActionBatch",
    "pripg_msgs/msg/PrivilegedStateBatch",
    "pripg_msgs/msg/ArenaGeometry",
    "pripg_msgs/msg/TrainingMetrics",
    "unitree_api/msg/Request",
    "unitree_api/msg/Response",
]


@pytest.fixture
def echo(processes, ros):
    proc = processes.python(HELPERS / "echo_node.py", *TYPES)
    return proc


@pytest.mark.parametrize("seq_len", [3, 100_000])
def test_every_message_type_crosses_processes_intact(echo, ros, seq_len):
    rng = np.random.default_rng(seq_len)
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    for type_name in TYPES:
        cls = message_class(type_name)
        name = type_name.rsplit("/", 1)[-1]
        received = ros.collect(cls, f"/pripg_test/out/{name}", qos)
        pub = ros.node.create_publisher(cls, f"/pripg_test/in/{name}", qos)
        ros.wait_for_subscriber(pub, timeout=20)
        ros.spin_until(lambda: ros.node.count_publishers(f"/pripg_test/out/{name}") > 0, 10, "echo publisher")
        sent = fill(cls(), rng, seq_len=seq_len)
        # Discovery of the echo's publisher by our subscription can lag: resend until it arrives.
        for _ in range(50):
            pub.publish(sent)
            try:
                ros.spin_until(lambda: bool(received), 0.5, f"echo of {name}")
                break
            except TimeoutError:
                continue
        assert received, f"no echo of {name}: {echo.output()[-2000:]}"
        assert to_plain(received[0]) == to_plain(sent), f"{name} changed on the way"


def test_plan_service_round_trip(echo, ros):
    from pripg_msgs.srv import Plan

    request = Plan.Request(step=41, num_envs=64, budget_s=0.005)
    response = ros.call(Plan, "/pripg_test/plan", request, timeout=20)
    assert response.step == 41 and response.num_envs == 64 and response.action_dim == 2
    u = np.frombuffer(response.u_dagger, dtype=np.float32)
    np.testing.assert_allclose(u, 41 + 0.25 * np.arange(128))
    assert list(response.valid) == [i % 3 != 0 for i in range(64)]
    assert response.compute_time_s == pytest.approx(0.005)
