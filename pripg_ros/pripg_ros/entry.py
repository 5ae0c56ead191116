"""The entry-point helpers every node executable shares: ROS/CLI argument split, rclpy init
with or without its signal handlers, the spin-until-shutdown main, flags as ROS parameters."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any


def run_node(prog: str, make_node: Any, parser: argparse.ArgumentParser, argv: Sequence[str] | None,
             user_errors: tuple = (ValueError, FileNotFoundError, RuntimeError)) -> int:
    """main() of a graph node: parse flags, init, build the node, spin until Ctrl-C/shutdown.

    A user mistake raised while building the node (user_errors) is one line on stderr and
    exit code 2, never a traceback. `make_node(flags)` returns the node; its close() (or
    destroy_node()) runs on the way out.
    """
    import sys

    import rclpy
    from rclpy.executors import ExternalShutdownException

    flags, ros_argv = parse_node_args(parser, argv)
    rclpy.init(args=ros_argv)
    node = None
    try:
        node = make_node(flags)
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except user_errors as err:
        print(f"{prog}: error: {err}", file=sys.stderr)
        return 2
    finally:
        if node is not None:
            getattr(node, "close", node.destroy_node)()
        rclpy.try_shutdown()
    return 0


def init_stoppable(argv: Sequence[str]) -> list[str]:
    """rclpy.init without rclpy's signal handlers; SIGINT/SIGTERM append their name to the
    returned list instead, so a node's own loop can finish its work (close a bag, send a last
    message) before it exits."""
    import signal

    import rclpy
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=list(argv), signal_handler_options=SignalHandlerOptions.NO)
    stop: list[str] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda s, _f: stop.append(signal.Signals(s).name))
    return stop


def parse_node_args(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> tuple[argparse.Namespace, list[str]]:
    """Split ROS arguments (--ros-args ...) from the executable's own flags and parse those.

    Returns (flags, full argv for rclpy.init). `--help` works without a ROS context.
    """
    import sys

    from rclpy.utilities import remove_ros_args

    full = list(sys.argv if argv is None else argv)
    flags = parser.parse_args(remove_ros_args(full)[1:])
    return flags, full


def declare_flags_as_parameters(node: Any, flags: argparse.Namespace, names: Sequence[str]) -> None:
    """Expose CLI flags as ROS parameters; a `--ros-args -p name:=value` overrides the flag.

    The parameter names are the flags' names (num_envs for --num-envs). The resolved values
    are written back into `flags`.
    """
    for name in names:
        value = getattr(flags, name)
        param = node.declare_parameter(name, value)
        setattr(flags, name, param.value)
