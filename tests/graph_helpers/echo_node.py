"""Echo node for graph tests: republishes every message it gets, and serves a Plan service.

Usage: echo_node.py TYPE [TYPE ...]   (TYPE like pripg_msgs/msg/ObservationBatch)
For each TYPE it subscribes /pripg_test/in/<Name> and republishes on /pripg_test/out/<Name>.
The Plan service /pripg_test/plan answers u_dagger[k] = step + 0.25 k, valid[i] = (i % 3 != 0),
so a caller can check the answer against the request.
"""

import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import QoSProfile, ReliabilityPolicy

sys.path.insert(0, __file__.rsplit("/", 2)[0])
from msg_fill import message_class  # noqa: E402


def main() -> None:
    rclpy.init()
    node = rclpy.create_node("pripg_test_echo")
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    for type_name in sys.argv[1:]:
        cls = message_class(type_name)
        name = type_name.rsplit("/", 1)[-1]
        pub = node.create_publisher(cls, f"/pripg_test/out/{name}", qos)
        node.create_subscription(cls, f"/pripg_test/in/{name}", pub.publish, qos)

    from pripg_msgs.srv import Plan

    def plan(request: Plan.Request, response: Plan.Response) -> Plan.Response:
        b = request.num_envs
        response.step = request.step
        response.num_envs = b
        response.action_dim = 2
        response.u_dagger = [float(request.step) + 0.25 * k for k in range(2 * b)]
        response.valid = [i % 3 != 0 for i in range(b)]
        response.iterations = [i for i in range(b)]
        response.compute_time_s = float(request.budget_s)
        return response

    node.create_service(Plan, "/pripg_test/plan", plan)
    print("echo ready", flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
