"""An OptiTrack stand-in for multi-host graph tests: PoseStamped like vrpn_mocap (sensor-data QoS,
frame "world", header stamp = wall clock at publish) of a robot standing still at (x, y, yaw),
at a steady rate, until SIGINT/SIGTERM.

Usage: mocap_stream.py [--rate 100] [--x 0] [--y -1.2] [--yaw 1.5708] [--topic /vrpn_mocap/go2/pose]
"""

from __future__ import annotations

import argparse
import math
import signal
import time


def main() -> int:
    p = argparse.ArgumentParser(formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--rate", type=float, default=100.0, help="poses per second")
    p.add_argument("--x", type=float, default=0.0)
    p.add_argument("--y", type=float, default=-1.2)
    p.add_argument("--yaw", type=float, default=math.pi / 2)
    p.add_argument("--topic", default="/vrpn_mocap/go2/pose")
    a = p.parse_args()

    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import qos_profile_sensor_data

    stop: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda s, _f: stop.append(s))
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node("pripg_mocap_stream")
    pub = node.create_publisher(PoseStamped, a.topic, qos_profile_sensor_data)
    msg = PoseStamped()
    msg.header.frame_id = "world"
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = a.x, a.y, 0.3
    msg.pose.orientation.z, msg.pose.orientation.w = math.sin(a.yaw / 2), math.cos(a.yaw / 2)
    start, k = time.monotonic(), 0
    try:
        while not stop:
            now_ns = time.time_ns()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now_ns, 1_000_000_000)
            pub.publish(msg)
            k += 1
            time.sleep(max(0.0, start + k / a.rate - time.monotonic()))  # a steady frame clock
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
