"""`ros2 lifecycle nodes|get|set|list` over the lifecycle_msgs services of managed nodes (the
deploy node), printed as ros2cli's ros2lifecycle prints them:

    ros2 lifecycle nodes                      every node with a <node>/get_state service
    ros2 lifecycle get /pripg_go2_deploy      inactive [2]
    ros2 lifecycle set /pripg_go2_deploy activate     Transitioning successful (exit 1: failed)
    ros2 lifecycle list /pripg_go2_deploy [-a]        the transitions available now (-a: all)
"""

from __future__ import annotations

import argparse

from .graph import CliError, GraphNode, absolute, add_discovery_arguments, full_node_name, run_verb

GET_STATE_TYPE = "lifecycle_msgs/srv/GetState"


def build_parser() -> argparse.ArgumentParser:
    fmt = argparse.ArgumentDefaultsHelpFormatter
    parser = argparse.ArgumentParser(prog="ros2 lifecycle", description="Drive managed (lifecycle) nodes.",
                                     formatter_class=fmt)
    verbs = parser.add_subparsers(dest="verb", required=True, metavar="VERB")

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--timeout", type=float, default=10.0,
                       help="seconds to wait for the node's lifecycle services and for a transition")
        add_discovery_arguments(p)

    p = verbs.add_parser("nodes", help="Output a list of nodes with lifecycle", formatter_class=fmt)
    p.add_argument("-a", "--all", action="store_true", help="display all nodes even hidden ones")
    p.add_argument("-c", "--count-nodes", action="store_true", help="only display the number of nodes discovered")
    add_discovery_arguments(p)
    p.set_defaults(func=cmd_nodes)

    p = verbs.add_parser("get", help="Get lifecycle state for one or more nodes", formatter_class=fmt)
    p.add_argument("node_name", nargs="?", help="name of the ROS node (default: every lifecycle node)")
    common(p)
    p.set_defaults(func=cmd_get)

    p = verbs.add_parser("set", help="Trigger lifecycle state transition", formatter_class=fmt)
    p.add_argument("node_name", help="name of the ROS node")
    p.add_argument("transition", help="the label or the id of the lifecycle transition (configure, activate, "
                   "deactivate, cleanup, shutdown)")
    common(p)
    p.set_defaults(func=cmd_set)

    p = verbs.add_parser("list", help="Output a list of available transitions", formatter_class=fmt)
    p.add_argument("node_name", help="name of the ROS node")
    p.add_argument("-a", "--all", action="store_true", help="display all existing transitions")
    common(p)
    p.set_defaults(func=cmd_list)
    return parser


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    return run_verb(args.func, args)


def lifecycle_nodes(g: GraphNode, include_hidden: bool = False) -> list[str]:
    """Full names of the nodes that serve <node>/get_state (lifecycle_msgs/srv/GetState)."""
    out = []
    for name, namespace in g.node.get_node_names_and_namespaces():
        full = full_node_name(name, namespace)
        if full == g.node.get_fully_qualified_name() or (not include_hidden and name.startswith("_")):
            continue
        services = dict(g.node.get_service_names_and_types_by_node(name, namespace))
        if GET_STATE_TYPE in services.get(f"{full}/get_state", []):
            out.append(full)
    return sorted(out)


def call(g: GraphNode, srv_type, service: str, request, timeout: float):
    """One service call from the CLI node; CliError when the service is not there or silent."""
    client = g.node.create_client(srv_type, service)
    try:
        if not g.spin_until(client.service_is_ready, timeout):
            raise CliError(f"Node not found or not a lifecycle node: no service {service}")
        future = client.call_async(request)
        if not g.spin_until(future.done, timeout):
            raise CliError(f"No answer from {service} within {timeout:g} s")
        return future.result()
    finally:
        g.node.destroy_client(client)


def get_state(g: GraphNode, node: str, timeout: float) -> tuple[str, int]:
    from lifecycle_msgs.srv import GetState

    state = call(g, GetState, f"{node}/get_state", GetState.Request(), timeout).current_state
    return state.label, state.id


def transitions(g: GraphNode, node: str, timeout: float, every: bool = False) -> list:
    from lifecycle_msgs.srv import GetAvailableTransitions

    service = f"{node}/get_transition_graph" if every else f"{node}/get_available_transitions"
    return list(call(g, GetAvailableTransitions, service, GetAvailableTransitions.Request(),
                     timeout).available_transitions)


def cmd_nodes(args: argparse.Namespace) -> None:
    with GraphNode() as g:
        # ready once a first lifecycle node's services are known (they come after its node name)
        g.settle(lambda: tuple(lifecycle_nodes(g, args.all)), args.spin_time, ready=lambda: bool(lifecycle_nodes(g)))
        names = lifecycle_nodes(g, args.all)
        if args.count_nodes:
            print(len(names))
        for name in [] if args.count_nodes else names:
            print(name)


def cmd_get(args: argparse.Namespace) -> None:
    with GraphNode() as g:
        if args.node_name:
            node = absolute(args.node_name)
            label, state_id = get_state(g, node, args.timeout)
            print(f"{label} [{state_id}]")
            return
        g.settle(lambda: tuple(lifecycle_nodes(g)), args.spin_time, ready=lambda: bool(lifecycle_nodes(g)))
        for node in lifecycle_nodes(g):
            label, state_id = get_state(g, node, args.timeout)
            print(f"{node}: {label} [{state_id}]")


def cmd_set(args: argparse.Namespace) -> None:
    from lifecycle_msgs.srv import ChangeState

    node = absolute(args.node_name)
    with GraphNode() as g:
        available = transitions(g, node, args.timeout)
        match = [t for t in available if t.transition.label == args.transition or str(t.transition.id) == args.transition]
        if not match:
            listed = "\n".join(f"- {t.transition.label} [{t.transition.id}]" for t in available)
            raise CliError(f"Unknown transition requested, available ones are:\n{listed}")
        request = ChangeState.Request()
        request.transition.id = match[0].transition.id
        request.transition.label = match[0].transition.label
        if not call(g, ChangeState, f"{node}/change_state", request, args.timeout).success:
            raise CliError("Transitioning failed")
        print("Transitioning successful")


def cmd_list(args: argparse.Namespace) -> None:
    node = absolute(args.node_name)
    with GraphNode() as g:
        for t in transitions(g, node, args.timeout, every=args.all):
            print(f"- {t.transition.label} [{t.transition.id}]\n\tStart: {t.start_state.label}\n\t"
                  f"Goal: {t.goal_state.label}")
