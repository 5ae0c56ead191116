"""Top-down pictures of navigation episodes (arena, cylinders, goal, trajectories), and an
offscreen MuJoCo image of the Go2 in the arena where OpenGL rendering works (MUJOCO_GL=egl).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Sequence

import numpy as np

from pripg_core.arena import Arena

logger = logging.getLogger(__name__)

OUTCOME_COLORS = {0: "tab:blue", 1: "tab:green", 2: "tab:red", 3: "tab:purple", 4: "tab:orange"}
OUTCOME_NAMES = {0: "running", 1: "success", 2: "collision", 3: "fall", 4: "timeout"}


def plot_episodes(
    arena: Arena,
    trajectories: Sequence[np.ndarray],
    path: str | os.PathLike,
    outcomes: Sequence[int] | None = None,
    title: str | None = None,
    arenas: Sequence[Arena] | None = None,
) -> Path:
    """Write a top-down PNG: walls, cylinders (physical radius), goal disc, spawn markers and
    one polyline per trajectory ((T, 2) world x, y), coloured by outcome code if given.

    arenas (one per trajectory) draws randomized cylinders faintly for each episode.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Rectangle

    if outcomes is not None and len(outcomes) != len(trajectories):
        raise ValueError("outcomes must have one entry per trajectory")
    fig, ax = plt.subplots(figsize=(5, 6.2), dpi=120)
    ax.add_patch(Rectangle((arena.x_min, arena.y_min), arena.x_max - arena.x_min,
                           arena.y_max - arena.y_min, fill=False, lw=2, ec="k"))
    ax.axhline(arena.spawn_y_max, color="0.7", ls=":", lw=1)
    if arenas is not None:
        for a in arenas:
            for c in a.obstacle_centers():
                ax.add_patch(Circle(c, a.obstacle_radius, color="0.6", alpha=0.15, lw=0))
    for c in arena.obstacle_centers():
        ax.add_patch(Circle(c, arena.obstacle_radius, color="0.35"))
        ax.add_patch(Circle(c, arena.obstacle_radius + arena.robot_radius, fill=False,
                            ls="--", ec="0.5", lw=0.8))
    ax.add_patch(Circle(arena.goal, arena.goal_radius, color="gold", alpha=0.6))
    ax.plot(*arena.goal, marker="*", color="k", ms=10)
    seen = set()
    for i, tr in enumerate(trajectories):
        tr = np.asarray(tr, dtype=np.float64).reshape(-1, 2)
        if len(tr) == 0:
            continue
        code = int(outcomes[i]) if outcomes is not None else 0
        label = OUTCOME_NAMES.get(code) if code not in seen and outcomes is not None else None
        seen.add(code)
        color = OUTCOME_COLORS.get(code, "tab:gray")
        ax.plot(tr[:, 0], tr[:, 1], color=color, lw=1.2, label=label)
        ax.plot(tr[0, 0], tr[0, 1], "o", color=color, ms=4)
    ax.set_xlim(arena.x_min - 0.2, arena.x_max + 0.2)
    ax.set_ylim(arena.y_min - 0.2, arena.y_max + 0.2)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if title:
        ax.set_title(title)
    if outcomes is not None:
        ax.legend(loc="upper right", fontsize=7)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def render_go2_image(
    sim, path: str | os.PathLike, width: int = 640, height: int = 480,
    distance: float = 7.0, elevation: float = -60.0,
) -> Path | None:
    """Offscreen MuJoCo image of a go2_mujoco.Go2Sim (free camera over the arena) as PNG.

    Returns None (and logs why) where no OpenGL context can be made; set MUJOCO_GL=egl before
    mujoco is first imported for headless rendering.
    """
    import mujoco

    try:
        renderer = mujoco.Renderer(sim.model, height, width)
    except Exception as exc:  # no GL platform here: not an error of the caller
        logger.warning("offscreen rendering unavailable (%s); set MUJOCO_GL=egl", exc)
        return None
    try:
        cam = mujoco.MjvCamera()
        cam.lookat[:] = [-0.1, 0.75, 0.0]
        cam.distance, cam.elevation, cam.azimuth = distance, elevation, 90.0
        renderer.update_scene(sim.data, camera=cam)
        pixels = renderer.render()
    finally:
        renderer.close()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    plt.imsave(path, pixels)
    return path
