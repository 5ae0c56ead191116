"""World/body velocity frames (paper Section VI-A).

The learner acts in the Go2's body frame (v_x forward, v_y left); the planner plans a world-frame
velocity for the single integrator. A robot at yaw psi turns a body velocity v into the world
velocity R(psi) v. At psi = +90 deg this gives the paper's fixed map u_body = (u_y, -u_x).
"""

from __future__ import annotations

import numpy as np


def body_to_world(v_body: np.ndarray, yaw: np.ndarray | float) -> np.ndarray:
    """World-frame velocity R(yaw) v_body; v_body has shape (..., 2), yaw broadcasts to (...)."""
    v = np.asarray(v_body, dtype=np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def world_to_body(v_world: np.ndarray, yaw: np.ndarray | float) -> np.ndarray:
    """Body-frame velocity R(yaw)^T v_world; the inverse of body_to_world."""
    v = np.asarray(v_world, dtype=np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1]], axis=-1)
