"""Motion-capture pose -> the learner observation s_t (eq. sObs) and the heading.

OptiTrack (Section VI-F) reaches ROS 2 through vrpn_mocap as geometry_msgs/PoseStamped on
/vrpn_mocap/<tracker>/pose, frame "world". Motive streams Y-up unless it is set to Z-up:

  - up_axis "z": the pose is already in the arena frame (x right, y towards the goal, z up).
  - up_axis "y": Motive's Y-up frame; it is turned into the Z-up arena frame by the proper
    rotation C = R_x(+90 deg): (x, y, z)_zup = (x_y, -z_y, y_y), orientation R_zup = C R C^T.

The heading psi is the yaw of the rigid body's x axis (the rigid body must be defined in Motive
with its x axis along the Go2's forward direction; `yaw_offset` corrects a rigid body that is
not), psi = atan2(R[1, 0], R[0, 0]) of the Z-up orientation. A calibration (calibration.py)
then maps the floor plane onto the arena: p_arena = R(rotation) p_xy + origin and
psi_arena = psi + rotation + yaw_offset; without one, rotation = 0 and `origin` only moves the
mocap origin onto the arena origin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

_C_YUP_TO_ZUP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


@dataclass(frozen=True)
class PoseConfig:
    """How a mocap pose becomes the arena pose.

    up_axis: the mocap frame's up axis: z, or y (Motive's default).
    origin: arena coordinates X Y of the mocap origin (m), added to every position.
    yaw_offset: added to the measured heading (rad), for a rigid body whose x axis is not the
        Go2's forward direction.
    rotation: the floor-plane rotation from the mocap frame to the arena frame (rad; a
        calibration file's), applied to positions and added to the heading.
    """

    up_axis: str = "z"
    origin: tuple[float, float] = (0.0, 0.0)
    yaw_offset: float = 0.0
    rotation: float = 0.0

    def __post_init__(self) -> None:
        if self.up_axis not in ("z", "y"):
            raise ValueError(f"up_axis must be 'z' or 'y', got {self.up_axis!r}")
        if len(self.origin) != 2 or not all(math.isfinite(v) for v in (*self.origin, self.yaw_offset,
                                                                       self.rotation)):
            raise ValueError(f"origin (2 values) and yaw_offset must be finite, got {self.origin}, "
                             f"{self.yaw_offset}")


@dataclass(frozen=True)
class PlanarPose:
    """Robot position (x, y) in the arena frame (m) and heading yaw (rad, in (-pi, pi])."""

    x: float
    y: float
    yaw: float

    def finite(self) -> bool:
        return math.isfinite(self.x) and math.isfinite(self.y) and math.isfinite(self.yaw)


def quat_to_matrix(qx: float, qy: float, qz: float, qw: float) -> np.ndarray:
    """Rotation matrix of a quaternion (x, y, z, w as in geometry_msgs); normalizes it.

    A zero or non-finite quaternion gives a NaN matrix (the pose is then rejected)."""
    n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if not (math.isfinite(n) and n > 1e-9):
        return np.full((3, 3), np.nan)
    x, y, z, w = qx / n, qy / n, qz / n, qw / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def wrap_angle(a: float) -> float:
    """Angle wrapped into [-pi, pi)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def planar_pose(position: tuple[float, float, float], orientation: tuple[float, float, float, float],
                config: PoseConfig = PoseConfig()) -> PlanarPose:
    """Arena-frame (x, y, yaw) of a mocap pose: position (x, y, z), orientation (x, y, z, w)."""
    p = np.asarray(position, dtype=np.float64)
    r = quat_to_matrix(*orientation)
    if config.up_axis == "y":
        p = _C_YUP_TO_ZUP @ p
        r = _C_YUP_TO_ZUP @ r @ _C_YUP_TO_ZUP.T
    yaw = math.atan2(r[1, 0], r[0, 0]) if np.all(np.isfinite(r)) else math.nan
    if math.isfinite(yaw):
        yaw = wrap_angle(yaw + config.rotation + config.yaw_offset)
    x, y = float(p[0]), float(p[1])
    if config.rotation:
        c, s = math.cos(config.rotation), math.sin(config.rotation)
        x, y = c * x - s * y, s * x + c * y
    return PlanarPose(x + config.origin[0], y + config.origin[1], yaw)


def observation(pose: PlanarPose, goal: tuple[float, float]) -> np.ndarray:
    """s_t = [x, y, x_goal, y_goal] (eq. sObs); heading and obstacles are not part of it."""
    return np.array([pose.x, pose.y, goal[0], goal[1]], dtype=np.float64)


def stamp_seconds(sec: int, nanosec: int) -> float:
    return float(sec) + 1e-9 * float(nanosec)
