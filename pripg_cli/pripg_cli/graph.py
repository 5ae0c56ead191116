"""The graph view every `ros2 topic|node|param` verb shares: one hidden rclpy node, spun with a
SingleThreadedExecutor, that waits for DDS discovery before it answers.

ros2cli asks a daemon that has watched the graph for a long time; here (no daemon on the pip
route) each command discovers the graph itself. Discovery takes 0.1-0.3 s on one machine and
arrives piece by piece, so `settle` waits for a first node, spins for at least --spin-time and
then until what the verb looks at has stopped changing for a moment; verbs about one node or
topic wait for that one.
"""

from __future__ import annotations

import argparse
import os
import signal
import time
from collections.abc import Callable, Hashable
from typing import Any

# A new participant (each command is one) finds a running node within 0.1 s here about half the
# time, otherwise only at that node's next periodic announcement (Fast DDS: every 3 s), 1.3-3 s
# later (measured with a sim node and a fresh CLI node, 12 tries): list verbs wait that long for
# a first node, verbs about one node or topic wait for that one (--timeout, 5 s).
FIRST_DISCOVERY_S = 4.0


class CliError(Exception):
    """A user-facing failure: printed as one line on stderr, exit code 1 (ros2cli's shape)."""


def add_discovery_arguments(parser: argparse.ArgumentParser) -> None:
    """--spin-time as in ros2cli (no daemon), and --no-daemon accepted for habit's sake."""
    parser.add_argument("--spin-time", dest="spin_time", type=float, default=0.5,
                        help="seconds to wait for discovery at least (there is no daemon)")
    parser.add_argument("--no-daemon", action="store_true", help="accepted; there is never a daemon here")


def is_hidden(name: str) -> bool:
    """ROS hides names with a token that starts with '_' (e.g. /_ros2cli_123, /x/_action/...)."""
    return any(token.startswith("_") for token in name.split("/"))


def absolute(name: str) -> str:
    return name if name.startswith("/") else "/" + name


def split_node_name(full_name: str) -> tuple[str, str]:
    """'/ns/name' -> ('name', '/ns'); '/name' -> ('name', '/')."""
    full_name = absolute(full_name)
    namespace, _, name = full_name.rpartition("/")
    return name, namespace or "/"


def full_node_name(name: str, namespace: str) -> str:
    return namespace.rstrip("/") + "/" + name


class GraphNode:
    """A hidden node (/_ros2cli_<pid>) on its own executor; a context manager."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        # No rclpy signal handlers. Ctrl-C (SIGINT) only sets a flag, and spin_once raises
        # KeyboardInterrupt, which the verbs end on, between two spins: Python's own handler
        # would raise it wherever the main thread is, also inside the executor's bookkeeping
        # of a callback, after which its shutdown can wait forever for that callback.
        rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
        self.interrupted = False
        signal.signal(signal.SIGINT, self._on_sigint)
        self.node = rclpy.create_node(f"_ros2cli_{os.getpid()}", start_parameter_services=False)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)

    def _on_sigint(self, _signum: int, _frame: object) -> None:
        self.interrupted = True

    def __enter__(self) -> GraphNode:
        return self

    def __exit__(self, *exc: object) -> None:
        import rclpy

        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown()

    # --------------------------------------------------------------------------- spinning
    def spin_once(self, timeout: float = 0.05) -> None:
        """One executor spin of at most `timeout` s; KeyboardInterrupt once Ctrl-C came."""
        if self.interrupted:
            raise KeyboardInterrupt
        self.executor.spin_once(timeout_sec=timeout)
        if self.interrupted:
            raise KeyboardInterrupt

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            self.spin_once(min(0.05, left))

    def spin_until(self, done: Callable[[], bool], timeout: float | None) -> bool:
        """Spin until done() (True) or `timeout` seconds (False; None: no limit)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while not done():
            if deadline is not None and time.monotonic() > deadline:
                return False
            self.spin_once()
        return True

    def settle(self, view: Callable[[], Hashable], spin_time: float, ready: Callable[[], bool] | None = None,
               first: float = FIRST_DISCOVERY_S, quiet: float = 0.3, limit: float = 8.0) -> None:
        """Wait for discovery: until ready() (default: some other node is known) or `first` s,
        then at least spin_time s in all and until view() has not changed for `quiet` s (at
        most `limit` s in all)."""
        start = time.monotonic()
        self.spin_until(ready or (lambda: bool(self.node_names(include_hidden=True))), first)
        last, changed = view(), time.monotonic()
        while True:
            now = time.monotonic()
            if now - start >= limit or (now - start >= spin_time and now - changed >= quiet):
                return
            self.spin_once()
            current = view()
            if current != last:
                last, changed = current, time.monotonic()

    # ------------------------------------------------------------------------------ graph
    def topics(self, include_hidden: bool = False) -> list[tuple[str, list[str]]]:
        return sorted((name, list(types)) for name, types in self.node.get_topic_names_and_types()
                      if include_hidden or not is_hidden(name))

    def node_names(self, include_hidden: bool = False) -> list[str]:
        """Full names of the nodes in the graph (this one excluded), sorted, duplicates kept."""
        own = self.node.get_fully_qualified_name()
        names = [full_node_name(n, ns) for n, ns in self.node.get_node_names_and_namespaces()]
        return sorted(n for n in names if n != own and (include_hidden or not is_hidden(n)))

    def wait_for_node(self, full_name: str, spin_time: float, timeout: float) -> bool:
        """True once the node is in the graph (waiting up to max(spin_time, timeout) s)."""
        return self.spin_until(lambda: full_name in self.node_names(include_hidden=True),
                               max(spin_time, timeout))

    def topic_types(self, topic: str) -> list[str]:
        return dict(self.node.get_topic_names_and_types()).get(topic, [])


def run_verb(func: Callable[[argparse.Namespace], Any], args: argparse.Namespace) -> int:
    """Run a verb: its CliError is one line on stderr and exit 1, Ctrl-C ends it with 0."""
    import sys

    try:
        func(args)
    except CliError as err:
        print(err, file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 0
    return 0
