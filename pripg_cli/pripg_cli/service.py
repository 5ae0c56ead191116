"""`ros2 service list|type|call` over rclpy's graph and client APIs, printed as ros2cli prints them."""

from __future__ import annotations

import argparse
import time
from typing import Any

import yaml

from .graph import CliError, GraphNode, absolute, add_discovery_arguments, is_hidden, run_verb
from .message_yaml import fill_message, service_class

# Fast DDS can deliver a request before the server has matched the new client's response reader,
# and the server then drops the answer: after this many seconds without one the request is sent
# again (ros2cli sends once and waits forever).
RESEND_AFTER_S = 5.0


def build_parser() -> argparse.ArgumentParser:
    fmt = argparse.ArgumentDefaultsHelpFormatter
    parser = argparse.ArgumentParser(prog="ros2 service", description="Inspect and call the graph's services.",
                                     formatter_class=fmt)
    verbs = parser.add_subparsers(dest="verb", required=True, metavar="VERB")

    p = verbs.add_parser("list", help="Output a list of available services", formatter_class=fmt)
    p.add_argument("-t", "--show-types", action="store_true", help="additionally show the service type")
    p.add_argument("-c", "--count-services", action="store_true", help="only display the number of services")
    p.add_argument("--include-hidden-services", action="store_true", help="consider hidden services as well")
    add_discovery_arguments(p)
    p.set_defaults(func=cmd_list)

    p = verbs.add_parser("type", help="Output a service's type", formatter_class=fmt)
    p.add_argument("service_name", help="name of the ROS service to get type (e.g. '/pripg/plan')")
    p.add_argument("--include-hidden-services", action="store_true", help="consider hidden services as well")
    p.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for the service to appear")
    add_discovery_arguments(p)
    p.set_defaults(func=cmd_type)

    p = verbs.add_parser("call", help="Call a service", formatter_class=fmt)
    p.add_argument("service_name", help="name of the ROS service to call to (e.g. '/pripg/plan')")
    p.add_argument("service_type", nargs="?", help="type of the ROS service (e.g. 'pripg_msgs/srv/Plan'); "
                   "default: the type the graph shows")
    p.add_argument("values", nargs="?", default="{}",
                   help="values to fill the request with in YAML format, e.g. '{step: 0, num_envs: 2}'")
    p.add_argument("-r", "--rate", type=float, default=None,
                   help="repeat the call at this rate (Hz); default: call once")
    p.add_argument("--timeout", type=float, default=None, help="give up after this many seconds")
    p.set_defaults(func=cmd_call)
    return parser


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    return run_verb(args.func, args)


def _services(g: GraphNode, include_hidden: bool) -> list[tuple[str, list[str]]]:
    return sorted((name, list(types)) for name, types in g.node.get_service_names_and_types()
                  if include_hidden or not is_hidden(name))


def cmd_list(args: argparse.Namespace) -> None:
    with GraphNode() as g:
        g.settle(lambda: tuple((n, tuple(t)) for n, t in _services(g, args.include_hidden_services)), args.spin_time)
        services = _services(g, args.include_hidden_services)
        if args.count_services:
            print(len(services))
            return
        for name, types in services:
            print(f"{name} [{', '.join(types)}]" if args.show_types else name)


def _service_types(g: GraphNode, name: str) -> list[str]:
    return dict(g.node.get_service_names_and_types()).get(name, [])


def cmd_type(args: argparse.Namespace) -> None:
    name = absolute(args.service_name)
    with GraphNode() as g:
        g.spin_until(lambda: bool(_service_types(g, name)), max(args.spin_time, args.timeout))
        types = _service_types(g, name)
        if not types or (is_hidden(name) and not args.include_hidden_services):
            raise CliError("Unknown service name")
        for t in types:
            print(t)


def _request(cls: Any, values: str) -> Any:
    try:
        data = yaml.safe_load(values)
    except yaml.YAMLError as err:
        raise CliError(f"the passed value is not valid YAML: {str(err).splitlines()[0]}") from None
    request = cls.Request()
    try:
        fill_message(request, {} if data is None else data)
    except ValueError as err:
        raise CliError(f"Failed to populate field: {err}") from None
    return request


def cmd_call(args: argparse.Namespace) -> None:
    name = absolute(args.service_name)
    if args.rate is not None and args.rate <= 0:
        raise CliError(f"rate must be greater than zero, got {args.rate}")
    deadline = None if args.timeout is None else time.monotonic() + args.timeout
    type_name, values = args.service_type, args.values
    if type_name is not None and "/" not in type_name and values == "{}":  # `call NAME VALUES`
        type_name, values = None, type_name
    with GraphNode() as g:
        if type_name is None:
            if not g.spin_until(lambda: bool(_service_types(g, name)), args.timeout or 5.0):
                raise CliError(f"Could not determine the type for the passed service '{name}'")
            type_name = _service_types(g, name)[0]
        try:
            cls = service_class(type_name)
        except ValueError as err:
            raise CliError(str(err)) from None
        request = _request(cls, values)
        client = g.node.create_client(cls, name)
        while True:  # as ros2cli: a line for every second without the service
            left = None if deadline is None else deadline - time.monotonic()
            if g.spin_until(client.service_is_ready, 1.0 if left is None else max(0.0, min(1.0, left))):
                break
            if left is not None and left <= 1.0:
                raise CliError(f"service '{name}' did not become available within {args.timeout} s")
            print("waiting for service to become available...", flush=True)
        g.spin_for(0.2)  # the server's match of our response reader (see RESEND_AFTER_S)
        while True:
            print(f"requester: making request: {request!r}\n", flush=True)
            response = _call(g, client, request, deadline)
            print(f"response:\n{response!r}\n", flush=True)
            if args.rate is None:
                return
            g.spin_for(1.0 / args.rate)


def _call(g: GraphNode, client: Any, request: Any, deadline: float | None) -> Any:
    while True:
        future = client.call_async(request)
        left = None if deadline is None else deadline - time.monotonic()
        wait = RESEND_AFTER_S if left is None else min(RESEND_AFTER_S, max(0.0, left))
        if g.spin_until(future.done, wait):
            return future.result()
        client.remove_pending_request(future)
        if deadline is not None and time.monotonic() >= deadline:
            raise CliError(f"no response from '{client.srv_name}' in time")
        print(f"requester: no response within {RESEND_AFTER_S:.0f} s, making the request again", flush=True)
