"""An observer for multi-host graph tests: one JSON line per message received, with its receive
time, written to a file as it arrives (the test process lives in another network namespace
and cannot subscribe itself).

Usage: wire_log.py OUT.jsonl SPEC [SPEC ...]
  SPEC = TOPIC:KIND, KIND one of
    pose     geometry_msgs/PoseStamped, sensor-data QoS: {"stamp": header stamp (s), "x", "y"}
    request  unitree_api/Request, reliable: {"id", "api_id", "parameter"}
    json     std_msgs/String holding JSON, reliable: {"data": the parsed JSON}
    obs      pripg_msgs/ObservationBatch, the batch QoS: {"step", "num_envs"}
Every line: {"topic", "t": time.time() at the callback, ...}. Prints "ready" on stdout once
its subscriptions exist. Stops on SIGINT/SIGTERM.
"""

from __future__ import annotations

import json
import signal
import sys
import time


def main() -> int:
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
    from std_msgs.msg import String

    from pripg_msgs.msg import ObservationBatch
    from pripg_ros import qos
    from unitree_api.msg import Request

    out_path, specs = sys.argv[1], sys.argv[2:]
    stop: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda s, _f: stop.append(s))
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node("pripg_wire_log")
    out = open(out_path, "a", buffering=1)
    reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)

    def writer(topic: str, fields):
        def on_message(msg) -> None:
            out.write(json.dumps({"topic": topic, "t": time.time(), **fields(msg)}) + "\n")
        return on_message

    kinds = {
        "pose": (PoseStamped, qos_profile_sensor_data,
                 lambda m: {"stamp": m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec,
                            "x": m.pose.position.x, "y": m.pose.position.y}),
        "request": (Request, reliable, lambda m: {"id": m.header.identity.id, "api_id": m.header.identity.api_id,
                                                  "parameter": m.parameter}),
        "json": (String, reliable, lambda m: {"data": json.loads(m.data)}),
        "obs": (ObservationBatch, qos.BATCH_QOS, lambda m: {"step": m.step, "num_envs": m.num_envs}),
    }
    for spec in specs:
        topic, _, kind = spec.rpartition(":")
        if kind not in kinds or not topic:
            print(f"wire_log: error: bad SPEC {spec!r} (TOPIC:pose|request|json|obs)", file=sys.stderr)
            return 2
        msg_type, profile, fields = kinds[kind]
        node.create_subscription(msg_type, topic, writer(topic, fields), profile)
    print("ready", flush=True)
    try:
        while not stop:
            rclpy.spin_once(node, timeout_sec=0.05)
    finally:
        out.close()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
