"""`ros2 run pripg_deploy_node go2`: the trained policy drives a Unitree Go2 (Section VI-F).

OptiTrack PoseStamped (sensor-data QoS) -> s_t (eq. sObs) -> deterministic policy action ->
command shaping -> sport Move on /api/sport/request (or Twist on cmd_vel) every 20 ms, with the
stops of safety.py. The logic lives in the ROS-free modules policy, pose_input, safety, command.
Latency: on the timer a pose waits up to one pose interval plus the cycle phase for its
command; following the pose stream (`--trigger auto`, the default, does so when the mocap rate
is a multiple of the control rate; trigger.py) the cycle runs on the pose's arrival at once;
`--realtime-priority N` (SCHED_FIFO) removes most scheduling jitter on a busy computer
(benchmarks/bench_deploy.py measures all of these).

Ctrl-Z (SIGTSTP) sends StopMove before the process suspends itself.
Exit codes: 0 goal reached or stopped by SIGINT/SIGTERM, 1 an error in the control loop, 2 bad
policy file or arguments (one line on stderr, nothing sent), 3 geofence breached. On every
exit the last message sent is a StopMove (zero Twist), published reliably; the node then waits
(<= stop_ack_timeout) for the sport Response to it or the subscribers' DDS acknowledgement.
A death the node cannot handle (SIGKILL, the OOM killer, a crash), or a control loop that stops
running (hang_timeout), is covered by the stop guard (stop_guard.py), a second process armed
before the first command, which then sends the StopMove.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import signal
import sys
import time

import rclpy
import rclpy.executors
from geometry_msgs.msg import PoseStamped, Twist
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args
from std_msgs.msg import Float64MultiArray, String

from .command import SPORT_REQUEST_TOPIC, CommandConfig, CommandShaper, fill_sport_request, fill_twist
from .policy import PolicyLoadError, load_deploy_policy
from .pose_input import PoseConfig, observation, planar_pose, stamp_seconds
from .safety import Decision, SafetyConfig, SafetyMonitor
from .stop_guard import StopGuard
from .trigger import MODES as TRIGGER_MODES
from .trigger import CycleTrigger, TriggerConfig

EXIT_CODES = {Decision.GOAL: 0, Decision.GEOFENCE: 3}
PARAMS = {  # ROS parameter name -> (argparse flag default, help)
    "policy": ("", "policy file (pripg-policy-v1)"),
    "goal": ([0.0, 2.8], "goal X Y (m)"),
    "pose_topic": ("/vrpn_mocap/go2/pose", "PoseStamped topic"),
    "rate": (50.0, "control rate (Hz)"),
    "output": ("sport", "sport (unitree_api Request) | twist (geometry_msgs/Twist)"),
    "command_topic": ("", "default /api/sport/request (sport) or cmd_vel (twist)"),
    "dry_run": (False, "compute and report commands, send nothing"),
    "trigger": ("auto", "timer: a cycle every 1/rate s on the latest pose; pose: a cycle on the "
                        "arrival of a pose once 1/rate - half a pose interval has passed (50 or "
                        "100 Hz mocap: 50 Hz, 120 Hz: 60 Hz); auto: pose while the mocap rate is "
                        "a multiple of the rate (within 2 percent), else timer. The timer always "
                        "catches stale poses"),
    "up_axis": ("z", "mocap up axis: z | y (Motive default)"),
    "pose_frame": ("", "accept only poses whose header.frame_id is this, e.g. world (empty: any)"),
    "origin": ([0.0, 0.0], "arena coordinates X Y of the mocap origin (m), added to every position"),
    "yaw_offset": (0.0, "added to the measured heading (rad): for a rigid body whose x axis is "
                        "not the Go2's forward direction"),
    "pose_timeout": (0.1, "stop when the last good pose is older (s)"),
    "max_jump": (0.25, "reject a pose farther than this (+ 1 m/s * min(dt, 0.5 s)) from the last (m)"),
    "geofence": ([-2.2, 2.0, -2.0, 3.5], "X_MIN X_MAX Y_MIN Y_MAX (m)"),
    "goal_radius": (0.3, "goal reached within (m)"),
    "max_vx": (0.7, "robot limit (m/s)"), "max_vy": (0.7, "robot limit (m/s)"),
    "max_wz": (0.6, "robot limit (rad/s)"),
    "smoothing_tau": (0.2, "command smoothing time constant (s), 0 = off"),
    "yaw_hold_gain": (1.5, "yaw hold gain, 0 = off"),
    "yaw_ref": (math.pi / 2, "heading held and trained at (rad)"),
    "status_period": (1.0, "status topic / log line period (s)"),
    "stop_ack_timeout": (3.5, "wait this long for the final StopMove to be acknowledged (s)"),
    "stop_guard": (True, "run the stop guard: a second process that sends StopMove if this one "
                         "is killed (SIGKILL, OOM, a crash) or its loop stops; --no-stop-guard: none"),
    "hang_timeout": (0.3, "the stop guard sends StopMove when the control loop has not run for "
                          "this long (s), 0 = only on death"),
    "executor": ("single", "single (SingleThreadedExecutor) | events (rclpy EventsExecutor)"),
    "realtime_priority": (0, "SCHED_FIFO priority of the node's threads (command line only; "
                             "needs CAP_SYS_NICE or an rtprio limit), 0 = normal scheduling"),
    "trace": (False, "publish [id >> 32, id & 0xffffffff, pose stamp, pose arrival, tick, publish] (wall s)"),
}


CHOICES = {"output": ["sport", "twist"], "trigger": list(TRIGGER_MODES), "up_axis": ["z", "y"],
           "executor": ["single", "events"]}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="go2", description=__doc__.splitlines()[0])
    for name, (default, help_) in PARAMS.items():
        flag = "--" + name.replace("_", "-")
        if isinstance(default, bool):
            p.add_argument(flag, action=argparse.BooleanOptionalAction if default else "store_true",
                           default=default, help=help_)
        elif isinstance(default, list):
            p.add_argument(flag, type=float, nargs=len(default), default=default, help=help_)
        else:
            p.add_argument(flag, type=type(default), default=default, help=help_,
                           choices=CHOICES.get(name))
    p.add_argument("--record", nargs="?", const="", default=None, metavar="DIR",
                   help="record poses, commands and status to a rosbag2 MCAP bag by a recorder "
                   "process (default DIR: bags/go2-<time>); it is stopped after the final StopMove")
    return p


def start_recording(node: "Go2DeployNode", directory: str):
    """Start the recorder (own process group: a Ctrl-C reaches this node first, so the final
    StopMove is recorded before the bag closes) and wait, before the control loop runs, until
    it listens to every topic that has a publisher and our command publisher has matched it
    (so the first command, and the poses it came from, are in the bag)."""
    import subprocess

    from pripg_bag.bag_io import record_command

    bag = directory or time.strftime("bags/go2-%Y%m%d-%H%M%S")
    if os.path.exists(bag):
        raise ValueError(f"--record {bag}: already exists (a bag is never overwritten)")
    topics = [node.resolve_topic_name(node.cfg["pose_topic"]), "/pripg/deploy/status"]
    if node.pub is not None:
        topics.append(node.pub.topic_name)
    watched = node.pub if node.pub is not None else node.status_pub
    proc = subprocess.Popen(record_command(bag, topics, stop_with_parent=True), stdin=subprocess.DEVNULL,
                            start_new_session=True)

    def recorder_listens(topic: str) -> bool:
        return any(i.node_name == "pripg_recorder" for i in node.get_subscriptions_info_by_topic(topic))

    def matched() -> bool:
        # the recorder subscribes to every topic that has a publisher now (ours, and the pose
        # stream too, so a short run is not over before its poses are recorded), and our
        # command publisher has matched every subscriber
        return (all(recorder_listens(t) for t in topics if node.count_publishers(t) > 0)
                and watched.get_subscription_count() >= node.count_subscribers(watched.topic_name))

    deadline = time.monotonic() + 30.0
    while not matched():  # no spinning meanwhile: no command goes out before the bag listens
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            raise ValueError(f"--record {bag}: the recorder did not start")
        time.sleep(0.05)
    node.get_logger().info(f"recording {', '.join(topics)} to {bag}")
    return proc


def stop_recording(proc) -> None:
    from pripg_bag.bag_io import stop_recorder

    stop_recorder(proc)


class Go2DeployNode(Node):
    def __init__(self, args: argparse.Namespace) -> None:
        super().__init__("pripg_go2_deploy")
        cfg = {k: self.declare_parameter(k, getattr(args, k)).value for k in PARAMS}
        self.cfg = cfg
        if not cfg["policy"]:
            raise ValueError("no policy file given (--policy PATH or -p policy:=PATH)")
        self.policy = load_deploy_policy(cfg["policy"])  # PolicyLoadError before any publisher
        if not cfg["hang_timeout"] >= 0:
            raise ValueError(f"hang_timeout {cfg['hang_timeout']}: need >= 0 (0 = off)")
        if cfg["output"] not in ("sport", "twist") or not cfg["rate"] > 0 or \
                cfg["executor"] not in ("single", "events") or cfg["trigger"] not in TRIGGER_MODES:
            raise ValueError("need output sport|twist, rate > 0, executor single|events, "
                             "trigger auto|timer|pose")
        self.trigger = CycleTrigger(TriggerConfig(mode=cfg["trigger"], rate=cfg["rate"]))
        goal = tuple(float(v) for v in cfg["goal"])
        self.goal = goal
        self.pose_cfg = PoseConfig(up_axis=cfg["up_axis"], origin=tuple(float(v) for v in cfg["origin"]),
                                   yaw_offset=float(cfg["yaw_offset"]))
        self.safety = SafetyMonitor(SafetyConfig(
            pose_timeout=cfg["pose_timeout"], max_jump=cfg["max_jump"], geofence=tuple(cfg["geofence"]),
            goal=goal, goal_radius=cfg["goal_radius"], frame_id=cfg["pose_frame"]))
        self.shaper = CommandShaper(CommandConfig(cfg["max_vx"], cfg["max_vy"], cfg["max_wz"],
                                                  cfg["smoothing_tau"], cfg["yaw_hold_gain"],
                                                  cfg["yaw_ref"]))
        self.period = 1.0 / cfg["rate"]
        sport = cfg["output"] == "sport"
        topic = cfg["command_topic"] or (SPORT_REQUEST_TOPIC if sport else "cmd_vel")
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.pub = None
        self.last_response_id: int | None = None
        if not cfg["dry_run"]:
            if sport:
                from unitree_api.msg import Request
                self._msg, self._fill = Request, fill_sport_request
            else:
                self._msg, self._fill = Twist, lambda m, c: fill_twist(m, c)
            self.pub = self.create_publisher(self._msg, topic, reliable)
            self._out = self._msg()
            if sport:
                from unitree_api.msg import Response
                self.create_subscription(Response, "/api/sport/response",
                                         self.on_response, reliable)
        self.status_pub = self.create_publisher(String, "/pripg/deploy/status", reliable)
        self.trace_pub = self.create_publisher(Float64MultiArray, "/pripg/deploy/trace", reliable) \
            if cfg["trace"] else None
        self.create_subscription(PoseStamped, cfg["pose_topic"], self.on_pose, qos_profile_sensor_data)
        self.create_timer(self.period, self.on_timer)
        self.create_timer(cfg["status_period"], self.on_status)
        self.exit_code: int | None = None
        self.decision = Decision.WAIT
        self.last_cmd = "none"
        self.last_stop = -math.inf
        self.ticks = self.sent = 0
        self.status_ticks, self.status_t = 0, time.monotonic()
        self.following = self.trigger.following
        self.guard: StopGuard | None = None
        self.guard_lost = False
        self.guard_ok = False  # see guard_matched
        self.pose_wall = self.tick_wall = 0.0
        self.get_logger().info(f"policy {cfg['policy']} ({self.policy.meta.get('algo')}, "
                               f"{self.policy.meta.get('env_steps')} steps), goal {goal}, "
                               f"pose {cfg['pose_topic']}, output {topic if self.pub else 'dry-run'}")

    # ------------------------------------------------------------------ callbacks
    def on_pose(self, msg: PoseStamped) -> None:
        now = time.monotonic()
        p, q = msg.pose.position, msg.pose.orientation
        pose = planar_pose((p.x, p.y, p.z), (q.x, q.y, q.z, q.w), self.pose_cfg)
        reason = self.safety.offer(pose, now, stamp_seconds(msg.header.stamp.sec, msg.header.stamp.nanosec),
                                   msg.header.frame_id)
        if reason is not None:
            what = f"frame {msg.header.frame_id!r}, expected {self.cfg['pose_frame']!r}" \
                if reason == "frame" else str(pose)
            self.get_logger().warning(f"pose rejected ({reason}): {what}", throttle_duration_sec=1.0)
            return
        self.pose_wall = time.time()
        run = self.trigger.on_pose(now)
        self.log_trigger()
        if run:
            self.tick(now)

    def on_response(self, msg) -> None:
        self.last_response_id = msg.header.identity.id

    def on_timer(self) -> None:
        now = time.monotonic()
        run = self.trigger.on_timer(now)
        self.log_trigger()
        if run:
            self.tick(now)

    def log_trigger(self) -> None:
        if self.trigger.following is not self.following:
            self.following = self.trigger.following
            rate = self.trigger.pose_rate()
            stream = "no pose stream" if rate is None else f"pose stream {rate:.1f} Hz"
            self.get_logger().info(f"cycles {'follow the poses' if self.following else 'on the timer'}"
                                   f" ({stream}, control {self.cfg['rate']:g} Hz)")

    def tick(self, now: float) -> None:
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
        ours = self.pub.get_subscription_count()
        if self.guard.matched() < ours:
            return False
        if ours > 0:
            self.guard_ok = True
            self.get_logger().info(f"stop guard armed: it reaches the {ours} subscriber(s) we do")
        return True

    def send(self, cmd):
        if self.pub is None:
            return None
        msg = self._fill(self._out, cmd)  # one reused message: publish() serializes at once
        self.pub.publish(msg)
        self.sent += 1
        if self.trace_pub is not None:
            rid = msg.header.identity.id if hasattr(msg, "header") else self.sent
            self.trace_pub.publish(Float64MultiArray(data=[float(rid >> 32), float(rid & 0xFFFFFFFF),
                                                           self.safety.stamp, self.pose_wall,
                                                           self.tick_wall, time.time()]))
        return msg

    def on_status(self) -> None:
        now = time.monotonic()
        rate = (self.ticks - self.status_ticks) / max(now - self.status_t, 1e-9)
        self.status_ticks, self.status_t = self.ticks, now
        age = self.safety.age(now)
        pose_rate = self.trigger.pose_rate()
        status = {"state": self.decision.value, "loop_rate_hz": round(rate, 2),
                  "trigger": self.trigger.current,
                  "pose_rate_hz": None if pose_rate is None else round(pose_rate, 1),
                  "pose_age_ms": round(1e3 * age, 1) if math.isfinite(age) else None,
                  "last_command": self.last_cmd, "commands_sent": self.sent,
                  "pose": None if self.safety.pose is None else
                  [round(v, 4) for v in (self.safety.pose.x, self.safety.pose.y, self.safety.pose.yaw)],
                  "poses_accepted": self.safety.accepted, "poses_rejected": dict(self.safety.rejected),
                  "stop_guard": "off" if self.guard is None else self.guard.state()}
        self.status_pub.publish(String(data=json.dumps(status)))
        if self.guard is not None and status["stop_guard"] != "armed" and not self.guard_lost:
            self.guard_lost = True
            self.get_logger().error(f"the stop guard {status['stop_guard']}: a kill of this node "
                                    "would no longer send StopMove")
        self.get_logger().info("status " + json.dumps(status))

    def suspend(self) -> None:
        """Ctrl-Z (SIGTSTP): StopMove, acknowledged (<= 0.5 s), then the process stops itself.
        After SIGCONT (`fg`) the loop goes on; the last pose is stale by then, so the robot
        stays stopped until fresh poses arrive."""
        self.get_logger().warning("SIGTSTP: StopMove, then suspended (fg or SIGCONT resumes)")
        self.shaper.reset()
        if self.pub is not None:
            self.send(None)
            self.last_stop, self.last_cmd = time.monotonic(), "stop"
            self.pub.wait_for_all_acked(Duration(nanoseconds=500_000_000))
        os.kill(os.getpid(), signal.SIGSTOP)
        self.get_logger().info("resumed: moving again once the poses are fresh")

    def final_stop(self, executor) -> None:
        """StopMove as the last message, delivered: wait (<= stop_ack_timeout) for the robot's
        Response to it or, failing that, for every subscriber's DDS acknowledgement (Fast DDS
        acknowledges on its heartbeat, every ~3 s by default)."""
        if self.pub is None:
            return
        msg = self.send(None)
        self.last_cmd = "stop"
        rid = getattr(getattr(msg, "header", None), "identity", None)
        deadline = time.monotonic() + self.cfg["stop_ack_timeout"]
        while time.monotonic() < deadline:
            if (rid is not None and rid.id == self.last_response_id) or \
                    self.pub.wait_for_all_acked(Duration(nanoseconds=1_000_000)):
                return
            executor.spin_once(timeout_sec=0.01)
        self.get_logger().warning("final StopMove not acknowledged within "
                                  f"{self.cfg['stop_ack_timeout']} s")


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv if argv is None else argv)
    args = build_parser().parse_args(remove_ros_args(argv)[1:])
    if args.realtime_priority > 0:  # before rclpy.init: the DDS threads inherit it
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.realtime_priority))
        except (OSError, AttributeError) as exc:
            print(f"go2: warning: SCHED_FIFO {args.realtime_priority} not set ({exc}); normal "
                  "scheduling (grant CAP_SYS_NICE or an rtprio limit)", file=sys.stderr)
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    node = recorder = None
    try:
        try:
            node = Go2DeployNode(args)
        except (PolicyLoadError, ValueError) as exc:
            print(f"go2: error: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}",
                  file=sys.stderr)
            return 2
        stop, suspend = [], []
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda s, _f: stop.append(signal.Signals(s).name))
        signal.signal(signal.SIGTSTP, lambda _s, _f: suspend.append(True))  # Ctrl-Z
        if node.cfg["executor"] == "events":  # spin_once with a finite timeout only (FACTS.md)
            from rclpy.experimental import EventsExecutor
            executor = EventsExecutor()
        else:
            executor = rclpy.executors.SingleThreadedExecutor()
        try:
            if node.pub is not None and node.cfg["stop_guard"]:
                node.guard = StopGuard(node.cfg["output"], node.pub.topic_name,
                                       node.cfg["stop_ack_timeout"], node.cfg["hang_timeout"])
            if args.record is not None:
                recorder = start_recording(node, args.record)
            if node.guard is not None:
                node.guard.wait_armed()
        except ValueError as exc:  # nothing was sent: release the guard, so it sends nothing
            print(f"go2: error: {exc}", file=sys.stderr)
            if node.guard is not None:
                node.guard.release()
            if recorder is not None:
                stop_recording(recorder)
            return 2
        executor.add_node(node)
        # The start-up objects (torch, rclpy: ~180k) go to the permanent generation. A full
        # collection over them takes 70-130 ms here, longer than the pose timeout; the loop
        # allocates too little to trigger one in runs of minutes (measured: the first came in
        # the teardown), but after freeze() one would scan only what the loop allocated.
        gc.collect()
        gc.freeze()
        try:
            while node.exit_code is None and not stop:
                executor.spin_once(timeout_sec=0.05)
                if suspend and not stop:
                    suspend.clear()
                    node.suspend()
        except Exception as exc:  # never leave the robot moving: stop, then report
            node.get_logger().error(f"control loop failed: {exc!r}; stopping")
            node.exit_code = 1
        if stop:
            node.get_logger().info(f"{stop[0]}: stopping")
            node.exit_code = 0
        if node.guard is not None:
            node.guard.stopping()
        node.final_stop(executor)
        if node.guard is not None:  # only now: a death before this line leaves it to the guard
            node.guard.release()
        if recorder is not None:
            stop_recording(recorder)
        return node.exit_code
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == "__main__":
    raise SystemExit(main())
