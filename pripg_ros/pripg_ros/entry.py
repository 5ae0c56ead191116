"""The one entry-point pattern of every executable: a Node subclass plus `run_node`.

    def main(argv=None) -> int:
        return entry.run_node("sim", SimNode, build_parser(), argv)

run_node parses the executable's own flags (the ROS arguments split off, so `--help` needs no
ROS context), initialises rclpy without rclpy's signal handlers, builds the node, spins it (or
runs the node's own loop), and shuts down. SIGINT and SIGTERM are handled alike: the signal's
name is appended to a `stop` list that the loop polls, so a node finishes its work (closes a
bag, sends a last StopMove) before it exits. Exit codes: what the loop returns (0 for a spun
node stopped by a signal), 2 for a user error (one line `prog: error: ...` on stderr, never a
traceback).
"""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Callable, Sequence
from typing import Any

# The exceptions that are a user's mistake unless a node names its own (one line, exit code 2).
USER_ERRORS: tuple[type[BaseException], ...] = (ValueError, FileNotFoundError, RuntimeError)


def run_node(prog: str, make_node: Callable[[argparse.Namespace], Any], parser: argparse.ArgumentParser,
             argv: Sequence[str] | None = None, user_errors: tuple[type[BaseException], ...] = USER_ERRORS, *,
             loop: Callable[[Any, list[str]], int] | None = None,
             before_init: Callable[[argparse.Namespace], None] | None = None,
             uses_ros: Callable[[argparse.Namespace], bool] | None = None, interrupt: bool = False) -> int:
    """main() of an executable; returns its exit code.

    - make_node(flags) builds the node. A user error raised there or in the loop (user_errors,
      or an rclpy ParameterException: a -p value of the wrong type or out of its range) is one
      line on stderr and exit code 2.
    - loop(node, stop) runs a node that needs its own loop and returns the exit code; it polls
      `stop`, the names of the signals received. Without a loop the node is spun until a
      signal (exit 0).
    - interrupt=True: a signal also raises KeyboardInterrupt (exit 0), for a loop that blocks
      without polling `stop` (train, whose Runner takes SIGINT over while it trains).
    - before_init(flags) runs before rclpy.init: what the DDS threads must inherit (deploy's
      real-time priority), or what must precede everything (train's logging setup).
    - uses_ros(flags) False: a mode without ROS (train --in-process): no rclpy.init, and
      make_node builds a plain object for the same loop.
    - On every way out of a ROS node, node.destroy_node() (a node overrides it to release its
      own resources first: the recorder closes its bag) and rclpy's shutdown.
    """
    from rclpy.exceptions import ParameterException

    flags, ros_argv = parse_node_args(parser, argv)
    if before_init is not None:
        before_init(flags)
    ros = uses_ros is None or uses_ros(flags)
    stop = init_stoppable(ros_argv, interrupt) if ros else stop_on_signals(interrupt)
    node = None
    try:
        node = make_node(flags)
        return (loop or spin_until_stopped)(node, stop)
    except (*user_errors, ParameterException) as err:
        print(f"{prog}: error: {one_line(err)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # stop_on_signals(interrupt=True): a stop before the loop could poll it
        print(f"{prog}: {stop[0] if stop else 'SIGINT'}: stopped", file=sys.stderr)
        return 0
    finally:
        if ros:
            import rclpy

            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()


def spin_until_stopped(node: Any, stop: list[str]) -> int:
    """The loop of a node that only reacts to its subscriptions, timers and services: spin until
    SIGINT/SIGTERM, exit code 0, on the executor named by the node's `executor_kind` (its
    --executor flag, executors.py), else on a SingleThreadedExecutor."""
    from .executors import make_executor

    executor = make_executor(getattr(node, "executor_kind", "single"))
    executor.add_node(node)
    try:
        while not stop:
            executor.spin_once(timeout_sec=0.05)  # a signal is seen within 50 ms
    finally:
        executor.shutdown(timeout_sec=0.0)
    node.get_logger().info(f"{stop[0]}: stopping")
    return 0


def init_stoppable(argv: Sequence[str], interrupt: bool = False) -> list[str]:
    """rclpy.init without rclpy's signal handlers; SIGINT/SIGTERM append their name to the
    returned list instead (stop_on_signals), so a node's own loop can finish its work (close a
    bag, send a last message) before it exits."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=list(argv), signal_handler_options=SignalHandlerOptions.NO)
    return stop_on_signals(interrupt)


def stop_on_signals(interrupt: bool = False) -> list[str]:
    """SIGINT and SIGTERM append their name to the returned list. interrupt=True: they also raise
    KeyboardInterrupt, for a loop that cannot poll the list (a blocking start-up).

    A SIGINT handler that the node installs later (train's Runner: stop after this step, save
    the checkpoints) takes SIGTERM too, so both signals always do the same thing."""
    stop: list[str] = []

    def handler(signum: int, frame: Any) -> None:
        current = signal.getsignal(signal.SIGINT)
        if signum == signal.SIGTERM and callable(current) and current is not handler:
            current(signal.SIGINT, frame)
            return
        stop.append(signal.Signals(signum).name)
        if interrupt:
            raise KeyboardInterrupt

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, handler)
    return stop


def parse_node_args(parser: argparse.ArgumentParser,
                    argv: Sequence[str] | None) -> tuple[argparse.Namespace, list[str]]:
    """Split ROS arguments (--ros-args ...) from the executable's own flags and parse those.

    Returns (flags, full argv for rclpy.init). `--help` works without a ROS context.
    """
    from rclpy.utilities import remove_ros_args

    full = list(sys.argv if argv is None else argv)
    try:
        own = remove_ros_args(full)
    except RuntimeError as err:  # RCLInvalidROSArgsError: e.g. a --params-file rcl cannot read
        parser.exit(2, f"{parser.prog}: error: {' '.join(str(err).split(', at ')[0].split())}\n")
    flags = parser.parse_args(own[1:])
    return flags, full


def one_line(err: BaseException) -> str:
    """The first line of an error's message (its type's name when it has none)."""
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__
