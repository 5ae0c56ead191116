"""The navigation arena of the paper (Section VI-B): one geometry for simulator and planner.

The arena is the single source of truth for obstacle and wall geometry. The simulator uses it
for collision and spawn rules; the planner receives the same numbers (over the privileged
arena topic in the node graph, or this object directly in-process) to build the obstacle and
wall halfspaces of eq. (TightenedSets). Nothing in here is ever part of the learner's
observation s_t (eq. sObs).

Frames: world frame, metres, x to the right, y towards the goal. A robot at yaw psi (rad)
moving with body-frame velocity (v_x, v_y) has world velocity R(psi) [v_x, v_y]^T. The paper's
fixed map u_body = (u_y, -u_x) of a world-frame planner velocity is the psi = +90 deg case.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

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
        obstacle_radius: physical cylinder radius (paper: 0.23 m).
        goal: goal position (paper: (0, 2.8)).
        goal_radius: success when the robot centre is closer than this (paper: 0.3 m).
        robot_radius: radius (m) of the disc that stands for the Go2 in the kinematic collision
            test (and the planner's margins); the MuJoCo backend uses real contacts. 0.32 gives
            the authors' crash distance r + 0.3 + 0.02 = 0.55 m.
        spawn_y_max: spawns are drawn with y <= spawn_y_max ("lower half"; the authors' code
            uses y <= 0).
        spawn_clearance: extra distance a spawn keeps beyond the collision distance.
        spawn_yaw: yaw of a spawned robot (rad); +90 deg faces the goal as in the paper.
    """

    x_min: float = -2.2
    x_max: float = 2.0
    y_min: float = -2.0
    y_max: float = 3.5
    obstacles: tuple[tuple[float, float], ...] = PAPER_OBSTACLES
    obstacle_radius: float = 0.23
    goal: tuple[float, float] = PAPER_GOAL
    goal_radius: float = 0.3
    robot_radius: float = 0.32
    spawn_y_max: float = 0.0
    spawn_clearance: float = 0.15
    spawn_yaw: float = HEADING_REF

    # ----------------------------------------------------------------- geometry as arrays
    def obstacle_centers(self) -> np.ndarray:
        """(K, 2) float64 array of cylinder centres."""
        return np.asarray(self.obstacles, dtype=np.float64).reshape(-1, 2)

    def obstacle_radii(self) -> np.ndarray:
        """(K,) float64 array of physical cylinder radii."""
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
    def spawn_valid(self, xy: np.ndarray) -> np.ndarray:
        """Spawn rule: lower half, clear of every cylinder and wall by a clearance."""
        xy = np.asarray(xy, dtype=np.float64)
        clear = self.robot_radius + self.spawn_clearance
        ok = xy[..., 1] <= self.spawn_y_max
        ok &= (self.obstacle_distances(xy) > clear).all(axis=-1)
        ok &= (self.wall_distances(xy) > clear).all(axis=-1)
        return ok

    def sample_spawns(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Draw n spawn positions uniformly over the valid lower half (rejection sampling)."""
        out = np.empty((0, 2))
        lo = np.array([self.x_min, self.y_min])
        hi = np.array([self.x_max, min(self.spawn_y_max, self.y_max)])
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
