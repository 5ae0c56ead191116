"""Test helpers for bags: feed a node from a bag out of the test process, and wait for a recorder.

BagFeeder publishes a bag's messages (raw CDR, untouched) from the test's own rclpy node
(ros_harness.RosClient) in bag order, with each topic's recorded QoS, and calls back after
every message, so that a test can drive a node in lock step (publish a state, then call the
node's service and collect what it answers) without a replay process and its timing.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from graph_harness import RosClient

from pripg_bag.bag_io import BagMessage, BagReader
from pripg_bag.record_node import message_class, qos_from_dicts


class BagFeeder:
    """Publishers for `topics` of a bag on the test's node (same names, types and QoS)."""

    def __init__(self, ros: RosClient, bag: str | Path | BagReader, topics: Iterable[str] | None = None) -> None:
        self.ros = ros
        self.reader = bag if isinstance(bag, BagReader) else BagReader(bag)
        self.topics = list(topics) if topics is not None else list(self.reader.topics)
        self.publishers = {}
        for topic in self.topics:
            info = self.reader.topics[topic]
            self.publishers[topic] = ros.node.create_publisher(
                message_class(info.msgtype), topic, qos_from_dicts(info.offered_qos_profiles))

    def messages(self) -> list[BagMessage]:
        return list(self.reader.messages(self.topics))

    def wait_for_subscribers(self, timeout: float = 15.0, topics: Iterable[str] | None = None) -> None:
        names = list(topics) if topics is not None else self.topics
        self.ros.spin_until(lambda: all(self.publishers[t].get_subscription_count() > 0 for t in names),
                            timeout, f"subscribers on {names}")

    def feed(self, after: Callable[[int, BagMessage], Any] | None = None, spin: float = 0.0) -> int:
        """Publish every message in bag order; after(index, message) runs after each one
        (spin: seconds to spin the test node between messages). Returns the count sent."""
        messages = self.messages()
        for i, msg in enumerate(messages):
            self.publishers[msg.topic].publish(msg.data)
            if spin > 0:
                self.ros.spin_for(spin)
            if after is not None:
                after(i, msg)
        return len(messages)


def recorder_subscribed(node: Any, topics: Iterable[str], recorder: str = "pripg_recorder") -> bool:
    """True when the node named `recorder` subscribes to every one of `topics` (absolute names)."""
    for topic in topics:
        if not any(i.node_name == recorder for i in node.get_subscriptions_info_by_topic(topic)):
            return False
    return True


def wait_for_recorder(ros: RosClient, topics: Iterable[str], timeout: float = 20.0,
                      recorder: str = "pripg_recorder") -> None:
    names = [t if t.startswith("/") else "/" + t for t in topics]
    ros.spin_until(lambda: recorder_subscribed(ros.node, names, recorder), timeout,
                   f"the recorder to subscribe to {names}")


def command_stream(requests: Iterable[Any], traces: Iterable[Any]) -> list[tuple[float, int, str]]:
    """The deploy node's command stream as (pose stamp, api_id, parameter), one entry per
    pose: each Request is matched to its trace (`go2 --trace`: [id >> 32, id & 0xffffffff,
    pose stamp, ...]) by request id; consecutive repeats (timer ticks on the same pose) are
    dropped, and so are requests without a trace. Works on rclpy messages and on rosbags'
    decoded ones alike."""
    stamp_of = {(int(t.data[0]) << 32) | int(t.data[1]): float(t.data[2]) for t in traces}
    stream: list[tuple[float, int, str]] = []
    for r in requests:
        stamp = stamp_of.get(int(r.header.identity.id))
        if stamp is None:
            continue
        key = (stamp, int(r.header.identity.api_id), str(r.parameter))
        if not stream or stream[-1] != key:
            stream.append(key)
    return stream
