"""REAP as the learner's planner agent, one object for both training paths.

The planner node (`reap`, reap_node.py) and `train --in-process` (the Runner's planner_fn) both
plan with a PlannerAgent, so the same privileged states give the same u_dagger, h and warm
starts on either path:

- the input is the privileged information at the wire's precision: positions and yaws are
  rounded to float32, as pripg_msgs/PrivilegedStateBatch carries them to the node, and so is the
  arena's geometry (cylinders, walls, goal, radii), as pripg_msgs/ArenaGeometry does;
- the envs that start an episode drop their warm starts before the plan (the node: the state's
  episode_start; in-process: the Runner's planner_reset after the step that ended them);
- the answer is the paper's u_dagger in the learner's action frame (Section VI-A and eq.
  PlannerLogit: u_dagger in the action box [u_low, u_high]^p with u_low = -u_high = -u_max):

      u_dagger = clip(R(psi)^T u_world, -u_max, u_max)   (float32, the body frame)

  The paper's fixed map u_dagger = (u_y, -u_x) is R(psi)^T at psi = +90 deg, which maps REAP's
  world box |u_i| <= u_max onto the same box; at the robot's actual heading (the yaw hold keeps it
  near +90 deg) the rotated box's corners reach u_max (|cos e| + |sin e|) for a heading error e,
  and the clip keeps u_dagger in the box the paper states.

A shared arena has one ReapPlanner for the batch; per-env arenas (randomized obstacles) one per
env. state() / set_state() hold every planner's warm starts and lag history as bytes
(pripg_core.packed_state): what the resume checkpoint stores, in-process directly and through the
node's pripg/planner_state service in the graph.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from pripg_core import packed_state
from pripg_core.arena import Arena

from .config import ReapConfig
from .reap import PlanResult, ReapPlanner

FORMAT = "pripg-planner-state-v1"


class PlannerStateError(ValueError):
    """A packed planner state that cannot be read or does not fit these planners (one line)."""


def u_dagger(result: PlanResult, u_max: float) -> np.ndarray:
    """The planner agent's action the learner sees: the body-frame u_dagger clipped to the action
    box [-u_max, u_max]^2, float32 (B, 2) (module docstring)."""
    return np.clip(result.u_body, -u_max, u_max).astype(np.float32)


def wire_precision(values: np.ndarray) -> np.ndarray:
    """values as the privileged-state message carries them: rounded to float32, as float64."""
    return np.asarray(values, dtype=np.float32).astype(np.float64)


def wire_arena(arena: Arena) -> Arena:
    """The arena as the arena message carries it to the planner node: every length and position
    it holds (cylinders, radii, walls, goal) rounded to float32."""
    f = lambda v: float(np.float32(v))  # noqa: E731
    return dataclasses.replace(
        arena, x_min=f(arena.x_min), x_max=f(arena.x_max), y_min=f(arena.y_min), y_max=f(arena.y_max),
        obstacles=tuple((f(x), f(y)) for x, y in arena.obstacles), obstacle_radius=f(arena.obstacle_radius),
        cylinder_radii=tuple(f(r) for r in arena.cylinder_radii),
        goal=(f(arena.goal[0]), f(arena.goal[1])), goal_radius=f(arena.goal_radius),
        robot_radius=f(arena.robot_radius))


class PlannerAgent:
    """The ReapPlanner(s) of one sim's envs: plan, the learner's answer, reset, state."""

    def __init__(self, arenas: Sequence[Arena], config: ReapConfig | None = None) -> None:
        arenas = [wire_arena(a) for a in arenas]
        if not arenas:
            raise ValueError("PlannerAgent needs at least one arena")
        self.config = ReapConfig() if config is None else config
        shared = all(a == arenas[0] for a in arenas)
        self.planners = [ReapPlanner(a, self.config) for a in (arenas[:1] if shared else arenas)]

    @property
    def per_env(self) -> bool:
        """One planner per env (per-env arenas) rather than one for the batch."""
        return len(self.planners) > 1

    # ----------------------------------------------------------------------- planning
    def reset(self, mask: np.ndarray | None = None) -> None:
        """Drop the warm starts (all, or the envs where mask is True): new episodes."""
        if mask is None:
            for planner in self.planners:
                planner.reset()
            return
        mask = np.asarray(mask, dtype=bool)
        if not self.per_env:
            warm = self.planners[0].warm_start()
            if warm is not None and warm[1].shape == mask.shape:
                self.planners[0].reset(mask)
            else:
                self.planners[0].reset()
            return
        for planner, start in zip(self.planners, mask):
            if start:
                planner.reset()

    def plan(self, position: np.ndarray, yaw: np.ndarray, episode_start: np.ndarray | None = None,
             budget: int | None = None, t_cpu: float | None = None) -> PlanResult:
        """REAP's plan for B envs from their privileged state at the wire's precision; the envs
        where episode_start is True drop their warm starts first. budget / t_cpu: as
        ReapPlanner.plan (None: the config's)."""
        position = wire_precision(position).reshape(-1, 2)
        b = len(position)
        yaw = wire_precision(np.broadcast_to(np.asarray(yaw, dtype=np.float64), (b,)))
        if self.per_env and len(self.planners) != b:
            raise ValueError(f"{b} envs but {len(self.planners)} arenas")
        if episode_start is not None:
            self.reset(episode_start)
        if not self.per_env:
            return self.planners[0].plan(position, yaw, budget=budget, t_cpu=t_cpu)
        parts = [planner.plan(position[i:i + 1], yaw[i:i + 1], budget=budget, t_cpu=t_cpu)
                 for i, planner in enumerate(self.planners)]
        return PlanResult(
            u_world=np.concatenate([p.u_world for p in parts]),
            u_body=np.concatenate([p.u_body for p in parts]),
            valid=np.concatenate([p.valid for p in parts]),
            iterations=np.concatenate([p.iterations for p in parts]),
            compute_time_s=sum(p.compute_time_s for p in parts),
            u_sequence=np.concatenate([p.u_sequence for p in parts]),
        )

    def u_dagger(self, result: PlanResult) -> np.ndarray:
        """u_dagger(result, config.u_max): the answer the learner gets."""
        return u_dagger(result, self.config.u_max)

    def act(self, position: np.ndarray, yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(u_dagger float32 (B, 2), h bool (B,)) of plan(position, yaw): the in-process planner_fn."""
        result = self.plan(position, yaw)
        return self.u_dagger(result), np.asarray(result.valid, bool)

    # -------------------------------------------------------------------------- state
    def snapshot(self) -> dict:
        """Every planner's warm starts and lag history (ReapPlanner.state), as copies."""
        return {"planners": [p.state() for p in self.planners]}

    def state(self) -> bytes:
        """snapshot() packed (pack()): what set_state() takes."""
        return pack(self.snapshot())

    def set_state(self, data: bytes) -> None:
        """Put a state() back; PlannerStateError (one line) if it is not one or does not fit."""
        states = unpack(data).get("planners")
        if not isinstance(states, list) or len(states) != len(self.planners):
            got = len(states) if isinstance(states, list) else "no"
            raise PlannerStateError(f"planner state of {got} planners, these envs have {len(self.planners)}")
        backup = [p.state() for p in self.planners]
        try:
            for planner, state in zip(self.planners, states):
                planner.set_state(state)
        except (ValueError, TypeError, AttributeError) as exc:
            for planner, state in zip(self.planners, backup):
                planner.set_state(state)
            raise PlannerStateError(str(exc).splitlines()[0] if str(exc) else type(exc).__name__) from None


def pack(snapshot: dict) -> bytes:
    """A PlannerAgent.snapshot() as bytes (pripg_core.packed_state, format FORMAT)."""
    return packed_state.pack(snapshot, FORMAT)


def unpack(data: bytes) -> dict:
    """pack()'s snapshot back; PlannerStateError (one line) on a malformed payload."""
    return packed_state.unpack(data, FORMAT, "planner state", PlannerStateError)
