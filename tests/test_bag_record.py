"""Graph tests of the recorder (`ros2 run pripg_bag record`): SIGINT/SIGTERM leave a
complete bag holding exactly what was published (bytes, counts, types, offered QoS, a latched
message published before the recorder started); a SIGKILL leaves a bag read up to its last
flush; bag_io.record_command starts it."""

from __future__ import annotations

import signal
import time

import pytest
from bag_harness import wait_for_recorder
from geometry_msgs.msg import PoseStamped
from mcap.reader import make_reader
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rosbags.rosbag2 import Reader as RosbagsReader
from std_msgs.msg import String

from pripg_bag.bag_io import BagReader, record_command

pytestmark = pytest.mark.graph
POSE, LATCHED = "/bag_test/pose", "/bag_test/latched"
RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
LATCH = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _poses(messages) -> list:
    """Decoded poses (CDR padding bytes are not zeroed by rmw, so bytes are compared decoded)."""
    return [deserialize_message(m.data, PoseStamped) for m in messages]


def _publish_poses(ros, pub, n: int, rate: float = 200.0) -> list:
    sent = []
    for i in range(n):
        msg = PoseStamped()
        msg.header.stamp = ros.node.get_clock().now().to_msg()
        msg.pose.position.x = float(i)
        pub.publish(msg)
        sent.append(msg)
        ros.spin_for(1.0 / rate)
    return sent


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_stopped_recorder_leaves_a_complete_bag_of_what_was_published(processes, ros, tmp_path, sig):
    latched = ros.node.create_publisher(String, LATCHED, LATCH)
    latched.publish(String(data="arena v0"))  # before the recorder exists: latched
    pose_pub = ros.node.create_publisher(PoseStamped, POSE, RELIABLE)
    bag = tmp_path / "bag"
    recorder = processes.start(record_command(bag, [POSE, LATCHED], flush_period=0.0), name="record")
    wait_for_recorder(ros, [POSE, LATCHED])
    ros.spin_until(lambda: pose_pub.get_subscription_count() > 0, 10.0, "the recorder's match")
    sent = _publish_poses(ros, pose_pub, 60)
    ros.spin_for(0.5)
    assert recorder.stop(sig) == 0, recorder.output()
    assert (bag / "metadata.yaml").exists()

    reader = BagReader(bag)
    assert reader.complete
    assert {t: (i.msgtype, i.count) for t, i in reader.topics.items()} == {
        POSE: ("geometry_msgs/msg/PoseStamped", 60), LATCHED: ("std_msgs/msg/String", 1)}
    assert _poses(reader.messages([POSE])) == sent
    assert [deserialize_message(m.data, String).data for m in reader.messages([LATCHED])] == ["arena v0"]
    assert reader.topics[LATCHED].offered_qos_profiles[0]["durability"] == "transient_local"
    assert reader.topics[POSE].offered_qos_profiles[0]["reliability"] == "reliable"
    with RosbagsReader(bag) as other:
        assert {c.topic: c.msgcount for c in other.connections} == {POSE: 60, LATCHED: 1}
    (mcap,) = bag.glob("*.mcap")
    with mcap.open("rb") as f:
        stats = make_reader(f).get_summary().statistics
    assert stats.message_count == 61


def test_killed_recorder_leaves_a_bag_read_up_to_its_last_flush(processes, ros, tmp_path):
    pose_pub = ros.node.create_publisher(PoseStamped, POSE, RELIABLE)
    bag = tmp_path / "bag"
    recorder = processes.start(record_command(bag, [POSE], flush_period=0.2), name="record")
    wait_for_recorder(ros, [POSE])
    ros.spin_until(lambda: pose_pub.get_subscription_count() > 0, 10.0, "the recorder's match")
    sent = _publish_poses(ros, pose_pub, 40)
    ros.spin_for(0.8)  # > 2 flush periods after the last message
    recorder.stop(signal.SIGKILL)
    assert not (bag / "metadata.yaml").exists()
    reader = BagReader(bag)
    assert not reader.complete
    assert _poses(reader.messages()) == sent


def test_recorder_waits_for_publishers_and_rejects_an_existing_dir(processes, ros, tmp_path):
    bag = tmp_path / "bag"
    recorder = processes.start(record_command(bag, [POSE]), name="record")
    time.sleep(1.0)  # no publisher yet: nothing to subscribe, but it keeps waiting
    assert recorder.alive()
    pose_pub = ros.node.create_publisher(PoseStamped, POSE, RELIABLE)
    wait_for_recorder(ros, [POSE])
    ros.spin_until(lambda: pose_pub.get_subscription_count() > 0, 10.0, "the recorder's match")
    sent = _publish_poses(ros, pose_pub, 5)
    ros.spin_for(0.3)
    assert recorder.stop() == 0
    assert _poses(BagReader(bag).messages()) == sent
    again = processes.start(record_command(bag, [POSE]), name="record-again")
    again.popen.wait(timeout=20)
    assert again.popen.returncode == 2 and "record: error:" in again.output()


PARENT = """
import os, sys, time
from pripg_bag.bag_io import start_recorder, stop_recorder
rec = start_recorder(sys.argv[1], [sys.argv[2]], flush_period=0.0)
print("recorder", rec.pid, flush=True)
if sys.argv[3] == "stop":
    while not os.path.exists(sys.argv[4]):  # the test's go
        time.sleep(0.05)
    print("rc", stop_recorder(rec), flush=True)
else:
    time.sleep(600)  # until killed
"""


@pytest.mark.parametrize("how", ["stop_recorder", "parent_killed"])
def test_recorder_started_by_another_process_closes_its_bag(processes, ros, tmp_path, how):
    """The API for `train --record` / `go2 --record`: start_recorder + stop_recorder, and a
    parent killed with SIGKILL still leaves a complete bag (--stop-with-parent)."""
    import sys

    pose_pub = ros.node.create_publisher(PoseStamped, POSE, RELIABLE)
    bag = tmp_path / "bag"
    go = tmp_path / "go"
    mode = ["stop", str(go)] if how == "stop_recorder" else ["wait"]
    parent = processes.start([sys.executable, "-c", PARENT, str(bag), POSE, *mode], name="parent")
    wait_for_recorder(ros, [POSE])
    ros.spin_until(lambda: pose_pub.get_subscription_count() > 0, 10.0, "the recorder's match")
    sent = _publish_poses(ros, pose_pub, 20)
    ros.spin_for(0.3)
    if how == "stop_recorder":
        go.touch()
    else:
        parent.popen.kill()  # the parent only, not its group: the recorder sees it die
        parent.popen.wait(timeout=5)
    deadline = time.monotonic() + 15.0
    while not (bag / "metadata.yaml").exists():
        assert time.monotonic() < deadline, parent.output()
        ros.spin_for(0.1)
    if how == "stop_recorder":
        parent.popen.wait(timeout=15)
        assert "rc 0" in parent.output(), parent.output()
    reader = BagReader(bag)
    assert reader.complete and _poses(reader.messages()) == sent
