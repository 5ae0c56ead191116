"""World/body velocity frames (paper Section VI-A).

The learner acts in the Go2's body frame (v_x forward, v_y left); the planner plans a world-frame
velocity for the single integrator. A robot at yaw psi turns a body velocity v into the world
velocity R(psi) v. At psi = +90 deg this gives the paper's fixed map u_body = (u_y, -u_x).
"""

from __future__ import annotations

import math

import numpy as np

# The heading the policy is trained and deployed at: the spawn yaw psi_0 = +90 deg (the robot
# faces the goal, +y), held by the yaw hold (Section VI-A and the authors' real-robot code).
HEADING_REF = math.pi / 2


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


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Yaw (rad, rotation about +z) of a unit quaternion in geometry_msgs order (x, y, z, w)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
