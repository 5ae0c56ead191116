"""`ros2 node list|info` over rclpy's graph API, printed as ros2cli prints them."""

from __future__ import annotations

import argparse
import sys

from .graph import CliError, GraphNode, absolute, add_discovery_arguments, is_hidden, run_verb, split_node_name


def build_parser() -> argparse.ArgumentParser:
    fmt = argparse.ArgumentDefaultsHelpFormatter
    parser = argparse.ArgumentParser(prog="ros2 node", description="Inspect the graph's nodes.", formatter_class=fmt)
    verbs = parser.add_subparsers(dest="verb", required=True, metavar="VERB")

    p = verbs.add_parser("list", help="Output a list of available nodes", formatter_class=fmt)
    p.add_argument("-a", "--all", action="store_true", help="display all nodes even hidden ones")
    p.add_argument("-c", "--count-nodes", action="store_true", help="only display the number of nodes discovered")
    add_discovery_arguments(p)
    p.set_defaults(func=cmd_list)

    p = verbs.add_parser("info", help="Output information about a node", formatter_class=fmt)
    p.add_argument("node_name", help="fully qualified node name to request information about (e.g. /pripg_sim)")
    p.add_argument("--include-hidden", action="store_true", help="display hidden topics, services, and actions")
    p.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for the node to appear")
    add_discovery_arguments(p)
    p.set_defaults(func=cmd_info)
    return parser


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    return run_verb(args.func, args)


def cmd_list(args: argparse.Namespace) -> None:
    with GraphNode() as g:
        g.settle(lambda: tuple(g.node_names(args.all)), args.spin_time)
        names = g.node_names(args.all)
        if args.count_nodes:
            print(len(names))
        else:
            for name in names:
                print(name)


def _section(title: str, names_and_types, include_hidden: bool) -> None:
    print(f"  {title}:")
    rows = sorted((n, t) for n, t in names_and_types if include_hidden or not is_hidden(n))
    print(*(f"    {name}: {', '.join(types)}" for name, types in rows), sep="\n")


def cmd_info(args: argparse.Namespace) -> None:
    from rclpy.action.graph import get_action_client_names_and_types_by_node, get_action_server_names_and_types_by_node

    full = absolute(args.node_name)
    name, namespace = split_node_name(full)
    with GraphNode() as g:
        if not g.wait_for_node(full, args.spin_time, args.timeout):
            raise CliError(f"Unable to find node '{full}'")
        n = g.node

        def endpoints():
            return (tuple(map(str, n.get_subscriber_names_and_types_by_node(name, namespace))),
                    tuple(map(str, n.get_publisher_names_and_types_by_node(name, namespace))),
                    tuple(map(str, n.get_service_names_and_types_by_node(name, namespace))))

        g.settle(endpoints, args.spin_time)
        count = g.node_names(include_hidden=True).count(full)
        if count > 1:
            print(f"There are {count} nodes in the graph with the exact name \"{full}\". You are seeing "
                  "information about only one of them.", file=sys.stderr)
        print(full)
        hidden = args.include_hidden
        _section("Subscribers", n.get_subscriber_names_and_types_by_node(name, namespace), hidden)
        _section("Publishers", n.get_publisher_names_and_types_by_node(name, namespace), hidden)
        _section("Service Servers", n.get_service_names_and_types_by_node(name, namespace), hidden)
        _section("Service Clients", n.get_client_names_and_types_by_node(name, namespace), hidden)
        _section("Action Servers", get_action_server_names_and_types_by_node(n, name, namespace), hidden)
        _section("Action Clients", get_action_client_names_and_types_by_node(n, name, namespace), hidden)
