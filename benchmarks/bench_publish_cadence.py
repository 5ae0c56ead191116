"""What one rclpy publish costs back to back and at the deploy node's 20 ms cadence.

A subscriber process and this publisher process on one isolated domain (localhost), a
unitree_api/Request Move on /api/sport/request with the deploy node's reliable QoS. Per mode,
the duration of `publish()` alone (perf_counter around the call):
  back_to_back: one publish after another;
  sleep_20ms: sleep 20 ms between publishes (the deploy node's cadence: both sides idle between);
  busy_20ms: busy-wait 20 ms between publishes (the publishing thread never sleeps);
  sleep_2ms: sleep 2 ms between publishes.
A publish that is cheap back to back and dear after an idle gap pays for waking the other
side (the subscriber's threads, the DDS threads) from inside the call.

    python benchmarks/bench_publish_cadence.py [--count 500] [--transport default|udp]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np
from bench_deploy import _isolate  # one random domain, localhost only, the transports

TOPIC = "/api/sport/request"


def _qos():
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def run_subscriber(seconds: float) -> int:
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    from unitree_api.msg import Request

    rclpy.init()
    node = rclpy.create_node("bench_cadence_subscriber")
    node.create_subscription(Request, TOPIC, lambda _m: None, _qos())
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    end = time.monotonic() + seconds
    try:
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
    except (KeyboardInterrupt, ExternalShutdownException):  # SIGINT/SIGTERM: the end
        pass
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def measure(pub, msg, count: int, gap: float, busy: bool) -> dict:
    costs = []
    for _ in range(count):
        if gap > 0:
            deadline = time.perf_counter() + gap
            if not busy:
                time.sleep(gap)
            while time.perf_counter() < deadline:
                pass
        t = time.perf_counter()
        pub.publish(msg)
        costs.append(time.perf_counter() - t)
    us = np.array(costs) * 1e6
    return {"p50_us": round(float(np.percentile(us, 50)), 1), "p99_us": round(float(np.percentile(us, 99)), 1)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--role", choices=["bench", "subscriber"], default="bench")
    p.add_argument("--seconds", type=float, default=120.0)
    p.add_argument("--count", type=int, default=500, help="publishes per mode")
    p.add_argument("--transport", choices=["default", "udp"], default="default")
    a = p.parse_args(argv)
    if a.role == "subscriber":
        return run_subscriber(a.seconds)
    _isolate(a.transport)  # the subscriber inherits the domain and the transports
    import rclpy

    from unitree_api.msg import Request

    sub = subprocess.Popen([sys.executable, __file__, "--role", "subscriber", "--seconds",
                            str(30.0 + a.count * 0.06)], start_new_session=True)
    rclpy.init()
    node = rclpy.create_node("bench_cadence_publisher")
    pub = node.create_publisher(Request, TOPIC, _qos())
    try:
        deadline = time.monotonic() + 30.0
        while pub.get_subscription_count() == 0:
            if time.monotonic() > deadline or sub.poll() is not None:
                raise RuntimeError("the subscriber did not match")
            time.sleep(0.05)
        time.sleep(1.0)
        msg = Request()
        msg.header.identity.api_id = 1008
        msg.parameter = '{"x": 0.10000, "y": 0.20000, "z": 0.00000}'
        modes = {"back_to_back": (0.0, False), "sleep_20ms": (0.02, False), "busy_20ms": (0.02, True),
                 "sleep_2ms": (0.002, False)}
        results = {name: measure(pub, msg, a.count, gap, busy) for name, (gap, busy) in modes.items()}
    finally:
        sub.terminate()
        sub.wait(timeout=10)
        node.destroy_node()
        rclpy.try_shutdown()
    print(json.dumps({"benchmark": "publish_cadence", "transport": a.transport, "count": a.count,
                      "cpu_count": os.cpu_count(), "load_avg_1min": round(os.getloadavg()[0], 2),
                      "publish_cost": results}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
