"""Benchmark of the REAP planner agent against the OSQP reference (issue 3).

One command:  .venv/bin/python benchmarks/bench_planner.py --out DIR [--mujoco-episodes 500]
              (prints JSON, writes DIR/gap_curves.png and DIR/result.json)
REAP runs as ReapConfig's default (the compiled iterations where they load: config.kernel in
the JSON); PRIPG_REAP_KERNEL=python runs reap.py's NumPy path instead.

Measures, all in one run on the same machine:
1. feasibility: violations of eq. (Constraintall) at EVERY iterate over >= 1e4 random
   feasible states and random budgets (cold and warm-started calls); goal 0.
2. gap ||u_REAP - u_OSQP|| at a large budget (goal <= 1e-3).
3. gap vs iterations and vs t_cpu, B = 1 and B = 64 (cold random states), and along
   closed-loop trajectories (warm-started, B = 64), with the default config and with the
   lag compensation off (the paper's plain MPC; the compensated start moves against the
   shifted warm start). OSQP always solves the QP REAP solved (same start, same rows).
4. throughput side by side: batched REAP plans/s at the smallest budget with mean gap
   <= 1e-2 m/s against OSQP solves/s on the same QPs (goal >= 5x at B = 64).
5. closed loop: REAP alone drives z+ = z + 0.02 u from 500 Arena.sample_spawns spawns
   (goal: >= 99% success within 0.3 m, 0 collisions, mean path optimality <= 1.10);
   with --mujoco-episodes N, also REAP alone driving the MuJoCo Go2 arena (the paper's metrics).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time

import numpy as np

_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

from pripg_core.arena import Arena  # noqa: E402
from pripg_planner_node.closed_loop import run_closed_loop  # noqa: E402
from pripg_planner_node.config import ReapConfig  # noqa: E402
from pripg_planner_node.osqp_reference import DEFAULT_SETTINGS, OsqpReference  # noqa: E402
from pripg_planner_node.reap import ReapPlanner  # noqa: E402


def progress(what: str, t_start: float) -> None:
    print(f"[bench_planner] {what} done at {time.perf_counter() - t_start:.0f} s",
          file=sys.stderr, flush=True)


def feasible_states(pl: ReapPlanner, rng: np.random.Generator, n: int) -> np.ndarray:
    """Half uniform over the arena's tightened set, half within 5 cm of a constraint."""
    ar, pr = pl.arena, pl.problem
    out = []
    while sum(len(o) for o in out) < n:
        cand = rng.uniform([ar.x_min, ar.y_min], [ar.x_max, ar.y_max], size=(4 * n, 2))
        near = cand[: n]
        k = rng.integers(0, len(pr.centers), size=len(near))
        ang = rng.uniform(0, 2 * np.pi, size=len(near))
        rad = pr.inflation[k] + rng.uniform(1e-4, 0.05, size=len(near))
        near = pr.centers[k] + rad[:, None] * np.stack([np.cos(ang), np.sin(ang)], 1)
        both = np.concatenate([cand[n:], near])
        both = both[pr.strictly_inside(both)]
        rng.shuffle(both)
        out.append(both)
    return np.concatenate(out)[:n]


def bench_feasibility(pl: ReapPlanner, rng: np.random.Generator, n_states: int) -> dict:
    batch = 250
    worst, iterates, violations, invalid = -np.inf, 0, 0, 0
    states = feasible_states(pl, rng, n_states)

    def check(k, u, z0, lc, idx):
        nonlocal worst, iterates, violations
        eta, g = pl.problem.condense(z0, lc)
        c = (np.einsum("bij,bj->bi", eta, u) + g).max(axis=1)
        worst = max(worst, float(c.max()))
        iterates += len(c)
        violations += int((c >= 0.0).sum() + (~np.isfinite(u)).any(axis=1).sum())

    budgets = []
    for s in range(0, n_states, batch):
        z = states[s:s + batch]
        pl.reset()
        for _call in range(2):  # a cold call, then a warm-started call one step later
            budget = int(rng.integers(0, 31))
            budgets.append(budget)
            res = pl.plan(z, np.zeros(len(z)), budget=budget, callback=check)
            invalid += int((~res.valid).sum())
            z = z + pl.config.dt * res.u_world
            if not pl.problem.strictly_inside(z).all():
                break
    pl.reset()
    return {"states": int(n_states), "calls": len(budgets), "budgets_range": [0, 30],
            "iterates_checked": iterates, "violations": violations,
            "max_row_value": worst, "invalid_plans": invalid}


def gap_of(pl: ReapPlanner, z: np.ndarray, u_star: np.ndarray, budget: int | None,
           t_cpu: float | None = None, batch: int = 64) -> tuple[np.ndarray, float]:
    """Cold-start gaps over z (in batches of `batch`), and mean wall time per plan() call."""
    gaps, times = [], []
    for s in range(0, len(z), batch):
        pl.reset()
        res = pl.plan(z[s:s + batch], np.zeros(len(z[s:s + batch])), budget=budget, t_cpu=t_cpu)
        times.append(res.compute_time_s)
        gaps.append(np.linalg.norm(res.u_world - u_star[s:s + batch, :2], axis=1))
    pl.reset()
    return np.concatenate(gaps), float(np.median(times))


def bench_gap_curves(pl: ReapPlanner, rng: np.random.Generator) -> dict:
    z = feasible_states(pl, rng, 256)
    u_star = OsqpReference(pl.problem).solve(z, pl.problem.linearize_at_rest(z), warm_start=False)
    ok = np.isfinite(u_star).all(axis=1)
    z, u_star = z[ok], u_star[ok]
    out = {"states": int(len(z))}
    large, _ = gap_of(pl, z, u_star, budget=300)
    out["large_budget"] = {"budget": 300, "mean_gap": float(large.mean()),
                           "max_gap": float(large.max())}
    budgets = [0, 1, 2, 3, 4, 5, 6, 8, 10, 12, 15, 20, 30, 50]
    for bsz, nz in ((1, 32), (64, 256)):
        rows = []
        for k in budgets:
            g, t = gap_of(pl, z[:nz], u_star[:nz], budget=k, batch=bsz)
            rows.append({"budget": k, "mean_gap": float(g.mean()), "max_gap": float(g.max()),
                         "call_time_s": t})
        out[f"vs_iterations_B{bsz}"] = rows
        rows = []
        for tc in ([2e-4, 5e-4, 1e-3, 2e-3, 5e-3, 1e-2] if bsz == 1
                   else [2e-3, 5e-3, 1e-2, 2e-2, 5e-2, 1e-1]):
            g, t = gap_of(pl, z[:nz], u_star[:nz], budget=10_000, t_cpu=tc, batch=bsz)
            rows.append({"t_cpu_s": tc, "mean_gap": float(g.mean()), "max_gap": float(g.max()),
                         "call_time_s": t})
        out[f"vs_t_cpu_B{bsz}"] = rows
    return out, z, u_star


def bench_throughput_cold(pl: ReapPlanner, z: np.ndarray, u_star: np.ndarray, curve: list) -> dict:
    """Independent random states: REAP cold start vs OSQP (default settings) cold."""
    k_star = next((r["budget"] for r in curve if r["mean_gap"] <= 1e-2), None)
    zb = z[:64]
    lc = pl.problem.linearize_at_rest(zb)
    reps = 20
    t_reap = []
    for _ in range(reps):
        pl.reset()
        t0 = time.perf_counter()
        res = pl.plan(zb, np.zeros(64), budget=k_star)
        t_reap.append(time.perf_counter() - t0)
    gap = np.linalg.norm(res.u_world - u_star[:64, :2], axis=1)
    osqp_default = OsqpReference(pl.problem, DEFAULT_SETTINGS)
    osqp_ref = OsqpReference(pl.problem)
    t_def, t_ref = [], []
    for _ in range(5):
        t0 = time.perf_counter()
        u_def = osqp_default.solve(zb, lc, warm_start=False)
        t_def.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        osqp_ref.solve(zb, lc, warm_start=False)
        t_ref.append(time.perf_counter() - t0)
    gap_def = np.linalg.norm(u_def[:, :2] - u_star[:64, :2], axis=1)
    reap_rate = 64 / np.median(t_reap)
    return {"scenario": "64 independent random feasible states, cold starts",
            "reap_budget": k_star, "reap_mean_gap": float(gap.mean()),
            "reap_plans_per_s": float(reap_rate),
            "osqp_default_solves_per_s": float(64 / np.median(t_def)),
            "osqp_default_mean_gap": float(np.nanmean(gap_def)),
            "osqp_reference_solves_per_s": float(64 / np.median(t_ref)),
            "speedup_vs_osqp_default": float(reap_rate / (64 / np.median(t_def))),
            "speedup_vs_osqp_reference": float(reap_rate / (64 / np.median(t_ref)))}


def bench_closed_loop_warm(arena: Arena, cfg: ReapConfig, rng: np.random.Generator,
                           steps: int = 25) -> dict:
    """Warm-started along trajectories (B = 64): gap per budget, and throughput at K*."""
    spawns = arena.sample_spawns(rng, 64)
    rows = []
    for k in (0, 1, 2, 3, 4, 6, 10):
        pl = ReapPlanner(arena, cfg)
        ref_default = OsqpReference(pl.problem, DEFAULT_SETTINGS)
        ref = OsqpReference(pl.problem)
        captured = {}

        def grab(it, u, z0, lc, idx):
            if it == 0:  # the QP REAP solves: its planning start (lag-compensated) and rows
                captured["lc"] = lc
                captured["z0"] = z0.copy()
                captured["idx"] = idx

        z = spawns.copy()
        gaps, t_reap, t_def = [], [], []
        for _ in range(steps):
            res = pl.plan(z, np.full(64, arena.spawn_yaw), budget=k, callback=grab)
            t_reap.append(res.compute_time_s)
            if not res.valid.all():
                break
            lc, z_plan = captured["lc"], captured["z0"]
            u_star = ref.solve(z_plan, lc)
            t0 = time.perf_counter()
            ref_default.solve(z_plan, lc)  # warm-started per env from its previous solution
            t_def.append(time.perf_counter() - t0)
            gaps.append(np.linalg.norm(res.u_world - u_star[:, :2], axis=1))
            z = z + cfg.dt * res.u_world
        g = np.concatenate(gaps)
        rows.append({"budget": k, "mean_gap": float(np.nanmean(g)),
                     "p99_gap": float(np.nanquantile(g, 0.99)), "max_gap": float(np.nanmax(g)),
                     "reap_plans_per_s": float(64 / np.median(t_reap)),
                     "osqp_default_warm_solves_per_s": float(64 / np.median(t_def))})
    k_row = next((r for r in rows if r["mean_gap"] <= 1e-2), None)
    return {"scenario": f"64 closed-loop trajectories x {steps} steps, both warm-started",
            "curve": rows, "at_gap_1e-2": k_row,
            "speedup_vs_osqp_default_warm": (k_row["reap_plans_per_s"]
                                             / k_row["osqp_default_warm_solves_per_s"]
                                             if k_row else None)}


def plot(path: str, curves: dict, warm: dict) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for bsz in (1, 64):
        it = curves[f"vs_iterations_B{bsz}"]
        ax[0].semilogy([r["budget"] for r in it], [r["mean_gap"] for r in it], "o-",
                       label=f"cold, B={bsz}")
        tc = curves[f"vs_t_cpu_B{bsz}"]
        ax[1].loglog([r["t_cpu_s"] for r in tc], [r["mean_gap"] for r in tc], "o-",
                     label=f"cold, B={bsz} (per call)")
    wc = warm["curve"]
    ax[0].semilogy([r["budget"] for r in wc], [r["mean_gap"] for r in wc], "s--",
                   label="warm closed loop, B=64")
    for a in ax:
        a.axhline(1e-2, color="gray", lw=0.8, ls=":")
        a.axhline(1e-3, color="gray", lw=0.8, ls=":")
        a.set_ylabel("mean gap ||u_REAP - u_OSQP|| (m/s)")
        a.legend()
        a.grid(True, which="both", alpha=0.3)
    ax[0].set_xlabel("iterations (budget)")
    ax[1].set_xlabel("t_cpu per plan() call (s)")
    fig.suptitle("REAP suboptimality gap (Definition AnytimePlanner)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="directory for gap_curves.png and result.json")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--feasibility-states", type=int, default=10_000)
    ap.add_argument("--spawns", type=int, default=500)
    ap.add_argument("--max-steps", type=int, default=3000)
    ap.add_argument("--mujoco-episodes", type=int, default=0,
                    help="also: REAP alone driving the MuJoCo Go2 arena (8 envs) for this many episodes")
    ap.add_argument("--quick", action="store_true", help="small sizes (smoke test)")
    args = ap.parse_args()
    # OSQP's C code prints polishing notes to fd 1 even with verbose=False: keep stdout JSON-only
    sys.stdout.flush()
    saved_stdout = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    try:
        result = run(args)
    finally:
        sys.stdout.flush()
        os.dup2(saved_stdout, 1)
        os.close(devnull)
    text = json.dumps(result, indent=1)
    print(text)
    if args.out:
        os.makedirs(args.out, exist_ok=True)
        with open(os.path.join(args.out, "result.json"), "w") as fh:
            fh.write(text)
        plot(os.path.join(args.out, "gap_curves.png"), result["gap"], result["throughput_warm"])


def bench_mujoco(episodes: int, seed: int) -> dict:
    """REAP alone (default ReapConfig) on the MuJoCo Go2 vector env: the paper's metrics."""
    from pripg_learner_node.evaluation.evaluation import evaluate_planner
    from pripg_sim_node.vector_env import make_vector_env

    env = make_vector_env("mujoco", 8, seed=seed)
    summary = evaluate_planner(ReapPlanner(env.arena, ReapConfig()), env, episodes, seed=seed).summary()
    env.close()
    return {"episodes": episodes, "num_envs": 8, **summary}


def run(args: argparse.Namespace) -> dict:
    if args.quick:
        args.feasibility_states, args.spawns = 500, 20
    rng = np.random.default_rng(args.seed)
    arena = Arena()
    cfg = ReapConfig()
    pl = ReapPlanner(arena, cfg)
    t_start = time.perf_counter()
    result = {"machine": platform.processor() or platform.machine(), "numpy": np.__version__,
              "config": {"beta": cfg.beta, "omega": cfg.omega, "horizon": cfg.horizon,
                         "max_iterations": cfg.max_iterations, "terminal_weight": cfg.terminal_weight,
                         "n_rows": pl.problem.n_rows, "n_u": pl.problem.n_u,
                         # ReapConfig.kernel: "auto" runs the compiled iterations where they load;
                         # PRIPG_REAP_KERNEL=python times reap.py's NumPy path instead
                         "kernel": "python" if pl.kernel is None else "compiled"}}
    result["feasibility"] = bench_feasibility(pl, rng, args.feasibility_states)
    progress("feasibility", t_start)
    curves, z, u_star = bench_gap_curves(pl, rng)
    result["gap"] = curves
    progress("gap curves", t_start)
    result["throughput_cold"] = bench_throughput_cold(pl, z, u_star, curves["vs_iterations_B64"])
    progress("throughput cold", t_start)
    warm = bench_closed_loop_warm(arena, cfg, rng)
    result["throughput_warm"] = warm
    # The same with the paper's plain MPC (no lag compensation): the compensated start moves
    # against the shifted warm start, so REAP needs more iterations for the same gap there.
    plain = dataclasses.replace(cfg, lag_lookahead=0.0)
    warm_plain = bench_closed_loop_warm(arena, plain, np.random.default_rng(args.seed + 1))
    result["throughput_warm_no_lag_compensation"] = warm_plain
    progress("throughput warm", t_start)
    spawns = arena.sample_spawns(np.random.default_rng(args.seed), args.spawns)
    cl = {}
    for budget in (cfg.max_iterations, 2):
        r = run_closed_loop(ReapPlanner(arena, cfg), spawns, max_steps=args.max_steps,
                            budget=budget)
        cl[f"budget_{budget}"] = r.summary()
        progress(f"closed loop budget {budget}", t_start)
    result["closed_loop"] = {"spawns": int(args.spawns), "max_steps": args.max_steps, **cl}
    main_cl = cl[f"budget_{cfg.max_iterations}"]
    result["goals"] = {
        "feasibility_violations_0": result["feasibility"]["violations"] == 0,
        "large_budget_gap_le_1e-3": curves["large_budget"]["max_gap"] <= 1e-3,
        "speedup_ge_5x_B64_cold": result["throughput_cold"]["speedup_vs_osqp_default"] >= 5.0,
        "speedup_ge_5x_B64_warm": bool(warm["speedup_vs_osqp_default_warm"] is not None
                                       and warm["speedup_vs_osqp_default_warm"] >= 5.0),
        "speedup_ge_5x_B64_warm_no_lag_compensation": bool(
            warm_plain["speedup_vs_osqp_default_warm"] is not None
            and warm_plain["speedup_vs_osqp_default_warm"] >= 5.0),
        "closed_loop_success_ge_0.99": main_cl["success_rate"] >= 0.99,
        "closed_loop_collisions_0": main_cl["collisions"] == 0,
        "closed_loop_path_optimality_le_1.10": (main_cl["mean_path_optimality_success"] or 9.0) <= 1.10,
    }
    if args.mujoco_episodes > 0:
        result["closed_loop_mujoco"] = bench_mujoco(args.mujoco_episodes, args.seed)
        progress("closed loop MuJoCo", t_start)
        mj = result["closed_loop_mujoco"]
        result["goals"].update({
            "mujoco_success_ge_99": mj["success_rate"] >= 99.0,
            "mujoco_collisions_0": mj["collision_rate"] == 0.0,
            "mujoco_path_optimality_le_1.10": (mj["path_optimality"] or 9.0) <= 1.10,
        })
    result["wall_time_s"] = time.perf_counter() - t_start
    return result


if __name__ == "__main__":
    main()
