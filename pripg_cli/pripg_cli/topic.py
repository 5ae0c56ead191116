"""`ros2 topic list|info|echo|hz|pub` over rclpy's graph API, printed as ros2cli prints them."""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections import deque
from typing import Any

from .graph import CliError, GraphNode, absolute, add_discovery_arguments, run_verb
from .message_yaml import DEFAULT_TRUNCATE_LENGTH, fill_message, message_class, to_plain, to_yaml


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ros2 topic", description="Inspect the graph's topics.",
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    verbs = parser.add_subparsers(dest="verb", required=True, metavar="VERB")
    fmt = argparse.ArgumentDefaultsHelpFormatter

    p = verbs.add_parser("list", help="Output a list of available topics", formatter_class=fmt)
    p.add_argument("-t", "--show-types", action="store_true", help="additionally show the topic type")
    p.add_argument("-c", "--count-topics", action="store_true", help="only display the number of topics")
    p.add_argument("-v", "--verbose", action="store_true", help="list publishers and subscribers per topic")
    p.add_argument("--include-hidden-topics", action="store_true", help="consider hidden topics as well")
    add_discovery_arguments(p)
    p.set_defaults(func=cmd_list)

    p = verbs.add_parser("info", help="Print information about a topic", formatter_class=fmt)
    p.add_argument("topic_name", help="name of the ROS topic to get info (e.g. '/chatter')")
    p.add_argument("-v", "--verbose", action="store_true",
                   help="print the node, type, GID and QoS of every publisher and subscription")
    add_discovery_arguments(p)
    p.set_defaults(func=cmd_info)

    p = verbs.add_parser("echo", help="Output messages from a topic", formatter_class=fmt)
    p.add_argument("topic_name", help="name of the ROS topic to listen to (e.g. '/chatter')")
    p.add_argument("message_type", nargs="?", help="type of the ROS message (e.g. 'std_msgs/msg/String'); "
                   "default: the type the graph shows")
    p.add_argument("--once", action="store_true", help="print the first message received and then exit")
    p.add_argument("--timeout", type=float, default=None, help="exit after this many seconds")
    p.add_argument("--field", default=None, help="echo a selected field of a message, e.g. 'header.stamp'")
    p.add_argument("-l", "--truncate-length", dest="truncate_length", type=int, default=DEFAULT_TRUNCATE_LENGTH,
                   help="length to truncate arrays and strings to")
    p.add_argument("-f", "--full-length", action="store_true", help="output all elements of arrays and strings")
    p.add_argument("--no-arr", action="store_true", help="don't print array fields of messages")
    p.add_argument("--no-str", action="store_true", help="don't print string fields of messages")
    p.add_argument("--flow-style", action="store_true", help="print collections in flow style")
    add_discovery_arguments(p)
    p.set_defaults(func=cmd_echo)

    p = verbs.add_parser("hz", help="Print the average publishing rate to screen", formatter_class=fmt)
    p.add_argument("topic_name", help="name of the ROS topic to listen to (e.g. '/chatter')")
    p.add_argument("-w", "--window", type=int, default=10000,
                   help="window size, in number of messages, for calculating the rate")
    p.add_argument("--timeout", type=float, default=None, help="exit after this many seconds")
    add_discovery_arguments(p)
    p.set_defaults(func=cmd_hz)

    p = verbs.add_parser("pub", help="Publish a message to a topic", formatter_class=fmt)
    p.add_argument("topic_name", help="name of the ROS topic to publish to (e.g. '/chatter')")
    p.add_argument("message_type", help="type of the ROS message (e.g. 'std_msgs/msg/String')")
    p.add_argument("values", nargs="?", default="{}",
                   help="values to fill the message with in YAML format, e.g. '{data: hello}'")
    p.add_argument("-r", "--rate", type=float, default=1.0, help="publishing rate in Hz")
    p.add_argument("-p", "--print", dest="print_nth", type=int, default=1,
                   help="print every N-th published message (0: none)")
    once = p.add_mutually_exclusive_group()
    once.add_argument("-1", "--once", action="store_true", help="publish one message and exit")
    once.add_argument("-t", "--times", type=int, default=0, help="publish this many times and then exit")
    p.add_argument("-w", "--wait-matching-subscriptions", dest="wait_matching", type=int, default=None,
                   help="wait until this many subscriptions match before publishing (default: 1 with "
                   "--once/--times, else 0)")
    p.add_argument("--keep-alive", type=float, default=0.1,
                   help="seconds to keep publishing's node alive after the last message")
    p.add_argument("--qos-reliability", choices=["reliable", "best_effort"], default="reliable",
                   help="quality of service reliability of the publisher")
    p.add_argument("--qos-durability", choices=["volatile", "transient_local"], default="volatile",
                   help="quality of service durability of the publisher")
    p.add_argument("--qos-depth", type=int, default=1, help="queue size of the publisher")
    p.set_defaults(func=cmd_pub)
    return parser


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    return run_verb(args.func, args)


# --------------------------------------------------------------------------------- list
def cmd_list(args: argparse.Namespace) -> None:
    with GraphNode() as g:
        g.settle(lambda: tuple((n, tuple(t)) for n, t in g.topics(args.include_hidden_topics)), args.spin_time)
        topics = g.topics(args.include_hidden_topics)
        if args.count_topics:
            print(len(topics))
            return
        if args.verbose:
            for kind, count in (("publisher", g.node.count_publishers), ("subscriber", g.node.count_subscribers)):
                print("Published topics:" if kind == "publisher" else "Subscribed topics:")
                for name, types in topics:
                    if n := count(name):
                        print(f" * {name} [{', '.join(types)}] {n} {kind}{'s' if n > 1 else ''}")
                print()
            return
        for name, types in topics:
            print(f"{name} [{', '.join(types)}]" if args.show_types else name)


# --------------------------------------------------------------------------------- info
def cmd_info(args: argparse.Namespace) -> None:
    topic = absolute(args.topic_name)
    with GraphNode() as g:
        def view():
            return (tuple(g.topic_types(topic)), g.node.count_publishers(topic), g.node.count_subscribers(topic))

        g.settle(view, args.spin_time, ready=lambda: bool(g.topic_types(topic)))
        types = g.topic_types(topic)
        if not types:
            raise CliError(f"Unknown topic '{topic}'")
        end = "\n\n" if args.verbose else "\n"
        print(f"Type: {types[0] if len(types) == 1 else types}", end=end)
        print(f"Publisher count: {g.node.count_publishers(topic)}", end=end)
        if args.verbose:
            for info in g.node.get_publishers_info_by_topic(topic):
                print(info, end=end)
        print(f"Subscription count: {g.node.count_subscribers(topic)}", end=end)
        if args.verbose:
            for info in g.node.get_subscriptions_info_by_topic(topic):
                print(info, end=end)


# ------------------------------------------------------------------------ subscriptions
def _wait_for_type(g: GraphNode, topic: str, spin_time: float, deadline: float | None) -> str:
    """The topic's type once the graph shows it (warns once while it does not)."""
    g.settle(lambda: tuple(g.topic_types(topic)), spin_time, ready=lambda: bool(g.topic_types(topic)))
    if not g.topic_types(topic):
        print(f"WARNING: topic [{topic}] does not appear to be published yet", file=sys.stderr, flush=True)
        left = None if deadline is None else max(0.0, deadline - time.monotonic())
        if not g.spin_until(lambda: bool(g.topic_types(topic)), left):
            raise CliError(f"Could not determine the type for the passed topic '{topic}'")
    return g.topic_types(topic)[0]


def _matching_qos(g: GraphNode, topic: str) -> Any:
    """A subscription QoS every publisher matches (ros2cli's choice): reliable only if every
    publisher is reliable, transient-local only if every publisher is."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    offered = [i.qos_profile for i in g.node.get_publishers_info_by_topic(topic)]
    reliable = bool(offered) and all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
    latched = bool(offered) and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
    return QoSProfile(depth=10,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def _deadline(timeout: float | None) -> float | None:
    return None if timeout is None else time.monotonic() + timeout


# --------------------------------------------------------------------------------- echo
def cmd_echo(args: argparse.Namespace) -> None:
    topic = absolute(args.topic_name)
    field = [f for f in (args.field or "").split(".") if f]
    if args.field is not None and not field:
        raise CliError(f"Invalid field value '{args.field}'")
    truncate = None if args.full_length else args.truncate_length
    deadline = _deadline(args.timeout)
    with GraphNode() as g:
        type_name = args.message_type or _wait_for_type(g, topic, args.spin_time, deadline)
        try:
            cls = message_class(type_name)
        except ValueError as err:
            raise CliError(str(err)) from None
        received = []

        def on_message(msg: Any) -> None:
            field_type = None  # of the selected field (for --no-arr)
            for name in field:
                fields = msg.get_fields_and_field_types() if hasattr(msg, "get_fields_and_field_types") else {}
                if name not in fields:
                    raise CliError(f"Invalid field '{'.'.join(field)}': {type(msg).__name__} has no field '{name}'")
                field_type, msg = fields[name], getattr(msg, name)
            plain = to_plain(msg, field_type, truncate, args.no_arr, args.no_str)
            text = to_yaml(plain, args.flow_style) if isinstance(plain, (dict, list)) else f"{plain}\n"
            sys.stdout.write(text + "---\n")
            sys.stdout.flush()
            received.append(True)

        g.node.create_subscription(cls, topic, on_message, _matching_qos(g, topic))
        left = None if deadline is None else max(0.0, deadline - time.monotonic())
        g.spin_until(lambda: args.once and bool(received), left)


# ----------------------------------------------------------------------------------- hz
class RateWindow:
    """Arrival times of the last `window` messages and ros2cli's rate statistics over them."""

    def __init__(self, window: int) -> None:
        if window < 2:
            raise CliError(f"--window must be >= 2, got {window}")
        self.times: deque[float] = deque(maxlen=window)
        self.new = 0

    def add(self, t: float) -> None:
        self.times.append(t)
        self.new += 1

    def report(self) -> str | None:
        """'average rate: ...' lines, or None when no message came since the last report."""
        if self.new == 0 or len(self.times) < 2:
            return None
        self.new = 0
        t = list(self.times)
        deltas = [b - a for a, b in zip(t, t[1:])]
        mean = sum(deltas) / len(deltas)
        std = math.sqrt(sum((d - mean) ** 2 for d in deltas) / len(deltas))
        rate = 1.0 / mean if mean > 0 else 0.0
        return (f"average rate: {rate:.3f}\n\tmin: {min(deltas):.3f}s max: {max(deltas):.3f}s "
                f"std dev: {std:.5f}s window: {len(t)}")


def cmd_hz(args: argparse.Namespace) -> None:
    from rclpy.qos import qos_profile_sensor_data

    topic = absolute(args.topic_name)
    window = RateWindow(args.window)
    deadline = _deadline(args.timeout)
    with GraphNode() as g:
        try:
            cls = message_class(_wait_for_type(g, topic, args.spin_time, deadline))
        except ValueError as err:
            raise CliError(str(err)) from None
        # raw: no deserialization, only arrival times; best effort matches every publisher
        g.node.create_subscription(cls, topic, lambda _data: window.add(time.monotonic()),
                                   qos_profile_sensor_data, raw=True)
        next_report = time.monotonic() + 1.0
        while deadline is None or time.monotonic() < deadline:
            g.spin_once()
            if time.monotonic() >= next_report:
                next_report += 1.0
                text = window.report()
                if text is not None:
                    print(text, flush=True)


# ---------------------------------------------------------------------------------- pub
def cmd_pub(args: argparse.Namespace) -> None:
    import yaml
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    topic = absolute(args.topic_name)
    if args.rate <= 0:
        raise CliError(f"rate must be greater than zero, got {args.rate}")
    times = 1 if args.once else args.times
    if times < 0:
        raise CliError(f"--times must be >= 0, got {args.times}")
    try:
        cls = message_class(args.message_type)
        data = yaml.safe_load(args.values)
    except ValueError as err:
        raise CliError(str(err)) from None
    except yaml.YAMLError as err:
        raise CliError(f"the passed value is not valid YAML: {str(err).splitlines()[0]}") from None
    try:
        msg = fill_message(cls(), {} if data is None else data)
    except ValueError as err:
        raise CliError(f"Failed to populate field: {err}") from None
    qos = QoSProfile(depth=max(1, args.qos_depth),
                     reliability=ReliabilityPolicy.RELIABLE if args.qos_reliability == "reliable"
                     else ReliabilityPolicy.BEST_EFFORT,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL if args.qos_durability == "transient_local"
                     else DurabilityPolicy.VOLATILE)
    wait = args.wait_matching if args.wait_matching is not None else (1 if times else 0)
    with GraphNode() as g:
        pub = g.node.create_publisher(cls, topic, qos)
        if wait > 0:
            print(f"Waiting for at least {wait} matching subscription(s)...", flush=True)
            g.spin_until(lambda: pub.get_subscription_count() >= wait, None)
        print("publisher: beginning loop", flush=True)
        count, period = 0, 1.0 / args.rate
        next_time = time.monotonic()
        while True:
            count += 1
            pub.publish(msg)
            if args.print_nth and (count - 1) % args.print_nth == 0:
                print(f"publishing #{count}: {msg!r}\n", flush=True)
            if times and count >= times:
                g.spin_for(args.keep_alive)
                return
            next_time += period
            g.spin_for(max(0.0, next_time - time.monotonic()))
