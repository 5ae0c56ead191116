"""Deploy-node latency and loop jitter across processes, with a real 2x256 actor in the loop.

Three processes on one isolated ROS domain: a pose publisher (PoseStamped, sensor-data QoS,
header stamp = wall clock at publish), the deploy node (`ros2 run pripg_deploy_node go2
--trace`), and a listener (this process) on /api/sport/request and /pripg/deploy/trace. The
trace names, per command, the request id, the stamp and arrival time of the pose it used, the
cycle start and the publish time (wall clock, one machine, so the clocks agree).

Modes:
  timer: the default node (50 Hz wall timer) with an OptiTrack-like 120 Hz pose stream
         (--timer-pose-rates: others, e.g. 240, where a pose waits at most 4.2 ms);
  pose:  --trigger pose (a cycle on each pose arrival, <= 50 Hz) with a 50 Hz pose stream
         (--pose-trigger-rates: others, e.g. 100 200), the case of a mocap rate that is a
         multiple of the control rate.
Reported (ms): pose_to_command = listener receipt of the command - publish time of the pose it
used (end to end; includes, in timer mode, the wait for the next 20 ms cycle: the pose sampling
wait, reported separately as sample_wait = cycle start - pose arrival); cycle_to_command =
receipt - cycle start (the node's own work: observation, policy, shaping, publish, transport);
compute = publish - cycle start; jitter = |interval between consecutive command receipts -
20 ms| (cross-process), and the node-side cycle-start jitter.

    python benchmarks/bench_deploy.py [--duration 15] [--modes timer pose]
        [--executors single events] [--realtime-priority 0] [--policy P.pt]
        [--pose-trigger-rates 50 100] [--timer-pose-rates 120 240]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _isolate() -> None:
    os.environ.setdefault("ROS_DOMAIN_ID", str(random.Random(os.getpid()).randint(1, 101)))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["FASTDDS_BUILTIN_TRANSPORTS"] = "UDPv4"
    os.environ["PYTHONUNBUFFERED"] = "1"
    paths = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if sys.prefix not in paths:
        os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join([sys.prefix, *paths])


def set_fifo(priority: int) -> None:
    """SCHED_FIFO for this process (before rclpy.init, so the DDS threads inherit it)."""
    if priority > 0:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))


def run_pose_publisher(rate: float, duration: float) -> int:
    """--role poses: a slow circle of radius 0.3 m about the origin, heading +90 deg."""
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import qos_profile_sensor_data

    rclpy.init()
    node = rclpy.create_node("bench_pose_publisher")
    pub = node.create_publisher(PoseStamped, "/vrpn_mocap/go2/pose", qos_profile_sensor_data)
    msg = PoseStamped()
    msg.header.frame_id = "world"
    msg.pose.orientation.z = msg.pose.orientation.w = math.sqrt(0.5)
    t0 = time.monotonic()
    k = 0
    try:
        while rclpy.ok() and time.monotonic() - t0 < duration:
            k += 1
            delay = t0 + k / rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            a = 0.2 * (time.monotonic() - t0)
            msg.pose.position.x, msg.pose.position.y = 0.3 * math.cos(a), 0.3 * math.sin(a)
            msg.header.stamp = node.get_clock().now().to_msg()
            pub.publish(msg)
    except KeyboardInterrupt:
        pass
    except Exception:  # rclpy's SIGINT handler invalidated the context mid-publish: the end
        if rclpy.ok():
            raise
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def pct(x: list[float] | np.ndarray, q: float) -> float | None:
    return round(float(np.percentile(x, q)), 3) if len(x) else None


def measure(mode: str, executor: str, policy: Path, duration: float, warmup: float,
            realtime: int = 0, pose_rate: float | None = None) -> dict:
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray
    from unitree_api.msg import Request

    if pose_rate is None:
        pose_rate = 120.0 if mode == "timer" else 50.0
    total = duration + warmup + 30.0  # the publisher outlives node start-up
    procs = [
        subprocess.Popen([sys.executable, __file__, "--role", "poses", "--rate", str(pose_rate),
                          "--duration", str(total), "--realtime-priority", str(realtime)],
                         start_new_session=True),
        subprocess.Popen([str(Path(sys.prefix) / "bin" / "ros2"), "run", "pripg_deploy_node", "go2",
                          "--policy", str(policy), "--trace", "--trigger", mode,
                          "--status-period", "5.0", "--executor", executor,
                          "--realtime-priority", str(realtime)], start_new_session=True,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL),
    ]
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("bench_listener", context=ctx)
    ex = EventsExecutor(context=ctx)
    ex.add_node(node)
    qos = QoSProfile(depth=500, reliability=ReliabilityPolicy.RELIABLE)
    recv: dict[int, float] = {}
    order: list[tuple[float, int]] = []
    traces: dict[int, list[float]] = {}

    def on_cmd(m):
        t = time.time()
        if m.header.identity.api_id == 1008:
            recv[m.header.identity.id] = t
            order.append((t, m.header.identity.id))

    def on_trace(m):
        d = list(m.data)
        traces[(int(d[0]) << 32) | int(d[1])] = d[2:]

    node.create_subscription(Request, "/api/sport/request", on_cmd, qos)
    node.create_subscription(Float64MultiArray, "/pripg/deploy/trace", on_trace, qos)
    try:
        deadline = time.monotonic() + 60.0
        while not order:
            if time.monotonic() > deadline or procs[1].poll() is not None:
                raise RuntimeError("the deploy node sent no Move")
            ex.spin_once(timeout_sec=0.05)
        t_start = time.monotonic() + warmup
        while time.monotonic() < t_start + duration:
            ex.spin_once(timeout_sec=0.05)
        t_cut = time.time() - duration
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(2)
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    rows = [(recv[i], *traces[i]) for t, i in order if t >= t_cut and i in traces]
    if len(rows) < 10:
        raise RuntimeError(f"too few traced commands ({len(rows)})")
    r = np.array(rows)  # receipt, pose stamp, pose arrival, cycle start, publish
    intervals = np.diff(r[:, 0]) * 1e3
    cycles = np.diff(r[:, 3]) * 1e3
    e2e = (r[:, 0] - r[:, 1]) * 1e3
    return {
        "mode": mode, "executor": executor, "realtime_priority": realtime,
        "pose_rate_hz": pose_rate, "commands": len(rows),
        "loop_rate_hz": round(1e3 / float(np.mean(intervals)), 2),
        "pose_to_command_ms": {"p50": pct(e2e, 50), "p99": pct(e2e, 99), "max": pct(e2e, 100)},
        "sample_wait_ms": {"p50": pct((r[:, 3] - r[:, 2]) * 1e3, 50), "p99": pct((r[:, 3] - r[:, 2]) * 1e3, 99)},
        "cycle_to_command_ms": {"p50": pct((r[:, 0] - r[:, 3]) * 1e3, 50),
                                "p99": pct((r[:, 0] - r[:, 3]) * 1e3, 99)},
        "compute_ms": {"p50": pct((r[:, 4] - r[:, 3]) * 1e3, 50), "p99": pct((r[:, 4] - r[:, 3]) * 1e3, 99)},
        "jitter_ms": {"p50": pct(np.abs(intervals - 20.0), 50), "p99": pct(np.abs(intervals - 20.0), 99),
                      "max": pct(np.abs(intervals - 20.0), 100)},
        "node_cycle_jitter_ms": {"p99": pct(np.abs(cycles - 20.0), 99)},
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--role", choices=["bench", "poses"], default="bench")
    p.add_argument("--rate", type=float, default=120.0)
    p.add_argument("--duration", type=float, default=15.0)
    p.add_argument("--warmup", type=float, default=2.0)
    p.add_argument("--modes", nargs="+", choices=["timer", "pose"], default=["timer", "pose"])
    p.add_argument("--executors", nargs="+", choices=["single", "events"], default=["single", "events"])
    p.add_argument("--realtime-priority", type=int, default=0,
                   help="SCHED_FIFO priority for all three processes (needs CAP_SYS_NICE)")
    p.add_argument("--policy", type=Path, help="policy file (default: a random 2x256 actor)")
    p.add_argument("--pose-trigger-rates", nargs="+", type=float, default=[50.0],
                   help="pose stream rates (Hz) for the pose mode; multiples of 50 Hz")
    p.add_argument("--timer-pose-rates", nargs="+", type=float, default=[120.0],
                   help="pose stream rates (Hz) for the timer mode")
    a = p.parse_args(argv)
    _isolate()
    set_fifo(a.realtime_priority)  # all three processes alike, so the measurement is fair
    if a.role == "poses":
        return run_pose_publisher(a.rate, a.duration)
    with tempfile.TemporaryDirectory() as tmp:
        policy = a.policy
        if policy is None:
            from pripg_deploy_node.demo_policy import write_demo_policy

            policy = Path(tmp) / "random_2x256.pt"
            write_demo_policy(policy, random=True)
        runs = [(m, e, r) for m in a.modes for e in a.executors
                for r in (a.pose_trigger_rates if m == "pose" else a.timer_pose_rates)]
        results = [measure(m, e, policy, a.duration, a.warmup, a.realtime_priority, r)
                   for m, e, r in runs]
    goals = {"latency_p99_ms": 5.0, "jitter_p99_ms": 2.0}
    out = {"benchmark": "deploy", "policy": str(a.policy or "random 2x256 actor (relu)"),
           "cpu_count": os.cpu_count(), "load_avg_1min": round(os.getloadavg()[0], 2),
           "goals": goals, "results": results}
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
