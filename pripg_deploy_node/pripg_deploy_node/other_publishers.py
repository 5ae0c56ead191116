"""One controller at a time: other publishers on the command topic, as the ROS graph shows them.

A second controller (Unitree's app through a bridge, a second `go2`, a teleop node, any DDS
participant writing rt/api/sport/request) would make the robot execute two command streams.
The graph's publishers on the command topic (Node.get_publishers_info_by_topic) are compared
with the expected ones: one endpoint of this node (its name and namespace) and one of its stop
guard. Whatever else is there (a second node of the same name included) is another controller
once it has been seen for GRACE seconds without a break: discovery can show an endpoint before
its node's name, and a publisher that only passes by is not a controller. `go2 --autostart`
activates only DISCOVERY_S after start-up, once a publisher that was there before it has been
discovered. ROS-free.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

GRACE = 0.3  # s an unexpected publisher must stay before it counts
# s after start-up before the graph is taken as known: a new participant learns of a running one
# at once or, if it missed that, at the next periodic announcement (Fast DDS: every 3 s)
DISCOVERY_S = 3.0
UNKNOWN = "_NODE_NAME_UNKNOWN_"  # the rmw's node name of an endpoint outside ROS


def describe(namespace: str, name: str, gid: Iterable[int] = ()) -> str:
    """'/ns/name' of a ROS node, or 'a DDS participant outside ROS (gid ...)'."""
    if name == UNKNOWN or not name:
        return "a DDS participant outside ROS (gid " + ".".join(f"{b:02x}" for b in list(gid)[:12]) + ")"
    return f"{namespace.rstrip('/')}/{name}"


def unexpected(infos: Iterable[Any], expected: Iterable[tuple[str, str]]) -> list[str]:
    """The publishers (TopicEndpointInfo-like: node_namespace, node_name, endpoint_gid) left after
    one endpoint of each expected (namespace, name) is taken out."""
    left = list(infos)
    for namespace, name in expected:
        for i, info in enumerate(left):
            if (info.node_namespace, info.node_name) == (namespace, name):
                del left[i]
                break
    return [describe(i.node_namespace, i.node_name, i.endpoint_gid) for i in left]


class OtherPublishers:
    """update() with the graph's publishers every check; persistent(now) once an unexpected one
    has stayed GRACE seconds."""

    def __init__(self, own: tuple[str, str], grace: float = GRACE) -> None:
        self.own = own
        self.grace = grace
        self.names: list[str] = []
        self.since = math.inf

    def update(self, infos: Iterable[Any], guard: tuple[str, str] | None, now: float) -> None:
        expected = [self.own] + ([guard] if guard is not None else [])
        self.names = unexpected(infos, expected)
        if not self.names:
            self.since = math.inf
        elif not math.isfinite(self.since):
            self.since = now

    def persistent(self, now: float) -> bool:
        return bool(self.names) and now - self.since >= self.grace

    def pending(self, now: float) -> bool:
        """An unexpected publisher seen, not yet for GRACE seconds."""
        return bool(self.names) and now - self.since < self.grace

    def line(self, topic: str) -> str:
        return (f"another publisher on {topic}: {', '.join(self.names)}; one controller at a time (stop it, or "
                "--allow-other-publishers where the topic is really shared)")
