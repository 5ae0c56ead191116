"""`ros2 run pripg_sim_node go2_standin`: one simulated Go2 in real time behind the Go2's ROS 2
sport interface and an OptiTrack-like pose stream, for deployment tests without the robot.

In:  unitree_api/msg/Request on /api/sport/request (reliable): Move (api_id 1008, parameter JSON
     {"x": vx, "y": vy, "z": wz}, body frame), StopMove (1003); other api ids are answered
     with an error code and stop the robot. A Move older than move_timeout (0.5 s) means stop.
Out: geometry_msgs/PoseStamped on /vrpn_mocap/go2/pose like vrpn_mocap (120 Hz, sensor-data QoS,
     frame "world", Z-up or Motive's Y-up, optional Gaussian noise and dropouts);
     unitree_api/msg/Response on /api/sport/response (code 0 = done);
     std_msgs/String JSON on /go2_standin/requests: every request as received (api_id, id,
     parameter, receive time), so tests see a StopMove "on the wire";
     std_msgs/String JSON on /go2_standin/state at 10 Hz: true pose, command, contacts.

Backends: "mujoco" (go2_mujoco.Go2Sim: the MuJoCo Go2 under the frozen walking policy, in the
paper's arena or the --arena file's) or "kinematic" (KinematicGo2 below: a first-order velocity
lag, cheap, for tests). With --pose-source mocap4r2 the pose goes out as the mocap4r2 OptiTrack
driver sends it: mocap4r2_msgs/RigidBodies on rigid_bodies (reliable, frame "map"), the robot
named --rigid-body. --mocap-frame ROT_DEG X Y puts the poses in a mocap frame that is not the
arena's (arena = R(rot) mocap + (x, y)), to rehearse `calibrate` and `go2 --calibration`.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from std_msgs.msg import String

from pripg_core import sport_api
from pripg_core.arena import Arena, load_arena
from pripg_core.frames import HEADING_REF, yaw_from_quaternion
from pripg_ros import entry, parameters
from unitree_api.msg import Request, Response

from .kinematic import KINEMATIC_FIT

API_ID_STOP_MOVE = sport_api.STOP_MOVE
API_ID_MOVE = sport_api.MOVE


class KinematicGo2:
    """One robot: v += (1 - exp(-dt/tau)) (u - v) for u = (vx, vy, wz), then the pose moves with
    the body velocity rotated by the heading (tau from KINEMATIC_FIT, fitted to Go2Sim)."""

    def __init__(self, x: float, y: float, yaw: float, tau: float = KINEMATIC_FIT.tau,
                 arena: Arena | None = None) -> None:
        self.p = np.array([x, y], dtype=np.float64)
        self.psi = float(yaw)
        self.v = np.zeros(3)
        self.tau = float(tau)
        self.arena = arena

    def tick(self, command: np.ndarray, dt: float = 0.02) -> None:
        self.v += (1.0 - math.exp(-dt / self.tau)) * (np.asarray(command, dtype=np.float64) - self.v)
        c, s = math.cos(self.psi), math.sin(self.psi)
        self.p += dt * np.array([c * self.v[0] - s * self.v[1], s * self.v[0] + c * self.v[1]])
        self.psi = (self.psi + dt * self.v[2] + math.pi) % (2 * math.pi) - math.pi

    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Trunk position (3,) and quaternion (w, x, y, z), like Go2Sim.pose()."""
        return (np.array([self.p[0], self.p[1], 0.3]),
                np.array([math.cos(self.psi / 2), 0.0, 0.0, math.sin(self.psi / 2)]))

    def collided(self) -> bool:
        return self.arena is not None and bool(self.arena.in_collision(self.p))

    def fallen(self) -> bool:
        return False


class SportState:
    """The sport-mode command state machine (ROS-free): last Move, StopMove, Move timeout."""

    def __init__(self, move_timeout: float = 0.5) -> None:
        self.move_timeout = float(move_timeout)
        self.velocity = np.zeros(3)
        self.t_move = -math.inf

    def request(self, api_id: int, parameter: str, now: float) -> int:
        """Apply one request; returns the response code (0 ok, 1 bad parameter, 2 unsupported)."""
        if api_id == API_ID_MOVE:
            try:
                p = json.loads(parameter)
                v = np.array([float(p["x"]), float(p["y"]), float(p["z"])])
            except (ValueError, TypeError, KeyError):
                return 1
            if not np.all(np.isfinite(v)):
                return 1
            self.velocity, self.t_move = v, now
            return 0
        self.velocity, self.t_move = np.zeros(3), -math.inf  # StopMove, or anything unknown
        return 0 if api_id == API_ID_STOP_MOVE else 2

    def command(self, now: float) -> np.ndarray:
        return self.velocity if now - self.t_move <= self.move_timeout else np.zeros(3)


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (w, x, y, z) quaternions."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])


_Q_C = np.array([math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0])  # R_x(+90 deg)


def to_y_up(pos: np.ndarray, quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Z-up arena pose -> Motive's Y-up frame (the inverse of pose_input's C = R_x(+90 deg))."""
    q_c_inv = _Q_C * np.array([1, -1, -1, -1])
    return np.array([pos[0], pos[2], -pos[1]]), quat_mul(quat_mul(q_c_inv, quat), _Q_C)


POSE_TOPIC = "/vrpn_mocap/go2/pose"
def to_mocap_frame(pos: np.ndarray, quat: np.ndarray, rot_deg: float, x: float, y: float) -> tuple[np.ndarray, np.ndarray]:
    """Arena pose -> a mocap frame placed at (x, y) and rotated by rot_deg in the arena
    (arena = R(rot) mocap + (x, y)): position R^T (p - (x, y)), heading - rot."""
    r = math.radians(rot_deg)
    c, s = math.cos(r), math.sin(r)
    dx, dy = pos[0] - x, pos[1] - y
    q_rot = np.array([math.cos(-r / 2), 0.0, 0.0, math.sin(-r / 2)])
    return np.array([c * dx + s * dy, -s * dx + c * dy, pos[2]]), quat_mul(q_rot, quat)


# Every flag is also a read-only ROS parameter of the same name (config/go2_standin.yaml).
PARAMETERS = ["backend", "x", "y", "yaw", "pose_topic", "pose_rate", "frame_id", "up_axis", "noise", "dropout",
              "move_timeout", "seed", "empty_arena", "arena", "pose_source", "rigid_body", "mocap_frame"]
RANGES = {"pose_rate": (1.0, None), "noise": (0.0, None), "dropout": (0.0, 1.0), "move_timeout": (0.0, None)}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="go2_standin", description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--backend", choices=["mujoco", "kinematic"], default="mujoco",
                   help="the MuJoCo Go2 under its walking policy, or the kinematic velocity lag")
    p.add_argument("--x", type=float, default=0.0, help="start position x (m)")
    p.add_argument("--y", type=float, default=-1.2, help="start position y (m)")
    p.add_argument("--yaw", type=float, default=HEADING_REF, help="start heading (rad)")
    p.add_argument("--pose-topic", default=POSE_TOPIC, help="PoseStamped topic published")
    p.add_argument("--pose-rate", type=float, default=120.0, help="pose stream rate (Hz)")
    p.add_argument("--frame-id", default="world", help="header.frame_id of the poses")
    p.add_argument("--up-axis", choices=["z", "y"], default="z", help="pose frame: z-up, or Motive's y-up")
    p.add_argument("--noise", type=float, default=0.0, help="position noise std (m)")
    p.add_argument("--dropout", type=float, default=0.0, help="probability a pose is not sent")
    p.add_argument("--move-timeout", type=float, default=0.5, help="a Move older than this means stop (s)")
    p.add_argument("--seed", type=int, default=0, help="seed of the noise and dropouts")
    p.add_argument("--empty-arena", action="store_true",
                   help="no cylinders or walls (without it: the paper's arena or --arena's, reported in "
                   "state.collided)")
    p.add_argument("--arena", default="", metavar="FILE",
                   help="arena file (config/arena_paper.yaml's layout) of the cylinders and walls; empty: the paper's")
    p.add_argument("--pose-source", choices=["pose_stamped", "mocap4r2"], default="pose_stamped",
                   help="pose_stamped: PoseStamped like vrpn_mocap; mocap4r2: RigidBodies like mocap4r2's "
                   "OptiTrack driver (on rigid_bodies unless --pose-topic is given, frame map unless --frame-id)")
    p.add_argument("--rigid-body", default="1", help="rigid_body_name of the robot in RigidBodies")
    p.add_argument("--mocap-frame", type=float, nargs=3, default=[0.0, 0.0, 0.0], metavar=("ROT_DEG", "X", "Y"),
                   help="the mocap frame in the arena: poses are published as mocap = R(rot)^T (arena - (x, y)), "
                   "heading - rot")
    return p


class Go2StandinNode(Node):
    """The robot (MuJoCo or kinematic) behind the sport interface, with its pose stream."""

    def __init__(self, a: argparse.Namespace) -> None:
        super().__init__("go2_standin")
        parameters.declare_flags(self, a, build_parser(), PARAMETERS, ranges=RANGES)
        self.a = a
        # the paper's cylinders and walls (or the arena file's), as in training
        arena = None if a.empty_arena else (load_arena(a.arena) if a.arena else Arena())
        if a.backend == "mujoco":
            from .go2_mujoco import Go2Sim
            self.robot = Go2Sim(arena)
            self.robot.reset(a.x, a.y, a.yaw)
        else:
            self.robot = KinematicGo2(a.x, a.y, a.yaw, arena=arena)
        self.rng = np.random.default_rng(a.seed)
        self.sport = SportState(a.move_timeout)
        reliable = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        if a.pose_source == "mocap4r2":
            from mocap4r2_msgs.msg import RigidBodies

            a.pose_topic = "rigid_bodies" if a.pose_topic == POSE_TOPIC else a.pose_topic
            a.frame_id = "map" if a.frame_id == "world" else a.frame_id
            self.frame_number = 0
            self.pose_pub = self.create_publisher(RigidBodies, a.pose_topic, reliable)
        else:
            self.pose_pub = self.create_publisher(PoseStamped, a.pose_topic, qos_profile_sensor_data)
        self.resp_pub = self.create_publisher(Response, "/api/sport/response", reliable)
        self.log_pub = self.create_publisher(String, "/go2_standin/requests", reliable)
        self.state_pub = self.create_publisher(String, "/go2_standin/state", reliable)
        self.create_subscription(Request, "/api/sport/request", self.on_request, reliable)
        self.create_timer(0.02, self.on_physics)
        self.create_timer(1.0 / a.pose_rate, self.on_pose)
        self.create_timer(0.1, self.on_state)
        self.get_logger().info(f"Go2 stand-in ({a.backend}) at ({a.x:.2f}, {a.y:.2f}, {a.yaw:.2f}), "
                               f"pose on {a.pose_topic} at {a.pose_rate:g} Hz ({a.up_axis}-up)")

    def on_request(self, msg: Request) -> None:
        now = time.monotonic()
        code = self.sport.request(msg.header.identity.api_id, msg.parameter, now)
        self.log_pub.publish(String(data=json.dumps({"api_id": msg.header.identity.api_id,
                                                     "id": msg.header.identity.id,
                                                     "parameter": msg.parameter, "t": time.time(),
                                                     "code": code})))
        resp = Response()
        resp.header.identity.id = msg.header.identity.id
        resp.header.identity.api_id = msg.header.identity.api_id
        resp.header.status.code = code
        self.resp_pub.publish(resp)

    def on_physics(self) -> None:
        if self.a.backend == "mujoco":
            self.robot.tick(self.sport.command(time.monotonic()))
        else:
            self.robot.tick(self.sport.command(time.monotonic()), 0.02)

    def on_pose(self) -> None:
        a = self.a
        if a.dropout > 0 and self.rng.random() < a.dropout:
            return
        pos, quat = self.robot.pose()
        if any(a.mocap_frame):
            pos, quat = to_mocap_frame(pos, quat, *a.mocap_frame)
        if a.noise > 0:
            pos = pos + self.rng.normal(0.0, a.noise, 3)
        if a.up_axis == "y":
            pos, quat = to_y_up(pos, quat)
        msg = PoseStamped()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = a.frame_id
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in pos)
        o = msg.pose.orientation
        o.w, o.x, o.y, o.z = (float(v) for v in quat)
        if a.pose_source == "mocap4r2":
            from mocap4r2_msgs.msg import RigidBodies, RigidBody

            self.frame_number += 1
            msg = RigidBodies(header=msg.header, frame_number=self.frame_number,
                              rigidbodies=[RigidBody(rigid_body_name=a.rigid_body, pose=msg.pose)])
        self.pose_pub.publish(msg)

    def on_state(self) -> None:
        pos, (w, x, y, z) = self.robot.pose()
        yaw = yaw_from_quaternion(x, y, z, w)
        self.state_pub.publish(String(data=json.dumps({
            "x": float(pos[0]), "y": float(pos[1]), "yaw": yaw,
            "command": self.sport.command(time.monotonic()).tolist(),
            "collided": bool(self.robot.collided()), "fallen": bool(self.robot.fallen())})))


def main(argv: list[str] | None = None) -> int:
    return entry.run_node("go2_standin", Go2StandinNode, build_parser(), argv)


if __name__ == "__main__":
    raise SystemExit(main())
