#!/usr/bin/env python3
"""Regenerate the paper's Table I and training-curve figure on this machine.

Trains every (algorithm, seed) of the protocol with `ros2 run pripg_learner_node train
--in-process` (the same learner as the graph, without ROS, so several runs share the cores),
then evaluates each run's best policy and REAP alone on the same spawns of the MuJoCo Go2 arena,
and writes into --out:

    table1.csv, table1.md        mean +- std over seeds: success %, crash %, path optimality,
                                 runtime (s), average velocity (m/s) of each run's best policy
                                 on fresh spawns, and the success % of the run's last
                                 periodic evaluation (the policy at the end of training)
    training_curves.png          episodic reward and success rate vs env steps (mean +- std)
    runs/<algo>-s<seed>/         the run folders (a rerun skips finished runs, and evaluations
                                 whose policy did not change: table1_eval.json)
    planner/gap_curves.png       the planner's anytime curve (gap to OSQP vs budget and t_cpu)
    planner/result.json          and the rest of benchmarks/bench_planner.py (feasibility,
                                 throughput against OSQP, single-integrator closed loop; REAP
                                 on the MuJoCo Go2 is the REAP row of the table); skipped on a
                                 rerun once written
    protocol.json                what was run, on which machine, and how long each invocation
                                 took (earlier invocations are kept: a rerun takes seconds)

    .venv/bin/python scripts/reproduce_results.py --protocol cpu      # this 2-core CPU
    .venv/bin/python scripts/reproduce_results.py --protocol paper    # 1M steps, 5 seeds
    .venv/bin/python scripts/reproduce_results.py --protocol smoke    # minutes: checks the pipeline
"""

from __future__ import annotations

import argparse
import concurrent.futures
import csv
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROTOCOLS = {
    # steps per run, seeds, evaluation episodes per run, plateau/anneal (P2P-SAC)
    "smoke": dict(steps=6_000, seeds=[0], episodes=8, plateau=3_000, anneal=1_000, eval_every=3_000),
    # sized to a 2-core CPU: 12 runs of 150k steps, two at a time (44-57 min there, plus ~5 min
    # for the planner benchmark); P2P-SAC still passes through all three phases of the
    # maturity schedule (T_p + T_d = 60k)
    "cpu": dict(steps=150_000, seeds=[0, 1, 2], episodes=32, plateau=40_000, anneal=20_000, eval_every=25_000),
    "paper": dict(steps=1_000_000, seeds=[0, 1, 2, 3, 4], episodes=100, plateau=100_000, anneal=0,
                  eval_every=50_000),
}
ALGOS = ["p2p_sac", "accel_sac", "sac", "ppo"]
METRICS = ["success_rate", "crash_rate", "path_optimality", "runtime_s", "average_velocity"]
LABELS = {"p2p_sac": "P2P-SAC", "accel_sac": "Accelerated SAC", "sac": "SAC", "ppo": "PPO", "reap": "REAP"}
PAPER = {"p2p_sac": "100 / 0 / 1.060", "accel_sac": "35 / 65 / 1.100", "reap": "100 / 0 / 1.10",
         "sac": "0 / - / -", "ppo": "0 / - / -"}


def train_run(algo: str, seed: int, proto: dict, out: Path, backend: str) -> dict:
    run = out / "runs" / f"{algo}-s{seed}"
    done = run / "summary.json"
    if done.exists():
        return json.loads(done.read_text())
    if run.exists():  # an unfinished run: resume it exactly
        argv = ["--resume", str(run)]
    else:
        argv = ["--algo", algo, "--seed", str(seed), "--backend", backend, "--steps", str(proto["steps"]),
                "--plateau-steps", str(proto["plateau"]), "--anneal-steps", str(proto["anneal"]),
                "--eval-every", str(proto["eval_every"]), "--out", str(run)]
    ros2 = Path(sys.prefix) / "bin" / "ros2"
    cmd = [str(ros2) if ros2.exists() else "ros2", "run", "pripg_learner_node", "train", "--in-process",
           "--no-progress", "--torch-threads", "1", *argv]
    t0 = time.time()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    lines = [line for line in proc.stdout.splitlines() if line.startswith("{")]
    if proc.returncode != 0 or not lines:
        raise RuntimeError(f"{algo} seed {seed} failed: {proc.stderr.strip().splitlines()[-1:]}")
    summary = json.loads(lines[-1]) | {"wall_s": time.time() - t0}
    done.write_text(json.dumps(summary, indent=2))
    return summary


def evaluate_policy(path: Path, episodes: int, seed: int, backend: str) -> dict:
    import torch

    from pripg_learner_node.checkpoint import load_policy
    from pripg_learner_node.evaluation import evaluate
    from pripg_sim_node.vector_env import make_vector_env

    actor, _ = load_policy(path)
    env = make_vector_env(backend, 8, seed=seed)

    def act(obs):
        with torch.no_grad():
            return actor.act_deterministic(torch.as_tensor(obs, dtype=torch.float32)).numpy()
    return evaluate(act, env, episodes, seed=seed).summary()


def evaluate_reap(episodes: int, seed: int, backend: str) -> dict:
    from pripg_learner_node.evaluation import evaluate_planner
    from pripg_planner_node.reap import ReapPlanner
    from pripg_sim_node.vector_env import make_vector_env

    env = make_vector_env(backend, 8, seed=seed)
    return evaluate_planner(ReapPlanner(env.arena), env, episodes, seed=seed).summary()


DIGITS = {"success_rate": 1, "crash_rate": 1, "path_optimality": 3, "runtime_s": 2, "average_velocity": 3,
          "final_eval_success": 1}


def planner_benchmark(out: Path, quick: bool) -> float | None:
    """benchmarks/bench_planner.py --out OUT (the anytime curve), unless OUT has its result;
    returns its wall time in seconds, or None when skipped."""
    if (out / "result.json").exists() and (out / "gap_curves.png").exists():
        return None
    t0 = time.time()
    cmd = [sys.executable, str(ROOT / "benchmarks" / "bench_planner.py"), "--out", str(out)]
    subprocess.run(cmd + (["--quick"] if quick else []), check=True, stdout=subprocess.DEVNULL)
    return round(time.time() - t0, 1)


def cached(path: Path, key: dict, compute) -> dict:
    """compute() once per key: a rerun reuses an evaluation whose inputs did not change."""
    if path.exists():
        stored = json.loads(path.read_text())
        if stored.get("key") == key:
            return stored["result"]
    result = compute()
    path.write_text(json.dumps({"key": key, "result": result}, indent=2))
    return result


def final_eval_success(run: Path) -> float:
    """Deterministic success % of the run's last periodic evaluation (the policy at the end of
    training, where Table I's columns use the best checkpoint)."""
    with open(run / "eval.csv") as f:
        rows = list(csv.DictReader(f))
    return float(rows[-1]["success_rate"]) if rows else float("nan")


def mean_std(values: list[float], digits: int) -> str:
    vals = [v for v in values if v == v]  # NaN where no episode succeeded
    if not vals:
        return "-"
    m = statistics.fmean(vals)
    s = statistics.stdev(vals) if len(vals) > 1 else 0.0
    return f"{m:.{digits}f} ± {s:.{digits}f}"


def write_table(rows: dict[str, list[dict]], out: Path) -> None:
    with open(out / "table1.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["method", "seed", *METRICS, "final_eval_success"])
        for method, results in rows.items():
            for r in results:
                w.writerow([method, r["seed"], *[r[m] for m in METRICS], r.get("final_eval_success", "")])
    lines = ["| method | success % | crash % | path optimality | runtime (s) | avg. velocity (m/s) "
             "| success % of the last policy | paper (success / crash / path) |",
             "|---|---|---|---|---|---|---|---|"]
    for method, results in rows.items():
        cells = [mean_std([r[m] for r in results], DIGITS[m]) for m in METRICS]
        cells.append(mean_std([r["final_eval_success"] for r in results if "final_eval_success" in r],
                              DIGITS["final_eval_success"]))
        lines.append(f"| {LABELS[method]} | " + " | ".join(cells) + f" | {PAPER.get(method, '-')} |")
    (out / "table1.md").write_text("\n".join(lines) + "\n")


def plot_curves(out: Path, algos: list[str], seeds: list[int]) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, (ax_r, ax_s) = plt.subplots(1, 2, figsize=(11, 4))
    for algo in algos:
        for ax, group, column in ((ax_r, "train", "episode/return"), (ax_s, "eval", "success_rate")):
            curves = []
            for seed in seeds:
                path = out / "runs" / f"{algo}-s{seed}" / f"{group}.csv"
                if path.exists():
                    with open(path) as f:
                        data = [(float(r["env_steps"]), float(r[column])) for r in csv.DictReader(f)
                                if r.get(column) not in (None, "", "nan")]
                    if data:
                        curves.append(np.array(data))
            if not curves:
                continue
            grid = np.unique(np.concatenate([c[:, 0] for c in curves]))
            ys = np.array([np.interp(grid, c[:, 0], c[:, 1]) for c in curves])
            m, s = ys.mean(0), ys.std(0)
            ax.plot(grid, m, label=LABELS[algo])
            ax.fill_between(grid, m - s, m + s, alpha=0.2)
    ax_r.set(xlabel="env steps", ylabel="episodic reward (last 100 episodes)")
    ax_s.set(xlabel="env steps", ylabel="deterministic eval success (%)", ylim=(-5, 105))
    ax_s.legend()
    fig.tight_layout()
    fig.savefig(out / "training_curves.png", dpi=120)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--protocol", choices=sorted(PROTOCOLS), default="cpu")
    p.add_argument("--algos", nargs="*", choices=ALGOS, default=ALGOS,
                   help="learners to train and evaluate (none: evaluate REAP alone)")
    p.add_argument("--seeds", nargs="+", type=int, default=None, help="override the protocol's seeds")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                   help="training runs in parallel (default: one per core)")
    p.add_argument("--backend", choices=["mujoco", "kinematic"], default="mujoco")
    p.add_argument("--out", default=None, help="default results/<protocol>")
    args = p.parse_args()
    proto = dict(PROTOCOLS[args.protocol])
    seeds = args.seeds if args.seeds is not None else proto["seeds"]
    out = Path(args.out or f"results/{args.protocol}")
    (out / "runs").mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    jobs = [(a, s) for a in args.algos for s in seeds]
    run_wall: dict[str, float] = {}  # each run's own training wall time (from its summary)
    with concurrent.futures.ThreadPoolExecutor(max_workers=args.jobs) as pool:
        futures = {pool.submit(train_run, a, s, proto, out, args.backend): (a, s) for a, s in jobs}
        for future in concurrent.futures.as_completed(futures):
            a, s = futures[future]
            summary = future.result()
            run_wall[f"{a}-s{s}"] = round(summary["wall_s"], 1)
            print(f"trained {a} seed {s}: {summary['env_steps']} steps, best eval "
                  f"{(summary.get('best_eval') or {}).get('success_rate')} % success", file=sys.stderr)
    train_s = time.time() - t0
    rows: dict[str, list[dict]] = {}
    for a in args.algos:
        for s in seeds:
            run = out / "runs" / f"{a}-s{s}"
            policy = run / "checkpoints" / "policy_best.pt"
            if not policy.exists():
                policy = policy.with_name("policy_last.pt")
            key = {"policy": str(policy), "mtime": policy.stat().st_mtime, "episodes": proto["episodes"],
                   "seed": 50_000 + s, "backend": args.backend}
            result = cached(run / "table1_eval.json", key,
                            lambda: evaluate_policy(policy, proto["episodes"], 50_000 + s, args.backend))
            rows.setdefault(a, []).append(result | {"seed": s, "final_eval_success": final_eval_success(run)})
    rows["reap"] = []
    for s in seeds:
        key = {"episodes": proto["episodes"], "seed": 50_000 + s, "backend": args.backend}
        result = cached(out / "runs" / f"reap_eval_s{s}.json", key,
                        lambda: evaluate_reap(proto["episodes"], 50_000 + s, args.backend))
        rows["reap"].append(result | {"seed": s})
    write_table(rows, out)
    if args.algos:
        plot_curves(out, args.algos, seeds)
    eval_s = time.time() - t0 - train_s
    planner_s = planner_benchmark(out / "planner", quick=args.protocol == "smoke")
    record = {"started": time.strftime("%Y-%m-%dT%H:%M:%S", time.localtime(t0)),
              "train_wall_s": round(train_s, 1), "eval_wall_s": round(eval_s, 1),
              "planner_benchmark_wall_s": planner_s, "total_wall_s": round(time.time() - t0, 1),
              "run_wall_s": run_wall}  # each run's own training time (cached runs: as trained)
    path = out / "protocol.json"
    previous = json.loads(path.read_text()).get("invocations", []) if path.exists() else []
    path.write_text(json.dumps({
        "protocol": args.protocol, **proto, "seeds": seeds, "algos": args.algos, "backend": args.backend,
        "jobs": args.jobs,
        # every invocation, oldest first: one from scratch trains everything; a rerun that
        # skips finished runs and evaluations takes seconds
        "invocations": [*previous, record],
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version()},
    }, indent=2))
    print((out / "table1.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
