"""numpy <-> pripg_msgs codecs of the training graph's batches and arena geometry.

Arrays go through array('f') / np.frombuffer: assigning a numpy array to a float32[] field
costs ~180 us per 1024 floats, the buffer route ~2 us (measured with rclpy 7.1 here).
"""

from __future__ import annotations

import array
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from pripg_core.arena import Arena


def f32(values: np.ndarray | Sequence[float]) -> array.array:
    """A float32[] field value from any array (fast path, no per-element conversion)."""
    return array.array("f", np.ascontiguousarray(values, dtype=np.float32).tobytes())


def u32(values: np.ndarray | Sequence[int]) -> array.array:
    return array.array("I", np.ascontiguousarray(values, dtype=np.uint32).tobytes())


def read_f32(field: Any, shape: tuple[int, ...]) -> np.ndarray:
    """A float32[] field as a numpy array of `shape`; ValueError if the size is wrong."""
    arr = np.frombuffer(field, dtype=np.float32) if isinstance(field, array.array) else np.asarray(field, np.float32)
    expected = math.prod(shape)  # not np.prod: ~20x the time of this on a tuple
    if arr.size != expected:
        raise ValueError(f"expected {expected} values for shape {shape}, got {arr.size}")
    return arr.reshape(shape)


def stamp(node: Any, header: Any, frame_id: str = "world") -> None:
    header.stamp = node.get_clock().now().to_msg()
    header.frame_id = frame_id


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
        shared = bool(np.all(radius[i] == radius[i, 0])) if k else True  # one radius: obstacle_radius
        arenas.append(Arena(
            x_min=bounds[0], x_max=bounds[1], y_min=bounds[2], y_max=bounds[3],
            obstacles=tuple(map(tuple, xy[i].tolist())), obstacle_radius=float(radius[i, 0]) if k else 0.23,
            cylinder_radii=() if shared else tuple(float(r) for r in radius[i]),
            goal=(float(msg.goal[0]), float(msg.goal[1])), goal_radius=float(msg.goal_radius),
            robot_radius=float(msg.robot_radius),
        ))
    return arenas


