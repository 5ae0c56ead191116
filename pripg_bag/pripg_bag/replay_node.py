"""`ros2 run pripg_bag replay BAG [--rate R | --fast] [--topics ...]`: publish a bag into a live graph.

Reads any rosbag2 bag (MCAP or SQLite3 storage, ours or another tool's; a cut-short MCAP up to
its last complete chunk) through bag_io.BagReader and publishes its messages as recorded
(serialized bytes, untouched: header stamps stay the recorded ones) with the recorded timing
scaled by 1/R (--rate 2: twice as fast), or back to back (--fast). Each topic is published
with the QoS of its first recorded offered profile (reliability, durability, history, depth),
reliable/volatile/keep-last 10 when the bag has none. Topics whose type is not installed are
skipped with a warning. --wait-for-subscribers S waits up to S seconds until every replayed
topic has a subscriber before the first message. At the end the node waits (up to 3 s) until
reliable subscribers have acknowledged everything, then exits 0; a bag it cannot read exits 2
with one line on stderr. SIGINT/SIGTERM stop it early (exit 0).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence

from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import ReliabilityPolicy

from pripg_ros import entry, parameters

from .bag_io import BagError, BagReader
from .record_node import message_class, qos_from_dicts

# The flags that are also ROS parameters (read-only; the node name is the flag's alone).
PARAMETERS = ["bag", "rate", "fast", "topics", "wait_for_subscribers", "min_subscribers", "delay"]
RANGES = {"rate": (0.0, None), "wait_for_subscribers": (0.0, None), "min_subscribers": (0, None),
          "delay": (0.0, None)}


class ReplayNode(Node):
    def __init__(self, flags: argparse.Namespace) -> None:
        super().__init__(flags.node_name)
        parameters.declare_flags(self, flags, build_parser(), PARAMETERS, ranges=RANGES)
        if flags.rate is not None and not flags.rate > 0:
            raise ValueError(f"--rate must be > 0, got {flags.rate}")
        self.flags = flags
        self.reader = BagReader(flags.bag)
        wanted = flags.topics or list(self.reader.topics)
        missing = [t for t in wanted if t not in self.reader.topics]
        if missing:
            raise BagError(f"topic(s) {missing} not in the bag (it has {sorted(self.reader.topics)})")
        self.publishers_by_topic = {}
        for topic in wanted:
            info = self.reader.topics[topic]
            try:
                cls = message_class(info.msgtype)
            except BagError as err:
                self.get_logger().warning(f"skipping {topic}: {err}")
                continue
            qos = qos_from_dicts(info.offered_qos_profiles)
            self.publishers_by_topic[topic] = self.create_publisher(cls, topic, qos)
        if not self.publishers_by_topic:
            raise BagError("no topic of the bag can be published (types not installed)")
        self.get_logger().info(
            f"replaying {sum(self.reader.topics[t].count for t in self.publishers_by_topic)} messages on "
            f"{sorted(self.publishers_by_topic)} from {flags.bag}"
            f"{'' if self.reader.complete else ' (incomplete bag)'}")

    def run(self, stop: list[str]) -> int:
        """Replay the bag (stopped early by SIGINT/SIGTERM), then wait (<= 3 s) for the reliable
        subscribers' acknowledgements; 0."""
        flags, pubs = self.flags, self.publishers_by_topic
        executor = SingleThreadedExecutor()
        executor.add_node(self)
        if flags.wait_for_subscribers > 0:
            deadline = time.monotonic() + flags.wait_for_subscribers
            want = max(1, flags.min_subscribers)
            while not stop and any(p.get_subscription_count() < want for p in pubs.values()):
                if time.monotonic() > deadline:
                    idle = sorted(t for t, p in pubs.items() if p.get_subscription_count() < want)
                    self.get_logger().warning(f"no subscriber on {idle} after {flags.wait_for_subscribers} s; "
                                              "replaying anyway")
                    break
                executor.spin_once(timeout_sec=0.02)
        if flags.delay > 0:
            _sleep_until(executor, time.monotonic() + flags.delay, stop)
        scale = 0.0 if flags.fast else 1.0 / (flags.rate or 1.0)
        sent = 0
        t_wall0 = time.monotonic()
        t_bag0 = None
        for msg in self.reader.messages(list(pubs)):
            if stop:
                break
            if t_bag0 is None:
                t_bag0 = msg.timestamp
            if scale > 0:
                _sleep_until(executor, t_wall0 + scale * (msg.timestamp - t_bag0) * 1e-9, stop)
            pubs[msg.topic].publish(msg.data)
            sent += 1
        end = time.monotonic() + 3.0
        for pub in pubs.values():
            if pub.qos_profile.reliability == ReliabilityPolicy.RELIABLE and pub.get_subscription_count():
                while (not stop and time.monotonic() < end
                       and not pub.wait_for_all_acked(Duration(nanoseconds=10_000_000))):
                    executor.spin_once(timeout_sec=0.0)
        self.get_logger().info(f"replayed {sent} messages in {time.monotonic() - t_wall0:.2f} s")
        return 0

    def destroy_node(self) -> None:
        self.reader.close()
        super().destroy_node()


def _sleep_until(executor: SingleThreadedExecutor, deadline: float, stop: list[str]) -> None:
    while not stop:
        left = deadline - time.monotonic()
        if left <= 0:
            return
        if left > 0.005:
            executor.spin_once(timeout_sec=min(left - 0.002, 0.05))
        else:
            time.sleep(left)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ros2 run pripg_bag replay",
        description="Publish a rosbag2 bag's messages into the graph with the recorded timing.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("bag", help="bag directory (or .mcap file)")
    speed = parser.add_mutually_exclusive_group()
    speed.add_argument("--rate", type=float, default=None, help="time scale: 2 replays twice as fast (none: 1)")
    speed.add_argument("--fast", action="store_true", help="publish back to back, ignoring the timing")
    parser.add_argument("--topics", nargs="+", default=[], metavar="TOPIC", help="topics to replay; default all")
    parser.add_argument("--wait-for-subscribers", dest="wait_for_subscribers", type=float, default=0.0,
                        metavar="S", help="wait up to S s for a subscriber on every replayed topic")
    parser.add_argument("--min-subscribers", dest="min_subscribers", type=int, default=1, metavar="N",
                        help="with --wait-for-subscribers: wait for N subscribers on every topic")
    parser.add_argument("--delay", type=float, default=0.0, help="seconds to wait before the first message")
    parser.add_argument("--node-name", dest="node_name", default="pripg_replay", help="the replay's node name")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    return entry.run_node("replay", ReplayNode, build_parser(), argv, (BagError, ValueError), loop=ReplayNode.run)
