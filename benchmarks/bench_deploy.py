"""Deploy-node latency and loop jitter across processes, with a real 2x256 actor in the loop.

Three processes on one isolated ROS domain: a pose publisher (PoseStamped, sensor-data QoS,
header stamp = wall clock at publish), the deploy node (`ros2 run pripg_deploy_node go2
--trace`), and a listener (this process) on /api/sport/request and /pripg/deploy/trace. The
trace names, per command, the request id, the stamp and arrival time of the pose it used, the
cycle start and the publish time (wall clock, one machine, so the clocks agree).

Cases (--cases TRIGGER@POSE_HZ ...; the node's --trigger, the pose stream's rate):
  auto@100 (the default node with Motive at 100 Hz): the cycles follow the poses, every 2nd;
  auto@120 (Motive's default rate, not a multiple of 50 Hz): auto stays on the 50 Hz timer;
  timer@R / pose@R: the trigger forced (pose@120 runs at 60 Hz, see trigger.py).
The pose stand-in holds its deadlines by sleeping and then spinning the last
--publisher-spin-ms (a camera system's frame clock is far steadier than a sleeping process).
Reported (ms): pose_to_command = listener receipt of the command - publish time of the pose it
used (end to end; includes, in timer mode, the wait for the next 20 ms cycle: the pose sampling
wait, reported separately as sample_wait = cycle start - pose arrival); cycle_to_command =
receipt - cycle start (the node's own work: observation, policy, shaping, publish, transport);
compute = publish - cycle start; jitter = |interval between consecutive command receipts -
20 ms| (cross-process: it includes the listener's own wake-up); loop_jitter = the same for the
node's publish times (the control loop's own jitter), node_cycle_jitter for its cycle starts;
pose_stream_jitter = the same for the publish stamps of the poses the commands used (the
stream's own timing, which a cycle that follows the poses inherits); node_added_jitter =
|command interval - interval of their poses' stamps|; node_trigger = what drove the node's
cycles at the end (its status topic), node_trigger_switches = its log lines of each switch.

    python benchmarks/bench_deploy.py [--duration 15] [--cases auto@100 auto@120 ...]
        [--transport default|udp] [--executors single events] [--node-realtime-priority N]
        [--realtime-priority 0] [--policy P.pt] [--node-args='ARGS' ...]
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


def _isolate(transport: str | None) -> None:
    """One random domain, localhost only; `transport` sets Fast DDS's transports (None: as
    inherited, for the pose stand-in this process starts)."""
    os.environ.setdefault("ROS_DOMAIN_ID", str(random.Random(os.getpid()).randint(1, 101)))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["PYTHONUNBUFFERED"] = "1"
    if transport is not None:
        os.environ["FASTDDS_BUILTIN_TRANSPORTS"] = {"default": "DEFAULT", "udp": "UDPv4"}[transport]
    paths = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if sys.prefix not in paths:
        os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join([sys.prefix, *paths])


def set_fifo(priority: int) -> None:
    """SCHED_FIFO for this process (before rclpy.init, so the DDS threads inherit it)."""
    if priority > 0:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))


def run_pose_publisher(rate: float, duration: float, spin: float) -> int:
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
            deadline = t0 + k / rate
            if deadline - time.monotonic() > spin:
                time.sleep(deadline - time.monotonic() - spin)
            while time.monotonic() < deadline:
                pass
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
            realtime: int, pose_rate: float, spin: float, node_realtime: int | None,
            node_args: list[str] = ()) -> dict:
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray, String

    from unitree_api.msg import Request

    total = duration + warmup + 30.0  # the publisher outlives node start-up
    node_log = tempfile.TemporaryFile("w+")
    procs = [
        subprocess.Popen([sys.executable, __file__, "--role", "poses", "--rate", str(pose_rate),
                          "--duration", str(total), "--realtime-priority", str(realtime),
                          "--publisher-spin-ms", str(1e3 * spin)],
                         start_new_session=True),
        subprocess.Popen([str(Path(sys.prefix) / "bin" / "ros2"), "run", "pripg_deploy_node", "go2",
                          "--policy", str(policy), "--trace", "--trigger", mode, "--state-topic", "",
                          "--status-period", "1.0", "--executor", executor,
                          *([] if node_realtime is None else ["--realtime-priority", str(node_realtime)]),
                          *node_args],
                         start_new_session=True,
                         stdout=node_log, stderr=subprocess.STDOUT),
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
    status: list[dict] = []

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
    node.create_subscription(String, "/pripg/deploy/status",
                             lambda m: status.append(json.loads(m.data)), qos)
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
    node_log.seek(0)
    switches = [line.split("]: ", 1)[-1].strip() for line in node_log
                if "cycles follow the poses" in line or "cycles on the timer" in line]
    node_log.close()
    rows = [(recv[i], *traces[i]) for t, i in order if t >= t_cut and i in traces]
    if len(rows) < 10:
        raise RuntimeError(f"too few traced commands ({len(rows)})")
    return {
        "mode": mode, "executor": executor, "standins_realtime_priority": realtime,
        "node_realtime_priority": "node default (0)" if node_realtime is None else node_realtime,
        "pose_rate_hz": pose_rate, "node_args": list(node_args), "commands": len(rows),
        "node_trigger": status[-1].get("trigger") if status else None,
        "node_trigger_switches": switches,  # the node's log lines, warm-up included
        **command_stats(rows),
    }


def command_stats(rows: list) -> dict:
    """Latency and jitter (ms) of traced commands: rows of (receipt, pose stamp, pose arrival,
    cycle start, publish), wall clock s, in the order received (see the module docstring)."""
    r = np.array(rows)  # receipt, pose stamp, pose arrival, cycle start, publish
    intervals = np.diff(r[:, 0]) * 1e3
    cycles = np.diff(r[:, 3]) * 1e3
    publishes = np.diff(r[:, 4]) * 1e3
    e2e = (r[:, 0] - r[:, 1]) * 1e3
    stamp_intervals = np.diff(r[:, 1]) * 1e3
    return {
        "loop_rate_hz": round(1e3 / float(np.mean(intervals)), 2),
        "pose_to_command_ms": {"p50": pct(e2e, 50), "p99": pct(e2e, 99), "max": pct(e2e, 100)},
        "sample_wait_ms": {"p50": pct((r[:, 3] - r[:, 2]) * 1e3, 50), "p99": pct((r[:, 3] - r[:, 2]) * 1e3, 99)},
        "cycle_to_command_ms": {"p50": pct((r[:, 0] - r[:, 3]) * 1e3, 50),
                                "p99": pct((r[:, 0] - r[:, 3]) * 1e3, 99)},
        "compute_ms": {"p50": pct((r[:, 4] - r[:, 3]) * 1e3, 50), "p99": pct((r[:, 4] - r[:, 3]) * 1e3, 99)},
        "jitter_ms": {"p50": pct(np.abs(intervals - 20.0), 50), "p99": pct(np.abs(intervals - 20.0), 99),
                      "max": pct(np.abs(intervals - 20.0), 100)},
        "node_cycle_jitter_ms": {"p99": pct(np.abs(cycles - 20.0), 99)},
        "loop_jitter_ms": {"p50": pct(np.abs(publishes - 20.0), 50),
                           "p99": pct(np.abs(publishes - 20.0), 99),
                           "max": pct(np.abs(publishes - 20.0), 100)},
        "pose_stream_jitter_ms": {"p99": pct(np.abs(stamp_intervals - 20.0), 99)},
        "node_added_jitter_ms": {"p50": pct(np.abs(intervals - stamp_intervals), 50),
                                 "p99": pct(np.abs(intervals - stamp_intervals), 99)},
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--role", choices=["bench", "poses"], default="bench")
    p.add_argument("--rate", type=float, default=120.0)
    p.add_argument("--duration", type=float, default=15.0)
    p.add_argument("--warmup", type=float, default=2.0)
    p.add_argument("--cases", nargs="+", default=["auto@100", "auto@120", "auto@50", "auto@200"],
                   help="TRIGGER@POSE_HZ: the node's --trigger (auto|timer|pose), the pose rate")
    p.add_argument("--executors", nargs="+", choices=["single", "events"], default=["single"])
    p.add_argument("--publisher-spin-ms", type=float, default=1.0,
                   help="the pose stand-in spins this long before each deadline (0: sleep only)")
    p.add_argument("--realtime-priority", type=int, default=0,
                   help="SCHED_FIFO priority of the pose stand-in and the listener (CAP_SYS_NICE)")
    p.add_argument("--transport", choices=["default", "udp"], default="default",
                   help="Fast DDS transports: default (what ROS 2 uses out of the box: shared "
                   "memory between processes of one host, plus UDPv4) or udp (UDPv4 only, as the "
                   "test suite runs)")
    p.add_argument("--node-realtime-priority", type=int, default=None,
                   help="the deploy node's --realtime-priority (default: the node's own default)")
    p.add_argument("--policy", type=Path, help="policy file (default: a random 2x256 actor)")
    p.add_argument("--node-args", action="append", type=lambda s: s.split(), metavar="'ARGS'",
                   help="extra arguments of the deploy node, one quoted string per variant (repeat "
                   "the option); each case runs once per variant, e.g. --node-args='' "
                   "--node-args='--no-stop-guard'")
    a = p.parse_args(argv)
    cases = []
    for case in a.cases:
        mode, _, rate = case.partition("@")
        if mode not in ("auto", "timer", "pose") or not rate.replace(".", "", 1).isdigit():
            p.error(f"--cases {case}: need TRIGGER@POSE_HZ, TRIGGER auto|timer|pose")
        cases.append((mode, float(rate)))
    _isolate(a.transport if a.role == "bench" else None)
    set_fifo(a.realtime_priority)  # the pose stand-in and the listener alike
    if a.role == "poses":
        return run_pose_publisher(a.rate, a.duration, 1e-3 * a.publisher_spin_ms)
    with tempfile.TemporaryDirectory() as tmp:
        policy = a.policy
        if policy is None:
            from pripg_deploy_node.demo_policy import write_demo_policy

            policy = Path(tmp) / "random_2x256.pt"
            write_demo_policy(policy, random=True)
        variants = a.node_args or [[]]
        results = [measure(m, e, policy, a.duration, a.warmup, a.realtime_priority, r,
                           1e-3 * a.publisher_spin_ms, a.node_realtime_priority, v)
                   for m, r in cases for e in a.executors for v in variants]
    goals = {"latency_p99_ms": 5.0, "jitter_p99_ms": 2.0}
    out = {"benchmark": "deploy", "policy": str(a.policy or "random 2x256 actor (relu)"),
           "cpu_count": os.cpu_count(), "load_avg_1min": round(os.getloadavg()[0], 2),
           "publisher_spin_ms": a.publisher_spin_ms, "transport": a.transport,
           "goals": goals, "results": results}
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
