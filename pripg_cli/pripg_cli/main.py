"""`ros2` for the pip route, where ros2cli is not installable (it is not on PyPI).

`ros2 run PKG EXE [ARGS...]` with ros2run's lookup (the ament index: the package's prefix, then
an executable file named EXE in <prefix>/lib/PKG), `ros2 pkg prefix|executables|list`, and the
commands of this package: `topic`, `node`, `param`, `service`, `interface` (rclpy's graph,
parameter and service APIs), `bag` (rosbag2 MCAP through pripg_bag) and `launch` (launch.py).
When a real ros2cli is importable (a real ROS 2 install sourced), it hands over to it.
scripts/setup.sh installs scripts/ros2 as .venv/bin/ros2.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable
from typing import NoReturn

GRAPH_COMMANDS = {
    "topic": "list|info|echo|hz|pub: the graph's topics",
    "node": "list|info: the graph's nodes",
    "param": "list|get|set|describe|dump: a node's parameters",
    "service": "list|type|call: the graph's services",
    "interface": "show: the definition of a message or service type",
    "bag": "info|record|play: rosbag2 MCAP bags (pripg_bag)",
    "launch": "run a launch file (the launch-XML subset of pripg_cli/launch.py)",
}


def command_main(command: str) -> Callable[[list[str]], int]:
    """The main(argv) of a command of GRAPH_COMMANDS."""
    if command == "topic":
        from pripg_cli.topic import main
    elif command == "node":
        from pripg_cli.node import main
    elif command == "param":
        from pripg_cli.param import main
    elif command == "service":
        from pripg_cli.service import main
    elif command == "interface":
        from pripg_cli.interface import main
    elif command == "bag":
        from pripg_cli.bag import main
    elif command == "launch":
        from pripg_cli.launch import main
    else:
        raise ValueError(f"unknown command {command!r}, expected one of {sorted(GRAPH_COMMANDS)}")
    return main


def _real_ros2cli():
    try:
        from ros2cli.cli import main  # type: ignore[import-not-found]
    except ImportError:
        return None
    return main


def _ensure_prefix_path() -> None:
    """The venv is a ROS prefix (share/ament_index): make sure the index lookup sees it."""
    paths = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if sys.prefix not in paths:
        paths.append(sys.prefix)
    os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join(paths)


def _fail(message: str) -> NoReturn:
    print(message, file=sys.stderr)
    raise SystemExit(1)


def _package_prefix(pkg: str) -> str:
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        return get_package_prefix(pkg)
    except (PackageNotFoundError, ValueError):
        _fail(f"Package '{pkg}' not found")


def _executables(prefix: str, pkg: str) -> list[str]:
    libdir = os.path.join(prefix, "lib", pkg)
    if not os.path.isdir(libdir):
        return []
    return sorted(
        name
        for name in os.listdir(libdir)
        if os.path.isfile(os.path.join(libdir, name)) and os.access(os.path.join(libdir, name), os.X_OK)
    )


def _is_python_script(path: str) -> bool:
    with open(path, "rb") as f:
        first = f.readline(256)
    return first.startswith(b"#!") and b"python" in first


def executable_argv(package: str, executable: str, argv: list[str]) -> list[str]:
    """The command line that runs EXE of PKG with `argv` (ros2run's lookup); a Python
    executable runs with this venv's interpreter, whatever PATH says. LookupError (one line)
    when the package or the executable is not there."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        prefix = get_package_prefix(package)
    except (PackageNotFoundError, ValueError):
        raise LookupError(f"Package '{package}' not found") from None
    exes = _executables(prefix, package)
    if executable not in exes:
        raise LookupError(f"No executable found (package '{package}' has: {', '.join(exes) or 'none'})")
    path = os.path.join(prefix, "lib", package, executable)
    return [sys.executable, path, *argv] if _is_python_script(path) else [path, *argv]


def cmd_run(args: argparse.Namespace) -> None:
    try:
        argv = executable_argv(args.package, args.executable, args.argv)
    except LookupError as err:
        _fail(str(err))
    if args.prefix:
        argv = [*args.prefix.split(), *(argv[1:] if argv[0] == sys.executable else argv)]
        os.execvp(argv[0], argv)
    os.execv(argv[0], argv)


def cmd_pkg(args: argparse.Namespace) -> None:
    if args.verb == "prefix":
        print(_package_prefix(args.package))
    elif args.verb == "executables":
        from ament_index_python.packages import get_packages_with_prefixes

        pkgs = [args.package] if args.package else sorted(get_packages_with_prefixes())
        for pkg in pkgs:
            for exe in _executables(_package_prefix(pkg), pkg):
                print(f"{pkg} {exe}")
    else:
        from ament_index_python.packages import get_packages_with_prefixes

        print("\n".join(sorted(get_packages_with_prefixes())))


def main(argv: list[str] | None = None) -> None:
    real = _real_ros2cli()
    if real is not None:
        raise SystemExit(real())
    _ensure_prefix_path()
    argv = sys.argv[1:] if argv is None else argv
    # The graph commands import rclpy (~0.3 s): only when asked for, so `ros2 run` stays quick.
    if argv[:1] and argv[0] in GRAPH_COMMANDS:
        raise SystemExit(command_main(argv[0])(argv[1:]))
    parser = argparse.ArgumentParser(
        prog="ros2",
        description="ros2 for the pip route (ros2cli is not on PyPI): run, pkg, topic, node, param, service, "
        "interface, bag, launch.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for command, text in GRAPH_COMMANDS.items():  # listed for --help; dispatched above
        sub.add_parser(command, help=text, add_help=False)
    run = sub.add_parser("run", help="run an executable of a package")
    run.add_argument("--prefix", help="prefix command, e.g. 'gdb -ex run --args'")
    run.add_argument("package")
    run.add_argument("executable")
    run.add_argument("argv", nargs="*", help="arguments passed to the executable")
    run.set_defaults(func=cmd_run)
    pkg = sub.add_parser("pkg", help="package queries")
    pkg.add_argument("verb", choices=["prefix", "executables", "list"])
    pkg.add_argument("package", nargs="?")
    pkg.set_defaults(func=cmd_pkg)
    if argv[:1] == ["run"]:
        # Everything after PKG EXE belongs to the executable (--help included), as in ros2run.
        rest = argv[1:]
        head = []
        while rest and rest[0].startswith("-") and len(head) < 2:
            head += rest[:2] if rest[0] == "--prefix" else rest[:1]
            rest = rest[2:] if rest[0] == "--prefix" else rest[1:]
        args = parser.parse_args(["run", *head, *rest[:2]])
        args.argv = rest[2:]
    else:
        args = parser.parse_args(argv)
    if args.command == "pkg" and args.verb == "prefix" and not args.package:
        parser.error("ros2 pkg prefix needs a package name")
    args.func(args)

