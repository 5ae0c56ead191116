"""`ros2 param list|get|set|describe|dump` over the nodes' rcl_interfaces parameter services
(rclpy's AsyncParameterClient), printed as ros2cli prints them; dump writes nav2's
`/node: ros__parameters: ...` YAML, which `--ros-args --params-file` reads back."""

from __future__ import annotations

import argparse
import re
from typing import Any

import yaml

from .graph import CliError, GraphNode, absolute, add_discovery_arguments, run_verb

TYPE_NAMES = {0: "not set", 1: "boolean", 2: "integer", 3: "double", 4: "string", 5: "byte array",
              6: "boolean array", 7: "integer array", 8: "double array", 9: "string array"}
# ros2cli's labels of `param get`, by ParameterType
VALUE_LABELS = {1: "Boolean value is:", 2: "Integer value is:", 3: "Double value is:", 4: "String value is:",
                5: "Byte values are:", 6: "Boolean values are:", 7: "Integer values are:",
                8: "Double values are:", 9: "String values are:"}


def build_parser() -> argparse.ArgumentParser:
    fmt = argparse.ArgumentDefaultsHelpFormatter
    parser = argparse.ArgumentParser(prog="ros2 param", description="Read the parameters of the graph's nodes.",
                                     formatter_class=fmt)
    verbs = parser.add_subparsers(dest="verb", required=True, metavar="VERB")

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--include-hidden-nodes", action="store_true", help="consider hidden nodes as well")
        p.add_argument("--timeout", type=float, default=5.0,
                       help="seconds to wait for the node and its parameter services")
        add_discovery_arguments(p)

    p = verbs.add_parser("list", help="Output a list of available parameters", formatter_class=fmt)
    p.add_argument("node_name", nargs="?", help="name of the ROS node (default: every node)")
    p.add_argument("--param-prefixes", nargs="+", default=[], help="only list parameters with these prefixes")
    p.add_argument("--param-type", action="store_true", help="print the parameter types")
    p.add_argument("--filter", default=None, help="only parameters whose name matches this regular expression")
    common(p)
    p.set_defaults(func=cmd_list)

    p = verbs.add_parser("get", help="Get parameter", formatter_class=fmt)
    p.add_argument("node_name", help="name of the ROS node")
    p.add_argument("parameter_name", help="name of the parameter")
    p.add_argument("--hide-type", action="store_true", help="hide the type information")
    common(p)
    p.set_defaults(func=cmd_get)

    p = verbs.add_parser("set", help="Set parameter", formatter_class=fmt)
    p.add_argument("node_name", help="name of the ROS node")
    p.add_argument("parameter_name", help="name of the parameter")
    p.add_argument("value", help="value of the parameter, as YAML (5, 0.5, true, text, [1.0, 2.0])")
    common(p)
    p.set_defaults(func=cmd_set)

    p = verbs.add_parser("describe", help="Show descriptive information about declared parameters",
                         formatter_class=fmt)
    p.add_argument("node_name", help="name of the ROS node")
    p.add_argument("parameter_names", nargs="+", help="names of the parameters")
    common(p)
    p.set_defaults(func=cmd_describe)

    p = verbs.add_parser("dump", help="Show all of the parameters of a node in a YAML file format",
                         formatter_class=fmt)
    p.add_argument("node_name", help="name of the ROS node")
    common(p)
    p.set_defaults(func=cmd_dump)
    return parser


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    return run_verb(args.func, args)


# ------------------------------------------------------------------------------ services
class ParameterReader:
    """The parameter services of one node, called from the CLI node (futures spun to the end)."""

    def __init__(self, g: GraphNode, node_name: str, timeout: float) -> None:
        from rclpy.parameter_client import AsyncParameterClient

        self.g, self.node_name, self.timeout = g, node_name, timeout
        self.client = AsyncParameterClient(g.node, node_name)
        if not self._spin(self.client.services_are_ready):
            raise CliError(f"Wait for service timed out waiting for parameter services for node {node_name}")

    def _spin(self, done) -> bool:
        return self.g.spin_until(done, self.timeout)

    def _result(self, future: Any, what: str) -> Any:
        if not self._spin(future.done) or future.result() is None:
            raise CliError(f"Exception while calling {what} service of node '{self.node_name}': "
                           f"{future.exception() or 'no answer within the timeout'}")
        return future.result()

    def names(self, prefixes: list[str] | None = None) -> list[str]:
        result = self._result(self.client.list_parameters(prefixes or [], 0), "list_parameters")
        return sorted(result.result.names)

    def values(self, names: list[str]) -> list[Any]:
        return list(self._result(self.client.get_parameters(names), "get_parameters").values)

    def set(self, parameter: Any) -> Any:
        return self._result(self.client.set_parameters([parameter]), "set_parameters").results[0]

    def descriptors(self, names: list[str]) -> list[Any]:
        return list(self._result(self.client.describe_parameters(names), "describe_parameters").descriptors)


def _open(g: GraphNode, args: argparse.Namespace, node_name: str) -> ParameterReader:
    if not g.wait_for_node(node_name, args.spin_time, args.timeout):
        raise CliError("Node not found")
    return ParameterReader(g, node_name, args.timeout)


def python_value(value: Any) -> Any:
    """A ParameterValue as plain Python (lists for arrays), as `param dump` writes it."""
    from rclpy.parameter import parameter_value_to_python

    v = parameter_value_to_python(value)
    return list(v) if not isinstance(v, (str, bytes)) and hasattr(v, "__len__") else v


# --------------------------------------------------------------------------------- verbs
def cmd_list(args: argparse.Namespace) -> None:
    pattern = re.compile(args.filter) if args.filter else None
    with GraphNode() as g:
        if args.node_name:
            nodes = [absolute(args.node_name)]
            if not g.wait_for_node(nodes[0], args.spin_time, args.timeout):
                raise CliError("Node not found")
        else:
            g.settle(lambda: tuple(g.node_names(args.include_hidden_nodes)), args.spin_time)
            nodes = sorted(set(g.node_names(args.include_hidden_nodes)))
        for node_name in nodes:
            try:
                reader = ParameterReader(g, node_name, args.timeout)
                names = reader.names(args.param_prefixes)
            except CliError as err:
                if args.node_name:
                    raise
                print(err)
                continue
            if pattern is not None:
                names = [n for n in names if pattern.match(n)]
            if not args.node_name and names:
                print(f"{node_name}:")
            types = {d.name: TYPE_NAMES.get(d.type, "unknown") for d in reader.descriptors(names)} \
                if args.param_type and names else {}
            for name in names:
                print(f"  {name} (type: {types[name]})" if args.param_type else f"  {name}")


def cmd_get(args: argparse.Namespace) -> None:
    with GraphNode() as g:
        reader = _open(g, args, absolute(args.node_name))
        values = reader.values([args.parameter_name])
    if not values or values[0].type == 0:
        raise CliError("Parameter not set.")
    value = values[0]
    shown = python_value(value)
    if args.hide_type:
        print(shown)
    else:
        print(VALUE_LABELS.get(value.type, f"Unknown parameter type '{value.type}'"), shown)


def cmd_set(args: argparse.Namespace) -> None:
    from rclpy.parameter import Parameter

    try:
        value = yaml.safe_load(args.value)
        parameter = Parameter(args.parameter_name, value=value)
    except (yaml.YAMLError, TypeError, ValueError) as err:
        raise CliError(f"Setting parameter failed: {args.value!r} is not a parameter value ({err})") from None
    with GraphNode() as g:
        result = _open(g, args, absolute(args.node_name)).set(parameter)
    if not result.successful:
        raise CliError("Setting parameter failed" + (f": {result.reason}" if result.reason else ""))
    print("Set parameter successful" + (f": {result.reason}" if result.reason else ""))


def cmd_describe(args: argparse.Namespace) -> None:
    with GraphNode() as g:
        reader = _open(g, args, absolute(args.node_name))
        descriptors = reader.descriptors(list(args.parameter_names))
    if len(descriptors) != len(args.parameter_names):
        raise CliError(f"No such parameter on {absolute(args.node_name)}: {', '.join(args.parameter_names)}")
    for d in descriptors:
        print(describe_text(d), end="")


def describe_text(d: Any) -> str:
    """ros2cli's `param describe` block for one ParameterDescriptor."""
    lines = [f"Parameter name: {d.name}", f"  Type: {TYPE_NAMES.get(d.type, 'unknown')}"]
    if d.description:
        lines.append(f"  Description: {d.description}")
    lines.append("  Constraints:")
    if d.read_only:
        lines.append("    Read only: true")
    ranges = list(d.floating_point_range) + list(d.integer_range)
    if ranges:
        lines += [f"    Min value: {ranges[0].from_value}", f"    Max value: {ranges[0].to_value}"]
        if ranges[0].step:
            lines.append(f"    Step: {ranges[0].step}")
    if d.additional_constraints:
        lines.append(f"    Additional constraints: {d.additional_constraints}")
    return "\n".join(lines) + "\n"


def cmd_dump(args: argparse.Namespace) -> None:
    node_name = absolute(args.node_name)
    with GraphNode() as g:
        reader = _open(g, args, node_name)
        names = reader.names()
        values = reader.values(names) if names else []
    params: dict[str, Any] = {}
    for name, value in zip(names, values):
        if value.type == 0:  # not set: a params file has no value for it (rcl reads null as "null")
            continue
        *parents, leaf = name.split(".")  # dotted names nest, as in a params file
        target = params
        for part in parents:
            target = target.setdefault(part, {})
        target[leaf] = python_value(value)
    print(yaml.safe_dump({node_name: {"ros__parameters": params}}, default_flow_style=False))
