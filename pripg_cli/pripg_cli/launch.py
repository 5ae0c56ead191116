"""`ros2 launch PKG FILE [name:=value ...]` for the pip route, where the launch packages are not
installable (they are not on PyPI): a reader of the launch-XML subset that this project's
launch files use, which starts their nodes through the learner's graph launcher.

The subset (the same files run unchanged under a real install's `ros2 launch`):
    <launch>                the root
    <arg name default? description?/>   a launch argument; `name:=value` on the command line
                            (or an include's <arg>) overrides the default; none: required
    <let name value/>       a variable
    <include file>          another launch file, with <arg name value/> children; its
                            variables stay its own
    <group>                 a scope for <let> and <push-ros-namespace namespace/>
    <node pkg exec name? namespace? args? ros_args? output? on_exit?>
                            with <param name value/>, <param from="params file"/> and
                            <remap from to/> children; output "screen" or "both" prints its
                            lines as [exec-N] line, "log" (the default) only writes its log
                            file; on_exit="shutdown" ends the launch when that node exits
    if="..." / unless="..." on any element: true/false (1/0)
    $(var NAME), $(find-pkg-share PKG), $(find-pkg-prefix PKG), $(env NAME [DEFAULT])
A node runs as `ros2 run PKG EXEC ARGS --ros-args -r __node:=NAME -r __ns:=NS -p k:=v
--params-file F -r from:=to` would (launch_ros builds the same command). Ctrl-C (or SIGTERM)
stops every child: SIGINT, then SIGKILL after 10 s. The launch ends when every node has
exited or one with on_exit="shutdown" has; its exit code is 1 when a node failed (exited
non-zero before the shutdown began), else 0. Logs: <ROS_LOG_DIR or ~/.ros/log>/launch-<time>-<pid>/.
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import signal
import subprocess
import sys
import threading
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

BOOLEANS = {"true": True, "1": True, "false": False, "0": False}
_SUBSTITUTION = re.compile(r"\$\(([^$()]*)\)")  # an innermost $(...)


class LaunchError(Exception):
    """A mistake in a launch file or its arguments: one line on stderr, exit code 1."""


@dataclass
class NodeAction:
    """One node of the launch: what `ros2 run` gets, and how its end is handled."""

    package: str
    executable: str
    argv: list[str]  # its own arguments, then --ros-args ...
    output: str = "log"
    shutdown_on_exit: bool = False
    label: str = ""  # exec-N, as launch names processes


@dataclass
class Scope:
    """The variables and the pushed namespace where an element is read."""

    variables: dict[str, str]
    namespace: str = ""

    def child(self) -> Scope:
        return Scope(dict(self.variables), self.namespace)


@dataclass
class LaunchPlan:
    """What a launch file declares (its arguments) and the nodes it starts, in order."""

    arguments: list[tuple[str, str | None, str]] = field(default_factory=list)  # (name, default, description)
    nodes: list[NodeAction] = field(default_factory=list)


# ------------------------------------------------------------------------------- substitutions
def _find_package(package: str, share: bool) -> str:
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        prefix = get_package_prefix(package)
    except (PackageNotFoundError, ValueError):
        raise LaunchError(f"package '{package}' not found") from None
    return os.path.join(prefix, "share", package) if share else prefix


def substitute(text: str, scope: Scope) -> str:
    """Every $(...) of `text` replaced, innermost first."""
    while (match := _SUBSTITUTION.search(text)) is not None:
        words = match.group(1).split()
        if not words:
            raise LaunchError(f"empty substitution in '{text}'")
        kind, rest = words[0], words[1:]
        if kind == "var" and len(rest) == 1:
            if rest[0] not in scope.variables:
                raise LaunchError(f"launch configuration '{rest[0]}' does not exist")
            value = scope.variables[rest[0]]
        elif kind in ("find-pkg-share", "find-pkg-prefix") and len(rest) == 1:
            value = _find_package(rest[0], share=kind == "find-pkg-share")
        elif kind == "env" and len(rest) in (1, 2):
            if rest[0] not in os.environ and len(rest) == 1:
                raise LaunchError(f"environment variable '{rest[0]}' does not exist")
            value = os.environ.get(rest[0], rest[-1])
        else:
            raise LaunchError(f"unknown substitution '$({match.group(1)})' (this reader knows var, "
                              "find-pkg-share, find-pkg-prefix and env)")
        text = text[:match.start()] + value + text[match.end():]
    return text


def _attr(element: ET.Element, name: str, scope: Scope, default: str | None = None, required: bool = False) -> str | None:
    value = element.get(name)
    if value is None:
        if required:
            raise LaunchError(f"<{element.tag}> needs the attribute '{name}'")
        return default
    return substitute(value, scope)


def _condition(element: ET.Element, scope: Scope) -> bool:
    """The element's if/unless attributes (true/false, 1/0)."""
    for attr, wanted in (("if", True), ("unless", False)):
        text = _attr(element, attr, scope)
        if text is None:
            continue
        value = BOOLEANS.get(text.strip().lower())
        if value is None:
            raise LaunchError(f"<{element.tag} {attr}=\"{text}\">: expected true or false")
        if value != wanted:
            return False
    return True


def _join_namespace(outer: str, inner: str) -> str:
    if inner.startswith("/"):
        return "/" + inner.strip("/")
    parts = [p for p in (outer.strip("/"), inner.strip("/")) if p]
    return "/" + "/".join(parts) if parts else ""


# ------------------------------------------------------------------------------------- reading
def read_launch_file(path: str | os.PathLike, arguments: dict[str, str]) -> LaunchPlan:
    """The plan of a launch file with the given `name:=value` arguments (LaunchError on any
    mistake, naming the file)."""
    plan = LaunchPlan()
    _read_file(Path(path), dict(arguments), Scope({}), plan, top=True, depth=0)
    counts: dict[str, int] = {}
    for node in plan.nodes:
        counts[node.executable] = counts.get(node.executable, 0) + 1
        node.label = f"{node.executable}-{counts[node.executable]}"
    return plan


def _read_file(path: Path, given: dict[str, str], scope: Scope, plan: LaunchPlan, top: bool, depth: int) -> None:
    if depth > 16:
        raise LaunchError(f"{path}: includes nested deeper than 16 (an include cycle?)")
    if not path.is_file():
        raise LaunchError(f"launch file not found: {path}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as err:
        raise LaunchError(f"{path}: not valid XML ({err})") from None
    if root.tag != "launch":
        raise LaunchError(f"{path}: the root element is <{root.tag}>, expected <launch>")
    file_scope = scope.child()
    try:
        _read_children(root, given, file_scope, plan, path, top, depth)
    except LaunchError as err:
        raise LaunchError(f"{path.name}: {err}") from None
    unknown = sorted(set(given) - {name for name, _, _ in _declared(root)})
    if unknown and not top:
        raise LaunchError(f"{path.name}: <include> gives arguments it does not declare: {', '.join(unknown)}")


def _declared(root: ET.Element) -> list[tuple[str, str | None, str]]:
    return [(a.get("name", ""), a.get("default"), a.get("description", "")) for a in root.findall("arg")]


def _read_children(parent: ET.Element, given: dict[str, str], scope: Scope, plan: LaunchPlan, path: Path,
                   top: bool, depth: int) -> None:
    for element in parent:
        if not isinstance(element.tag, str):  # comments
            continue
        if not _condition(element, scope):
            continue
        tag = element.tag
        if tag == "arg":
            name = _attr(element, "name", scope, required=True)
            default = element.get("default")
            if top:
                plan.arguments.append((name, default, element.get("description", "")))
            if name in given:
                scope.variables[name] = given[name]
            elif default is not None:
                scope.variables[name] = substitute(default, scope)
            else:
                raise LaunchError(f"required launch argument '{name}' was not given (give {name}:=VALUE)")
        elif tag == "let":
            scope.variables[_attr(element, "name", scope, required=True)] = _attr(element, "value", scope,
                                                                                   required=True)
        elif tag == "push-ros-namespace":
            scope.namespace = _join_namespace(scope.namespace, _attr(element, "namespace", scope, required=True))
        elif tag == "group":
            _read_children(element, given, scope.child(), plan, path, top, depth)
        elif tag == "include":
            file = _attr(element, "file", scope, required=True)
            args = {}
            for child in element:
                if child.tag != "arg":
                    raise LaunchError(f"<include> takes <arg> children only, not <{child.tag}>")
                args[_attr(child, "name", scope, required=True)] = _attr(child, "value", scope, required=True)
            target = Path(file) if os.path.isabs(file) else path.parent / file
            _read_file(target, args, Scope({}, scope.namespace), plan, top=False, depth=depth + 1)
        elif tag == "node":
            plan.nodes.append(_node(element, scope))
        else:
            raise LaunchError(f"<{tag}> is not in the launch-XML subset this reader knows (arg, let, "
                              "include, group, push-ros-namespace, node)")


def _node(element: ET.Element, scope: Scope) -> NodeAction:
    package = _attr(element, "pkg", scope, required=True)
    executable = _attr(element, "exec", scope, required=True)
    own = shlex.split(_attr(element, "args", scope, default=""))
    ros = shlex.split(_attr(element, "ros_args", scope, default=""))
    name = _attr(element, "name", scope)
    if name:
        ros += ["-r", f"__node:={name}"]
    namespace = _join_namespace(scope.namespace, _attr(element, "namespace", scope, default=""))
    if namespace:
        ros += ["-r", f"__ns:={namespace}"]
    for child in element:
        if not isinstance(child.tag, str) or not _condition(child, scope):
            continue
        if child.tag == "param":
            source = _attr(child, "from", scope)
            if source is not None:
                ros += ["--params-file", source]
            else:
                ros += ["-p", f"{_attr(child, 'name', scope, required=True)}:={_attr(child, 'value', scope, required=True)}"]
        elif child.tag == "remap":
            ros += ["-r", f"{_attr(child, 'from', scope, required=True)}:={_attr(child, 'to', scope, required=True)}"]
        else:
            raise LaunchError(f"<node> takes <param> and <remap> children, not <{child.tag}>")
    output = _attr(element, "output", scope, default="log")
    if output not in ("log", "screen", "both"):
        raise LaunchError(f"<node output=\"{output}\">: expected log, screen or both")
    on_exit = _attr(element, "on_exit", scope)
    if on_exit not in (None, "shutdown"):
        raise LaunchError(f"<node on_exit=\"{on_exit}\">: this reader knows only on_exit=\"shutdown\"")
    argv = [*own, "--ros-args", *ros] if ros else own
    return NodeAction(package, executable, argv, output, on_exit == "shutdown")


def find_launch_file(package: str, name: str) -> Path:
    """FILE in the package's share folder (share/PKG/launch/FILE, or anywhere below share/PKG)."""
    share = Path(_find_package(package, share=True))
    direct = share / "launch" / name
    if direct.is_file():
        return direct
    found = sorted(p for p in share.rglob(name) if p.is_file()) if share.is_dir() else []
    if not found:
        available = sorted(p.name for p in (share / "launch").glob("*.launch.*")) if (share / "launch").is_dir() else []
        raise LaunchError(f"file '{name}' was not found in the share directory of package '{package}' "
                          f"[{share}] (launch files there: {', '.join(available) or 'none'})")
    return found[0]


# ------------------------------------------------------------------------------------- running
def _log_dir() -> Path:
    base = os.environ.get("ROS_LOG_DIR") or os.path.join(os.environ.get("ROS_HOME", os.path.expanduser("~/.ros")),
                                                         "log")
    return Path(base) / time.strftime(f"launch-%Y-%m-%d-%H-%M-%S-{os.getpid()}")


def _say(level: str, who: str, text: str) -> None:
    with _PRINT_LOCK:
        print(f"[{level}] [{who}]: {text}", flush=True)


_PRINT_LOCK = threading.Lock()


def _echo(label: str):
    def echo(line: str) -> None:
        with _PRINT_LOCK:
            print(f"[{label}] {line}", flush=True)
    return echo


def run_plan(plan: LaunchPlan) -> int:
    """Start the plan's nodes, wait for their end (or Ctrl-C / SIGTERM), stop every child."""
    from pripg_cli.main import executable_argv
    from pripg_learner_node.ros.graph_launcher import GraphLauncher

    commands = []
    for node in plan.nodes:  # every executable found before anything starts
        try:
            commands.append(executable_argv(node.package, node.executable, node.argv))
        except LookupError as err:
            raise LaunchError(f"{node.label}: {err}") from None
    log_dir = _log_dir()
    launcher = GraphLauncher(log_dir)
    stop = threading.Event()
    reason: list[str] = []

    def on_signal(signum: int, _frame: object) -> None:
        if not stop.is_set():
            reason.append("user interrupted with ctrl-c (SIGINT)" if signum == signal.SIGINT
                          else "caught SIGTERM")
        stop.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    _say("INFO", "launch", f"All log files can be found below {log_dir}")
    failed = False
    running: dict[str, tuple[NodeAction, subprocess.Popen]] = {}
    try:
        for node, argv in zip(plan.nodes, commands):
            proc = launcher.start_argv(node.label, argv,
                                       echo=_echo(node.label) if node.output in ("screen", "both") else None)
            running[node.label] = (node, proc)
            _say("INFO", node.label, f"process started with pid [{proc.pid}]")
        while running and not stop.is_set():
            stop.wait(0.1)
            for label, (node, proc) in list(running.items()):
                if proc.poll() is None:
                    continue
                del running[label]
                if proc.returncode == 0:
                    _say("INFO", label, f"process has finished cleanly [pid {proc.pid}]")
                else:
                    failed = True
                    _say("ERROR", label, f"process has died [pid {proc.pid}, exit code {proc.returncode}, "
                         f"cmd '{' '.join(proc.args)}'].")
                if node.shutdown_on_exit and not stop.is_set():
                    reason.append(f"{label} exited (on_exit=\"shutdown\")")
                    stop.set()
        if reason:
            _say("WARNING" if reason[0].startswith(("user", "caught")) else "INFO", "launch", reason[0])
        for label, (_node, proc) in running.items():
            if proc.poll() is None:
                _say("INFO", label, "sending signal 'SIGINT' to process")
    finally:
        launcher.stop(timeout=10.0)
        for s, handler in old.items():
            signal.signal(s, handler)
    for label, (_node, proc) in running.items():  # those the shutdown stopped
        _say("INFO", label, f"process has finished [pid {proc.pid}, exit code {proc.returncode}]")
    return 1 if failed else 0


# ---------------------------------------------------------------------------------------- main
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ros2 launch", description="Run a launch file (the launch-XML subset of pripg_cli/launch.py).")
    parser.add_argument("package_name", help="name of the package, or the path of a launch file")
    parser.add_argument("launch_file_name", nargs="?", help="name of the launch file in the package")
    parser.add_argument("launch_arguments", nargs="*", metavar="name:=value", help="launch arguments")
    parser.add_argument("-s", "--show-args", "--show-arguments", dest="show_args", action="store_true",
                        help="show the arguments of the launch file and exit")
    parser.add_argument("-p", "--print", "--print-description", dest="print_plan", action="store_true",
                        help="print the commands the launch file would run and exit")
    return parser


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    words = [w for w in [args.launch_file_name, *args.launch_arguments] if w is not None]
    try:
        if os.path.isfile(args.package_name) or args.launch_file_name is None or ":=" in (args.launch_file_name or ""):
            path, rest = Path(args.package_name), words
        else:
            path, rest = find_launch_file(args.package_name, args.launch_file_name), words[1:]
        given = {}
        for word in rest:
            name, sep, value = word.partition(":=")
            if not sep or not name:
                raise LaunchError(f"malformed launch argument '{word}', expected format '<name>:=<value>'")
            given[name] = value
        if args.show_args:
            root = ET.parse(path).getroot() if path.is_file() else None
            if root is None:
                raise LaunchError(f"launch file not found: {path}")
            print("Arguments (pass arguments as '<name>:=<value>'):")
            for name, default, description in _declared(root):
                print(f"\n    '{name}':\n        {description or 'no description given'}")
                print(f"        (default: '{default}')" if default is not None else "")
            return 0
        plan = read_launch_file(path, given)
        if args.print_plan:
            for node in plan.nodes:
                print(f"{node.label}: ros2 run {node.package} {node.executable} {shlex.join(node.argv)}".rstrip())
            return 0
        return run_plan(plan)
    except LaunchError as err:
        print(f"launch: error: {err}", file=sys.stderr)
        return 1
