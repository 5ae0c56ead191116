"""Training throughput against what two cores allow, all measured side by side in one run.

1. The parts of a vector step (planner, update, env step, act), timed one after the other in
   this process with the Runner of `train --in-process`, past learning_starts.
2. The two-core bound: max(sum / 2, update, env step, planner) per vector step.
3. Short `train --in-process` and `train` (through the graph, as `make train` runs it) runs,
   their rates from train.csv after learning_starts, as ratios to the bound (in_process_vs_bound,
   graph_vs_bound; *_in_run against the bound from the run's own time/ columns), and on Linux
   the CPU time per vector step of each process (cpu_ms_per_vector_step).
4. reap_vs_sim_step and p2p_update_vs_sac (P2P-SAC's update over plain SAC's, immature and
   mature, with the matmul FLOP ratio of the two for reference).
`goals` holds the issue's goals against this run's figures; docs/results.md explains each
field. The load average at the start and the end is part of the JSON.

    .venv/bin/python benchmarks/bench_train_throughput.py --out results/bench/train_throughput.json
    .venv/bin/python benchmarks/bench_train_throughput.py --smoke     # ~1 min, small sizes
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import shlex
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # graph harness, netns (test tooling)
from bench_graph_cost import run_train  # noqa: E402  (the same `train` invocation)
from bench_sac_update import gate_flops, update_flops  # noqa: E402  (the matmul FLOP counts)

GOALS = {"reap_vs_sim_step": ("<=", 0.5), "p2p_update_vs_sac": ("<=", 1.1),
         "graph_vs_bound": (">=", 0.8), "graph_vs_bound_in_run": (">=", 0.8)}


def train_flags(args: argparse.Namespace, out: Path) -> list[str]:
    return ["--backend", args.backend, "--num-envs", str(args.num_envs), "--seed", "0",
            "--algo", args.algo, "--out", str(out), "--no-progress", "--in-process"]


class Timed:
    """Wraps a callable and keeps the wall time of every call while `on`."""

    def __init__(self, fn) -> None:
        self.fn, self.times, self.on = fn, [], False

    def __call__(self, *a, **kw):
        if not self.on:
            return self.fn(*a, **kw)
        t0 = time.perf_counter()
        out = self.fn(*a, **kw)
        self.times.append(time.perf_counter() - t0)
        return out

    def median_ms(self) -> float:
        return 1e3 * statistics.median(self.times)


def time_parts(args: argparse.Namespace, run_dir: Path) -> tuple[dict, dict, Callable[[], float]]:
    """Runner.step of `train --in-process` with its parts timed (see the module docstring):
    (ms per vector step of each part, their sum, the whole step, the alternating update
    timings; what ran: kernels, step counts; a function that times the update again, median
    ms of 5 x --updates-per-round updates of the same agent on the same replay contents)."""
    from pripg_learner_node import train_node
    from pripg_learner_node.runners.runner import make_agent

    flags = train_node.build_parser().parse_args(train_flags(args, run_dir))
    configs = train_node.resolve_configs(flags)
    runner = train_node._in_process(configs, flags)  # the Runner that `train --in-process` runs
    config = runner.config
    config.update_thread = False  # each part on its own, one after the other on this thread
    runner.obs, _ = runner.env.reset(seed=config.seed)
    agent, env = runner.agent, runner.env
    parts = {"planner": Timed(runner.planner_fn), "update": Timed(agent.update),
             "env_step": Timed(env.step), "act": Timed(agent.act)}
    runner.planner_fn, agent.update, env.step, agent.act = (
        parts["planner"], parts["update"], parts["env_step"], parts["act"])
    observed = []
    observe = agent.observe
    agent.observe = lambda batch: (observed.append(batch), observe(batch))[1]
    warmup = max(args.warmup_steps, config.sac.learning_starts + 100 * runner.num_envs)
    while runner.env_steps < warmup:
        runner.step()
    steps = []
    for t in parts.values():
        t.on = True
    for _ in range(args.parts_steps):
        t0 = time.perf_counter()
        runner.step()
        steps.append(time.perf_counter() - t0)
    for t in parts.values():
        t.on = False
    result = {name: t.median_ms() for name, t in parts.items()}
    result["sum"] = sum(result[k] for k in parts)
    result["runner_step"] = 1e3 * statistics.median(steps)
    from pripg_planner_node.reap import ReapPlanner

    reap_kernel = ("python" if ReapPlanner(env.arena, configs.sections["reap"]).kernel is None
                   else "compiled")
    # plain SAC's update on the same replay contents, alternating with the chosen algorithm's
    sac_config = type(config).from_dict({**config.to_dict(), "algo": "sac"})
    sac = make_agent(sac_config, runner.obs_dim, runner.action_dim, env.single_action_space.low,
                     env.single_action_space.high, runner.num_envs)
    for batch in observed:
        sac.observe(batch)

    def round_s(fn) -> float:  # seconds per update over one round of --updates-per-round
        t0 = time.perf_counter()
        for _ in range(args.updates_per_round):
            fn()
        return (time.perf_counter() - t0) / args.updates_per_round

    def alternate() -> tuple[float, float]:
        chosen, plain = [], []
        for _ in range(args.update_rounds):
            chosen.append(round_s(parts["update"].fn))
            plain.append(round_s(sac.update))
        return 1e3 * statistics.median(chosen), 1e3 * statistics.median(plain)

    result["update_alternating"], result["sac_update_alternating"] = alternate()
    schedule = getattr(agent, "schedule", None)
    immature = None if schedule is None else schedule.state_dict()
    if schedule is not None and hasattr(agent, "maturity"):
        # the same agent once its schedule has run out (M_t = 1: P2P-SAC's gate evaluates
        # min_j Q_j(s, u_dagger), one more critic forward per update), the same replay contents
        schedule.load_state_dict({**schedule.state_dict(),
                                  "t": schedule.config.plateau_steps + schedule.config.anneal_steps + 1})
        assert agent.maturity == 1
        result["update_alternating_mature"], result["sac_update_alternating_mature"] = alternate()
        schedule.load_state_dict(immature)  # as at the timed steps, for update_again

    def update_again() -> float:
        return 1e3 * statistics.median(round_s(parts["update"].fn) for _ in range(5))

    sizes = {"batch": config.sac.batch_size, "obs": agent.obs_dim, "act": agent.action_dim,
             "hidden": tuple(config.network.hidden_sizes)}
    info = {"matmul_gflop_sac_update": update_flops(**sizes) / 1e9,
            "matmul_gflop_gate": gate_flops(**sizes) / 1e9,
            "reap_kernel": reap_kernel, "update_kernel": getattr(agent, "update_kernel_in_use", None),
            "env_steps_before_timing": int(warmup), "learning_starts": int(config.sac.learning_starts),
            "timed_vector_steps": int(args.parts_steps)}
    env.close()
    return result, info, update_again


PARTS = ("planner", "update", "env_step", "act")


def two_core_bound(parts: dict, **now: float) -> float:
    """max(sum / 2, update, env step, planner) in ms per vector step; keyword arguments replace
    parts' times (the update timed again later, the parts as a run measured them)."""
    t = {part: now.get(part, parts[part]) for part in PARTS}
    return max(sum(t.values()) / 2, t["update"], t["env_step"], t["planner"])


IN_RUN = {"update": "time/update_ms", "act": "time/act_ms", "planner": "time/planner_ms"}


def parts_in_run(run_dir: Path, learning_starts: int) -> dict:
    """The parts as a `train` run measured them (its train.csv time/ columns, step_times.py):
    medians over the rows whose interval lies wholly after learning_starts, ms per vector step.
    The env's part through the graph is the learner's wait for the sims (time/env_ms), not
    their step: it is reported as env_wait and not used for the bound."""
    after = [row for _, row in rows_after(run_dir, learning_starts)]
    out = {part: statistics.median(float(row[key]) for row in after) for part, key in IN_RUN.items()
           if after and row_has(after, key)}
    if after and row_has(after, "time/env_ms"):
        out["env_wait"] = statistics.median(float(row["time/env_ms"]) for row in after)
    return out


def row_has(rows: list[dict], key: str) -> bool:
    return all(row.get(key) not in (None, "") for row in rows)


def rows_after(run_dir: Path, learning_starts: int) -> list[tuple[int, dict]]:
    """The train.csv rows whose interval lies wholly after learning_starts, each with the env
    steps of the row before it (0 for the first)."""
    with open(run_dir / "train.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    prevs = [0] + [int(r["env_steps"]) for r in rows[:-1]]
    return [(prev, row) for prev, row in zip(prevs, rows) if prev >= learning_starts]


def rate_after_learning_starts(run_dir: Path, learning_starts: int) -> dict:
    """Env steps/s over the train.csv intervals that lie wholly after learning_starts."""
    steps = time_s = 0.0
    for prev, row in rows_after(run_dir, learning_starts):
        rate = float(row.get("rate/env_steps_per_s") or 0.0)
        if rate > 0:
            steps += int(row["env_steps"]) - prev
            time_s += (int(row["env_steps"]) - prev) / rate
    if steps == 0:
        raise RuntimeError(f"{run_dir}: no train.csv interval after learning_starts "
                           f"{learning_starts}: use more --train-steps")
    return {"env_steps_measured": int(steps), "env_steps_per_s": steps / time_s}


def time_training(args: argparse.Namespace, tmp: Path, learning_starts: int, domain: int,
                  parts: dict, update_now: Callable[[], float]) -> dict:
    """`train --in-process` and `train` through the graph, --train-steps each, --rounds times
    (alternating which goes first); update_now() times the update (ms) just before each run,
    for the bound then; each run's own parts (parts_in_run) give the bound in the run."""
    modes = {"in_process": [], "graph": shlex.split(args.graph_flags)}
    if args.compare_flags is not None:
        modes["graph_compare"] = shlex.split(args.compare_flags)
    out: dict[str, list] = {mode: [] for mode in modes}
    run_args = argparse.Namespace(backend=args.backend, num_envs=args.num_envs,
                                  steps=args.train_steps)
    for r in range(args.rounds):
        order = list(modes) if r % 2 == 0 else list(reversed(modes))
        for mode in order:
            run_dir = tmp / f"{mode}-{r}"
            update_ms = update_now()
            bound_ms = two_core_bound(parts, update=update_ms)
            summary = run_train("in_process" if mode == "in_process" else "graph", run_args, run_dir, domain,
                                args.transports, cpu_from_steps=learning_starts + 1000, graph_flags=modes[mode],
                                plateau_steps=2 * args.train_steps)  # immature throughout, as the parts
            rate = rate_after_learning_starts(run_dir, learning_starts)
            in_run = parts_in_run(run_dir, learning_starts)
            bound_in_run = two_core_bound(parts, **{k: v for k, v in in_run.items() if k in IN_RUN})
            out[mode].append({**rate, "whole_run_env_steps_per_s": summary["env_steps_per_s"],
                              "update_ms_before": update_ms, "bound_ms_before": bound_ms,
                              "vs_bound_before": rate["env_steps_per_s"] / (args.num_envs / (bound_ms / 1e3)),
                              "parts_in_run_ms": in_run, "bound_in_run_ms": bound_in_run,
                              "vs_bound_in_run": rate["env_steps_per_s"] / (args.num_envs / (bound_in_run / 1e3)),
                              "update_in_run_vs_before": in_run.get("update", float("nan")) / update_ms,
                              # the CPU and wall measurements of run_train (Linux)
                              **{k: v for k, v in summary.items()
                                 if k not in ("env_steps", "wall_time_s", "env_steps_per_s")}})
            print(f"[bench_train_throughput] {mode} round {r}: "
                  f"{rate['env_steps_per_s']:.0f} env steps/s", file=sys.stderr, flush=True)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--backend", default="mujoco", choices=["mujoco", "kinematic"])
    p.add_argument("--num-envs", type=int, default=8)
    p.add_argument("--algo", default="p2p_sac", help="the learner whose update is timed")
    p.add_argument("--warmup-steps", type=int, default=3200,
                   help="env steps before the parts are timed (at least learning_starts + 100 vector steps)")
    p.add_argument("--parts-steps", type=int, default=300, help="vector steps with the parts timed")
    p.add_argument("--update-rounds", type=int, default=5, help="alternating rounds, P2P-SAC vs SAC update")
    p.add_argument("--updates-per-round", type=int, default=40)
    p.add_argument("--train-steps", type=int, default=10_000,
                   help="env steps of each `train` run (learning_starts of them without updates)")
    p.add_argument("--rounds", type=int, default=1, help="`train` runs per mode")
    p.add_argument("--transports", default="DEFAULT", choices=["DEFAULT", "UDPv4"],
                   help="FASTDDS_BUILTIN_TRANSPORTS of the `train` runs: DEFAULT (shared memory "
                        "and UDP) is what `make train` uses; UDPv4 is how the tests run")
    p.add_argument("--graph-flags", default="", help="more train flags of the graph runs")
    p.add_argument("--compare-flags", default=None,
                   help="also graph runs with these train flags, side by side (graph_compare), e.g. "
                   "\"--executor single --pin-cpus off\"")
    p.add_argument("--no-train", action="store_true", help="only the parts and the bound")
    p.add_argument("--smoke", action="store_true",
                   help="small sizes: 60 timed vector steps, 2 update rounds, 4000-step runs")
    p.add_argument("--domain", type=int, default=None,
                   help="ROS_DOMAIN_ID of the graph runs (default: a free one, reserved)")
    p.add_argument("--out", default=None, help="also write the JSON to this file")
    args = p.parse_args()
    if args.smoke:
        args.parts_steps, args.update_rounds, args.updates_per_round = 60, 2, 20
        args.train_steps = 4000
    import torch

    torch.set_num_threads(1)  # as `train` (--torch-threads default): the parts on one core
    load_start = os.getloadavg()
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="pripg-throughput-") as tmp:
        tmp = Path(tmp)
        parts, info, update_again = time_parts(args, tmp / "parts")
        print(f"[bench_train_throughput] parts done at {time.perf_counter() - t_start:.0f} s",
              file=sys.stderr, flush=True)
        bound_ms = two_core_bound(parts)
        bound_rate = args.num_envs / (bound_ms / 1e3)
        result = {
            "benchmark": "train_throughput",
            "settings": vars(args),
            "machine": platform.processor() or platform.machine(),
            "cpu_count": os.cpu_count(),
            "parts_ms_per_vector_step": parts,
            "parts_info": info,
            "two_core_bound_ms": bound_ms,
            "two_core_bound_env_steps_per_s": bound_rate,
            "reap_vs_sim_step": parts["planner"] / parts["env_step"],
            "p2p_update_vs_sac": parts["update_alternating"] / parts["sac_update_alternating"],
        }
        if "update_alternating_mature" in parts:
            result["p2p_update_vs_sac_mature"] = (parts["update_alternating_mature"]
                                                  / parts["sac_update_alternating_mature"])
            result["p2p_update_vs_sac_mature_matmul_ratio"] = 1.0 + (
                info["matmul_gflop_gate"] / info["matmul_gflop_sac_update"])
            result["p2p_update_vs_sac_mature_vs_matmul_ratio"] = (
                result["p2p_update_vs_sac_mature"] / result["p2p_update_vs_sac_mature_matmul_ratio"])
        if not args.no_train:
            from graph_harness import reserve_domain_id

            learning_starts = info["learning_starts"]
            domain = reserve_domain_id() if args.domain is None else args.domain

            runs = time_training(args, tmp, learning_starts, domain, parts, update_again)
            for mode, rows in runs.items():
                rate = statistics.median(r["env_steps_per_s"] for r in rows)
                result[mode] = {"env_steps_per_s": rate, "runs": rows}
                result[f"{mode}_vs_bound"] = rate / bound_rate
                # against the bound timed again right before each run (the machine's speed drifts)
                result[f"{mode}_vs_bound_before_run"] = statistics.median(r["vs_bound_before"] for r in rows)
                # against the bound from the parts as the run itself measured them
                result[f"{mode}_vs_bound_in_run"] = statistics.median(r["vs_bound_in_run"] for r in rows)
                cpu = [r["cpu_ms_per_vector_step"] for r in rows if "cpu_ms_per_vector_step" in r]
                if cpu:  # what each process computes per vector step, ROS work included
                    per_role = {role: statistics.median(c.get(role, 0.0) for c in cpu) for role in cpu[0]}
                    result[mode]["cpu_ms_per_vector_step"] = per_role
                    result[mode]["cpu_ms_per_vector_step_total"] = sum(per_role.values())
                busy = [r["training_thread_busy"] for r in rows if "training_thread_busy" in r]
                if busy:  # the share of the wall time the training loop's thread computes
                    result[mode]["training_thread_busy"] = statistics.median(busy)
                    result[mode]["training_thread_cpu_ms_per_vector_step"] = statistics.median(
                        r["training_thread_cpu_ms_per_vector_step"] for r in rows
                        if "training_thread_cpu_ms_per_vector_step" in r)
            graph_cpu = result["graph"].get("cpu_ms_per_vector_step")
            if graph_cpu:  # no schedule on two cores beats half the graph's own CPU work, nor its learner's
                floor_ms = max(result["graph"]["cpu_ms_per_vector_step_total"] / 2, graph_cpu.get("learner", 0.0))
                result["graph_cpu_floor_ms"] = floor_ms
                result["graph_vs_cpu_floor"] = result["graph"]["env_steps_per_s"] / (args.num_envs / (floor_ms / 1e3))
            if args.compare_flags is not None:
                result["graph_vs_graph_compare"] = (result["graph"]["env_steps_per_s"]
                                                    / result["graph_compare"]["env_steps_per_s"])
    result["goals"] = {f"{key} {op} {value}": (result[key] <= value if op == "<=" else result[key] >= value)
                       for key, (op, value) in GOALS.items() if key in result}
    result["load_average_start"] = list(load_start)
    result["load_average_end"] = list(os.getloadavg())
    result["wall_time_s"] = time.perf_counter() - t_start
    text = json.dumps(result, indent=1)
    print(text)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
