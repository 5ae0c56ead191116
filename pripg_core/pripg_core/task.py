"""The navigation task of the paper (Section VI-B): reward, termination, horizon, randomization.

Reward (Section VI-B): r(u_t) = -c_step + r_mag(u_t) with c_step = 1.0 and
r_mag = -0.02 ||u_t||_2^2, plus the terminal rewards +100 (goal) and -200 (crash: a collision
or a fall). Episodes terminate on goal success (distance < 0.3 m), collision, or fall (trunk
z < 0.1 m or base contact); the timeout T_max = 8000 steps is a truncation (not a terminal
state for bootstrapping).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np

from .arena import Arena

# Gymnasium vector env ids of the arena per backend; the simulator package registers them when it
# is imported (gymnasium.make_vec("pripg_sim_node:" + id) imports it by itself).
ENV_IDS = {"mujoco": "PriPG/Go2Arena-v0", "kinematic": "PriPG/KinematicArena-v0"}

# The agent's action box [-ACTION_LIMIT, ACTION_LIMIT]^2 (m/s, body frame; Section VI-C).
ACTION_LIMIT = 0.7


class Outcome(enum.IntEnum):
    """info["outcome"] codes of the vector env, one per env and step (0 while running)."""

    RUNNING = 0
    SUCCESS = 1
    COLLISION = 2
    FALL = 3
    TIMEOUT = 4


# plain ints for the hot path (IntEnum attribute access is slow)
RUNNING, SUCCESS, COLLISION, FALL, TIMEOUT = (int(o) for o in Outcome)


@dataclass
class TaskConfig:
    """Task parameters; defaults are the paper's values (Section VI-B) or the authors' code.

    Attributes:
        arena: geometry, goal (success radius) and spawn rules.
        control_dt: learner period Delta t_ctrl (50 Hz).
        step_cost: c_step.
        magnitude_cost: coefficient of -||u||^2 in r_mag.
        goal_reward: terminal reward on success.
        crash_reward: terminal reward on collision or fall.
        t_max: timeout in control steps (a truncation).
        fall_height: trunk height (m) below which the robot has fallen (MuJoCo backend).
        randomize_obstacles: move each cylinder by up to obstacle_jitter per episode
            (Arena.randomized); off in the paper.
        obstacle_jitter: half-width of the uniform per-axis obstacle displacement (m).
        yaw_hold_gain: wz = gain * (spawn yaw - yaw), the heading hold of the authors' real-robot
            code, so the body frame stays near the world frame rotated by +90 deg.
        yaw_rate_limit: clip of the yaw-hold command (rad/s).
    """

    arena: Arena = field(default_factory=Arena)
    control_dt: float = 0.02
    step_cost: float = 1.0
    magnitude_cost: float = 0.02
    goal_reward: float = 100.0
    crash_reward: float = -200.0
    t_max: int = 8000
    fall_height: float = 0.1
    randomize_obstacles: bool = False
    obstacle_jitter: float = 0.15
    yaw_hold_gain: float = 1.5
    yaw_rate_limit: float = 0.6

    def __post_init__(self) -> None:
        if not isinstance(self.arena, Arena):
            raise ValueError("TaskConfig.arena must be an Arena")
        if self.control_dt <= 0:
            raise ValueError(f"control_dt must be > 0, got {self.control_dt}")
        if int(self.t_max) < 1:
            raise ValueError(f"t_max must be >= 1, got {self.t_max}")
        if self.obstacle_jitter < 0:
            raise ValueError(f"obstacle_jitter must be >= 0, got {self.obstacle_jitter}")

    # ------------------------------------------------------------------------- reward
    def step_reward(self, u: np.ndarray) -> np.ndarray:
        """r(u_t) = -c_step - 0.02 ||u_t||^2 for a batch u of shape (B, 2)."""
        u = np.asarray(u, dtype=np.float64)
        return -self.step_cost - self.magnitude_cost * (u * u).sum(axis=-1)

    def terminal_reward(self, outcome: np.ndarray) -> np.ndarray:
        """+goal_reward on success, crash_reward on collision or fall, 0 otherwise."""
        outcome = np.asarray(outcome)
        r = np.zeros(outcome.shape, dtype=np.float64)
        r[outcome == SUCCESS] = self.goal_reward
        r[(outcome == COLLISION) | (outcome == FALL)] = self.crash_reward
        return r

    def outcome(
        self, success: np.ndarray, collision: np.ndarray, fall: np.ndarray, length: np.ndarray
    ) -> np.ndarray:
        """Outcome code per env. A crash outranks success (touching an obstacle while inside the
        goal disc is still a crash); a fall outranks a collision; timeout only if nothing else."""
        out = np.zeros(np.shape(success), dtype=np.int8)
        out[np.asarray(length) >= self.t_max] = TIMEOUT
        out[np.asarray(success)] = SUCCESS
        out[np.asarray(collision)] = COLLISION
        out[np.asarray(fall)] = FALL
        return out

    def yaw_hold(self, yaw: np.ndarray, yaw_ref: np.ndarray) -> np.ndarray:
        """wz command of the heading hold: gain * wrap(yaw_ref - yaw), clipped."""
        err = (np.asarray(yaw_ref) - np.asarray(yaw) + np.pi) % (2 * np.pi) - np.pi
        return np.clip(self.yaw_hold_gain * err, -self.yaw_rate_limit, self.yaw_rate_limit)

    def yaw_hold_scalar(self, yaw: float, yaw_ref: float) -> float:
        """yaw_hold() of one robot in float arithmetic (the same numbers, without numpy's
        per-call cost on a scalar)."""
        err = (yaw_ref - yaw + math.pi) % (2 * math.pi) - math.pi
        limit = self.yaw_rate_limit
        return min(max(self.yaw_hold_gain * err, -limit), limit)
