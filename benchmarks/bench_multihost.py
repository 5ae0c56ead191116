"""Deploy latency and training throughput across network-namespace hosts, next to the same on one
host, in one run (JSON on stdout, and in --out).

Deploy (bench_deploy.py's measurement: its pose stand-in, its trace rows and command_stats): the
pose stand-in (bench_deploy.run_pose_publisher, --pose-rate Hz), the deploy node (`ros2 run
pripg_deploy_node go2 --trace`, --policy) and a listener (this script, --role listener: the
robot's side, with the receipt time of every Move and the node's trace of it) run
  loopback: all three in one namespace host, over its loopback;
  veth:     each on its own host (mocap, control, robot), joined by veth links to a bridge.
Every host runs the same DDS settings (netns.Lan.dds_env: discovery range SUBNET,
Fast DDS over UDPv4), so the difference is the links.

Training (`train`, kinematic backend, P2P-SAC with REAP, --num-envs envs): the sim and planner
nodes in namespace /b on host b and the learner on host a, next to the learner on host a
starting them itself (all on one host), in the order A B B A. Rate: env steps/s over the
train.csv intervals after learning_starts (bench_train_throughput.rate_after_learning_starts).
"veth_vs_loopback" pairs are [loopback, veth].

Needs root (network namespaces; netns says why not otherwise). Every namespace, veth
and bridge is removed at the end.

    sudo .venv/bin/python benchmarks/bench_multihost.py --out results/bench/multihost.json
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # graph harness, netns (test tooling)
import bench_deploy  # noqa: E402  (the pose stand-in and the latency statistics)
from bench_train_throughput import rate_after_learning_starts  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
ROS2 = [str(Path(sys.prefix) / "bin" / "ros2")] if (Path(sys.prefix) / "bin" / "ros2").exists() else ["ros2"]


# ---------------------------------------------------------------------------- listener role
def run_listener(out: Path, duration: float, warmup: float) -> int:
    """The robot's side: Moves (receipt time by request id), the node's trace, its status;
    --warmup s after the first Move it records for --duration s, then writes `out`."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray, String

    from unitree_api.msg import Request

    rclpy.init()
    node = rclpy.create_node("bench_multihost_listener")
    executor = EventsExecutor()
    executor.add_node(node)
    qos = QoSProfile(depth=500, reliability=ReliabilityPolicy.RELIABLE)
    order: list[tuple[float, int]] = []
    traces: dict[int, list[float]] = {}
    status: list[dict] = []

    def on_request(m) -> None:
        if m.header.identity.api_id == 1008:
            order.append((time.time(), m.header.identity.id))

    def on_trace(m) -> None:
        d = list(m.data)
        traces[(int(d[0]) << 32) | int(d[1])] = d[2:]

    node.create_subscription(Request, "/api/sport/request", on_request, qos)
    node.create_subscription(Float64MultiArray, "/pripg/deploy/trace", on_trace, qos)
    node.create_subscription(String, "/pripg/deploy/status", lambda m: status.append(json.loads(m.data)), qos)
    deadline = time.monotonic() + 90.0
    while not order:
        if time.monotonic() > deadline:
            print("bench_multihost listener: no Move within 90 s", file=sys.stderr)
            return 1
        executor.spin_once(timeout_sec=0.05)
    t_cut = time.time() + warmup
    end = time.monotonic() + warmup + duration
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    for _ in range(10):  # traces still in flight
        executor.spin_once(timeout_sec=0.02)
    rows = [(t, *traces[i]) for t, i in order if t >= t_cut and i in traces]
    out.write_text(json.dumps({"rows": rows, "trigger": status[-1].get("trigger") if status else None}))
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


# ---------------------------------------------------------------------------- processes
class Started:
    """Processes started inside hosts (own process groups); stop() ends them all."""

    def __init__(self, lan, log_dir: Path) -> None:
        self.lan, self.log_dir, self.procs = lan, log_dir, []

    def start(self, host: str, argv: list[str], name: str) -> subprocess.Popen:
        log = open(self.log_dir / f"{name}.log", "w")
        proc = subprocess.Popen(self.lan[host].wrap(argv), stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, env={**os.environ, **self.lan.dds_env(host)},
                                start_new_session=True)
        log.close()
        self.procs.append(proc)
        return proc

    def stop(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGINT)
        for proc in self.procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=5)
        self.procs.clear()

    def tail(self, name: str) -> str:
        return (self.log_dir / f"{name}.log").read_text(errors="replace")[-1500:]


def deploy_case(lan, hosts: dict[str, str], args: argparse.Namespace, tmp: Path, label: str) -> dict:
    """One deploy measurement with the roles on `hosts` (mocap, control, robot -> host)."""
    started = Started(lan, tmp)
    out = tmp / f"{label}-listener.json"
    try:
        listener = started.start(hosts["robot"], [sys.executable, __file__, "--role", "listener", "--out", str(out),
                                                  "--duration", str(args.duration), "--warmup", str(args.warmup)],
                                 f"{label}-listener")
        started.start(hosts["mocap"], [sys.executable, __file__, "--role", "poses", "--pose-rate",
                                       str(args.pose_rate)], f"{label}-poses")
        started.start(hosts["control"], [*ROS2, "run", "pripg_deploy_node", "go2", "--policy", str(args.policy),
                                         "--state-topic", "",
                                         "--trace", "--status-period", "1.0"], f"{label}-go2")
        try:
            rc = listener.wait(timeout=90 + args.warmup + args.duration + 30)
        except subprocess.TimeoutExpired:
            rc = None
        if rc != 0:
            raise RuntimeError(f"{label}: the listener failed ({rc}): {started.tail(f'{label}-listener')} | "
                               f"go2: {started.tail(f'{label}-go2')}")
    finally:
        started.stop()
    data = json.loads(out.read_text())
    if len(data["rows"]) < 10:
        raise RuntimeError(f"{label}: too few traced commands ({len(data['rows'])})")
    return {"case": label, "hosts": hosts, "pose_rate_hz": args.pose_rate, "commands": len(data["rows"]),
            "node_trigger": data["trigger"], **bench_deploy.command_stats(data["rows"])}


def train_case(lan, args: argparse.Namespace, tmp: Path, label: str, sim_host: str) -> dict:
    """`train` on host a; the sim and planner on `sim_host` (a: started by train itself)."""
    started = Started(lan, tmp)
    run = tmp / f"{label}-run"
    learning_starts = args.train_steps // 4
    flags = ["--backend", "kinematic", "--num-envs", str(args.num_envs), "--steps", str(args.train_steps),
             "--eval-every", "0", "--no-progress", "--seed", "0", "--out", str(run), "--discovery-timeout", "5",
             "--set", f"sac.learning_starts={learning_starts}", "--set", f"log_every={args.train_steps // 16}"]
    try:
        if sim_host != "a":
            ns = ["--ros-args", "-r", "__ns:=/b"]
            started.start(sim_host, [*ROS2, "run", "pripg_sim_node", "sim", "--backend", "kinematic",
                                     "--num-envs", str(args.num_envs), *ns], f"{label}-sim")
            started.start(sim_host, [*ROS2, "run", "pripg_planner_node", "reap", *ns], f"{label}-reap")
            flags += ["--sim-namespaces", "/b", "--discovery-timeout", "30"]
        learner = started.start("a", [*ROS2, "run", "pripg_learner_node", "train", *flags], f"{label}-train")
        try:
            rc = learner.wait(timeout=600)
        except subprocess.TimeoutExpired:
            rc = None
        if rc != 0:
            raise RuntimeError(f"{label}: train failed ({rc}): {started.tail(f'{label}-train')}")
    finally:
        started.stop()
    lines = [ln for ln in (tmp / f"{label}-train.log").read_text().splitlines() if ln.startswith("{")]
    summary = json.loads(lines[-1])
    return {"case": label, "sim_and_planner_host": sim_host, "learner_host": "a", "num_envs": args.num_envs,
            "env_steps": summary["env_steps"], "learning_starts": learning_starts,
            "planner_unanswered_steps": summary.get("planner_unanswered_steps"),
            **rate_after_learning_starts(run, learning_starts)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--role", choices=["bench", "listener", "poses"], default="bench")
    p.add_argument("--out", type=Path, default=None, help="also write the JSON here (listener: its rows)")
    p.add_argument("--duration", type=float, default=10.0, help="deploy: seconds measured per case")
    p.add_argument("--warmup", type=float, default=2.0, help="deploy: seconds after the first Move not measured")
    p.add_argument("--pose-rate", type=float, default=100.0, help="deploy: mocap rate (Hz)")
    p.add_argument("--policy", type=Path, default=REPO / "tests" / "data" / "trained_policy.pt")
    p.add_argument("--train-steps", type=int, default=4000, help="training: env steps per run")
    p.add_argument("--num-envs", type=int, default=8, help="training: envs of the sim node")
    a = p.parse_args(argv)
    if a.role == "listener":
        return run_listener(a.out, a.duration, a.warmup)
    if a.role == "poses":  # bench_deploy's pose stand-in, with this host's DDS settings
        return bench_deploy.run_pose_publisher(a.pose_rate, 600.0, 1e-3)

    import netns
    from graph_harness import reserve_domain_id

    why = netns.unavailable()
    if why is not None:
        print(f"bench_multihost: error: network namespaces unavailable: {why}", file=sys.stderr)
        return 2
    os.environ["ROS_DOMAIN_ID"] = str(reserve_domain_id())
    os.environ["PYTHONUNBUFFERED"] = "1"
    prefixes = [x for x in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if x]
    if sys.prefix not in prefixes:
        os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join([sys.prefix, *prefixes])
    load = [round(os.getloadavg()[0], 2)]
    with tempfile.TemporaryDirectory() as tmp_name, netns.Lan.create(["solo", "mocap", "control", "robot"]) as lan:
        tmp = Path(tmp_name)
        deploy = [deploy_case(lan, {"mocap": "solo", "control": "solo", "robot": "solo"}, a, tmp, "loopback"),
                  deploy_case(lan, {"mocap": "mocap", "control": "control", "robot": "robot"}, a, tmp, "veth")]
        multicast = lan.multicast_works()
    with tempfile.TemporaryDirectory() as tmp_name, netns.Lan.create(["a", "b"]) as lan:
        tmp = Path(tmp_name)
        order = [("one_host", "a"), ("sim_on_other_host", "b")]
        order += order[::-1]  # A B B A: a first run's one-off costs (a kernel build) fall on both
        training = [train_case(lan, a, tmp, f"{label}-{k}", host) for k, (label, host) in enumerate(order)]
    load.append(round(os.getloadavg()[0], 2))

    def mean_rate(host: str) -> float:
        rates = [t["env_steps_per_s"] for t in training if t["sim_and_planner_host"] == host]
        return sum(rates) / len(rates)

    pick = lambda k, field, q: deploy[k][field][q]  # noqa: E731
    out = {"benchmark": "multihost", "cpu_count": os.cpu_count(), "load_avg_1min_start_end": load,
           "dds": {"discovery_range": "SUBNET", "transport": "UDPv4", "multicast_across_bridge": multicast},
           "policy": str(a.policy.relative_to(REPO) if a.policy.is_relative_to(REPO) else a.policy),
           "deploy": deploy, "training": training,
           "veth_vs_loopback": {"pose_to_command_p50_ms": [pick(0, "pose_to_command_ms", "p50"),
                                                           pick(1, "pose_to_command_ms", "p50")],
                                "pose_to_command_p99_ms": [pick(0, "pose_to_command_ms", "p99"),
                                                           pick(1, "pose_to_command_ms", "p99")],
                                "loop_jitter_p99_ms": [pick(0, "loop_jitter_ms", "p99"),
                                                       pick(1, "loop_jitter_ms", "p99")]},
           "training_env_steps_per_s": {"one_host": round(mean_rate("a"), 1),
                                        "sim_on_other_host": round(mean_rate("b"), 1)},
           "sim_on_other_host_vs_one_host": round(mean_rate("b") / mean_rate("a"), 3)}
    text = json.dumps(out, indent=2)
    print(text)
    if a.out is not None:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
