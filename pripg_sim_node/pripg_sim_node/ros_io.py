"""The training graph's topic contract: names, QoS, and numpy <-> pripg_msgs batch codecs.

One module for every node of the graph, so that the sim, planner and learner agree on names,
QoS and array layouts by construction. Topic names are relative: a sim started in namespace
/sim1 publishes /sim1/pripg/observation, and its planner and the learner follow it there.

Public (learner) topics: OBSERVATION, ACTION, PLAN (service), METRICS.
Privileged (planner-only) topics: PRIVILEGED_STATE, PRIVILEGED_ARENA. Their names all start
with PRIVILEGED_PREFIX, which the learner must never subscribe to (a graph test checks).

Arrays go through array('f') / np.frombuffer: assigning a numpy array to a float32[] field
costs ~180 us per 1024 floats, the buffer route ~2 us (FACTS.md).
"""

from __future__ import annotations

import argparse
import array
from collections.abc import Sequence
from typing import Any

import numpy as np
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .arena import Arena

OBSERVATION = "pripg/observation"
ACTION = "pripg/action"
PLAN = "pripg/plan"
METRICS = "pripg/metrics"
PRIVILEGED_PREFIX = "pripg/privileged/"
PRIVILEGED_STATE = PRIVILEGED_PREFIX + "state"
PRIVILEGED_ARENA = PRIVILEGED_PREFIX + "arena"

# Lock-step batches: reliable, a short queue (one batch is in flight at a time).
BATCH_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
# Arena geometry: latched, a late planner still gets it.
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_LAST)


# ----------------------------------------------------------------------------- arrays
def f32(values: np.ndarray | Sequence[float]) -> array.array:
    """A float32[] field value from any array (fast path, no per-element conversion)."""
    return array.array("f", np.ascontiguousarray(values, dtype=np.float32).tobytes())


def u32(values: np.ndarray | Sequence[int]) -> array.array:
    return array.array("I", np.ascontiguousarray(values, dtype=np.uint32).tobytes())


def read_f32(field: Any, shape: tuple[int, ...]) -> np.ndarray:
    """A float32[] field as a numpy array of `shape`; ValueError if the size is wrong."""
    arr = np.frombuffer(field, dtype=np.float32) if isinstance(field, array.array) else np.asarray(field, np.float32)
    expected = int(np.prod(shape))
    if arr.size != expected:
        raise ValueError(f"expected {expected} values for shape {shape}, got {arr.size}")
    return arr.reshape(shape)


def stamp(node: Any, header: Any, frame_id: str = "world") -> None:
    header.stamp = node.get_clock().now().to_msg()
    header.frame_id = frame_id


# ------------------------------------------------------------------------------ arena
def arena_to_msg(arenas: Sequence[Arena], version: int) -> Any:
    """ArenaGeometry for one shared arena (len 1) or one per env (obstacles may differ)."""
    from pripg_msgs.msg import ArenaGeometry

    first = arenas[0]
    msg = ArenaGeometry()
    msg.version = int(version)
    msg.num_envs = len(arenas)
    msg.num_obstacles = len(first.obstacles)
    msg.obstacle_xy = f32(np.concatenate([a.obstacle_centers().ravel() for a in arenas]))
    msg.obstacle_radius = f32(np.concatenate([a.obstacle_radii() for a in arenas]))
    msg.bounds = np.array([first.x_min, first.x_max, first.y_min, first.y_max], np.float32)
    msg.goal = np.asarray(first.goal, np.float32)
    msg.goal_radius = float(first.goal_radius)
    msg.robot_radius = float(first.robot_radius)
    return msg


def arenas_from_msg(msg: Any) -> list[Arena]:
    """The arenas of an ArenaGeometry message (one per env, or a single shared one)."""
    n, k = int(msg.num_envs), int(msg.num_obstacles)
    if n < 1:
        raise ValueError("ArenaGeometry.num_envs must be >= 1")
    xy = read_f32(msg.obstacle_xy, (n, k, 2)).astype(np.float64)
    radius = read_f32(msg.obstacle_radius, (n, k)).astype(np.float64)
    bounds = [float(v) for v in msg.bounds]
    if not (np.isfinite(xy).all() and np.isfinite(radius).all() and np.isfinite(bounds).all()):
        raise ValueError("ArenaGeometry contains NaN or inf")
    arenas = []
    for i in range(n):
        if not np.allclose(radius[i], radius[i, 0]):
            raise ValueError("ArenaGeometry: cylinders of one arena must share one radius")
        arenas.append(Arena(
            x_min=bounds[0], x_max=bounds[1], y_min=bounds[2], y_max=bounds[3],
            obstacles=tuple(map(tuple, xy[i].tolist())), obstacle_radius=float(radius[i, 0]) if k else 0.23,
            goal=(float(msg.goal[0]), float(msg.goal[1])), goal_radius=float(msg.goal_radius),
            robot_radius=float(msg.robot_radius),
        ))
    return arenas


# ----------------------------------------------------------------------- CLI + params
def run_node(prog: str, make_node: Any, parser: argparse.ArgumentParser, argv: Sequence[str] | None,
             user_errors: tuple = (ValueError, FileNotFoundError, RuntimeError)) -> int:
    """main() of a graph node: parse flags, init, build the node, spin until Ctrl-C/shutdown.

    A user mistake raised while building the node (user_errors) is one line on stderr and
    exit code 2, never a traceback. `make_node(flags)` returns the node; its close() (or
    destroy_node()) runs on the way out.
    """
    import sys

    import rclpy
    from rclpy.executors import ExternalShutdownException

    flags, ros_argv = parse_node_args(parser, argv)
    rclpy.init(args=ros_argv)
    node = None
    try:
        node = make_node(flags)
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except user_errors as err:
        print(f"{prog}: error: {err}", file=sys.stderr)
        return 2
    finally:
        if node is not None:
            getattr(node, "close", node.destroy_node)()
        rclpy.try_shutdown()
    return 0


def init_stoppable(argv: Sequence[str]) -> list[str]:
    """rclpy.init without rclpy's signal handlers; SIGINT/SIGTERM append their name to the
    returned list instead, so a node's own loop can finish its work (close a bag, send a last
    message) before it exits."""
    import signal

    import rclpy
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=list(argv), signal_handler_options=SignalHandlerOptions.NO)
    stop: list[str] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda s, _f: stop.append(signal.Signals(s).name))
    return stop


def parse_node_args(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> tuple[argparse.Namespace, list[str]]:
    """Split ROS arguments (--ros-args ...) from the executable's own flags and parse those.

    Returns (flags, full argv for rclpy.init). `--help` works without a ROS context.
    """
    import sys

    from rclpy.utilities import remove_ros_args

    full = list(sys.argv if argv is None else argv)
    flags = parser.parse_args(remove_ros_args(full)[1:])
    return flags, full


def declare_flags_as_parameters(node: Any, flags: argparse.Namespace, names: Sequence[str]) -> None:
    """Expose CLI flags as ROS parameters; a `--ros-args -p name:=value` overrides the flag.

    The parameter names are the flags' names (num_envs for --num-envs). The resolved values
    are written back into `flags`.
    """
    for name in names:
        value = getattr(flags, name)
        param = node.declare_parameter(name, value)
        setattr(flags, name, param.value)
