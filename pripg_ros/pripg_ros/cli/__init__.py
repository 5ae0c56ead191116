"""What a ROS user types first, for the pip route where ros2cli is not installable (it is not on
PyPI): `ros2 topic list|info|echo|hz`, `ros2 node list|info`, `ros2 param list|get|set|describe|dump`,
`ros2 lifecycle nodes|get|set|list`,
over rclpy's graph and parameter APIs, with ros2cli's output shape where it is simple to match.
scripts/ros2 (installed as .venv/bin/ros2) dispatches these commands here; `ros2 bag` is
pripg_bag.cli. Each command is one short-lived hidden node (/_ros2cli_<pid>) that discovers
the graph itself, since there is no ros2 daemon: see graph.py.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

COMMANDS = ("topic", "node", "param", "lifecycle")


def command_main(command: str) -> Callable[[list[str]], int]:
    """The main(argv) of a command (one of COMMANDS)."""
    if command == "topic":
        from .topic import main
    elif command == "node":
        from .node import main
    elif command == "param":
        from .param import main
    elif command == "lifecycle":
        from .lifecycle import main
    else:
        raise ValueError(f"unknown command {command!r}, expected one of {COMMANDS}")
    return main


def main(argv: Sequence[str]) -> int:
    """`ros2 COMMAND VERB ...` for COMMAND in COMMANDS; argv starts with COMMAND."""
    argv = list(argv)
    return command_main(argv[0])(argv[1:])
