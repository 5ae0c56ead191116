"""Closed-loop evaluation of the planner agent on the kinematic single integrator.

The REAP planner alone drives z+ = z + dt u (eq. LinearModel, the planner's own model) from a
set of spawns; the Arena decides success (goal within goal_radius) and collision
(Arena.in_collision). Metrics follow the authors' evaluation: success, collision, steps, and
path optimality = path length / straight-line spawn-goal distance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .reap import ReapPlanner


@dataclass
class ClosedLoopResult:
    success: np.ndarray  # (n,) bool
    collision: np.ndarray  # (n,) bool
    steps: np.ndarray  # (n,) int steps until the episode ended (or max_steps)
    path_length: np.ndarray  # (n,) m
    straight_distance: np.ndarray  # (n,) m, spawn to goal
    invalid_steps: np.ndarray  # (n,) int steps where the planner reported valid = False
    mean_iterations: float
    plan_time_s: float  # total wall-clock time spent in plan()
    spawns: np.ndarray  # (n, 2)
    final_positions: np.ndarray  # (n, 2)

    @property
    def path_optimality(self) -> np.ndarray:
        return self.path_length / np.maximum(self.straight_distance, 1e-12)

    def summary(self) -> dict:
        ok = self.success
        return {
            "episodes": int(ok.size),
            "success_rate": float(ok.mean()),
            "collisions": int(self.collision.sum()),
            "timeouts": int((~ok & ~self.collision).sum()),
            "mean_path_optimality_success": float(self.path_optimality[ok].mean()) if ok.any() else None,
            "max_path_optimality_success": float(self.path_optimality[ok].max()) if ok.any() else None,
            "mean_steps_success": float(self.steps[ok].mean()) if ok.any() else None,
            "invalid_steps": int(self.invalid_steps.sum()),
            "mean_iterations": self.mean_iterations,
            "plan_time_s": self.plan_time_s,
            "failed_spawns": self.spawns[~ok][:10].round(3).tolist(),
            "failed_final_positions": self.final_positions[~ok][:10].round(3).tolist(),
        }


def run_closed_loop(planner: ReapPlanner, spawns: np.ndarray, max_steps: int = 3000,
                    budget: int | None = None, t_cpu: float | None = None) -> ClosedLoopResult:
    """Drive every spawn with the planner until goal, collision or max_steps.

    All spawns run as one batch; finished episodes leave it (ReapPlanner.keep).
    """
    arena = planner.arena
    z = np.array(spawns, dtype=np.float64)
    z_spawn = z.copy()
    if z.ndim != 2 or z.shape[1] != 2:
        raise ValueError("spawns must have shape (n, 2)")
    if max_steps < 1:
        raise ValueError("max_steps must be >= 1")
    n = z.shape[0]
    dt = planner.config.dt
    yaw = np.full(n, arena.spawn_yaw)
    goal = arena.goal_array()
    straight = np.linalg.norm(z - goal, axis=1)
    success = np.zeros(n, dtype=bool)
    collision = np.zeros(n, dtype=bool)
    steps = np.full(n, max_steps, dtype=np.int64)
    path = np.zeros(n)
    invalid = np.zeros(n, dtype=np.int64)
    iters_sum, plans, plan_time = 0, 0, 0.0
    planner.reset()
    idx = np.arange(n)  # envs still running, in the planner's batch order
    for t in range(max_steps):
        res = planner.plan(z[idx], yaw[idx], budget=budget, t_cpu=t_cpu)
        plan_time += res.compute_time_s
        iters_sum += int(res.iterations.sum())
        plans += idx.size
        invalid[idx] += ~res.valid
        z_new = z[idx] + dt * res.u_world
        path[idx] += np.linalg.norm(z_new - z[idx], axis=1)
        z[idx] = z_new
        hit = arena.in_collision(z_new)
        done = arena.at_goal(z_new) & ~hit
        collision[idx[hit]] = True
        success[idx[done]] = True
        ended = hit | done
        steps[idx[ended]] = t + 1
        if ended.any():
            planner.keep(~ended)  # finished episodes leave the batch
            idx = idx[~ended]
        if idx.size == 0:
            break
    planner.reset()
    return ClosedLoopResult(success, collision, steps, path, straight, invalid,
                            iters_sum / max(plans, 1), plan_time, z_spawn, z)
