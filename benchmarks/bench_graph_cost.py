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
import time
from collections.abc import Sequence
from pathlib import Path

ROLES = {"pripg_learner_node/train": "learner", "pripg_sim_node/sim": "sim", "pripg_planner_node/reap": "planner"}


TRAINING_THREAD = "learner_training_thread"


def _cpu_s(stat_path: str) -> tuple[int, float]:
    """(parent pid, CPU seconds: user + system) from a /proc stat file."""
    fields = Path(stat_path).read_text().rsplit(")", 1)[1].split()
    return int(fields[1]), (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def node_cpu_s(root: int) -> dict[str, float]:
    """CPU seconds (user + system) so far of each node process under `root` (the `ros2 run`
    of train and what it started), per role (ROLES, by command line), from Linux's /proc; and
    TRAINING_THREAD: the learner's main thread alone, the one that runs the training loop
    (part of "learner")."""
    parent, stat = {}, {}
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            parent[int(pid)], cpu = _cpu_s(f"/proc/{pid}/stat")
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        stat[int(pid)] = (cmdline, cpu)
    out: dict[str, float] = {}
    for pid, (cmdline, cpu) in stat.items():
        ancestor = pid
        while ancestor not in (root, 0, 1) and ancestor in parent:
            ancestor = parent[ancestor]
        role = next((r for key, r in ROLES.items() if key in cmdline), None)
        if ancestor == root and role is not None:
            out[role] = out.get(role, 0.0) + cpu
            if role == "learner":
                try:
                    out[TRAINING_THREAD] = _cpu_s(f"/proc/{pid}/task/{pid}/stat")[1]
                except OSError:
                    pass
    return out


def _last_env_steps(csv_path: Path) -> int | None:
    try:
        lines = csv_path.read_text().splitlines()
    except OSError:
        return None
    last = lines[-1].split(",", 1)[0] if len(lines) > 1 else ""
    return int(last) if last.isdigit() else None


def run_train(mode: str, args: argparse.Namespace, out: Path, domain: int,
              transports: str = "UDPv4", cpu_from_steps: int | None = None, graph_flags: Sequence[str] = (),
              plateau_steps: int | None = None) -> dict:
    """One `train` run; transports: FASTDDS_BUILTIN_TRANSPORTS ("DEFAULT": Fast DDS's shared
    memory and UDP, what `make train` uses; "UDPv4": UDP only, as the tests run); graph_flags:
    more train flags of a graph run (none: train's defaults); plateau_steps: --plateau-steps
    (default: half the run, so that P2P-SAC runs both immature and mature).
    cpu_from_steps (Linux): also the CPU time per vector step of each node process
    (cpu_ms_per_vector_step: learner, sim, planner) between the first train.csv row at or
    after that many env steps and the last row before the run ends."""
    ros2 = Path(sys.prefix) / "bin" / "ros2"
    argv = [str(ros2) if ros2.exists() else "ros2", "run", "pripg_learner_node", "train",
            "--backend", args.backend, "--num-envs", str(args.num_envs), "--steps", str(args.steps),
            "--plateau-steps", str(args.steps // 2 if plateau_steps is None else plateau_steps),
            "--eval-every", "0", "--no-progress",
            "--seed", "0", "--out", str(out), "--discovery-timeout", "1"]
    if mode == "in_process":
        argv.append("--in-process")
    else:
        argv += list(graph_flags)
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
           "FASTDDS_BUILTIN_TRANSPORTS": transports}
    samples: list[tuple[int, float, dict]] = []  # (env steps, time, node_cpu_s) at each new row
    with tempfile.TemporaryFile("w+") as err:
        proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=err, text=True, env=env)
        if cpu_from_steps is not None and sys.platform == "linux":
            while proc.poll() is None:
                steps = _last_env_steps(out / "train.csv")
                if steps is not None and steps >= cpu_from_steps and (not samples or steps != samples[-1][0]):
                    samples.append((steps, time.monotonic(), node_cpu_s(proc.pid)))
                time.sleep(0.05)  # rows come every ~0.5 s; a busier poll costs the cores it measures
        stdout, _ = proc.communicate(timeout=3600)
        err.seek(0)
        stderr = err.read()
    lines = [line for line in stdout.splitlines() if line.startswith("{")]
    if proc.returncode != 0 or not lines:
        raise RuntimeError(f"{mode} run failed ({proc.returncode}): {stderr[-2000:]}")
    summary = json.loads(lines[-1])
    result = {"env_steps": summary["env_steps"], "wall_time_s": summary["wall_time_s"],
              "env_steps_per_s": summary["env_steps"] / summary["wall_time_s"]}
    if len(samples) >= 2:
        (s0, t0, c0), (s1, t1, c1) = samples[0], samples[-1]
        vector_steps = (s1 - s0) / args.num_envs
        ms = {role: 1e3 * (c1[role] - c0.get(role, 0.0)) / vector_steps for role in c1}
        thread_ms = ms.pop(TRAINING_THREAD, None)
        result["cpu_ms_per_vector_step"] = ms
        result["cpu_measured_env_steps"] = s1 - s0
        result["wall_ms_per_vector_step"] = 1e3 * (t1 - t0) / vector_steps
        if thread_ms is not None:  # how busy the training loop's thread is over the same steps
            result["training_thread_cpu_ms_per_vector_step"] = thread_ms
            result["training_thread_busy"] = thread_ms / result["wall_ms_per_vector_step"]
    return result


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
