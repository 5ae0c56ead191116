"""Privileged state of the simulator: z_t of eq. (zObs) and more, never part of s_t (eq. sObs).

The planner agent (REAP) reads this; the learning agent only passes it through to a planner
callable. In the node graph it travels on the separate /pripg/privileged/* topics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class PrivilegedState:
    """Batched privileged state of B environments.

    Attributes:
        position: (B, 2) float64 world (x, y) of the robot, z_t = h_z(x_t) of eq. (zObs).
        yaw: (B,) float64 heading in rad (world frame).
        full_state: (B, n) float64 backend-specific state (kinematic: [vx_body, vy_body];
            MuJoCo: qpos and qvel of the Go2); n may be 0.
    """

    position: np.ndarray
    yaw: np.ndarray
    full_state: np.ndarray

    def __post_init__(self) -> None:
        self.position = np.asarray(self.position, dtype=np.float64)
        self.yaw = np.asarray(self.yaw, dtype=np.float64)
        self.full_state = np.asarray(self.full_state, dtype=np.float64)
        b = self.position.shape[0] if self.position.ndim == 2 else -1
        if self.position.ndim != 2 or self.position.shape[1] != 2:
            raise ValueError(f"position must have shape (B, 2), got {self.position.shape}")
        if self.yaw.shape != (b,):
            raise ValueError(f"yaw must have shape ({b},), got {self.yaw.shape}")
        if self.full_state.ndim != 2 or self.full_state.shape[0] != b:
            raise ValueError(f"full_state must have shape ({b}, n), got {self.full_state.shape}")

    @property
    def num_envs(self) -> int:
        return int(self.position.shape[0])
