"""Where the deploy node's poses come from: a PoseStamped topic or mocap4r2 RigidBodies.

- "pose_stamped": geometry_msgs/PoseStamped, one rigid body per topic (vrpn_mocap,
  natnet_ros2, the Go2 stand-in).
- "mocap4r2": mocap4r2_msgs/RigidBodies of the mocap4r2 OptiTrack driver, every tracked body in
  one message on `rigid_bodies` (reliable, frame "map"); the body is picked by its
  rigid_body_name (OptiTrack: the numeric id as text, `--rigid-body 1`). A frame without that
  body gives no pose, so the pose timeout stops the robot as it does for a silent PoseStamped
  topic.

Either way a message becomes a MocapPose (position, orientation, stamp, frame), the input of
pose_input.planar_pose and of the same checks (NaN, stale, jump, frame, geofence) in safety.py.
A best-effort subscriber (sensor-data QoS) receives from reliable and best-effort publishers.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

SOURCES = ("pose_stamped", "mocap4r2")
MOCAP4R2_TOPIC = "rigid_bodies"


@dataclass(frozen=True)
class MocapPose:
    """One body's pose as the mocap system gave it (mocap frame)."""

    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]  # x, y, z, w
    stamp: tuple[int, int]  # sec, nanosec
    frame_id: str


def _pose(pose: Any, header: Any) -> MocapPose:
    p, q = pose.position, pose.orientation
    return MocapPose((p.x, p.y, p.z), (q.x, q.y, q.z, q.w), (header.stamp.sec, header.stamp.nanosec),
                     header.frame_id)


def from_pose_stamped(msg: Any) -> MocapPose:
    return _pose(msg.pose, msg.header)


def rigid_body_reader(rigid_body: str) -> Callable[[Any], MocapPose | None]:
    """A reader of RigidBodies messages: the pose of the body named `rigid_body` (None when the
    frame does not hold it)."""
    def read(msg: Any) -> MocapPose | None:
        for body in msg.rigidbodies:
            if body.rigid_body_name == rigid_body:
                return _pose(body.pose, msg.header)
        return None
    return read


def message_type(source: str) -> type:
    """The ROS message class of a pose source."""
    if source == "mocap4r2":
        from mocap4r2_msgs.msg import RigidBodies

        return RigidBodies
    if source == "pose_stamped":
        from geometry_msgs.msg import PoseStamped

        return PoseStamped
    raise ValueError(f"pose source {source!r}: one of {', '.join(SOURCES)}")


def reader(source: str, rigid_body: str = "") -> Callable[[Any], MocapPose | None]:
    """msg -> MocapPose (or None) for a pose source; mocap4r2 needs the rigid body's name."""
    if source == "mocap4r2":
        if not rigid_body:
            raise ValueError("--pose-source mocap4r2 needs --rigid-body ID (the rigid_body_name, e.g. 1)")
        return rigid_body_reader(rigid_body)
    message_type(source)  # checks the name
    return from_pose_stamped
