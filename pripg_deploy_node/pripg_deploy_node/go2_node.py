"""`ros2 run pripg_deploy_node go2`: the trained policy drives a Unitree Go2 (Section VI-F).

OptiTrack PoseStamped or mocap4r2 RigidBodies (sensor-data QoS; pose_sources.py), mapped to the
arena by the calibration -> s_t (eq. sObs) -> deterministic policy action ->
command shaping -> sport Move on /api/sport/request (or Twist on cmd_vel) every 20 ms, with the
stops of safety.py. The logic lives in the ROS-free modules policy, pose_input, safety, command,
robot_state; this node wires them to the topics (senders.py: the two outputs), config.py builds
its flags and parameters, and runtime.py runs it.

A managed (lifecycle) node, as ROS drivers of hardware are: configure loads and checks the
policy and arms the stop guard; activate checks the robot (its SportModeState shows a mode that
walks, unless --stand-up; no other publisher on the command topic) and lets commands flow;
deactivate sends StopMove and keeps the node configured; shutdown and errors end on StopMove.
`--autostart` (the default) configures and activates by itself once the robot's state and the
graph are known; `--no-autostart` waits for `ros2 lifecycle set /pripg_go2_deploy ...`.

Exit codes (each with one line saying why): 0 goal reached, SIGINT/SIGTERM or the shutdown
transition; 1 an error in the control loop; 2 bad policy file, arguments or parameters (nothing
sent); 3 geofence breached; 4 the robot refuses (a mode that does not walk, a refused Move or
stand-up); 5 another publisher on the command topic; 6 the robot is not ready (not standing
without --stand-up, or no standing mode after the stand-up).
On every exit the last message sent is a StopMove (zero Twist), published reliably; the node
then waits (<= stop_ack_timeout) for the robot's answer to it or the subscribers' DDS
acknowledgement. A death the node cannot handle (SIGKILL, the OOM killer, a crash), or a control
loop that stops running (hang_timeout), is covered by the stop guard (stop_guard.py).
Ctrl-Z (SIGTSTP) sends StopMove before the process suspends itself.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from std_msgs.msg import Float64MultiArray, String

from pripg_core import topics
from pripg_core.frames import body_to_world
from pripg_ros import entry, markers
from pripg_ros.live_viz import LiveMarkers

from . import config, deploy_arena, pose_sources, runtime
from .calibration import load_calibration
from .command import CommandConfig, CommandShaper, VelocityCommand
from .other_publishers import OtherPublishers
from .policy import PolicyLoadError, load_deploy_policy
from .pose_input import PoseConfig, observation, planar_pose, stamp_seconds
from .robot_state import API_NAMES, WALKING_MODES, RobotWatch, StandUp, mode_name
from .safety import Decision, SafetyMonitor
from .senders import SENDERS
from .stop_guard import GUARD_NODE, StopGuard
from .trigger import CycleTrigger, TriggerConfig

NODE_NAME = "pripg_go2_deploy"
EXIT_GOAL, EXIT_ERROR, EXIT_USER, EXIT_GEOFENCE, EXIT_REFUSED, EXIT_OTHER_PUBLISHER, EXIT_NOT_READY = range(7)
EXIT_CODES = {Decision.GOAL: EXIT_GOAL, Decision.GEOFENCE: EXIT_GEOFENCE}
STATUS_TOPIC = "/" + topics.DEPLOY_STATUS
TRACE_TOPIC = "/pripg/deploy/trace"
SUCCESS, FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE


def build_parser() -> argparse.ArgumentParser:
    return config.build_parser(__doc__.splitlines()[0])


class Go2DeployNode(LifecycleNode):
    """Poses in, the policy's shaped commands out, one control cycle per tick() while active."""

    def __init__(self, args: argparse.Namespace, **node_kwargs) -> None:
        super().__init__(NODE_NAME, **node_kwargs)  # node_kwargs: e.g. an rclpy context
        self.config = config.declare(self, args)  # a ValueError of one line for a bad value
        cfg = self.cfg = self.config.node
        self.record: str | None = args.record  # command line only, like realtime_priority
        if not cfg.policy:
            raise ValueError("no policy file given (--policy PATH or -p policy:=PATH)")
        if cfg.stand_up and cfg.output != "sport":
            raise ValueError("--stand-up needs --output sport (StandUp and BalanceStand are sport requests)")
        self.policy = None  # loaded at configure
        self.trigger = CycleTrigger(TriggerConfig(mode=cfg.trigger, rate=cfg.rate))
        self.room: deploy_arena.DeployArena | None = None  # the policy's arena, from configure on
        self.goal = self.config.safety.goal
        self.pose_cfg = pose_config(self.config.pose, cfg.calibration)
        self.read_pose = pose_sources.reader(cfg.pose_source, cfg.rigid_body)
        self.safety = SafetyMonitor(self.config.safety)
        self.shaper = CommandShaper(self.config.command)
        self.period = 1.0 / cfg.rate
        sender_class = SENDERS[cfg.output]
        self.command_topic = cfg.command_topic or sender_class.default_topic
        self.use_state = cfg.output == "sport" and bool(cfg.state_topic) and not cfg.dry_run
        self.robot = RobotWatch(cfg.state_timeout, cfg.refusal_timeout)
        self.sender = None if cfg.dry_run else sender_class(self, self.command_topic, on_answer=self.on_answer)
        if self.sender is not None and cfg.output == "sport":
            self.sender.noreply_moves = self.use_state  # without a state, Move's answer shows a refusal
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.status_pub = self.create_publisher(String, STATUS_TOPIC, reliable)
        self.trace_pub = self.create_publisher(Float64MultiArray, TRACE_TOPIC, reliable) if cfg.trace else None
        self.pose_topic = cfg.pose_topic
        if cfg.pose_source == "mocap4r2" and self.pose_topic == topics.POSE:
            self.pose_topic = pose_sources.MOCAP4R2_TOPIC
        self.create_subscription(pose_sources.message_type(cfg.pose_source), self.pose_topic, self.on_pose,
                                 qos_profile_sensor_data)
        if cfg.output == "sport" and cfg.state_topic:
            from unitree_go.msg import SportModeState

            self.create_subscription(SportModeState, cfg.state_topic, self.on_robot_state, qos_profile_sensor_data)
        self.create_timer(self.period, self.on_timer)
        # the pose deadline, restarted by every accepted pose: a stale pose stops the robot
        # pose_timeout after its arrival, not up to one control period later
        self.pose_deadline = self.create_timer(self.config.safety.pose_timeout + 0.001, self.on_pose_deadline)
        self.create_timer(cfg.status_period, self.on_status)
        self.started = time.monotonic()  # the graph is known DISCOVERY_S later (runtime.autostart)
        self.others = OtherPublishers((self.get_namespace(), self.get_name()))
        if self.sender is not None and not cfg.allow_other_publishers:
            self.create_timer(0.1, self.on_graph)
        self.path = markers.RecentPaths(1, length=300, stride=1, min_step=0.02)  # poses sampled at viz_rate
        self.viz = LiveMarkers(self, "/" + topics.VIZ, cfg.viz_rate, self.viz_markers)
        self.exit_code: int | None = None
        self.failure: tuple[int, str] | None = None  # the exit code and line of a refused transition
        self.exit_reason = ""
        self.active = False
        self.lifecycle = "unconfigured"
        self.stand_up: StandUp | None = None
        self.decision = Decision.WAIT
        self.state = "unconfigured"  # what the status reports: the decision, or why there is none
        self.last_cmd = "none"
        self.last_stop = -math.inf
        self.ticks = self.sent = 0
        self.status_ticks, self.status_accepted, self.status_t = 0, 0, time.monotonic()
        self.following = self.trigger.following
        self.guard: StopGuard | None = None  # configure arms it before the first command
        self.recorder = None
        self.guard_lost = False
        self.guard_ok = False  # see guard_matched
        self.pose_wall = self.tick_wall = 0.0

    # ------------------------------------------------------------------ lifecycle
    def fail(self, code: int, line: str, log: bool = True) -> TransitionCallbackReturn:
        """A refused transition: its exit code and line (runtime.autostart ends on them)."""
        self.failure = (code, line)
        if log:
            self.get_logger().error(line)
        return FAILURE

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Load and check the policy; arm the stop guard and start the recorder."""
        try:
            self.policy = load_deploy_policy(self.cfg.policy)
            self.set_room(self.policy.meta)
            self.guard, self.recorder = runtime.start(self)
        except (PolicyLoadError, ValueError) as exc:  # --autostart: `go2: error: ...`, exit 2
            return self.fail(EXIT_USER, entry.one_line(exc), log=not self.cfg.autostart)
        meta, cfg, room = self.policy.meta, self.cfg, self.room
        self.lifecycle = self.state = "inactive"
        self.get_logger().info(f"configured: policy {cfg.policy} ({meta.get('algo')}, {meta.get('env_steps')} steps), "
                               f"goal {self.goal}, arena {room.source} ({len(room.arena.obstacles)} cylinders), "
                               f"geofence {list(room.geofence)}, pose {self.pose_topic} ({cfg.pose_source}), output "
                               f"{self.command_topic if self.sender else 'dry-run'}, robot state "
                               f"{cfg.state_topic if self.use_state else 'not read'}, stop guard "
                               f"{'armed' if self.guard else 'off'}")
        return SUCCESS

    def set_room(self, policy_meta: dict) -> None:
        """Goal, goal radius, geofence, held heading and markers: the policy's arena unless
        --arena/--goal/--geofence/--goal-radius say otherwise (deploy_arena.resolve)."""
        cfg = self.cfg
        self.room = deploy_arena.resolve(policy_meta, cfg.arena, cfg.goal, cfg.geofence, cfg.goal_radius,
                                         cfg.strict_arena)
        for warning in self.room.warnings:
            self.get_logger().warning(warning)
        self.goal = self.room.goal
        self.safety.config = dataclasses.replace(self.config.safety, goal=self.room.goal,
                                                 goal_radius=self.room.goal_radius, geofence=self.room.geofence)
        command = self.config.command
        if command.yaw_ref == CommandConfig().yaw_ref:  # left at its default: the arena's spawn yaw
            command = dataclasses.replace(command, yaw_ref=self.room.arena.spawn_yaw)
        self.shaper = CommandShaper(command)

    def activation_blocker(self, now: float) -> tuple[int, str] | None:
        """Why the node may not activate now (exit code, line), or None."""
        if self.sender is not None and self.others.persistent(now):
            return EXIT_OTHER_PUBLISHER, self.others.line(self.command_topic)
        if not self.use_state:
            return None
        if self.robot.mode is None or not self.robot.fresh(now):
            return EXIT_NOT_READY, (f"no robot state on {self.cfg.state_topic} (is the robot on, its sport "
                                    "service running, the network and ROS_DOMAIN_ID right?): not activating")
        if not self.cfg.stand_up and not self.robot.walks():
            return EXIT_NOT_READY, (f"the robot is not standing (mode {mode_name(self.robot.mode)}; Move walks in "
                                    "1 balanceStand or 3 locomotion): stand it up first (go2 --stand-up, or "
                                    "Unitree's app or remote), then activate")
        return None

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        blocker = self.activation_blocker(time.monotonic())
        if blocker is not None:
            return self.fail(*blocker)
        self.failure = None
        self.robot.reset()
        self.shaper.reset()
        self.stand_up = StandUp(self.cfg.request_timeout) if self.cfg.stand_up and self.sender is not None else None
        self.active = True
        self.lifecycle = "active"
        what = "standing the robot up, then commands" if self.stand_up else "commands flow"
        self.get_logger().info(f"activated: {what} (robot mode {mode_name(self.robot.mode)})")
        return SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        self.lifecycle = self.state = "inactive"
        self.stop_now()
        self.get_logger().info("deactivated: StopMove sent; configured, activate to resume")
        return SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        runtime.release(self)
        self.policy = None
        self.lifecycle = self.state = "unconfigured"
        return SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        self.lifecycle = "finalized"
        if self.exit_code is None:
            self.get_logger().info("shutdown transition: stopping")
            self.exit_code = EXIT_GOAL
        return SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        self.stop_now()
        if self.exit_code is None:
            self.exit_code = EXIT_ERROR
        return SUCCESS

    def finish(self, code: int, line: str, error: bool = True) -> None:
        """End the run: StopMove now, the exit code, its one line."""
        self.active = False
        self.stop_now()
        self.exit_code = code
        self.exit_reason = line
        (self.get_logger().error if error else self.get_logger().info)(f"{line} (exit {code})")

    def stop_now(self) -> None:
        self.shaper.reset()
        self.send(None)
        self.last_stop, self.last_cmd = time.monotonic(), "stop"

    # ------------------------------------------------------------------ the robot's side
    def on_robot_state(self, msg) -> None:
        now = time.monotonic()
        before = self.robot.mode
        self.robot.on_state(msg.mode, now)
        if before is not None and msg.mode != before and not (before in WALKING_MODES and msg.mode in WALKING_MODES):
            self.get_logger().info(f"robot mode {mode_name(before)} -> {mode_name(msg.mode)}")

    def on_answer(self, request_id: int, api_id: int, code: int) -> None:
        self.robot.on_answer(request_id, api_id, code, time.monotonic())
        if code != 0:
            self.get_logger().error(f"the robot refused {API_NAMES.get(api_id, api_id)} (code {code})",
                                    throttle_duration_sec=1.0)

    def on_graph(self) -> None:
        infos = self.get_publishers_info_by_topic(self.resolve_topic_name(self.command_topic))
        guard = ("/", GUARD_NODE) if self.guard is not None else None
        self.others.update(infos, guard, time.monotonic())
        if self.active and self.others.persistent(time.monotonic()):
            self.finish(EXIT_OTHER_PUBLISHER, self.others.line(self.command_topic))

    # ------------------------------------------------------------------ callbacks
    def on_pose(self, msg) -> None:
        now = time.monotonic()
        mocap = self.read_pose(msg)
        if mocap is None:  # a RigidBodies frame without our body: no pose (the pose timeout stops)
            self.get_logger().warning(f"rigid body {self.cfg.rigid_body!r} not in the RigidBodies frame",
                                      throttle_duration_sec=1.0)
            return
        pose = planar_pose(mocap.position, mocap.orientation, self.pose_cfg)
        reason = self.safety.offer(pose, now, stamp_seconds(*mocap.stamp), mocap.frame_id)
        if reason is not None:
            what = f"frame {mocap.frame_id!r}, expected {self.config.safety.pose_frame!r}" \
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
        if self.decision is Decision.RUN and self.safety.age(now) > self.config.safety.pose_timeout:
            self.tick(now)

    def log_trigger(self) -> None:
        if self.trigger.following is not self.following:
            self.following = self.trigger.following
            rate = self.trigger.pose_rate()
            stream = "no pose stream" if rate is None else f"pose stream {rate:.1f} Hz"
            self.get_logger().info(f"cycles {'follow the poses' if self.following else 'on the timer'}"
                                   f" ({stream}, control {self.cfg.rate:g} Hz)")

    def set_state(self, state: str, now: float) -> None:
        if state != self.state:
            self.get_logger().info(f"state {self.state} -> {state} (pose age {1e3 * self.safety.age(now):.0f} ms, "
                                   f"pose {self.safety.pose}, robot mode {mode_name(self.robot.mode)})")
            self.state = state

    def hold_stopped(self, now: float) -> None:
        """A StopMove now, then re-asserted at 2 Hz."""
        self.shaper.reset()
        if self.last_cmd != "stop" or now - self.last_stop > 0.5:
            self.send(None)  # nothing in a dry run, which reports the stop all the same
            self.last_stop, self.last_cmd = now, "stop"

    def tick(self, now: float) -> None:
        """One control cycle: while active, the robot's checks and the safety decision, then a
        Move (RUN) or a StopMove (a stop)."""
        if self.exit_code is not None:
            return
        self.trigger.cycle(now)
        if self.guard is not None:
            self.guard.beat()
        self.tick_wall = time.time()
        self.ticks += 1
        if not self.active:
            return
        if not self.guard_matched():  # no first command before the stop guard reaches the robot too
            self.set_state("wait", now)
            return
        if self.stand_up is not None and not self.stand_up.done:
            self.stand_up_step(now)
            return
        if self.use_state and not self.robot.fresh(now):
            self.set_state("no_robot_state", now)  # moves again once the state is fresh
            self.hold_stopped(now)
            return
        refusal = self.robot.refusal(now, self.use_state)
        if refusal is not None:
            self.finish(EXIT_REFUSED, f"the robot refuses to walk: {refusal} for "
                        f"{1e3 * self.cfg.refusal_timeout:.0f} ms; stand it up (go2 --stand-up) and run again")
            return
        if self.robot.refused():
            self.set_state("refused", now)
            self.hold_stopped(now)
            return
        d = self.safety.decide(now)
        self.decision = d
        self.set_state(d.value, now)
        if d is Decision.RUN:
            pose = self.safety.pose
            u = self.policy(observation(pose, self.goal))
            cmd = self.shaper(u, pose.yaw, now)
            self.send(cmd)
            self.last_cmd = [round(v, 4) for v in cmd.as_tuple()]
        elif d.stops:
            self.hold_stopped(now)
            if d.terminal:
                self.finish(EXIT_CODES[d], f"{d.value}: stopped at {self.safety.pose}", error=d is not Decision.GOAL)

    def stand_up_step(self, now: float) -> None:
        """--stand-up: StandUp, then BalanceStand, each answered, then a walking mode."""
        s = self.stand_up
        self.set_state("stand_up", now)
        api = s.next_request()
        if api is not None:
            s.sent(self.sender.request(api), now)
            self.sent += 1
            self.get_logger().info(f"{API_NAMES[api]} sent, waiting for its answer")
        code = self.sender.answer(s.request_id) if s.request_id is not None else None
        error = s.step(now, code, self.robot.walks() and self.robot.fresh(now))
        if error is not None:
            self.finish(EXIT_REFUSED if "refused" in error else EXIT_NOT_READY, f"stand-up failed: {error}")
        elif s.done:
            self.get_logger().info(f"standing (mode {mode_name(self.robot.mode)}): commands flow")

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
        safety = self.safety.config
        room = [] if self.room is None else \
            markers.wall_markers(self.room.arena) + markers.cylinder_markers(self.room.arena)
        out = room + [markers.goal_marker(self.goal, safety.goal_radius), markers.geofence_marker(safety.geofence)]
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
        robot_age = self.robot.state_age(now)
        status = {"state": self.state, "lifecycle": self.lifecycle, "loop_rate_hz": round(rate, 2),
                  "trigger": self.trigger.current,
                  "pose_rate_hz": None if pose_rate is None else round(pose_rate, 1),
                  "pose_arrivals_hz": round(arrivals, 1),
                  "pose_age_ms": round(1e3 * age, 1) if math.isfinite(age) else None,
                  "last_command": self.last_cmd, "commands_sent": self.sent,
                  "pose": None if self.safety.pose is None else
                  [round(v, 4) for v in (self.safety.pose.x, self.safety.pose.y, self.safety.pose.yaw)],
                  "poses_accepted": self.safety.accepted, "poses_rejected": dict(self.safety.rejected),
                  "robot_mode": mode_name(self.robot.mode),
                  "robot_state_age_ms": round(1e3 * robot_age, 1) if math.isfinite(robot_age) else None,
                  "answer_codes": {str(k): v for k, v in sorted(self.robot.codes.items())},
                  "other_publishers": self.others.names,
                  "stop_guard": "off" if self.guard is None else self.guard.state(),
                  "arena": None if self.room is None else self.room.source, "goal": list(self.goal),
                  "arena_warnings": [] if self.room is None else self.room.warnings}
        self.status_pub.publish(String(data=json.dumps(status)))
        if self.guard is not None and status["stop_guard"] != "armed" and not self.guard_lost:
            self.guard_lost = True
            self.get_logger().error(f"the stop guard {status['stop_guard']}: a kill of this node "
                                    "would no longer send StopMove")
        self.get_logger().info("status " + json.dumps(status))


def pose_config(pose: PoseConfig, calibration: str) -> PoseConfig:
    """The mocap-to-arena map: the calibration file's, else origin and yaw_offset as given."""
    if not calibration:
        return pose
    if any(pose.origin) or pose.yaw_offset:
        raise ValueError("--calibration replaces --origin and --yaw-offset: give one or the other")
    cal = load_calibration(calibration)
    return dataclasses.replace(pose, origin=cal.translation, yaw_offset=cal.heading_offset, rotation=cal.rotation)


def main(argv: list[str] | None = None) -> int:
    return entry.run_node("go2", Go2DeployNode, build_parser(), argv, (PolicyLoadError, ValueError),
                          loop=runtime.run, before_init=runtime.set_realtime_priority)


if __name__ == "__main__":
    raise SystemExit(main())
