"""Benchmark: gradient updates/s of our SAC update vs Stable-Baselines3 SAC, and vs the
matmul-bound limit, side by side in one run. Prints JSON.

Same problem for both: obs dim 4, action dim 2 in [-0.7, 0.7] (the navigation task), 2x256
ReLU actor and twin critics, batch 256, Adam 3e-4, auto temperature, one critic + actor +
temperature + Polyak step per update, sampling from a replay buffer of random transitions.
Measurements alternate between the two implementations (--rounds rounds of --updates
updates each) and report medians, so machine noise hits both alike.

Matmul-bound limit: the update's matmul FLOPs (counted layer by layer below) divided by the
sgemm rate measured in this run on the update's own matmul shapes; ratio = ours / limit.

    .venv/bin/pip install -r benchmarks/requirements.txt   # Stable-Baselines3, pinned
    .venv/bin/python benchmarks/bench_sac_update.py [--threads 1] [--updates 200] [--rounds 5]
    .venv/bin/python benchmarks/bench_sac_update.py --rounds 3 --updates 100   # ~1 min
    .venv/bin/python benchmarks/bench_sac_update.py --profile   # where our update's time goes

"ours" is agent.update() with the default SACConfig.update_kernel ("auto": the compiled update
of fast/kernel.py on a CPU); the other kernels, "manual" (fast/manual.py) and "autograd"
(sac.py's reference update), are timed alongside (--others, "none" for neither). --kernel
manual (or autograd) profiles or times that one as "ours".

--profile runs torch.profiler over --updates of our update instead and reports, per update,
the time in matmul ops (mm, addmm, bmm, baddbmm; their GFLOP/s against the sgemm rate of this
run) and in everything else, with the largest other ops.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]

from pripg_learner_node.algorithms.sac import SACAgent  # noqa: E402
from pripg_learner_node.config import RunConfig  # noqa: E402
from pripg_learner_node.storage.replay import TransitionBatch  # noqa: E402

OBS, ACT, HID, BATCH, FILL = 4, 2, 256, 256, 20_000


def random_batch(rng, n):
    return TransitionBatch(
        obs=rng.normal(size=(n, OBS)).astype(np.float32),
        action=rng.uniform(-0.7, 0.7, (n, ACT)).astype(np.float32),
        reward=rng.normal(size=n).astype(np.float32),
        next_obs=rng.normal(size=(n, OBS)).astype(np.float32),
        terminated=rng.random(n) < 0.01, truncated=np.zeros(n, bool),
        planner_action=np.zeros((n, ACT), np.float32), planner_valid=np.zeros(n, bool))


def make_ours(device, kernel="auto"):
    """Our agent.update() with SACConfig.update_kernel = kernel; returns (run, the kernel that
    runs: "autograd", "manual" or "compiled")."""
    cfg = RunConfig(algo="sac", device=device)
    cfg.sac.learning_starts = 0
    cfg.sac.buffer_capacity = FILL
    cfg.sac.update_kernel = kernel
    agent = SACAgent(OBS, ACT, [-0.7] * ACT, [0.7] * ACT, cfg, device, seed=0)
    agent.observe(random_batch(np.random.default_rng(0), FILL))
    used = agent.update_kernel_in_use
    return (lambda n: [agent.update() for _ in range(n)]), used


def make_sb3(device):
    import gymnasium as gym
    from stable_baselines3 import SAC
    from stable_baselines3.common.logger import configure

    class Dummy(gym.Env):
        observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS,), np.float32)
        action_space = gym.spaces.Box(-0.7, 0.7, (ACT,), np.float32)

        def reset(self, seed=None, options=None):
            return np.zeros(OBS, np.float32), {}

        def step(self, a):
            return np.zeros(OBS, np.float32), 0.0, False, False, {}

    model = SAC("MlpPolicy", Dummy(), learning_rate=3e-4, buffer_size=FILL, batch_size=BATCH,
                tau=0.005, gamma=0.99, policy_kwargs={"net_arch": [HID, HID]},
                learning_starts=0, device=device, seed=0)
    model.set_logger(configure(None, []))
    b = random_batch(np.random.default_rng(0), FILL)
    for i in range(FILL):
        model.replay_buffer.add(b.obs[i:i + 1], b.next_obs[i:i + 1], b.action[i:i + 1],
                                b.reward[i:i + 1], b.terminated[i:i + 1], [{}])
    return lambda n: model.train(gradient_steps=n, batch_size=BATCH)


def _layers(obs: int, act: int, hidden: tuple[int, ...]) -> tuple[list, list]:
    """(in, out) of the actor's layers (trunk, then the mean and log_std heads as one) and of
    one critic's."""
    actor = list(zip((obs, *hidden), hidden)) + [(hidden[-1], 2 * act)]
    critic = list(zip((obs + act, *hidden), hidden)) + [(hidden[-1], 1)]
    return actor, critic


def update_flops(batch: int = BATCH, obs: int = OBS, act: int = ACT,
                 hidden: tuple[int, ...] = (HID, HID)) -> int:
    """Matmul FLOPs of one SAC update with twin critics (2 * m * k * n per matmul).

    actor layers (4->256->256->2 mean, ->2 log_std) forward A; one critic (6->256->256->1)
    forward C. target: A + 2C (no grad); critic step: 2C forward + 2C weight grads + 2C input
    grads of the hidden layers (none for the first layer: the batch needs no gradient); actor
    step: A + 2C forward, 2C input grads through the frozen critics down to the action (the
    first layer's input gradient only for its ACT action columns: the update computes no
    gradient w.r.t. the observation), actor weight grads A + input grads of its hidden
    layers."""
    actor, critic = _layers(obs, act, hidden)
    f = lambda layers: sum(2 * batch * i * o for i, o in layers)  # noqa: E731
    A, C = f(actor), f(critic)
    A_in, C_in = f(actor[1:]), f(critic[1:])  # input grads skip the first layer
    C_to_action = C_in + f([(act, hidden[0])])  # ... or, down to the action, its action rows only
    target = A + 2 * C
    critic_step = 2 * C + 2 * C + 2 * C_in
    actor_step = A + 2 * C + 2 * C_to_action + A + A_in
    return target + critic_step + actor_step


def gate_flops(batch: int = BATCH, obs: int = OBS, act: int = ACT,
               hidden: tuple[int, ...] = (HID, HID)) -> int:
    """Matmul FLOPs that a mature P2P-SAC update adds to update_flops: the gate's
    min_j Q_j(s, u_dagger) (eq. PlannerAdvantage), a forward of both critics, no gradient."""
    _, critic = _layers(obs, act, hidden)
    return 2 * sum(2 * batch * i * o for i, o in critic)


def sgemm_rate(threads):
    """FLOP/s of torch.mm on the update's matmul shapes, weighted by their FLOPs."""
    shapes = [(BATCH, HID, HID), (BATCH, 6, HID), (BATCH, HID, 4), (HID, BATCH, HID)]
    total_flops, total_time = 0.0, 0.0
    for m, k, n in shapes:
        a, b = torch.randn(m, k), torch.randn(k, n)
        for _ in range(20):
            a @ b
        reps = 400
        t = time.perf_counter()
        for _ in range(reps):
            a @ b
        total_time += time.perf_counter() - t
        total_flops += 2.0 * m * k * n * reps
    return total_flops / total_time


GEMM_OPS = ("aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm")


def profile_update(run, updates: int, threads: int) -> dict:
    """Per-update op time from torch.profiler: matmuls against the rest."""
    from torch.profiler import ProfilerActivity, profile

    run(20)
    t = time.perf_counter()
    run(updates)
    wall_ms = (time.perf_counter() - t) / updates * 1e3  # unprofiled
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        run(updates)
    ops = {e.key: (e.self_cpu_time_total, e.count) for e in prof.key_averages()}
    per = lambda us: round(us / updates / 1e3, 3)  # noqa: E731  (ms per update)
    gemm_us = sum(ops.get(k, (0, 0))[0] for k in GEMM_OPS)
    total_us = sum(t for t, _ in ops.values())
    others = sorted(((t, k, c) for k, (t, c) in ops.items() if k not in GEMM_OPS), reverse=True)
    rate = statistics.median(sgemm_rate(threads) for _ in range(3))
    flops = update_flops()
    return {
        "benchmark": "sac_update_profile", "threads": threads, "updates": updates,
        "wall_ms_per_update_unprofiled": round(wall_ms, 3),
        "op_time_ms_per_update": per(total_us),
        "matmul_ms_per_update": per(gemm_us),
        "matmul_gflops_in_update": round(flops / (gemm_us / updates * 1e-6) / 1e9, 1),
        "sgemm_gflops": round(rate / 1e9, 1),
        "matmul_ms_at_sgemm_rate": round(flops / rate * 1e3, 3),
        "other_ops_ms_per_update": per(total_us - gemm_us),
        "other_op_calls_per_update": round(sum(c for _, _, c in others) / updates, 1),
        "largest_other_ops_ms_per_update": {k: per(t) for t, k, _ in others[:12]},
        "note": "profiler time: each op call is inflated by the profiler's own ~1-2 us",
    }


def main() -> None:
    p = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()),
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--updates", type=int, default=200, help="updates per round and runner")
    p.add_argument("--rounds", type=int, default=5, help="alternating measurement rounds")
    p.add_argument("--device", default="cpu", help="torch device of our agents and SB3's")
    p.add_argument("--kernel", choices=["auto", "compiled", "manual", "autograd"], default="auto",
                   help="SACConfig.update_kernel of 'ours' (auto: compiled on a CPU)")
    p.add_argument("--others", nargs="+", choices=["manual", "autograd", "none"],
                   default=["manual", "autograd"],
                   help="our other update kernels, timed alongside (none: neither)")
    p.add_argument("--no-sb3", action="store_true", help="do not time Stable-Baselines3")
    p.add_argument("--profile", action="store_true", help="profile our update instead (JSON)")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    ours, kernel = make_ours(args.device, args.kernel)
    if args.profile:
        out = profile_update(ours, args.updates, args.threads)
        print(json.dumps({**out, "kernel": kernel}, indent=2))
        return
    runners = {"ours": ours}
    for other in args.others:
        if other not in ("none", kernel):
            runners[other] = make_ours(args.device, other)[0]
    if not args.no_sb3:
        runners["sb3"] = make_sb3(args.device)
    for run in runners.values():
        run(20)  # warm-up
    rates = {k: [] for k in runners}
    gemm = []
    for _ in range(args.rounds):
        gemm.append(sgemm_rate(args.threads))
        for name, run in runners.items():
            t = time.perf_counter()
            run(args.updates)
            rates[name].append(args.updates / (time.perf_counter() - t))
    med = {k: statistics.median(v) for k, v in rates.items()}
    flops = update_flops()
    gemm_rate = statistics.median(gemm)
    limit = gemm_rate / flops
    out = {
        "benchmark": "sac_update", "device": args.device, "threads": args.threads,
        "batch": BATCH, "hidden": [HID, HID], "updates_per_round": args.updates,
        "rounds": args.rounds,
        "ours_kernel": kernel,
        "ours_updates_per_s": round(med["ours"], 1),
        "ours_all_rounds": [round(x, 1) for x in rates["ours"]],
        "update_gflop": round(flops / 1e9, 3),
        "sgemm_gflops": round(gemm_rate / 1e9, 1),
        "matmul_bound_updates_per_s": round(limit, 1),
        "ours_over_matmul_bound": round(med["ours"] / limit, 3),
        "goal_ours_over_matmul_bound": 0.7,
    }
    # Per-round ratios pair measurements taken seconds apart (robust to a machine whose load
    # changes between rounds); the best round approximates the uncontended speed.
    out["ours_over_matmul_bound_per_round_median"] = round(statistics.median(
        o / (g / flops) for o, g in zip(rates["ours"], gemm)), 3)
    out["ours_best_round_over_matmul_bound"] = round(max(rates["ours"]) / (max(gemm) / flops), 3)
    for other in ("manual", "autograd"):
        if other in med:
            out.update({f"{other}_kernel_updates_per_s": round(med[other], 1),
                        f"{other}_kernel_over_matmul_bound": round(med[other] / limit, 3),
                        f"ours_over_{other}_kernel_per_round_median": round(statistics.median(
                            o / b for o, b in zip(rates["ours"], rates[other])), 2)})
    if "sb3" in med:
        out.update({"sb3_updates_per_s": round(med["sb3"], 1),
                    "sb3_all_rounds": [round(x, 1) for x in rates["sb3"]],
                    "ours_over_sb3": round(med["ours"] / med["sb3"], 2),
                    "ours_over_sb3_per_round_median": round(statistics.median(
                        o / b for o, b in zip(rates["ours"], rates["sb3"])), 2),
                    "ours_over_sb3_best_rounds": round(max(rates["ours"]) / max(rates["sb3"]), 2),
                    "goal_ours_over_sb3": 1.5})
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
