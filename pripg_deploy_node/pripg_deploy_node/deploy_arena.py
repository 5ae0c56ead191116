"""The arena a deployment runs in: the policy's own unless the user says otherwise.

A policy file records the arena it was trained in and the goal of its observation s_t
(pripg_learner_node.modules.policy_file; an older file: the paper's). `go2` takes its goal, goal
radius, geofence (the walls) and markers from it. An `--arena FILE`, `--goal` or `--geofence`
replaces the policy's; one that disagrees with it is a warning (the policy was trained for
another room, and drives to a goal it never saw), or an ArenaMismatch with --strict-arena.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from pripg_core.arena import Arena, arena_differences, load_arena
from pripg_learner_node.modules.policy_file import policy_arena


class ArenaMismatch(ValueError):
    """--strict-arena: an arena, goal or geofence that is not the policy's (one line)."""


@dataclass(frozen=True)
class DeployArena:
    """What the node drives in: the arena (markers), goal, goal radius and geofence
    (x_min, x_max, y_min, y_max), and the warnings where they are not the policy's."""

    arena: Arena
    goal: tuple[float, float]
    goal_radius: float
    geofence: tuple[float, float, float, float]
    source: str  # "policy" or the arena file
    warnings: list[str] = field(default_factory=list)


def _walls(arena: Arena) -> tuple[float, float, float, float]:
    return (arena.x_min, arena.x_max, arena.y_min, arena.y_max)


def resolve(policy_meta: dict, arena_file: str = "", goal: Sequence[float] = (), geofence: Sequence[float] = (),
            goal_radius: float = 0.0, strict: bool = False, tol: float = 1e-6) -> DeployArena:
    """The deployment's arena from the policy's meta and the user's overrides (empty / 0: not
    given). Raises ArenaMismatch under `strict` where an override disagrees with the policy."""
    own = policy_arena(policy_meta)
    warnings: list[str] = []
    arena, source = own, "policy"
    if arena_file:
        arena, source = load_arena(arena_file), arena_file
        diff = arena_differences(arena, own, tol)
        if diff:
            warnings.append(f"--arena {arena_file} is not the arena the policy was trained in: {'; '.join(diff)}")
    own_goal = tuple(float(v) for v in policy_meta.get("goal", own.goal))
    chosen_goal = tuple(float(v) for v in goal) if len(goal) else tuple(float(v) for v in arena.goal)
    if len(goal) and not all(math.isclose(a, b, abs_tol=tol) for a, b in zip(chosen_goal, own_goal)):
        warnings.append(f"--goal {chosen_goal} is not the goal the policy was trained for {own_goal}")
    fence = tuple(float(v) for v in geofence) if len(geofence) else _walls(arena)
    if len(geofence) and not all(math.isclose(a, b, abs_tol=tol) for a, b in zip(fence, _walls(own))):
        warnings.append(f"--geofence {list(fence)} is not the walls of the policy's arena {list(_walls(own))}")
    if strict and warnings:
        raise ArenaMismatch(warnings[0] + " (--strict-arena)")
    radius = float(goal_radius) if goal_radius > 0 else float(arena.goal_radius)
    return DeployArena(arena, chosen_goal, radius, fence, source, warnings)  # type: ignore[arg-type]
