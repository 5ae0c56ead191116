"""Live markers: visualization_msgs/Marker builders for the arena, the robots, their recent
paths, the planner's predicted horizon and the deploy node's command (RViz, Foxglove).

Pure functions of the project's plain data (Arena, numpy positions); no node, no publishing
(live_viz.py publishes them). Everything is in the world frame of the arena (metres, x to the
right, y towards the goal, z up), the frame_id the nodes stamp: "world". Marker namespaces:

  walls, cylinders, goal            the arena (cylinders at their true radius and height)
  robots, paths                     one ARROW (heading) and one LINE_STRIP (recent path) per env
  plan, planner_margins             REAP's predicted horizon per env, its inflated cylinders
  command, geofence                 the deploy node's commanded velocity and its geofence

Each marker's id is its index in its namespace (env i has id i), so a newer array replaces the
older markers in place; a robot without a path or plan gets a DELETE for its id.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Sequence

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from pripg_core.arena import Arena

# The MuJoCo arena's cylinder and wall height and wall thickness (pripg_sim_node.go2_mujoco's
# OBSTACLE_HEIGHT and WALL_THICKNESS; tests/test_viz_graph.py checks that they agree).
OBSTACLE_HEIGHT = 0.5
WALL_THICKNESS = 0.05
ROBOT_HEIGHT = 0.3  # the Go2's trunk height when standing, where its heading arrow is drawn

RGBA = tuple[float, float, float, float]
CYLINDER_COLOR: RGBA = (0.8, 0.3, 0.2, 1.0)  # the MuJoCo model's colours
WALL_COLOR: RGBA = (0.5, 0.5, 0.55, 1.0)
GOAL_COLOR: RGBA = (0.1, 0.8, 0.2, 0.5)
MARGIN_COLOR: RGBA = (1.0, 0.6, 0.0, 0.2)
PLAN_COLOR: RGBA = (1.0, 0.6, 0.0, 1.0)
COMMAND_COLOR: RGBA = (0.9, 0.1, 0.6, 1.0)
GEOFENCE_COLOR: RGBA = (0.9, 0.7, 0.1, 1.0)
# One colour per env (robot and path), repeating: matplotlib's tab10.
ENV_COLORS: tuple[RGBA, ...] = tuple(
    (r / 255, g / 255, b / 255, 1.0) for r, g, b in
    ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
     (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)))


def env_color(i: int) -> RGBA:
    return ENV_COLORS[i % len(ENV_COLORS)]


# --------------------------------------------------------------------------- primitives
def _marker(ns: str, marker_id: int, marker_type: int, color: RGBA = (1.0, 1.0, 1.0, 1.0)) -> Marker:
    m = Marker(ns=ns, id=int(marker_id), type=marker_type, action=Marker.ADD)
    m.pose.orientation.w = 1.0
    m.color = ColorRGBA(r=float(color[0]), g=float(color[1]), b=float(color[2]), a=float(color[3]))
    return m


def _delete(ns: str, marker_id: int) -> Marker:
    return Marker(ns=ns, id=int(marker_id), action=Marker.DELETE)


def _points(xy: np.ndarray, z: float) -> list[Point]:
    return [Point(x=float(x), y=float(y), z=float(z)) for x, y in np.asarray(xy, np.float64).reshape(-1, 2)]


def _disc(ns: str, marker_id: int, center: Sequence[float], radius: float, height: float,
          color: RGBA, z0: float = 0.0) -> Marker:
    """A CYLINDER standing on z = z0: centre (x, y), radius and height in metres."""
    m = _marker(ns, marker_id, Marker.CYLINDER, color)
    m.pose.position.x, m.pose.position.y, m.pose.position.z = float(center[0]), float(center[1]), z0 + height / 2
    m.scale.x = m.scale.y = 2.0 * float(radius)
    m.scale.z = float(height)
    return m


# ------------------------------------------------------------------------------- arena
def wall_markers(arena: Arena, height: float = OBSTACLE_HEIGHT, thickness: float = WALL_THICKNESS) -> list[Marker]:
    """The four walls as CUBEs outside the arena, inner faces on x_min, x_max, y_min, y_max
    (the MuJoCo model's wall boxes: ids 0..3 = x_min, x_max, y_min, y_max)."""
    t = thickness
    cx, cy = (arena.x_min + arena.x_max) / 2, (arena.y_min + arena.y_max) / 2
    length_x = arena.x_max - arena.x_min + 4 * t
    length_y = arena.y_max - arena.y_min + 4 * t
    boxes = [((arena.x_min - t, cy), (2 * t, length_y)), ((arena.x_max + t, cy), (2 * t, length_y)),
             ((cx, arena.y_min - t), (length_x, 2 * t)), ((cx, arena.y_max + t), (length_x, 2 * t))]
    out = []
    for i, ((x, y), (sx, sy)) in enumerate(boxes):
        m = _marker("walls", i, Marker.CUBE, WALL_COLOR)
        m.pose.position.x, m.pose.position.y, m.pose.position.z = float(x), float(y), height / 2
        m.scale.x, m.scale.y, m.scale.z = float(sx), float(sy), float(height)
        out.append(m)
    return out


def cylinder_markers(arena: Arena, height: float = OBSTACLE_HEIGHT, ns: str = "cylinders") -> list[Marker]:
    """Every cylinder of the arena at its centre, radius and height."""
    return [_disc(ns, k, c, r, height, CYLINDER_COLOR)
            for k, (c, r) in enumerate(zip(arena.obstacle_centers(), arena.obstacle_radii()))]


def goal_marker(goal: Sequence[float], radius: float) -> Marker:
    """The goal region: a flat disc of the success radius."""
    return _disc("goal", 0, goal, radius, 0.01, GOAL_COLOR)


def arena_markers(arenas: Sequence[Arena], height: float = OBSTACLE_HEIGHT) -> list[Marker]:
    """Walls and goal of the first arena and the cylinders of each: one shared arena draws its
    cylinders in namespace "cylinders", per-env arenas (randomized obstacles) in
    "cylinders/env<i>"."""
    if not arenas:
        raise ValueError("arena_markers needs at least one arena")
    first = arenas[0]
    out = wall_markers(first, height) + [goal_marker(first.goal, first.goal_radius)]
    if len(arenas) == 1:
        return out + cylinder_markers(first, height)
    for i, arena in enumerate(arenas):
        out += cylinder_markers(arena, height, ns=f"cylinders/env{i}")
    return out


# ------------------------------------------------------------------------------ robots
def robot_markers(position: np.ndarray, yaw: np.ndarray) -> list[Marker]:
    """One ARROW per robot at (x, y) pointing along its heading (yaw about +z)."""
    position = np.asarray(position, np.float64).reshape(-1, 2)
    yaw = np.asarray(yaw, np.float64).reshape(-1)
    out = []
    for i, ((x, y), psi) in enumerate(zip(position, yaw)):
        m = _marker("robots", i, Marker.ARROW, env_color(i))
        m.pose.position.x, m.pose.position.y, m.pose.position.z = float(x), float(y), ROBOT_HEIGHT
        m.pose.orientation.z, m.pose.orientation.w = math.sin(psi / 2), math.cos(psi / 2)
        m.scale.x, m.scale.y, m.scale.z = 0.4, 0.08, 0.08  # length, width, height (m)
        out.append(m)
    return out


def path_markers(paths: Sequence[np.ndarray], ns: str = "paths", width: float = 0.02) -> list[Marker]:
    """One LINE_STRIP per path ((L, 2) positions, oldest first); DELETE where L < 2."""
    out = []
    for i, path in enumerate(paths):
        path = np.asarray(path, np.float64).reshape(-1, 2)
        if len(path) < 2:
            out.append(_delete(ns, i))
            continue
        m = _marker(ns, i, Marker.LINE_STRIP, env_color(i))
        m.scale.x = float(width)
        m.points = _points(path, 0.02)
        out.append(m)
    return out


class RecentPaths:
    """The last `length` positions of every env, one kept every `stride` steps and only once it
    is `min_step` m or more from the last one kept (a robot standing still adds nothing); an
    env's path starts over at its episode start (its spawn is the first point)."""

    def __init__(self, num_envs: int, length: int = 100, stride: int = 5, min_step: float = 0.0) -> None:
        if num_envs < 1 or length < 2 or stride < 1 or not min_step >= 0:
            raise ValueError(f"RecentPaths: need num_envs >= 1, length >= 2, stride >= 1, min_step >= 0, got "
                             f"{num_envs}, {length}, {stride}, {min_step}")
        self.stride, self.min_step = stride, min_step
        self._paths = [deque(maxlen=length) for _ in range(num_envs)]
        self._steps = 0

    def append(self, position: np.ndarray, episode_start: Iterable[bool]) -> None:
        """Positions (B, 2) of one step; episode_start (B,) marks envs that just reset."""
        keep = self._steps % self.stride == 0
        self._steps += 1
        if not keep and not np.any(episode_start):
            return
        position = np.asarray(position, np.float64).reshape(-1, 2)
        for path, (x, y), start in zip(self._paths, position, episode_start):
            if start:
                path.clear()
            if start or (keep and (not path or math.hypot(x - path[-1][0], y - path[-1][1]) >= self.min_step)):
                path.append((float(x), float(y)))

    def paths(self) -> list[np.ndarray]:
        """(L_i, 2) arrays, oldest first."""
        return [np.asarray(p, np.float64).reshape(-1, 2) for p in self._paths]


# ----------------------------------------------------------------------------- planner
def predicted_positions(z0: np.ndarray, u_sequence: np.ndarray, dt: float) -> np.ndarray:
    """The predicted horizon of eq. (modelConstratins), zhat_{k+1} = A zhat_k + B u_k with the
    single integrator A = I, B = dt I (eq. LinearModel) and zhat_0 = z_t.

    z0: (B, 2) positions; u_sequence: (B, 2N) world-frame inputs u_0..u_{N-1}.
    Returns (B, N + 1, 2): zhat_0..zhat_N.
    """
    z0 = np.asarray(z0, np.float64).reshape(-1, 2)
    u = np.asarray(u_sequence, np.float64).reshape(len(z0), -1, 2)
    steps = np.cumsum(dt * u, axis=1)
    return np.concatenate([z0[:, None, :], z0[:, None, :] + steps], axis=1)


def horizon_markers(horizons: np.ndarray, valid: Sequence[bool]) -> list[Marker]:
    """One LINE_STRIP per env through its predicted positions (B, N + 1, 2); DELETE where the
    planner had no valid plan (h_t = 0)."""
    out = []
    for i, (points, ok) in enumerate(zip(np.asarray(horizons, np.float64), valid)):
        if not ok:
            out.append(_delete("plan", i))
            continue
        m = _marker("plan", i, Marker.LINE_STRIP, PLAN_COLOR)
        m.scale.x = 0.03
        m.points = _points(points, 0.05)
        out.append(m)
    return out


def margin_markers(centers: np.ndarray, inflation: np.ndarray) -> list[Marker]:
    """The planner's inflated cylinders (eq. TightenedSets) as translucent flat discs."""
    return [_disc("planner_margins", k, c, r, 0.02, MARGIN_COLOR)
            for k, (c, r) in enumerate(zip(np.asarray(centers).reshape(-1, 2), np.asarray(inflation).reshape(-1)))]


# ------------------------------------------------------------------------------ deploy
def velocity_marker(position: Sequence[float], v_world: Sequence[float] | None, seconds: float = 1.0) -> Marker:
    """The commanded velocity as an ARROW from the robot to where it gets in `seconds` (world
    frame); DELETE when there is no command or it is zero."""
    if v_world is None or not np.any(np.asarray(v_world, np.float64)):
        return _delete("command", 0)
    x, y = float(position[0]), float(position[1])
    m = _marker("command", 0, Marker.ARROW, COMMAND_COLOR)
    m.points = [Point(x=x, y=y, z=ROBOT_HEIGHT),
                Point(x=x + seconds * float(v_world[0]), y=y + seconds * float(v_world[1]), z=ROBOT_HEIGHT)]
    m.scale.x, m.scale.y, m.scale.z = 0.04, 0.08, 0.1  # shaft diameter, head diameter, head length
    return m


def geofence_marker(bounds: Sequence[float]) -> Marker:
    """The rectangle X_MIN X_MAX Y_MIN Y_MAX as a closed LINE_STRIP on the floor."""
    x0, x1, y0, y1 = (float(v) for v in bounds)
    m = _marker("geofence", 0, Marker.LINE_STRIP, GEOFENCE_COLOR)
    m.scale.x = 0.03
    m.points = _points(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]]), 0.01)
    return m


# ------------------------------------------------------------------------------- array
def marker_array(markers: Iterable[Marker], stamp: Time | None = None, frame_id: str = "world") -> MarkerArray:
    """A MarkerArray whose markers all carry one header; lifetime 0 (they stay until replaced)."""
    out = MarkerArray()
    for m in markers:
        m.header.frame_id = frame_id
        if stamp is not None:
            m.header.stamp = stamp
        m.lifetime = Duration()
        out.markers.append(m)
    return out

