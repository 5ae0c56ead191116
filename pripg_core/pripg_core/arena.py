"""The navigation arena of the paper (Section VI-B): one geometry for simulator and planner.

The arena is the single source of truth for obstacle and wall geometry. The simulator uses it
for collision and spawn rules; the planner receives the same numbers (over the privileged
arena topic in the node graph, or this object directly in-process) to build the obstacle and
wall halfspaces of eq. (TightenedSets). Nothing in here is ever part of the learner's
observation s_t (eq. sObs).

Frames: world frame, metres, x to the right, y towards the goal. A robot at yaw psi (rad)
moving with body-frame velocity (v_x, v_y) has world velocity R(psi) [v_x, v_y]^T. The paper's
fixed map u_body = (u_y, -u_x) of a world-frame planner velocity is the psi = +90 deg case.

An arena file (config/arena_paper.yaml is the paper's) describes one room for every command
(`--arena FILE`): walls, cylinders with their radii, the goal and its radius, the spawn region
and yaw. load_arena() reads and checks one: a goal or spawn region outside the walls,
overlapping cylinders or an empty spawn region is a one-line ArenaError.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from .frames import HEADING_REF

# Paper, Section VI-B: six cylinders, symmetric about x = 0.
PAPER_OBSTACLES: tuple[tuple[float, float], ...] = (
    (0.00, 0.15),  # entry
    (0.00, 1.45),  # centre
    (1.30, 0.75),
    (-1.30, 0.75),
    (1.30, -0.45),
    (-1.30, -0.45),
)

# Paper, Section VI-B: the goal position (m).
PAPER_GOAL: tuple[float, float] = (0.0, 2.8)


@dataclass(frozen=True)
class Arena:
    """Geometry, goal and spawn rules of the arena. Defaults are the paper's values.

    Attributes:
        x_min, x_max, y_min, y_max: the four walls (paper: x in [-2.2, 2.0], y in [-2.0, 3.5]).
        obstacles: cylinder centres (x, y) in metres.
        obstacle_radius: physical cylinder radius (paper: 0.23 m), of every cylinder unless
            cylinder_radii gives one per cylinder.
        cylinder_radii: the radius of each cylinder (m), in the order of obstacles; empty: every
            cylinder has obstacle_radius.
        goal: goal position (paper: (0, 2.8)).
        goal_radius: success when the robot centre is closer than this (paper: 0.3 m).
        robot_radius: radius (m) of the disc that stands for the Go2 in the kinematic collision
            test (and the planner's margins); the MuJoCo backend uses real contacts. 0.32 gives
            the authors' crash distance r + 0.3 + 0.02 = 0.55 m.
        spawn_y_max: spawns are drawn with y <= spawn_y_max ("lower half"; the authors' code
            uses y <= 0).
        spawn_x_min, spawn_x_max, spawn_y_min: the rest of the spawn rectangle (m); not set: the
            walls.
        spawn_clearance: extra distance a spawn keeps beyond the collision distance.
        spawn_yaw: yaw of a spawned robot (rad); +90 deg faces the goal as in the paper.
    """

    x_min: float = -2.2
    x_max: float = 2.0
    y_min: float = -2.0
    y_max: float = 3.5
    obstacles: tuple[tuple[float, float], ...] = PAPER_OBSTACLES
    obstacle_radius: float = 0.23
    cylinder_radii: tuple[float, ...] = ()
    goal: tuple[float, float] = PAPER_GOAL
    goal_radius: float = 0.3
    robot_radius: float = 0.32
    spawn_y_max: float = 0.0
    spawn_clearance: float = 0.15
    spawn_yaw: float = HEADING_REF
    spawn_x_min: float | None = None
    spawn_x_max: float | None = None
    spawn_y_min: float | None = None

    def __post_init__(self) -> None:
        if self.cylinder_radii and len(self.cylinder_radii) != len(self.obstacles):
            raise ValueError(f"cylinder_radii has {len(self.cylinder_radii)} radii for "
                             f"{len(self.obstacles)} cylinders")

    # ----------------------------------------------------------------- geometry as arrays
    def obstacle_centers(self) -> np.ndarray:
        """(K, 2) float64 array of cylinder centres."""
        return np.asarray(self.obstacles, dtype=np.float64).reshape(-1, 2)

    def obstacle_radii(self) -> np.ndarray:
        """(K,) float64 array of physical cylinder radii."""
        if self.cylinder_radii:
            return np.asarray(self.cylinder_radii, dtype=np.float64)
        return np.full(len(self.obstacles), self.obstacle_radius, dtype=np.float64)

    def goal_array(self) -> np.ndarray:
        return np.asarray(self.goal, dtype=np.float64)

    def wall_halfspaces(self, margin: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """The four walls as halfspaces a_i^T z + b_i <= 0 (eq. TightenedSets form).

        Returns (a, b) with a of shape (4, 2) and b of shape (4,), for the region that keeps
        the robot centre at least `margin` inside every wall.
        """
        a = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])
        b = np.array(
            [
                self.x_min + margin,  # -x + x_min + m <= 0  <=>  x >= x_min + m
                -(self.x_max - margin),
                self.y_min + margin,
                -(self.y_max - margin),
            ]
        )
        return a, b

    # ----------------------------------------------------------------------- predicates
    def obstacle_distances(self, xy: np.ndarray) -> np.ndarray:
        """Distance of each position to each cylinder surface, shape (..., K)."""
        xy = np.asarray(xy, dtype=np.float64)
        c = self.obstacle_centers()
        d = np.hypot(xy[..., 0, None] - c[:, 0], xy[..., 1, None] - c[:, 1])  # 2.5x norm's speed
        return d - self.obstacle_radii()

    def wall_distances(self, xy: np.ndarray) -> np.ndarray:
        """Distance of each position to each wall (positive inside), shape (..., 4)."""
        a, b = self.wall_halfspaces(0.0)
        return -(np.asarray(xy, dtype=np.float64) @ a.T + b)

    def in_collision(self, xy: np.ndarray, robot_radius: float | None = None) -> np.ndarray:
        """True where a disc of `robot_radius` at xy touches a cylinder or a wall."""
        r = self.robot_radius if robot_radius is None else robot_radius
        hit_obstacle = (self.obstacle_distances(xy) <= r).any(axis=-1)
        hit_wall = (self.wall_distances(xy) <= r).any(axis=-1)
        return hit_obstacle | hit_wall

    def at_goal(self, xy: np.ndarray) -> np.ndarray:
        """True where the robot centre is within goal_radius of the goal."""
        xy = np.asarray(xy, dtype=np.float64)
        gx, gy = self.goal
        return np.hypot(xy[..., 0] - gx, xy[..., 1] - gy) < self.goal_radius

    # -------------------------------------------------------------------------- spawning
    def spawn_box(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) corners of the spawn rectangle: the spawn_* bounds, the walls where unset."""
        lo = np.array([self.x_min if self.spawn_x_min is None else self.spawn_x_min,
                       self.y_min if self.spawn_y_min is None else self.spawn_y_min])
        hi = np.array([self.x_max if self.spawn_x_max is None else self.spawn_x_max,
                       min(self.spawn_y_max, self.y_max)])
        return lo, hi

    def spawn_valid(self, xy: np.ndarray) -> np.ndarray:
        """Spawn rule: lower half, clear of every cylinder and wall by a clearance."""
        xy = np.asarray(xy, dtype=np.float64)
        clear = self.robot_radius + self.spawn_clearance
        ok = xy[..., 1] <= self.spawn_y_max
        if self.spawn_x_min is not None:
            ok &= xy[..., 0] >= self.spawn_x_min
        if self.spawn_x_max is not None:
            ok &= xy[..., 0] <= self.spawn_x_max
        if self.spawn_y_min is not None:
            ok &= xy[..., 1] >= self.spawn_y_min
        ok &= (self.obstacle_distances(xy) > clear).all(axis=-1)
        ok &= (self.wall_distances(xy) > clear).all(axis=-1)
        return ok

    def sample_spawns(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Draw n spawn positions uniformly over the valid lower half (rejection sampling)."""
        out = np.empty((0, 2))
        lo, hi = self.spawn_box()
        for _ in range(1000):
            cand = rng.uniform(lo, hi, size=(max(4 * n, 16), 2))
            out = np.concatenate([out, cand[self.spawn_valid(cand)]])
            if len(out) >= n:
                return out[:n]
        raise RuntimeError("arena spawn region is empty: check spawn_y_max and clearances")

    def randomized(self, rng: np.random.Generator, jitter: float) -> Arena:
        """A copy with every cylinder moved uniformly by up to `jitter` m in x and y.

        Used for the optional per-episode obstacle randomization (a harder POMDP).
        """
        centers = self.obstacle_centers() + rng.uniform(-jitter, jitter, size=(len(self.obstacles), 2))
        return replace(self, obstacles=tuple(map(tuple, centers.tolist())))


# ------------------------------------------------------------------------------ arena files
class ArenaError(ValueError):
    """An arena file that cannot be read or describes no usable arena (one-line message)."""


# Grid step (m) of the search for a spawn point that the spawn rule accepts.
_SPAWN_GRID = 0.02


def check_arena(arena: Arena) -> None:
    """Raise ArenaError (one line) unless the goal and the spawn region lie inside the walls,
    no two cylinders overlap and at least one spawn point satisfies the spawn rule."""
    if not (arena.x_min < arena.x_max and arena.y_min < arena.y_max):
        raise ArenaError(f"walls: x_min < x_max and y_min < y_max needed, got x [{arena.x_min}, "
                         f"{arena.x_max}], y [{arena.y_min}, {arena.y_max}]")
    gx, gy = arena.goal
    if not (arena.x_min < gx < arena.x_max and arena.y_min < gy < arena.y_max):
        raise ArenaError(f"goal ({gx}, {gy}) is outside the walls x [{arena.x_min}, {arena.x_max}], "
                         f"y [{arena.y_min}, {arena.y_max}]")
    if arena.goal_radius <= 0 or arena.robot_radius <= 0:
        raise ArenaError("goal radius and robot radius must be > 0")
    centers, radii = arena.obstacle_centers(), arena.obstacle_radii()
    if (radii <= 0).any():
        k = int(np.flatnonzero(radii <= 0)[0])
        raise ArenaError(f"cylinder {k} has radius {radii[k]}: radii must be > 0")
    for i in range(len(centers)):
        for j in range(i + 1, len(centers)):
            gap = math.dist(centers[i], centers[j]) - radii[i] - radii[j]
            if gap < 0:
                raise ArenaError(f"cylinders {i} ({centers[i, 0]}, {centers[i, 1]}) and {j} "
                                 f"({centers[j, 0]}, {centers[j, 1]}) overlap by {-gap:.3f} m")
    hit = np.flatnonzero(arena.obstacle_distances(np.asarray(arena.goal)) <= 0)
    if len(hit):
        raise ArenaError(f"goal ({gx}, {gy}) is inside cylinder {int(hit[0])}")
    lo, hi = arena.spawn_box()
    if (lo < [arena.x_min, arena.y_min]).any() or (hi > [arena.x_max, arena.y_max]).any() or \
            (lo > [arena.x_max, arena.y_max]).any():
        raise ArenaError(f"spawn region x [{lo[0]}, {hi[0]}], y [{lo[1]}, {hi[1]}] is outside the walls "
                         f"x [{arena.x_min}, {arena.x_max}], y [{arena.y_min}, {arena.y_max}]")
    xs = np.arange(lo[0], hi[0] + 1e-9, _SPAWN_GRID)
    ys = np.arange(lo[1], hi[1] + 1e-9, _SPAWN_GRID)
    grid = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    if not len(grid) or not arena.spawn_valid(grid).any():
        clear = arena.robot_radius + arena.spawn_clearance
        raise ArenaError(f"spawn region x [{lo[0]}, {hi[0]}], y [{lo[1]}, {hi[1]}] is empty: no point in it "
                         f"is {clear:.2f} m (robot radius + spawn clearance) clear of every cylinder and wall")


# An arena file's layout: section -> {key: Arena field}; cylinders are a list of {x, y, radius}.
_FILE_KEYS: dict[str, dict[str, str]] = {
    "walls": {"x_min": "x_min", "x_max": "x_max", "y_min": "y_min", "y_max": "y_max"},
    "goal": {"x": "goal_x", "y": "goal_y", "radius": "goal_radius"},
    "spawn": {"x_min": "spawn_x_min", "x_max": "spawn_x_max", "y_min": "spawn_y_min",
              "y_max": "spawn_y_max", "clearance": "spawn_clearance", "yaw_deg": "spawn_yaw_deg"},
    "robot": {"radius": "robot_radius"},
}
_REQUIRED = ("walls", "cylinders", "goal")


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ArenaError(f"{where}: expected a finite number, got {value!r}")
    return float(value)


def arena_from_dict(data: Mapping[str, Any], base: Arena | None = None) -> Arena:
    """The Arena an arena file's mapping describes (keys absent: `base`'s, the paper's by
    default), checked with check_arena. ArenaError names the key of any mistake."""
    base = Arena() if base is None else base
    if not isinstance(data, Mapping):
        raise ArenaError(f"expected a mapping with {', '.join(_REQUIRED)}, got {type(data).__name__}")
    unknown = sorted(set(data) - set(_FILE_KEYS) - {"cylinders"})
    if unknown:
        raise ArenaError(f"unknown key {unknown[0]!r} (known: {', '.join([*_FILE_KEYS, 'cylinders'])})")
    missing = [k for k in _REQUIRED if k not in data]
    if missing:
        raise ArenaError(f"missing section {missing[0]!r} (an arena file has {', '.join(_REQUIRED)})")
    values: dict[str, Any] = {}
    for section, keys in _FILE_KEYS.items():
        part = data.get(section) or {}
        if not isinstance(part, Mapping):
            raise ArenaError(f"{section}: expected a mapping of {', '.join(keys)}")
        for key, value in part.items():
            if key not in keys:
                raise ArenaError(f"{section}: unknown key {key!r} (known: {', '.join(keys)})")
            values[keys[key]] = _number(value, f"{section}.{key}")
    cylinders = data["cylinders"] or []
    if not isinstance(cylinders, list):
        raise ArenaError("cylinders: expected a list of {x, y, radius}")
    centers, radii = [], []
    for k, cyl in enumerate(cylinders):
        if not isinstance(cyl, Mapping) or set(cyl) != {"x", "y", "radius"}:
            raise ArenaError(f"cylinders[{k}]: expected {{x, y, radius}}, got {cyl!r}")
        centers.append((_number(cyl["x"], f"cylinders[{k}].x"), _number(cyl["y"], f"cylinders[{k}].y")))
        radii.append(_number(cyl["radius"], f"cylinders[{k}].radius"))
    goal = (values.pop("goal_x", base.goal[0]), values.pop("goal_y", base.goal[1]))
    if "spawn_yaw_deg" in values:
        values["spawn_yaw"] = math.radians(values.pop("spawn_yaw_deg"))
    # one shared radius stays obstacle_radius (the paper's form); different radii: one each
    if radii and all(r == radii[0] for r in radii):
        values.update(obstacle_radius=radii[0], cylinder_radii=())
    else:
        values.update(cylinder_radii=tuple(radii))
    arena = replace(base, obstacles=tuple(centers), goal=goal, **values)
    check_arena(arena)
    return arena


def arena_to_dict(arena: Arena) -> dict[str, Any]:
    """The arena file's mapping of `arena` (arena_from_dict's inverse)."""
    spawn = {k: getattr(arena, f) for k, f in _FILE_KEYS["spawn"].items()
             if f != "spawn_yaw_deg" and getattr(arena, f) is not None}
    spawn["yaw_deg"] = math.degrees(arena.spawn_yaw)
    return {
        "walls": {k: getattr(arena, f) for k, f in _FILE_KEYS["walls"].items()},
        "cylinders": [{"x": float(c[0]), "y": float(c[1]), "radius": float(r)}
                      for c, r in zip(arena.obstacle_centers(), arena.obstacle_radii())],
        "goal": {"x": float(arena.goal[0]), "y": float(arena.goal[1]), "radius": arena.goal_radius},
        "spawn": spawn,
        "robot": {"radius": arena.robot_radius},
    }


def load_arena(path: str | Path) -> Arena:
    """The checked Arena of an arena file (YAML); ArenaError "<path>: <what is wrong>"."""
    from .config_io import ConfigError, load_yaml

    try:
        return arena_from_dict(load_yaml(path))
    except ConfigError as err:
        raise ArenaError(str(err)) from None
    except ArenaError as err:
        raise ArenaError(f"{path}: {err}") from None


def arena_differences(arena: Arena, other: Arena, tol: float = 1e-6) -> list[str]:
    """What differs between two arenas, in words ("goal (0.0, 2.8) vs (1.0, 2.0)"): walls,
    cylinders, goal and goal radius, within `tol` m (float32 round trips agree); [] if none."""
    out = []
    walls = np.array([arena.x_min, arena.x_max, arena.y_min, arena.y_max])
    walls_o = np.array([other.x_min, other.x_max, other.y_min, other.y_max])
    if not np.allclose(walls, walls_o, atol=tol, rtol=0):
        out.append(f"walls {walls.tolist()} vs {walls_o.tolist()}")
    cyl = np.column_stack([arena.obstacle_centers(), arena.obstacle_radii()])
    cyl_o = np.column_stack([other.obstacle_centers(), other.obstacle_radii()])
    if cyl.shape != cyl_o.shape or not np.allclose(cyl, cyl_o, atol=tol, rtol=0):
        out.append(f"cylinders ({len(cyl)} vs {len(cyl_o)}, x y radius) differ")
    if not np.allclose(arena.goal, other.goal, atol=tol, rtol=0):
        out.append(f"goal {tuple(arena.goal)} vs {tuple(other.goal)}")
    if abs(arena.goal_radius - other.goal_radius) > tol:
        out.append(f"goal radius {arena.goal_radius} vs {other.goal_radius}")
    return out
