"""`ros2 run pripg_bag record DIR [--topics T ...]`: record live topics into a rosbag2 MCAP bag.

Subscribes raw (serialized CDR, no deserialization) to the given topics, or to every topic
but /rosout and /parameter_events when none are given, as their publishers appear: the type
comes from the graph, the subscription QoS is adapted to the publishers (reliable only when
every publisher is reliable, transient-local only when every publisher is, so that latched
topics such as the arena geometry are recorded too), and the publishers' offered QoS profiles
are written into the bag. Messages are written as they arrive, stamped with their receive
time. SIGINT or SIGTERM closes the bag completely (summary, footer, metadata.yaml; exit 0), and so
does the death of its parent with --stop-with-parent;
every --flush-period seconds the open chunk is written out, so even a SIGKILL leaves a bag
that bag_io.BagReader reads up to its last flush. The writing is bag_io.BagWriter.
"""

from __future__ import annotations

import argparse
import importlib
import os
from collections.abc import Sequence
from functools import partial
from typing import Any

from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy

from pripg_ros import entry, parameters

from .bag_io import DEFAULT_CHUNK_BYTES, BagError, BagWriter, qos_dict

EXCLUDED = ("/rosout", "/parameter_events")
# The flags that are also ROS parameters (read-only; the node name is the flag's alone).
PARAMETERS = ["dir", "topics", "flush_period", "chunk_bytes", "meta", "stop_with_parent"]
RANGES = {"flush_period": (0.0, None), "chunk_bytes": (1, None)}


# ------------------------------------------------------------------ types and QoS (rclpy)
def message_class(msgtype: str) -> Any:
    """The rclpy message class of pkg/msg/Type (also pkg/srv/Name_Request|_Response)."""
    parts = msgtype.split("/")
    if len(parts) != 3:
        raise BagError(f"type name {msgtype!r} is not of the form pkg/msg/Type")
    pkg, kind, name = parts
    try:
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ImportError, AttributeError):
        raise BagError(f"message type {msgtype} is not installed (no {pkg}.{kind}.{name})") from None


def qos_to_dict(qos: QoSProfile) -> dict[str, Any]:
    """An rclpy QoSProfile as a rosbag2 (v9) offered-QoS dict."""
    profile = qos_dict(reliability=qos.reliability.name.lower(), durability=qos.durability.name.lower(),
                       depth=qos.depth, history=qos.history.name.lower(), liveliness=qos.liveliness.name.lower())
    for key in ("deadline", "lifespan", "liveliness_lease_duration"):
        ns = getattr(qos, key).nanoseconds
        if 0 < ns < 2**63 - 1:
            profile[key] = {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}
    profile["avoid_ros_namespace_conventions"] = bool(qos.avoid_ros_namespace_conventions)
    return profile


def qos_from_dicts(profiles: Sequence[dict[str, Any]], default_depth: int = 10) -> QoSProfile:
    """The QoS to publish a recorded topic with: the first offered profile's reliability,
    durability, history and depth (reliable, volatile, keep-last 10 when none is known)."""
    if not profiles:
        return QoSProfile(depth=default_depth, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
    p = profiles[0]

    def pick(enum: Any, key: str, default: Any) -> Any:
        try:
            value = enum[str(p.get(key, "")).upper()]
        except KeyError:
            return default
        return default if value.name in ("SYSTEM_DEFAULT", "UNKNOWN", "BEST_AVAILABLE") else value

    history = pick(HistoryPolicy, "history", HistoryPolicy.KEEP_LAST)
    depth = int(p.get("depth", 0)) or default_depth
    return QoSProfile(history=history, depth=depth,
                      reliability=pick(ReliabilityPolicy, "reliability", ReliabilityPolicy.RELIABLE),
                      durability=pick(DurabilityPolicy, "durability", DurabilityPolicy.VOLATILE),
                      liveliness=pick(LivelinessPolicy, "liveliness", LivelinessPolicy.AUTOMATIC))


def subscription_qos(offered: Sequence[QoSProfile], depth: int = 100) -> QoSProfile:
    """A subscription QoS compatible with every offered profile (rosbag2's adaptation)."""
    reliable = bool(offered) and all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
    latched = bool(offered) and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


# ---------------------------------------------------------------------------------- node
class RecordNode(Node):
    def __init__(self, flags: argparse.Namespace) -> None:
        super().__init__(flags.node_name)
        parameters.declare_flags(self, flags, build_parser(), PARAMETERS, ranges=RANGES)
        custom = {}
        for item in flags.meta:
            key, sep, value = item.partition("=")
            if not sep or not key:
                raise ValueError(f"--meta needs KEY=VALUE, got {item!r}")
            custom[key] = value
        self.writer = BagWriter(flags.dir, chunk_bytes=flags.chunk_bytes, custom_data=custom)
        self.stop_with_parent = flags.stop_with_parent
        self.wanted = {self.resolve_topic_name(t) for t in flags.topics} if flags.topics else None
        self.subscriptions_by_topic: dict[str, Any] = {}
        self.skipped: set[str] = set()
        self.create_timer(0.1, self.discover)
        if flags.flush_period > 0:
            self.create_timer(flags.flush_period, self.writer.flush)
        self.discover()
        self.get_logger().info(
            f"recording {'all topics' if self.wanted is None else sorted(self.wanted)} into {flags.dir}")

    def discover(self) -> None:
        for name, types in self.get_topic_names_and_types():
            if name in self.subscriptions_by_topic or name in self.skipped:
                continue
            if (self.wanted is not None and name not in self.wanted) or (self.wanted is None and name in EXCLUDED):
                continue
            infos = [i for i in self.get_publishers_info_by_topic(name) if i.node_name != self.get_name()]
            if not infos or not types:
                continue  # no publisher yet: its QoS is unknown
            msgtype = types[0]
            try:
                cls = message_class(msgtype)
                offered = [i.qos_profile for i in infos]
                self.writer.add_topic(name, msgtype, [qos_to_dict(q) for q in offered])
            except BagError as err:
                self.get_logger().warning(f"not recording {name}: {err}")
                self.skipped.add(name)
                continue
            qos = subscription_qos(offered)
            self.subscriptions_by_topic[name] = self.create_subscription(
                cls, name, partial(self.on_message, name), qos, raw=True)
            self.get_logger().info(f"subscribed to {name} ({msgtype}, {qos.reliability.name.lower()}, "
                                   f"{qos.durability.name.lower()})")

    def on_message(self, topic: str, data: bytes) -> None:
        self.writer.write(topic, self.get_clock().now().nanoseconds, data)

    def run(self, stop: list[str]) -> int:
        """Record until SIGINT/SIGTERM (or, with --stop-with-parent, the parent's death); 0."""
        executor = SingleThreadedExecutor()
        executor.add_node(self)
        parent = os.getppid()
        while not stop:
            executor.spin_once(timeout_sec=0.05)
            if self.stop_with_parent and os.getppid() != parent:
                stop.append("parent process exited")
        self.get_logger().info(f"{stop[0]}: closing the bag")
        return 0

    def destroy_node(self) -> None:
        """Close the bag completely (summary, footer, metadata.yaml), then the node."""
        self.writer.close()
        counts = ", ".join(f"{t}: {n}" for t, n in self.writer.counts.items()) or "nothing"
        self.get_logger().info(f"bag {self.writer.path} closed ({counts})")
        super().destroy_node()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ros2 run pripg_bag record",
        description="Record topics into a rosbag2 bag (MCAP storage, CDR). SIGINT/SIGTERM closes it.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("dir", help="bag directory to create (must not exist)")
    parser.add_argument("--topics", nargs="+", default=[], metavar="TOPIC",
                        help="topics to record (relative names resolve in the node's namespace); default all")
    parser.add_argument("--flush-period", dest="flush_period", type=float, default=1.0,
                        help="seconds between chunk flushes, what a SIGKILL can lose (0: only by size)")
    parser.add_argument("--chunk-bytes", dest="chunk_bytes", type=int, default=DEFAULT_CHUNK_BYTES,
                        help="MCAP chunk size: a chunk is written out when it is this large")
    parser.add_argument("--meta", action="append", default=[], metavar="KEY=VALUE",
                        help="custom_data entry of metadata.yaml (repeatable)")
    parser.add_argument("--node-name", dest="node_name", default="pripg_recorder", help="the recorder's node name")
    parser.add_argument("--stop-with-parent", dest="stop_with_parent", action="store_true",
                        help="close the bag and exit when the parent process dies (a recorder started "
                        "by another node)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    return entry.run_node("record", RecordNode, build_parser(), argv, (BagError, ValueError), loop=RecordNode.run)
