"""The deploy node's configuration: one source for every default of `go2`'s flags and its ROS
parameters.

The sections are the configuration classes of the ROS-free modules (PoseConfig, SafetyConfig,
CommandConfig) plus NodeConfig below (topics, rates, the robot protocol, the lifecycle). Each
field is a --flag (dashes for underscores) and a read-only ROS parameter of the same name, both
with the field's default and its docstring line as the description, as the sim and reap nodes
build theirs (pripg_ros.parameters). The precedence: the field's default, then the flag, then a
ROS parameter (-p name:=value, --params-file config/deploy.yaml).
"""

from __future__ import annotations

import argparse
import math
import typing
from dataclasses import dataclass
from typing import Any

from pripg_core import config_io, topics

from .command import CommandConfig
from .pose_input import PoseConfig
from .pose_sources import SOURCES as POSE_SOURCES
from .safety import SafetyConfig
from .trigger import MODES as TRIGGER_MODES

OUTPUTS = ("sport", "twist")
SPORT_MODE_STATE = "/sportmodestate"  # unitree_go/msg/SportModeState (rt/sportmodestate on DDS)


@dataclass(frozen=True)
class NodeConfig:
    """The node: its inputs, its output and the robot's protocol, its rates and its lifecycle.

    policy: the policy file, pripg-policy-v1 (.pt) or its ONNX export (.onnx, run by onnxruntime),
        loaded and checked at configure.
    arena: arena file (config/arena_paper.yaml's layout) of the goal, geofence and markers;
        empty: the arena the policy was trained in (an older policy file: the paper's).
    goal: goal X Y (m); empty: the arena's goal.
    geofence: X_MIN X_MAX Y_MIN Y_MAX of the area the robot may be in (m); empty: the arena's walls.
    goal_radius: the goal is reached within this distance (m); 0: the arena's goal radius.
    strict_arena: an arena, goal or geofence that is not the policy's is an error (exit 2), not a
        warning.
    pose_source: pose_stamped (geometry_msgs/PoseStamped: vrpn_mocap, natnet) or mocap4r2
        (mocap4r2_msgs/RigidBodies, the body named by rigid_body).
    rigid_body: rigid_body_name of the robot in mocap4r2's RigidBodies (OptiTrack: its id, e.g. 1).
    calibration: calibration file of `calibrate` (rotation, translation and heading offset from
        mocap to arena), applied to every pose; replaces origin and yaw_offset.
    pose_topic: the robot's mocap pose topic (sensor-data QoS); with pose_source mocap4r2 and
        this default: rigid_bodies.
    rate: control rate (Hz).
    trigger: timer: a cycle every 1/rate s; pose: a cycle on a pose's arrival; auto: pose while
        the mocap rate is a multiple of the rate (within 2 percent), else timer.
    output: sport (unitree_api Request on /api/sport/request) or twist (geometry_msgs/Twist).
    command_topic: the command topic; empty: /api/sport/request (sport) or cmd_vel (twist).
    state_topic: the robot's unitree_go/SportModeState topic (sport output); empty: no state,
        and Move is then sent wanting an answer, whose code shows a refusal.
    dry_run: compute and report commands, send nothing.
    autostart: configure and activate at start (one command); off: wait for lifecycle
        transitions (ros2 lifecycle set /pripg_go2_deploy configure, then activate).
    stand_up: on activation send StandUp then BalanceStand, wait for both answers and a
        standing mode, then run; off: a robot that does not stand is refused.
    allow_other_publishers: accept other publishers on the command topic (a setup that
        really shares it); off: one stops the node (exit 5).
    request_timeout: how long a request that wants an answer (StandUp, BalanceStand) waits for
        it, and for the robot to show a standing mode (s).
    state_timeout: the robot's state must be newer than this to activate and while active (s).
    refusal_timeout: a robot that refuses (a non-walking mode, a non-zero answer code) for this
        long stops the run (exit 4) (s).
    status_period: the status topic and log line period (s).
    stop_ack_timeout: how long the final StopMove waits for the robot's answer or the
        subscribers' DDS acknowledgement (s).
    stop_guard: run the stop guard, a second process that sends StopMove if this one is killed
        (SIGKILL, OOM, a crash) or its loop stops.
    hang_timeout: the stop guard sends StopMove when the control loop has not run for this long
        (s), 0 = only on death.
    executor: single (SingleThreadedExecutor) or events (rclpy EventsExecutor).
    realtime_priority: SCHED_FIFO priority of the node's threads (command line only; needs
        CAP_SYS_NICE or an rtprio limit), 0 = normal scheduling.
    viz_rate: rate of the live markers on /pripg/viz (path, goal, geofence, commanded velocity;
        built only while someone subscribes) (Hz), 0 = off.
    trace: publish per command [id >> 32, id & 0xffffffff, pose stamp, pose arrival, tick,
        publish] (wall s) on /pripg/deploy/trace.
    """

    policy: str = ""
    arena: str = ""
    goal: tuple[float, ...] = ()
    geofence: tuple[float, ...] = ()
    goal_radius: float = 0.0
    strict_arena: bool = False
    pose_source: str = "pose_stamped"
    rigid_body: str = ""
    calibration: str = ""
    pose_topic: str = topics.POSE
    rate: float = 50.0
    trigger: str = "auto"
    output: str = "sport"
    command_topic: str = ""
    state_topic: str = SPORT_MODE_STATE
    dry_run: bool = False
    autostart: bool = True
    stand_up: bool = False
    allow_other_publishers: bool = False
    request_timeout: float = 5.0
    state_timeout: float = 0.2
    refusal_timeout: float = 0.2
    status_period: float = 1.0
    stop_ack_timeout: float = 3.5
    stop_guard: bool = True
    hang_timeout: float = 0.3
    executor: str = "single"
    realtime_priority: int = 0
    viz_rate: float = 5.0
    trace: bool = False

    def __post_init__(self) -> None:
        for name, n in (("goal", 2), ("geofence", 4)):
            if len(getattr(self, name)) not in (0, n):
                raise ValueError(f"{name}: {n} values or none (the arena's), got {list(getattr(self, name))}")


SECTIONS: tuple[type, ...] = (NodeConfig, PoseConfig, SafetyConfig, CommandConfig)
TWO_PI = 2 * math.pi
RANGES: dict[str, tuple[float | None, float | None]] = {
    "rate": (1.0, 1000.0), "request_timeout": (0.1, 60.0), "state_timeout": (0.01, 10.0),
    "refusal_timeout": (0.0, 10.0), "status_period": (0.05, 60.0), "stop_ack_timeout": (0.0, 30.0),
    "hang_timeout": (0.0, 10.0), "realtime_priority": (0, 99), "viz_rate": (0.0, 50.0),
    "yaw_offset": (-TWO_PI, TWO_PI), "pose_timeout": (0.0, 10.0), "max_jump": (0.0, 10.0),
    "max_speed": (0.0, 10.0), "max_gap": (0.0, 10.0), "goal_radius": (0.0, 5.0),
    "max_vx": (0.0, 2.5), "max_vy": (0.0, 1.0), "max_wz": (0.0, 4.0), "smoothing_tau": (0.0, 5.0),
    "yaw_hold_gain": (0.0, 10.0), "yaw_ref": (-TWO_PI, TWO_PI),
}
CHOICES: dict[str, tuple[str, ...]] = {"trigger": TRIGGER_MODES, "output": OUTPUTS, "executor": ("single", "events"),
                                       "up_axis": ("z", "y"), "pose_source": POSE_SOURCES}
# Fields of the ROS-free sections the node resolves itself: the arena's goal, geofence and goal
# radius (NodeConfig's of the same names say what the user asked for) and the calibration's
# rotation. They are no flags or parameters of their own.
RESOLVED = {"goal", "geofence", "goal_radius", "rotation"}


@dataclass(frozen=True)
class DeployConfig:
    """The resolved sections (each section's fields are flat parameter names)."""

    node: NodeConfig
    pose: PoseConfig
    safety: SafetyConfig
    command: CommandConfig


def _field_type(tp: Any) -> tuple[type, int | str]:
    """(item type, tuple length, "*" for a variable one; 0 for a scalar) of a flat field type."""
    if typing.get_origin(tp) is tuple:
        args = typing.get_args(tp)
        return args[0], "*" if Ellipsis in args else len(args)
    return tp, 0


def parameter_leaves(section: type, config: Any = None) -> list:
    """The section's fields that are flags and parameters (not those the node resolves)."""
    own = section is NodeConfig
    return [leaf for leaf in config_io.leaves(config if config is not None else section())
            if own or leaf.name not in RESOLVED]


def build_parser(description: str = "") -> argparse.ArgumentParser:
    """`go2`'s flags: one per field of SECTIONS, with the field's default and description."""
    p = argparse.ArgumentParser(prog="go2", description=description,
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    for section in SECTIONS:
        for leaf in parameter_leaves(section):
            flag = "--" + leaf.name.replace("_", "-")
            item, n = _field_type(leaf.type)
            help_text = leaf.description.replace("%", "%%")
            if item is bool:
                p.add_argument(flag, action=argparse.BooleanOptionalAction, default=leaf.value, help=help_text)
            elif n:
                p.add_argument(flag, type=item, nargs=n, default=list(leaf.value), help=help_text,
                               metavar=leaf.name.upper())
            else:
                p.add_argument(flag, type=item, default=leaf.value, help=help_text, choices=CHOICES.get(leaf.name))
    p.add_argument("--record", nargs="?", const="", default=None, metavar="DIR",
                   help="record poses, commands and status to a rosbag2 MCAP bag by a recorder process "
                   "(DIR without a value: bags/go2-<time>); it is stopped after the final StopMove")
    return p


def from_flags(flags: argparse.Namespace) -> DeployConfig:
    """The sections with what the flags set (each section's own checks apply: a ValueError of one
    line for a bad value)."""
    built = []
    for section in SECTIONS:
        values = {}
        for leaf in parameter_leaves(section):
            value = getattr(flags, leaf.name)
            values[leaf.name] = tuple(value) if isinstance(value, list) else value
        built.append(section(**values))
    return DeployConfig(*built)


def declare(node: Any, flags: argparse.Namespace) -> DeployConfig:
    """Every field as a read-only ROS parameter (pripg_ros.parameters.declare_config), the flags'
    values as defaults; returns the resolved sections."""
    from pripg_ros import parameters

    config = from_flags(flags)
    resolved = [parameters.declare_config(node, getattr(config, name), ranges=RANGES, choices=CHOICES,
                                          skip=() if name == "node" else RESOLVED)
                for name in ("node", "pose", "safety", "command")]
    parameters.warn_unused_overrides(node)
    return DeployConfig(*resolved)
