"""Sim-in-the-loop course: the deploy node drives the MuJoCo Go2 stand-in from random
lower-half spawns to the goal, with a checkpoint trained by `train`.

For each spawn (Arena.sample_spawns, seeded): start `ros2 run pripg_sim_node go2_standin
--backend mujoco --x X --y Y` (real time, OptiTrack-like poses), then `ros2 run
pripg_deploy_node go2 --policy P`, and watch the stand-in's state until the deploy node exits.
A spawn counts as reached when the deploy node exits 0 (goal reached, StopMove sent) with the
robot within the goal radius (+5 cm of coasting), never in contact with a cylinder or wall and
never fallen, and the last request the stand-in executed is a StopMove. Prints one JSON line per
spawn, then a JSON summary: wall_s runs from the deploy node's start to its exit (start-up,
the stop guard and the final StopMove's acknowledgement included), drive_s from the first Move
the stand-in executed to its first StopMove.

    .venv/bin/python benchmarks/bench_deploy_course.py --policy runs/<run>/checkpoints/policy_best.pt [--spawns 6]
        [--pose-rate 120] [--plot course.png]

--plot draws the stand-in's path of every spawn over the arena (plotting.plot_episodes),
coloured by outcome (reached, collided, fallen, other).

--pose-rate is the stand-in's pose rate: 120 Hz (Motive's default) keeps the deploy node on its
50 Hz timer, 100 Hz makes its default `--trigger auto` follow the poses.
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the graph harness (test tooling)

from graph_harness import ProcessManager, RosClient, isolate_ros_environment, reserve_domain_id  # noqa: E402


def run_spawn(policy: str, x: float, y: float, log_dir: Path, timeout: float,
              pose_rate: float) -> dict:
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    processes, ros = ProcessManager(log_dir), RosClient()
    try:
        states = ros.collect(String, "/go2_standin/state", QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE))
        processes.ros2_run("pripg_sim_node", "go2_standin", "--backend", "mujoco", "--standing", "--x", f"{x}", "--y", f"{y}",
                           "--pose-rate", f"{pose_rate}")
        ros.spin_until(lambda: bool(states), 40.0, "the stand-in")
        requests = ros.collect(String, "/go2_standin/requests", QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE))
        t0 = time.monotonic()
        deploy = processes.ros2_run("pripg_deploy_node", "go2", "--policy", policy, "--status-period", "0.5")
        status = ros.collect(String, "/pripg/deploy/status", QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        while deploy.alive() and time.monotonic() - t0 < timeout:
            ros.spin_for(0.1)
        ros.spin_for(0.5)
        statuses = [json.loads(m.data) for m in status]
        triggers = collections.Counter(s["trigger"] for s in statuses if s["state"] == "run")
        trace = [json.loads(m.data) for m in states]
        final = trace[-1]
        reqs = [json.loads(m.data) for m in requests]  # what the stand-in executed, with its clock
        moves = [r["t"] for r in reqs if r["api_id"] == 1008]
        stops = [r["t"] for r in reqs if r["api_id"] == 1003 and moves and r["t"] > moves[0]]
        return {"spawn": [round(x, 3), round(y, 3)], "exit_code": deploy.popen.poll(),
                "wall_s": round(time.monotonic() - t0, 2), "final": [round(final["x"], 3), round(final["y"], 3)],
                "goal_distance": round(math.hypot(final["x"], final["y"] - 2.8), 3),
                "collided": any(t["collided"] for t in trace), "fallen": any(t["fallen"] for t in trace),
                "drive_s": round(stops[0] - moves[0], 2) if stops else None,  # first Move to StopMove
                "last_request_stop": bool(reqs) and reqs[-1]["api_id"] == 1003,
                "status_while_running": dict(triggers),  # 2 Hz samples: what drove the cycles
                "path": [[t["x"], t["y"]] for t in trace]}  # the stand-in's positions (for --plot)
    finally:
        processes.stop_all()
        ros.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--policy", required=True)
    parser.add_argument("--spawns", type=int, default=6)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--timeout", type=float, default=90.0, help="seconds per spawn")
    parser.add_argument("--pose-rate", type=float, default=120.0, help="the stand-in's pose rate (Hz)")
    parser.add_argument("--plot", default=None, metavar="PNG", help="draw every spawn's path to this PNG")
    args = parser.parse_args()
    isolate_ros_environment(reserve_domain_id())
    from pripg_core.arena import Arena

    arena = Arena()
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, (x, y) in enumerate(arena.sample_spawns(np.random.default_rng(args.seed), args.spawns)):
            log_dir = Path(tmp) / f"spawn{i}"
            log_dir.mkdir()
            results.append(run_spawn(args.policy, float(x), float(y), log_dir, args.timeout,
                                     args.pose_rate))
            print(json.dumps({k: v for k, v in results[-1].items() if k != "path"}), flush=True)
    reached = [r for r in results if r["exit_code"] == 0 and r["goal_distance"] < arena.goal_radius + 0.05
               and not r["collided"] and not r["fallen"] and r["last_request_stop"]]
    if args.plot:
        from pripg_core.task import COLLISION, FALL, SUCCESS, TIMEOUT
        from pripg_learner_node.evaluation.plotting import plot_episodes

        outcomes = [SUCCESS if r in reached else COLLISION if r["collided"] else FALL if r["fallen"] else TIMEOUT
                    for r in results]
        plot_episodes(arena, [np.asarray(r["path"]) for r in results], args.plot, outcomes,
                      title=f"go2 --policy {Path(args.policy).name}: {len(reached)}/{len(results)} reached")
    print(json.dumps({"benchmark": "deploy_course", "policy": args.policy, "pose_rate_hz": args.pose_rate,
                      "spawns": len(results),
                      "reached_goal_without_collision": len(reached),
                      "mean_wall_s": float(np.mean([r["wall_s"] for r in reached])) if reached else None,
                      "mean_drive_s": float(np.mean([r["drive_s"] for r in reached])) if reached else None}))


if __name__ == "__main__":
    main()
