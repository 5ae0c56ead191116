"""`ros2 run pripg_deploy_node go2`: the trained policy drives a Unitree Go2 (Section VI-F).

OptiTrack PoseStamped or mocap4r2 RigidBodies (sensor-data QoS; pose_sources.py), mapped by the
calibration -> s_t (eq. sObs) -> deterministic policy action ->
command shaping -> sport Move on /api/sport/request (or Twist on cmd_vel) every 20 ms, with the
stops of safety.py. The logic lives in the ROS-free modules policy, pose_input, safety, command;
this node wires them to the topics (senders.py: the two outputs), and runtime.py runs it (the
stop guard, the recorder, the control loop, the final StopMove). Goal, geofence and markers are
the policy file's arena unless --arena/--goal/--geofence say otherwise (deploy_arena.py).
Latency: on the timer a pose waits up to one pose interval plus the cycle phase for its
command; following the pose stream (`--trigger auto`, the default, does so when the mocap rate
is a multiple of the control rate; trigger.py) the cycle runs on the pose's arrival at once;
`--realtime-priority N` (SCHED_FIFO) removes most scheduling jitter on a busy computer
(benchmarks/bench_deploy.py measures all of these).

Ctrl-Z (SIGTSTP) sends StopMove before the process suspends itself.
Exit codes: 0 goal reached or stopped by SIGINT/SIGTERM, 1 an error in the control loop, 2 bad
policy file, arguments or parameters (one line on stderr, nothing sent), 3 geofence breached.
On every exit the last message sent is a StopMove (zero Twist), published reliably; the node
then waits (<= stop_ack_timeout) for the sport Response to it or the subscribers' DDS
acknowledgement. A death the node cannot handle (SIGKILL, the OOM killer, a crash), or a control
loop that stops running (hang_timeout), is covered by the stop guard (stop_guard.py), a second
process armed before the first command, which then sends the StopMove.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import dataclass
from typing import Any

from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from std_msgs.msg import Float64MultiArray, String

from pripg_core import topics
from pripg_core.frames import HEADING_REF, body_to_world
from pripg_core.task import ACTION_LIMIT
from pripg_ros import entry, markers, parameters
from pripg_ros.live_viz import LiveMarkers

from . import deploy_arena, pose_sources, runtime
from .calibration import load_calibration
from .command import CommandConfig, CommandShaper, VelocityCommand
from .policy import PolicyLoadError, load_deploy_policy
from .pose_input import PoseConfig, observation, planar_pose, stamp_seconds
from .safety import Decision, SafetyConfig, SafetyMonitor
from .senders import SENDERS
from .stop_guard import StopGuard
from .trigger import MODES as TRIGGER_MODES
from .trigger import CycleTrigger, TriggerConfig

EXIT_CODES = {Decision.GOAL: 0, Decision.GEOFENCE: 3}
STATUS_TOPIC = "/" + topics.DEPLOY_STATUS
TRACE_TOPIC = "/pripg/deploy/trace"


@dataclass(frozen=True)
class Param:
    """A deploy parameter (also a --flag of the same name): its default, its description, and
    its range (inclusive) or the only values a string may take, for its descriptor. Every one
    is read once at the start (read-only). The configs' own checks (e.g. pose_timeout > 0)
    still apply inside a range."""

    default: Any
    description: str
    range: tuple[float, float] | None = None
    choices: tuple[str, ...] | None = None
    nargs: int | None = None  # a list flag that is empty unless given (then: this many values)


TWO_PI = 2 * math.pi
PARAMS: dict[str, Param] = {
    "policy": Param("", "policy file: pripg-policy-v1 (.pt) or its ONNX export (.onnx, run by onnxruntime)"),
    "arena": Param("", "arena file (config/arena_paper.yaml's layout) of the goal, geofence and markers; "
                   "empty: the arena the policy was trained in (an older policy file: the paper's)"),
    "goal": Param([], "goal X Y (m); empty: the arena's goal", nargs=2),
    "strict_arena": Param(False, "an arena, goal or geofence that is not the policy's is an error (exit 2), "
                          "not a warning"),
    "pose_source": Param("pose_stamped", "pose_stamped (geometry_msgs/PoseStamped) | mocap4r2 "
                         "(mocap4r2_msgs/RigidBodies, the body named by rigid_body)", choices=pose_sources.SOURCES),
    "rigid_body": Param("", "rigid_body_name of the robot in mocap4r2 RigidBodies (OptiTrack: its id, e.g. 1)"),
    "pose_topic": Param(topics.POSE, "pose topic (pose_source mocap4r2 and this default: rigid_bodies)"),
    "rate": Param(50.0, "control rate (Hz)", (1.0, 1000.0)),
    "output": Param("sport", "sport (unitree_api Request) | twist (geometry_msgs/Twist)", choices=tuple(SENDERS)),
    "command_topic": Param("", "default /api/sport/request (sport) or cmd_vel (twist)"),
    "dry_run": Param(False, "compute and report commands, send nothing"),
    "trigger": Param("auto", "timer: a cycle every 1/rate s on the latest pose; pose: a cycle on the "
                     "arrival of a pose once 1/rate - half a pose interval has passed; auto: pose while the "
                     "mocap rate is a multiple of the rate (within 2 percent), else timer. The timer always "
                     "catches stale poses",
                     choices=tuple(TRIGGER_MODES)),
    "up_axis": Param("z", "mocap up axis: z | y (Motive default)", choices=("z", "y")),
    "pose_frame": Param("", "accept only poses whose header.frame_id is this, e.g. world (empty: any)"),
    "calibration": Param("", "calibration file of `calibrate` (rotation, translation and heading offset from "
                         "mocap to arena), applied to every pose; replaces origin and yaw_offset"),
    "origin": Param([0.0, 0.0], "arena coordinates X Y of the mocap origin (m), added to every position"),
    "yaw_offset": Param(0.0, "added to the measured heading (rad): for a rigid body whose x axis is not "
                        "the Go2's forward direction", (-TWO_PI, TWO_PI)),
    "pose_timeout": Param(0.1, "stop when the last good pose is older (s, > 0)", (0.0, 10.0)),
    "max_jump": Param(0.25, "reject a pose farther than this (+ 1 m/s * min(dt, 0.5 s)) from the last "
                      "(m, > 0)", (0.0, 10.0)),
    "geofence": Param([], "X_MIN X_MAX Y_MIN Y_MAX (m); empty: the arena's walls", nargs=4),
    "goal_radius": Param(0.0, "goal reached within (m); 0: the arena's goal radius", (0.0, 5.0)),
    "max_vx": Param(ACTION_LIMIT, "robot limit (m/s, > 0)", (0.0, 1.5)),
    "max_vy": Param(ACTION_LIMIT, "robot limit (m/s, > 0)", (0.0, 1.5)),
    "max_wz": Param(0.6, "robot limit (rad/s)", (0.0, 3.0)),
    "smoothing_tau": Param(0.2, "command smoothing time constant (s), 0 = off", (0.0, 5.0)),
    "yaw_hold_gain": Param(1.5, "yaw hold gain, 0 = off", (0.0, 10.0)),
    "yaw_ref": Param(HEADING_REF, "heading held and trained at (rad); left at this default, the spawn yaw of "
                     "the arena", (-TWO_PI, TWO_PI)),
    "status_period": Param(1.0, "status topic / log line period (s)", (0.05, 60.0)),
    "stop_ack_timeout": Param(3.5, "wait this long for the final StopMove to be acknowledged (s)", (0.0, 30.0)),
    "stop_guard": Param(True, "run the stop guard: a second process that sends StopMove if this one is "
                        "killed (SIGKILL, OOM, a crash) or its loop stops; --no-stop-guard: none"),
    "hang_timeout": Param(0.3, "the stop guard sends StopMove when the control loop has not run for this "
                          "long (s), 0 = only on death", (0.0, 10.0)),
    "executor": Param("single", "single (SingleThreadedExecutor) | events (rclpy EventsExecutor)",
                      choices=("single", "events")),
    "realtime_priority": Param(0, "SCHED_FIFO priority of the node's threads (command line only; needs "
                               "CAP_SYS_NICE or an rtprio limit), 0 = normal scheduling", (0, 99)),
    "viz_rate": Param(5.0, f"Hz of the live markers on /{topics.VIZ} (path, goal, geofence, commanded "
                      "velocity; built only while someone subscribes), 0 = off", (0.0, 50.0)),
    "trace": Param(False, "publish [id >> 32, id & 0xffffffff, pose stamp, pose arrival, tick, publish] "
                   "(wall s)"),
}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="go2", description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    for name, param in PARAMS.items():
        flag, default = "--" + name.replace("_", "-"), param.default
        if isinstance(default, bool):
            p.add_argument(flag, action=argparse.BooleanOptionalAction if default else "store_true",
                           default=default, help=param.description)
        elif isinstance(default, list):
            p.add_argument(flag, type=float, nargs=param.nargs or len(default), default=default,
                           help=param.description)
        else:
            p.add_argument(flag, type=type(default), default=default, help=param.description,
                           choices=param.choices)
    p.add_argument("--record", nargs="?", const="", default=None, metavar="DIR",
                   help="record poses, commands and status to a rosbag2 MCAP bag by a recorder "
                   "process (DIR without a value: bags/go2-<time>); it is stopped after the final StopMove")
    return p


class Go2DeployNode(Node):
    """Poses in, the policy's shaped commands out, one control cycle per tick()."""

    def __init__(self, args: argparse.Namespace) -> None:
        super().__init__("pripg_go2_deploy")
        cfg = {name: parameters.declare(self, name, getattr(args, name),
                                        Parameter.Type.DOUBLE_ARRAY if p.nargs else
                                        Parameter.Type.from_parameter_value(p.default), p.description,
                                        value_range=p.range, choices=p.choices)
               for name, p in PARAMS.items()}
        for name, p in PARAMS.items():
            if p.nargs and len(cfg[name]) not in (0, p.nargs):
                raise ValueError(f"parameter {name}: {p.nargs} values, got {list(cfg[name])}")
        self.cfg = cfg
        self.record: str | None = args.record  # command line only, like realtime_priority
        if not cfg["policy"]:
            raise ValueError("no policy file given (--policy PATH or -p policy:=PATH)")
        self.policy = load_deploy_policy(cfg["policy"])  # PolicyLoadError before any publisher
        self.trigger = CycleTrigger(TriggerConfig(mode=cfg["trigger"], rate=cfg["rate"]))
        # goal, geofence and markers: the policy's arena unless --arena/--goal/--geofence say otherwise
        self.room = deploy_arena.resolve(self.policy.meta, cfg["arena"], cfg["goal"], cfg["geofence"],
                                         cfg["goal_radius"], cfg["strict_arena"])
        for warning in self.room.warnings:
            self.get_logger().warning(warning)
        goal = self.room.goal
        self.goal = goal
        self.pose_cfg = pose_config(cfg)
        self.safety = SafetyMonitor(SafetyConfig(
            pose_timeout=cfg["pose_timeout"], max_jump=cfg["max_jump"], geofence=self.room.geofence,
            goal=goal, goal_radius=self.room.goal_radius, frame_id=cfg["pose_frame"]))
        yaw_ref = cfg["yaw_ref"]
        if yaw_ref == PARAMS["yaw_ref"].default:  # the heading the policy was trained at
            yaw_ref = self.room.arena.spawn_yaw
        self.shaper = CommandShaper(CommandConfig(cfg["max_vx"], cfg["max_vy"], cfg["max_wz"],
                                                  cfg["smoothing_tau"], cfg["yaw_hold_gain"], yaw_ref))
        self.period = 1.0 / cfg["rate"]
        sender_class = SENDERS[cfg["output"]]
        topic = cfg["command_topic"] or sender_class.default_topic
        self.sender = None if cfg["dry_run"] else sender_class(self, topic)
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.status_pub = self.create_publisher(String, STATUS_TOPIC, reliable)
        self.trace_pub = self.create_publisher(Float64MultiArray, TRACE_TOPIC, reliable) if cfg["trace"] else None
        self.read_pose = pose_sources.reader(cfg["pose_source"], cfg["rigid_body"])
        pose_topic = cfg["pose_topic"]
        if cfg["pose_source"] == "mocap4r2" and pose_topic == topics.POSE:
            pose_topic = pose_sources.MOCAP4R2_TOPIC
        self.create_subscription(pose_sources.message_type(cfg["pose_source"]), pose_topic, self.on_pose,
                                 qos_profile_sensor_data)
        self.create_timer(self.period, self.on_timer)
        # the pose deadline, restarted by every accepted pose: a stale pose stops the robot
        # pose_timeout after its arrival, not up to one control period later (measured across
        # hosts: StopMove at the robot 103-121 ms after the last pose on the 20 ms timer alone)
        self.pose_deadline = self.create_timer(cfg["pose_timeout"] + 0.001, self.on_pose_deadline)
        self.create_timer(cfg["status_period"], self.on_status)
        self.path = markers.RecentPaths(1, length=300, stride=1, min_step=0.02)  # poses sampled at viz_rate
        self.viz = LiveMarkers(self, "/" + topics.VIZ, cfg["viz_rate"], self.viz_markers)
        self.exit_code: int | None = None
        self.decision = Decision.WAIT
        self.last_cmd = "none"
        self.last_stop = -math.inf
        self.ticks = self.sent = 0
        self.status_ticks, self.status_accepted, self.status_t = 0, 0, time.monotonic()
        self.following = self.trigger.following
        self.guard: StopGuard | None = None  # runtime.start arms it before the first cycle
        self.guard_lost = False
        self.guard_ok = False  # see guard_matched
        self.pose_wall = self.tick_wall = 0.0
        self.get_logger().info(f"policy {cfg['policy']} ({self.policy.meta.get('algo')}, "
                               f"{self.policy.meta.get('env_steps')} steps), goal {goal}, arena "
                               f"{self.room.source} ({len(self.room.arena.obstacles)} cylinders), geofence "
                               f"{list(self.room.geofence)}, pose {pose_topic} ({cfg['pose_source']}), output "
                               f"{topic if self.sender else 'dry-run'}")

    # ------------------------------------------------------------------ callbacks
    def on_pose(self, msg) -> None:
        now = time.monotonic()
        mocap = self.read_pose(msg)
        if mocap is None:  # a RigidBodies frame without our body: no pose (the pose timeout stops)
            self.get_logger().warning(f"rigid body {self.cfg['rigid_body']!r} not in the RigidBodies frame",
                                      throttle_duration_sec=1.0)
            return
        pose = planar_pose(mocap.position, mocap.orientation, self.pose_cfg)
        reason = self.safety.offer(pose, now, stamp_seconds(*mocap.stamp), mocap.frame_id)
        if reason is not None:
            what = f"frame {mocap.frame_id!r}, expected {self.cfg['pose_frame']!r}" \
                if reason == "frame" else str(pose)
            self.get_logger().warning(f"pose rejected ({reason}): {what}", throttle_duration_sec=1.0)
            return
        self.pose_wall = time.time()
        self.pose_deadline.reset()
        run = self.trigger.on_pose(now)
        self.log_trigger()
        if run:
            self.tick(now)

    def on_timer(self) -> None:
        now = time.monotonic()
        run = self.trigger.on_timer(now)
        self.log_trigger()
        if run:
            self.tick(now)

    def on_pose_deadline(self) -> None:
        """No pose accepted for pose_timeout: run a cycle now, which sends the StopMove."""
        now = time.monotonic()
        if self.decision is Decision.RUN and self.safety.age(now) > self.cfg["pose_timeout"]:
            self.tick(now)

    def log_trigger(self) -> None:
        if self.trigger.following is not self.following:
            self.following = self.trigger.following
            rate = self.trigger.pose_rate()
            stream = "no pose stream" if rate is None else f"pose stream {rate:.1f} Hz"
            self.get_logger().info(f"cycles {'follow the poses' if self.following else 'on the timer'}"
                                   f" ({stream}, control {self.cfg['rate']:g} Hz)")

    def tick(self, now: float) -> None:
        """One control cycle: the safety decision, then a Move (RUN) or a StopMove (a stop)."""
        if self.exit_code is not None:
            return
        self.trigger.cycle(now)
        if self.guard is not None:
            self.guard.beat()
        self.tick_wall = time.time()
        self.ticks += 1
        d = self.safety.decide(now)
        if d is Decision.RUN and not self.guard_matched():
            d = Decision.WAIT  # no first Move before the stop guard reaches the robot too
        if d is not self.decision:
            self.get_logger().info(f"state {self.decision.value} -> {d.value} (pose age "
                                   f"{1e3 * self.safety.age(now):.0f} ms, pose {self.safety.pose})")
        self.decision = d
        if d is Decision.RUN:
            pose = self.safety.pose
            u = self.policy(observation(pose, self.goal))
            cmd = self.shaper(u, pose.yaw, now)
            self.send(cmd)
            self.last_cmd = [round(v, 4) for v in cmd.as_tuple()]
        elif d.stops:
            self.shaper.reset()
            if self.last_cmd != "stop" or now - self.last_stop > 0.5:  # re-assert at 2 Hz
                self.send(None)
                self.last_stop, self.last_cmd = now, "stop"
            if d.terminal:
                self.exit_code = EXIT_CODES[d]
                self.get_logger().info(f"{d.value}: stopped at {self.safety.pose}, exit {self.exit_code}")

    def guard_matched(self) -> bool:
        """False while our publisher has matched more subscribers than the stop guard's. Once
        both have matched the same (> 0) it stays True: a subscriber that joins later must
        not stall the loop."""
        if self.guard is None or self.guard_ok:
            return True
        ours = self.sender.publisher.get_subscription_count()
        if self.guard.matched() < ours:
            return False
        if ours > 0:
            self.guard_ok = True
            self.get_logger().info(f"stop guard armed: it reaches the {ours} subscriber(s) we do")
        return True

    def send(self, cmd: VelocityCommand | None) -> int | None:
        """Publish a command (None: the stop); returns its id (sport request id, or the Twist's
        number), None in a dry run."""
        if self.sender is None:
            return None
        rid = self.sender.send(cmd)
        self.sent += 1
        if self.trace_pub is not None:
            self.trace_pub.publish(Float64MultiArray(data=[float(rid >> 32), float(rid & 0xFFFFFFFF),
                                                           self.safety.stamp, self.pose_wall,
                                                           self.tick_wall, time.time()]))
        return rid

    def viz_markers(self) -> list:
        """Live markers: goal, geofence, and the robot's heading, path and commanded velocity."""
        out = markers.wall_markers(self.room.arena) + markers.cylinder_markers(self.room.arena) + [
            markers.goal_marker(self.goal, self.room.goal_radius), markers.geofence_marker(self.room.geofence)]
        pose = self.safety.pose
        if pose is None:
            return out
        self.path.append([(pose.x, pose.y)], [False])
        moving = isinstance(self.last_cmd, list)  # body-frame (vx, vy, wz) of the last Move
        v_world = body_to_world(self.last_cmd[:2], pose.yaw) if moving else None
        return out + markers.robot_markers([(pose.x, pose.y)], [pose.yaw]) + \
            markers.path_markers(self.path.paths()) + [markers.velocity_marker((pose.x, pose.y), v_world)]

    def on_status(self) -> None:
        now = time.monotonic()
        rate = (self.ticks - self.status_ticks) / max(now - self.status_t, 1e-9)
        # poses accepted per second since the last status: what really arrives (pose_rate_hz is
        # the stream's own rate as the trigger estimates it, blind to dropped poses by design)
        arrivals = (self.safety.accepted - self.status_accepted) / max(now - self.status_t, 1e-9)
        self.status_ticks, self.status_accepted, self.status_t = self.ticks, self.safety.accepted, now
        age = self.safety.age(now)
        pose_rate = self.trigger.pose_rate()
        status = {"state": self.decision.value, "loop_rate_hz": round(rate, 2),
                  "trigger": self.trigger.current,
                  "pose_rate_hz": None if pose_rate is None else round(pose_rate, 1),
                  "pose_arrivals_hz": round(arrivals, 1),
                  "pose_age_ms": round(1e3 * age, 1) if math.isfinite(age) else None,
                  "last_command": self.last_cmd, "commands_sent": self.sent,
                  "pose": None if self.safety.pose is None else
                  [round(v, 4) for v in (self.safety.pose.x, self.safety.pose.y, self.safety.pose.yaw)],
                  "poses_accepted": self.safety.accepted, "poses_rejected": dict(self.safety.rejected),
                  "stop_guard": "off" if self.guard is None else self.guard.state(),
                  "arena": self.room.source, "goal": list(self.goal), "arena_warnings": self.room.warnings}
        self.status_pub.publish(String(data=json.dumps(status)))
        if self.guard is not None and status["stop_guard"] != "armed" and not self.guard_lost:
            self.guard_lost = True
            self.get_logger().error(f"the stop guard {status['stop_guard']}: a kill of this node "
                                    "would no longer send StopMove")
        self.get_logger().info("status " + json.dumps(status))


def pose_config(cfg: dict) -> PoseConfig:
    """The mocap-to-arena map: the calibration file's, else origin and yaw_offset."""
    if not cfg["calibration"]:
        return PoseConfig(up_axis=cfg["up_axis"], origin=tuple(float(v) for v in cfg["origin"]),
                          yaw_offset=float(cfg["yaw_offset"]))
    if any(cfg["origin"]) or cfg["yaw_offset"]:
        raise ValueError("--calibration replaces --origin and --yaw-offset: give one or the other")
    cal = load_calibration(cfg["calibration"])
    return PoseConfig(up_axis=cfg["up_axis"], origin=cal.translation, yaw_offset=cal.heading_offset,
                      rotation=cal.rotation)


def main(argv: list[str] | None = None) -> int:
    return entry.run_node("go2", Go2DeployNode, build_parser(), argv, (PolicyLoadError, ValueError),
                          loop=runtime.run, before_init=runtime.set_realtime_priority)


if __name__ == "__main__":
    raise SystemExit(main())
