"""Frames of the arena for render_mode="rgb_array": a top-down numpy raster, or MuJoCo's camera.

Top-down (every backend, numpy only): world point (x, y) maps to pixel
    column = (x - x_min + margin) * scale,  row = (y_max + margin - y) * scale,
scale = width / (x_max - x_min + 2 margin) pixels per metre, so +y is up and the frame is
(H, W, 3) uint8 RGB: the arena floor (white) inside its walls (dark grey), the cylinders (grey
discs of each cylinder's radius), the goal disc (gold, goal_radius), and the robot as its collision
disc (blue, robot_radius) with a red tick along its body x axis (heading yaw).

MuJoCo (the Go2 backend): a fixed camera looking straight down on the arena's centre, the goal
disc drawn into the scene. It needs an OpenGL context (MUJOCO_GL=egl or osmesa set before mujoco
is first imported, or a DISPLAY for glfw); camera="auto" renders the top-down frame where none is
configured or one cannot be made (one logged line), camera="mujoco" raises RenderUnavailable.
"""

from __future__ import annotations

import logging
import os
from typing import Any

import numpy as np

from pripg_core.arena import Arena

logger = logging.getLogger(__name__)

CAMERAS = ("auto", "topdown", "mujoco")
OUTSIDE, FLOOR, WALL = (200, 200, 200), (255, 255, 255), (60, 60, 60)
OBSTACLE, GOAL, ROBOT, HEADING = (110, 110, 110), (255, 200, 0), (30, 60, 255), (220, 30, 30)


class RenderUnavailable(RuntimeError):
    """MuJoCo's offscreen renderer cannot run here (one-line reason)."""


class TopDown:
    """The top-down raster of one arena layout (walls and cylinders drawn once, then copied)."""

    def __init__(self, arena: Arena, width: int = 480, margin: float = 0.15) -> None:
        if int(width) < 16:
            raise ValueError(f"render width must be >= 16 pixels, got {width}")
        self.arena, self.margin = arena, float(margin)
        self.scale = int(width) / (arena.x_max - arena.x_min + 2 * margin)
        self.width = int(width)
        self.height = int(round((arena.y_max - arena.y_min + 2 * margin) * self.scale))
        self._x = arena.x_min - margin + (np.arange(self.width) + 0.5) / self.scale  # pixel centres
        self._y = arena.y_max + margin - (np.arange(self.height) + 0.5) / self.scale
        self._base: dict[tuple, np.ndarray] = {}

    def pixel(self, x: float, y: float) -> tuple[int, int]:
        """(row, column) of world point (x, y) in this raster's frames."""
        a = self.arena
        row = int((a.y_max + self.margin - y) * self.scale)
        col = int((x - a.x_min + self.margin) * self.scale)
        return min(max(row, 0), self.height - 1), min(max(col, 0), self.width - 1)

    def _disc(self, img: np.ndarray, x: float, y: float, r: float, color) -> None:
        cols = np.flatnonzero(np.abs(self._x - x) <= r)
        rows = np.flatnonzero(np.abs(self._y - y) <= r)
        if len(cols) == 0 or len(rows) == 0:
            return
        c0, c1, r0, r1 = cols[0], cols[-1] + 1, rows[0], rows[-1] + 1
        inside = (self._x[None, c0:c1] - x) ** 2 + (self._y[r0:r1, None] - y) ** 2 <= r * r
        img[r0:r1, c0:c1][inside] = color

    def background(self, arena: Arena) -> np.ndarray:
        """Floor, walls, cylinders and goal of `arena` (this raster's bounds) as a new frame."""
        key = tuple(map(tuple, arena.obstacle_centers().tolist()))
        base = self._base.get(key)
        if base is None:
            a = self.arena
            base = np.empty((self.height, self.width, 3), np.uint8)
            base[:] = OUTSIDE
            inx = (self._x >= a.x_min) & (self._x <= a.x_max)
            iny = (self._y >= a.y_min) & (self._y <= a.y_max)
            base[np.ix_(iny, inx)] = FLOOR
            wall = max(1, int(round(0.03 * self.scale)))  # 3 cm wall lines
            cols, rows = np.flatnonzero(inx), np.flatnonzero(iny)
            base[rows[0]:rows[-1] + 1, cols[0]:cols[0] + wall] = WALL
            base[rows[0]:rows[-1] + 1, cols[-1] + 1 - wall:cols[-1] + 1] = WALL
            base[rows[0]:rows[0] + wall, cols[0]:cols[-1] + 1] = WALL
            base[rows[-1] + 1 - wall:rows[-1] + 1, cols[0]:cols[-1] + 1] = WALL
            self._disc(base, *a.goal, a.goal_radius, GOAL)
            for (cx, cy), radius in zip(key, arena.obstacle_radii()):
                self._disc(base, cx, cy, radius, OBSTACLE)
            if len(self._base) >= 64:  # randomized obstacles: a bounded cache of layouts
                self._base.clear()
            self._base[key] = base
        return base.copy()

    def frame(self, arena: Arena, position: np.ndarray | None, yaw: float = 0.0) -> np.ndarray:
        """The arena with the robot at `position` (None: the arena alone, before a reset)."""
        img = self.background(arena)
        if position is not None:
            x, y = float(position[0]), float(position[1])
            r = self.arena.robot_radius
            self._disc(img, x, y, r, ROBOT)
            tick = max(0.02, 2.0 / self.scale)
            for s in np.linspace(0.0, r, 12):  # the heading tick: small discs along body x
                self._disc(img, x + s * np.cos(yaw), y + s * np.sin(yaw), tick, HEADING)
        return img


class MujocoCamera:
    """MuJoCo's offscreen renderer over the Go2 backend's robots, a camera straight down."""

    def __init__(self, model: Any, arena: Arena, width: int, height: int) -> None:
        import mujoco

        self._mujoco, self.arena = mujoco, arena
        visual = model.vis.global_  # the offscreen buffer must hold the frame (no effect on physics)
        visual.offwidth, visual.offheight = max(visual.offwidth, width), max(visual.offheight, height)
        try:
            self._renderer = mujoco.Renderer(model, height, width)
        except Exception as exc:  # no OpenGL platform or library here
            msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise RenderUnavailable(f"MuJoCo offscreen rendering unavailable "
                                    f"(MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r}): {msg}") from None
        cam = mujoco.MjvCamera()
        cam.lookat[:] = [(arena.x_min + arena.x_max) / 2, (arena.y_min + arena.y_max) / 2, 0.0]
        span = max(arena.x_max - arena.x_min, arena.y_max - arena.y_min)
        cam.distance, cam.elevation, cam.azimuth = 1.3 * span, -90.0, 90.0
        self._camera = cam

    def frame(self, data: Any) -> np.ndarray:
        mujoco, scene = self._mujoco, self._renderer.scene
        self._renderer.update_scene(data, camera=self._camera)
        if scene.ngeom < scene.maxgeom:  # the goal disc, a flat cylinder on the floor
            a = self.arena
            mujoco.mjv_initGeom(scene.geoms[scene.ngeom], mujoco.mjtGeom.mjGEOM_CYLINDER,
                                np.array([a.goal_radius, 0.003, 0.0]), np.array([*a.goal, 0.003]),
                                np.eye(3).reshape(-1), np.array([1.0, 0.8, 0.0, 0.7], np.float32))
            scene.ngeom += 1
        return self._renderer.render().copy()

    def close(self) -> None:
        self._renderer.close()


def _gl_configured() -> bool:
    """MUJOCO_GL names a headless platform (egl, osmesa), or glfw has a display to open."""
    gl = os.environ.get("MUJOCO_GL", "").lower()
    return gl in ("egl", "osmesa") or (gl in ("", "glfw") and bool(os.environ.get("DISPLAY")))


class ArenaRenderer:
    """The frames of a vector env's robots: MuJoCo's camera on the Go2 backend (camera "auto"
    where it can run, or "mujoco"), the top-down raster otherwise (or with "topdown")."""

    def __init__(self, backend: Any, arena: Arena, camera: str = "auto", width: int = 480) -> None:
        if camera not in CAMERAS:
            raise ValueError(f"render camera must be one of {', '.join(CAMERAS)}, got {camera!r}")
        self.backend = backend
        self.topdown = TopDown(arena, width)
        self.mujoco: MujocoCamera | None = None
        sims = getattr(backend, "sims", None)
        if camera == "mujoco" and sims is None:
            raise ValueError("render camera 'mujoco' needs the MuJoCo backend")
        if camera == "auto" and sims is not None and not _gl_configured():
            logger.info("no OpenGL platform configured (MUJOCO_GL unset and no DISPLAY): "
                        "rendering the top-down frame")
        elif camera != "topdown" and sims is not None:
            try:
                self.mujoco = MujocoCamera(backend.model, arena, self.topdown.width, self.topdown.height)
            except RenderUnavailable as exc:
                if camera == "mujoco":
                    raise
                logger.warning("%s; rendering the top-down frame instead", exc)

    def frame(self, i: int, arena: Arena, position: np.ndarray | None) -> np.ndarray:
        """Env i's frame; position None before the first reset (the arena alone)."""
        if self.mujoco is not None:
            return self.mujoco.frame(self.backend.sims[i].data)
        yaw = 0.0 if position is None else float(self.backend.yaw()[i])
        return self.topdown.frame(arena, position, yaw)

    def close(self) -> None:
        if self.mujoco is not None:
            self.mujoco.close()
            self.mujoco = None
