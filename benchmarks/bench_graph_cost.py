"""What the ROS 2 graph costs: env steps/s of `train` through the graph against `train
--in-process` (env and planner as Python objects), same settings, measured side by side.

Each round runs both modes once, alternating which goes first; the rate of a run is the
Runner's env steps over its training wall time (node start-up and discovery excluded, since
they are paid once per run). Prints JSON: per-round rates, the median ratio graph/in-process
(goal >= 0.8), and the settings.

    .venv/bin/python benchmarks/bench_graph_cost.py [--backend kinematic] [--steps 6000] [--rounds 3]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path


def run_train(mode: str, args: argparse.Namespace, out: Path, domain: int,
              transports: str = "UDPv4") -> dict:
    """One `train` run; transports: FASTDDS_BUILTIN_TRANSPORTS ("DEFAULT": Fast DDS's shared
    memory and UDP, what `make train` uses; "UDPv4": UDP only, as the tests run)."""
    ros2 = Path(sys.prefix) / "bin" / "ros2"
    argv = [str(ros2) if ros2.exists() else "ros2", "run", "pripg_learner_node", "train",
            "--backend", args.backend, "--num-envs", str(args.num_envs), "--steps", str(args.steps),
            "--plateau-steps", str(args.steps // 2), "--eval-every", "0", "--no-progress",
            "--seed", "0", "--out", str(out), "--discovery-timeout", "1"]
    if mode == "in_process":
        argv.append("--in-process")
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
           "FASTDDS_BUILTIN_TRANSPORTS": transports}
    proc = subprocess.run(argv, capture_output=True, text=True, env=env, timeout=3600)
    lines = [line for line in proc.stdout.splitlines() if line.startswith("{")]
    if proc.returncode != 0 or not lines:
        raise RuntimeError(f"{mode} run failed ({proc.returncode}): {proc.stderr[-2000:]}")
    summary = json.loads(lines[-1])
    return {"env_steps": summary["env_steps"], "wall_time_s": summary["wall_time_s"],
            "env_steps_per_s": summary["env_steps"] / summary["wall_time_s"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backend", default="kinematic", choices=["kinematic", "mujoco"])
    parser.add_argument("--num-envs", type=int, default=8)
    parser.add_argument("--steps", type=int, default=6000,
                        help="env steps per run (the first 2000 collect without updates)")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "57")))
    args = parser.parse_args()
    rounds = []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            order = ["in_process", "graph"] if r % 2 == 0 else ["graph", "in_process"]
            result = {mode: run_train(mode, args, Path(tmp) / f"{mode}-{r}", args.domain) for mode in order}
            result["ratio"] = result["graph"]["env_steps_per_s"] / result["in_process"]["env_steps_per_s"]
            rounds.append(result)
            print(f"round {r}: ratio {result['ratio']:.3f}", file=sys.stderr)
    ratios = [r["ratio"] for r in rounds]
    print(json.dumps({
        "benchmark": "graph_cost",
        "settings": vars(args),
        "rounds": rounds,
        "graph_over_in_process_median": statistics.median(ratios),
        "goal": ">= 0.8",
        "cpu_count": os.cpu_count(),
    }, indent=2))


if __name__ == "__main__":
    main()
