"""`ros2 run pripg_sim_node go2_standin`: one simulated Go2 in real time behind the Go2's ROS 2
sport interface and an OptiTrack-like pose stream, for deployment tests without the robot.

In:  unitree_api/msg/Request on /api/sport/request (reliable): Move (api_id 1008, parameter JSON
     {"x": vx, "y": vy, "z": wz}, body frame), StopMove (1003), StandUp (1004), BalanceStand
     (1002), RecoveryStand (1006), Damp (1001), StandDown (1005); SportState below is the
     robot's behaviour: it starts lying damp (--standing: balanced) and refuses Move until it
     stands; the last Move is held for move_timeout (1.0 s), as the Go2 coasts.
Out: geometry_msgs/PoseStamped on /vrpn_mocap/go2/pose like vrpn_mocap (120 Hz, sensor-data QoS,
     frame "world", Z-up or Motive's Y-up, optional Gaussian noise and dropouts);
     unitree_api/msg/Response on /api/sport/response (code 0 = done), only to requests that
     want one (header.policy.noreply false);
     unitree_go/msg/SportModeState on /sportmodestate (100 Hz): mode, position, velocity;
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
from unitree_go.msg import SportModeState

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


# The stand-in's answer codes (the real robot has its own non-zero codes; the deploy node
# takes any non-zero code as a refusal).
OK, BAD_PARAMETER, UNSUPPORTED, NOT_STANDING = 0, 1, 2, 3
# SportModeState.mode numbers (Unitree's sport service)
IDLE, BALANCE_STAND, LOCOMOTION, LIE_DOWN, JOINT_LOCK, DAMPING = 0, 1, 3, 5, 6, 7
WALKING = (BALANCE_STAND, LOCOMOTION)


class SportState:
    """The sport service as the Go2 runs it (ROS-free): its mode, the last Move, StopMove, and
    how long a Move is held.

    Move walks only in balanceStand (1) or locomotion (3) and is refused (NOT_STANDING) in any
    other mode; StandUp (1004) locks the joints standing (6 jointLock), BalanceStand (1002)
    balances from there (1), RecoveryStand (1006) gets up from anything (1), Damp (1001) goes
    limp (7 damping), StandDown (1005) lies down (5). StopMove always succeeds. The last Move
    is held for move_timeout seconds (the Go2 keeps walking for about 1-2 s)."""

    def __init__(self, move_timeout: float = 1.0, standing: bool = False) -> None:
        self.move_timeout = float(move_timeout)
        self.velocity = np.zeros(3)
        self.t_move = -math.inf
        self.mode = BALANCE_STAND if standing else DAMPING

    def request(self, api_id: int, parameter: str, now: float) -> int:
        """Apply one request; returns the answer code (0 ok, else why not)."""
        if api_id == API_ID_MOVE:
            try:
                p = json.loads(parameter)
                v = np.array([float(p["x"]), float(p["y"]), float(p["z"])])
            except (ValueError, TypeError, KeyError):
                return BAD_PARAMETER
            if not np.all(np.isfinite(v)):
                return BAD_PARAMETER
            if self.mode not in WALKING:
                return NOT_STANDING
            self.velocity, self.t_move = v, now
            self.mode = LOCOMOTION
            return OK
        self.velocity, self.t_move = np.zeros(3), -math.inf  # every other request stops first
        if api_id == API_ID_STOP_MOVE:
            self.mode = BALANCE_STAND if self.mode == LOCOMOTION else self.mode
            return OK
        if api_id == sport_api.STAND_UP:
            self.mode = JOINT_LOCK
        elif api_id == sport_api.BALANCE_STAND:
            if self.mode not in (JOINT_LOCK, BALANCE_STAND, LOCOMOTION, IDLE):
                return NOT_STANDING
            self.mode = BALANCE_STAND
        elif api_id == sport_api.RECOVERY_STAND:
            self.mode = BALANCE_STAND
        elif api_id == sport_api.DAMP:
            self.mode = DAMPING
        elif api_id == sport_api.STAND_DOWN:
            self.mode = LIE_DOWN
        else:
            return UNSUPPORTED
        return OK

    def damp(self) -> None:
        """The robot goes limp (a fall, the remote's damping): stops and refuses Move."""
        self.velocity, self.t_move, self.mode = np.zeros(3), -math.inf, DAMPING

    def command(self, now: float) -> np.ndarray:
        if now - self.t_move <= self.move_timeout:
            return self.velocity
        if self.mode == LOCOMOTION:
            self.mode = BALANCE_STAND
        return np.zeros(3)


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
              "move_timeout", "seed", "empty_arena", "standing", "state_topic", "state_rate", "damp_after",
              "arena", "pose_source", "rigid_body", "mocap_frame"]
RANGES = {"pose_rate": (1.0, None), "noise": (0.0, None), "dropout": (0.0, 1.0), "move_timeout": (0.0, None),
          "state_rate": (1.0, 1000.0), "damp_after": (0.0, None)}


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
    p.add_argument("--move-timeout", type=float, default=1.0,
                   help="the last Move is held this long, as the Go2 keeps walking after it (s)")
    p.add_argument("--standing", action="store_true",
                   help="start standing in balanceStand (mode 1); without it the robot lies damp (mode 7) and "
                   "refuses Move until StandUp and BalanceStand")
    p.add_argument("--state-topic", default="/sportmodestate", help="unitree_go/SportModeState topic published")
    p.add_argument("--state-rate", type=float, default=100.0, help="SportModeState rate (Hz)")
    p.add_argument("--damp-after", type=float, default=0.0,
                   help="go limp (damping, Move refused) this long after the first Move, as in a fall (s), 0 = never")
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
        self.sport = SportState(a.move_timeout, standing=a.standing)
        self.first_move = None  # monotonic time of the first Move executed (--damp-after)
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
        self.sport_state_pub = self.create_publisher(SportModeState, a.state_topic, qos_profile_sensor_data)
        self._sport_msg = SportModeState()
        self.create_subscription(Request, "/api/sport/request", self.on_request, reliable)
        self.create_timer(1.0 / a.state_rate, self.on_sport_state)
        self.create_timer(0.02, self.on_physics)
        self.create_timer(1.0 / a.pose_rate, self.on_pose)
        self.create_timer(0.1, self.on_state)
        self.get_logger().info(f"Go2 stand-in ({a.backend}) at ({a.x:.2f}, {a.y:.2f}, {a.yaw:.2f}), "
                               f"pose on {a.pose_topic} at {a.pose_rate:g} Hz ({a.up_axis}-up)")

    def on_request(self, msg: Request) -> None:
        now = time.monotonic()
        code = self.sport.request(msg.header.identity.api_id, msg.parameter, now)
        if code == 0 and msg.header.identity.api_id == API_ID_MOVE and self.first_move is None:
            self.first_move = now
        self.log_pub.publish(String(data=json.dumps({"api_id": msg.header.identity.api_id,
                                                     "id": msg.header.identity.id,
                                                     "parameter": msg.parameter, "t": time.time(),
                                                     "code": code, "noreply": msg.header.policy.noreply,
                                                     "mode": self.sport.mode})))
        if msg.header.policy.noreply:  # as the robot: no answer wanted, none sent
            return
        resp = Response()
        resp.header.identity.id = msg.header.identity.id
        resp.header.identity.api_id = msg.header.identity.api_id
        resp.header.status.code = code
        self.resp_pub.publish(resp)

    def on_physics(self) -> None:
        if self.a.damp_after > 0 and self.first_move is not None and self.sport.mode != DAMPING and \
                time.monotonic() - self.first_move >= self.a.damp_after:
            self.sport.damp()
            self.get_logger().warning(f"damp-after {self.a.damp_after:g} s: the robot goes limp (mode 7)")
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

    def on_sport_state(self) -> None:
        """unitree_go/SportModeState as the robot's sport service publishes it (position and
        velocity in the odometry frame, here the arena's)."""
        m = self._sport_msg
        now_ns = time.time_ns()
        m.stamp.sec, m.stamp.nanosec = now_ns // 1_000_000_000, now_ns % 1_000_000_000
        m.mode = self.sport.mode
        pos, (w, x, y, z) = self.robot.pose()
        yaw = yaw_from_quaternion(x, y, z, w)
        m.position = [float(v) for v in pos]
        m.body_height = float(pos[2])
        v = self.sport.command(time.monotonic())
        c, s = math.cos(yaw), math.sin(yaw)
        m.velocity = [float(c * v[0] - s * v[1]), float(s * v[0] + c * v[1]), 0.0]
        m.yaw_speed = float(v[2])
        m.imu_state.quaternion = [float(w), float(x), float(y), float(z)]
        m.imu_state.rpy = [0.0, 0.0, float(yaw)]
        self.sport_state_pub.publish(m)

    def on_state(self) -> None:
        pos, (w, x, y, z) = self.robot.pose()
        yaw = yaw_from_quaternion(x, y, z, w)
        self.state_pub.publish(String(data=json.dumps({
            "x": float(pos[0]), "y": float(pos[1]), "yaw": yaw,
            "command": self.sport.command(time.monotonic()).tolist(),
            "collided": bool(self.robot.collided()), "fallen": bool(self.robot.fallen()),
            "mode": self.sport.mode})))


def main(argv: list[str] | None = None) -> int:
    return entry.run_node("go2_standin", Go2StandinNode, build_parser(), argv)


if __name__ == "__main__":
    raise SystemExit(main())
