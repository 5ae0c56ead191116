"""The two command outputs of the deploy node and its stop guard (command.py has the wire format).

SportSender: unitree_api/msg/Request on /api/sport/request, Move (api_id 1008) for a command
and StopMove (1003) to stop; with responses=True it also listens to the robot's
unitree_api/msg/Response, so that the final StopMove can wait for the robot's answer to it.
TwistSender: geometry_msgs/Twist (e.g. cmd_vel, for bridges such as go2_ros2_sdk); the stop is a
zero Twist, and no answer ever comes.
Both publish reliably with topics.COMMAND's QoS (depth 1, lifespan 100 ms: no stale command is
resent after a dropped link returns) and reuse one message (publish() serializes it at once).
"""

from __future__ import annotations

from geometry_msgs.msg import Twist
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from pripg_core import topics
from pripg_ros import qos
from unitree_api.msg import Request, Response

from .command import VelocityCommand, fill_sport_request, fill_twist

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


class SportSender:
    """The Unitree sport API: send(cmd) publishes Move, send(None) StopMove."""

    default_topic = topics.SPORT_REQUEST

    def __init__(self, node: Node, topic: str, responses: bool = True) -> None:
        self.publisher = node.create_publisher(Request, topic, qos.COMMAND_QOS)
        self._msg = Request()
        self.last_response_id: int | None = None
        if responses:
            node.create_subscription(Response, topics.SPORT_RESPONSE, self._on_response, RELIABLE)

    def send(self, cmd: VelocityCommand | None) -> int:
        """Publish Move (cmd) or StopMove (None); returns the request id."""
        msg = fill_sport_request(self._msg, cmd)
        self.publisher.publish(msg)
        return msg.header.identity.id

    def answered(self, request_id: int) -> bool:
        """Whether the robot's last Response is the one to this request."""
        return request_id == self.last_response_id

    def _on_response(self, msg: Response) -> None:
        self.last_response_id = msg.header.identity.id


class TwistSender:
    """A velocity topic: send(cmd) publishes the Twist, send(None) a zero Twist."""

    default_topic = "cmd_vel"  # relative: a namespaced node (-r __ns:=/go2) drives /go2/cmd_vel

    def __init__(self, node: Node, topic: str, responses: bool = True) -> None:
        self.publisher = node.create_publisher(Twist, topic, qos.COMMAND_QOS)
        self._msg = Twist()
        self._count = 0

    def send(self, cmd: VelocityCommand | None) -> int:
        """Publish the Twist; returns its number (1, 2, ...): a Twist carries no id."""
        self.publisher.publish(fill_twist(self._msg, cmd))
        self._count += 1
        return self._count

    def answered(self, request_id: int) -> bool:
        """A Twist is never answered: the final stop waits for the DDS acknowledgement only."""
        return False


SENDERS = {"sport": SportSender, "twist": TwistSender}
