"""The two command outputs of the deploy node and its stop guard (command.py has the wire format).

SportSender: unitree_api/msg/Request on /api/sport/request as Unitree's SportClient sends them:
Move (api_id 1008, header.policy.noreply = true) for a command, StopMove (1003, parameter "{}",
answered) to stop, and the stand-up requests (answered); with responses=True it also listens
to the robot's unitree_api/msg/Response and keeps the code of every answer to its requests.
TwistSender: geometry_msgs/Twist (e.g. cmd_vel, for bridges such as go2_ros2_sdk); the stop is a
zero Twist, and no answer ever comes.
Both publish reliably with topics.COMMAND's QoS (depth 1, lifespan 100 ms: no stale command is
resent after a dropped link returns) and reuse one message (publish() serializes it at once).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable

from geometry_msgs.msg import Twist
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from pripg_core import topics
from pripg_ros import qos
from unitree_api.msg import Request, Response

from .command import VelocityCommand, fill_request, fill_sport_request, fill_twist

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


class SportSender:
    """The Unitree sport API: send(cmd) publishes Move, send(None) StopMove, request(api_id)
    another request that wants an answer (StandUp, BalanceStand). With responses=True it
    listens to the robot's Responses and keeps the codes of the answers to its own requests
    (answer(id)); on_answer(request_id, api_id, code) is called for each."""

    default_topic = topics.SPORT_REQUEST
    KEEP = 512  # requests whose answer is still looked for

    def __init__(self, node: Node, topic: str, responses: bool = True,
                 on_answer: Callable[[int, int, int], None] | None = None) -> None:
        self.publisher = node.create_publisher(Request, topic, qos.COMMAND_QOS)
        self._msg = Request()
        self.noreply_moves = True  # as SportClient; False: every Move wants an answer
        self.on_answer = on_answer
        self._pending: OrderedDict[int, int] = OrderedDict()  # request id -> api id
        self._answers: OrderedDict[int, int] = OrderedDict()  # request id -> code
        self.responses = responses
        if responses:
            node.create_subscription(Response, topics.SPORT_RESPONSE, self._on_response, RELIABLE)

    def send(self, cmd: VelocityCommand | None) -> int:
        """Publish Move (cmd) or StopMove (None); returns the request id."""
        msg = fill_sport_request(self._msg, cmd, noreply=self.noreply_moves)
        return self._publish(msg)

    def request(self, api_id: int, parameter: str = "{}") -> int:
        """Publish a request that wants an answer; returns its id."""
        return self._publish(fill_request(self._msg, api_id, parameter, noreply=False))

    def _publish(self, msg: Request) -> int:
        rid = msg.header.identity.id
        if self.responses and not msg.header.policy.noreply:
            self._pending[rid] = msg.header.identity.api_id
            while len(self._pending) > self.KEEP:
                self._pending.popitem(last=False)
        self.publisher.publish(msg)
        return rid

    def answer(self, request_id: int) -> int | None:
        """The code the robot answered this request with; None before an answer."""
        return self._answers.get(request_id)

    def answered(self, request_id: int) -> bool:
        """Whether the robot has answered this request."""
        return request_id in self._answers

    def _on_response(self, msg: Response) -> None:
        rid = msg.header.identity.id
        api_id = self._pending.pop(rid, None)
        if api_id is None:  # an answer to another client's request
            return
        code = int(msg.header.status.code)
        self._answers[rid] = code
        while len(self._answers) > self.KEEP:
            self._answers.popitem(last=False)
        if self.on_answer is not None:
            self.on_answer(rid, api_id, code)


class TwistSender:
    """A velocity topic: send(cmd) publishes the Twist, send(None) a zero Twist."""

    default_topic = "cmd_vel"  # relative: a namespaced node (-r __ns:=/go2) drives /go2/cmd_vel

    def __init__(self, node: Node, topic: str, responses: bool = True,
                 on_answer: Callable[[int, int, int], None] | None = None) -> None:
        self.publisher = node.create_publisher(Twist, topic, qos.COMMAND_QOS)
        self._msg = Twist()
        self._count = 0

    def send(self, cmd: VelocityCommand | None) -> int:
        """Publish the Twist; returns its number (1, 2, ...): a Twist carries no id."""
        self.publisher.publish(fill_twist(self._msg, cmd))
        self._count += 1
        return self._count

    def request(self, api_id: int, parameter: str = "{}") -> int:
        raise ValueError("--output twist has no sport requests (StandUp, BalanceStand): stand the robot up "
                         "through its bridge, or use --output sport")

    def answer(self, request_id: int) -> int | None:
        return None

    def answered(self, request_id: int) -> bool:
        """A Twist is never answered: the final stop waits for the DDS acknowledgement only."""
        return False


SENDERS = {"sport": SportSender, "twist": TwistSender}
