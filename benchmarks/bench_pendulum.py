"""Benchmark: our SAC on Gymnasium's Pendulum-v1 reaches mean return > -250 within 20k steps.

Trains SAC (pripg_learner_node.algorithms.sac, paper defaults: 2x256 ReLU, Adam 3e-4, batch 256,
gamma 0.99, Polyak 0.995, auto temperature) with the in-process Runner on a 1-env vector env,
evaluates the deterministic policy every --eval-every steps on 10 episodes, and prints JSON:
the learning curve (env steps, mean eval return), the final numbers, the first step at which
the mean return exceeded the threshold, and the wall time.

    python benchmarks/bench_pendulum.py [--steps 20000] [--seed 0] [--threads 1] [--out DIR]
"""

from __future__ import annotations

import argparse
import csv
import json
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

from pripg_learner_node.config import RunConfig  # noqa: E402
from pripg_learner_node.runners.runner import Runner, make_gym_vector_env  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=20_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--eval-every", type=int, default=2_000)
    p.add_argument("--learning-starts", type=int, default=1_000)
    p.add_argument("--threshold", type=float, default=-250.0)
    p.add_argument("--device", default="auto")
    p.add_argument("--out", default=None, help="run folder (default: a temporary one)")
    args = p.parse_args()
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="bench_pendulum_"))
    cfg = RunConfig(algo="sac", total_steps=args.steps, seed=args.seed, device=args.device,
                    num_envs=1, eval_every=args.eval_every, eval_episodes=10,
                    checkpoint_every=0, log_every=1_000, run_dir=str(out),
                    torch_threads=args.threads, progress=False, tensorboard=False)
    cfg.sac.learning_starts = args.learning_starts
    cfg.sac.buffer_capacity = max(args.steps, 1)
    env = make_gym_vector_env("Pendulum-v1", 1)
    eval_env = make_gym_vector_env("Pendulum-v1", 1)
    t0 = time.perf_counter()
    result = Runner(cfg, env, eval_env=eval_env).train()
    wall = time.perf_counter() - t0
    with open(out / "eval.csv", newline="") as f:
        curve = [(int(r["env_steps"]), float(r["mean_return"])) for r in csv.DictReader(f)]
    reached = next((s for s, ret in curve if ret > args.threshold), None)
    print(json.dumps({
        "benchmark": "sac_pendulum", "steps": args.steps, "seed": args.seed,
        "threads": args.threads, "threshold": args.threshold,
        "curve": [{"env_steps": s, "eval_mean_return": round(r, 1)} for s, r in curve],
        "final_eval_mean_return": curve[-1][1] if curve else None,
        "best_eval_mean_return": max(r for _, r in curve) if curve else None,
        "first_step_above_threshold": reached,
        "passed": curve[-1][1] > args.threshold if curve else False,
        "wall_time_s": round(wall, 1), "env_steps_per_s": round(args.steps / wall, 1),
        "run_dir": str(out), "interrupted": result["interrupted"],
    }, indent=2))


if __name__ == "__main__":
    main()
