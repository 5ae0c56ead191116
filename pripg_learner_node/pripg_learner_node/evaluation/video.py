"""Rollout videos of evaluation episodes, as MP4 (the ffmpeg of imageio-ffmpeg) or GIF (Pillow).

Two sources of frames:
- MuJoCo's offscreen renderer, on the MuJoCo backend where an OpenGL context can be made
  (MUJOCO_GL=egl: Debian's libegl1 + libegl-mesa0, or MUJOCO_GL=osmesa: libosmesa6).
  `MujocoStateRecorder` is evaluation.evaluate's on_step hook: it keeps every counted
  episode's MuJoCo state (qpos, every `stride` steps; a few kB per second of episode), so any
  episode can be rendered afterwards (`mujoco_frames`): a fixed camera over the arena, the goal
  disc and the path so far drawn into the scene.
- A top-down matplotlib animation of a recorded Episode's trajectory (`topdown_frames`), for
  the kinematic backend or where no OpenGL backend exists: the arena as in plotting, the
  robot's collision disc, its path so far and the time.
Frames are (H, W, 3) uint8 RGB; one video frame every `stride` control steps.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pripg_core.arena import Arena
from pripg_learner_node.evaluation import plotting
from pripg_learner_node.evaluation.evaluation import COLLISION, FALL, OUTCOME_NAMES

ROBOT_COLOR = "#1a3cff"  # the top-down robot disc (a colour nothing else in the figure uses)
VIDEO_FORMATS = ("mp4", "gif")


class RendererUnavailable(RuntimeError):
    """No OpenGL context for MuJoCo's offscreen renderer here (one-line reason)."""


def frame_stride(control_dt: float, fps: float) -> int:
    """Control steps per video frame for real-time playback at `fps`."""
    if fps <= 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    return max(1, int(round(1.0 / (fps * control_dt))))


def mp4_available() -> bool:
    try:
        import imageio_ffmpeg

        return os.path.exists(imageio_ffmpeg.get_ffmpeg_exe())
    except Exception:  # not installed, or no binary for this platform
        return False


# ---------------------------------------------------------------------------------- MuJoCo
class MujocoStateRecorder:
    """on_step(env, episode_ids) hook: qpos of each env's counted episode every `stride` steps.

    env is the MuJoCo-backend vector env (env.backend.sims[i].data holds robot i)."""

    def __init__(self, stride: int = 2) -> None:
        self.stride = int(stride)
        self.states: dict[int, list[np.ndarray]] = {}
        self._steps: dict[int, int] = {}

    def __call__(self, env, episode_ids: np.ndarray) -> None:
        sims = env.backend.sims
        for i, ep in enumerate(np.asarray(episode_ids).tolist()):
            if ep < 0:
                continue
            n = self._steps.get(ep, 0)
            if n % self.stride == 0:
                self.states.setdefault(ep, []).append(sims[i].data.qpos.copy())
            self._steps[ep] = n + 1


def _arena_camera(mujoco, arena: Arena):
    cam = mujoco.MjvCamera()
    cam.lookat[:] = [(arena.x_min + arena.x_max) / 2, (arena.y_min + arena.y_max) / 2, 0.0]
    span = max(arena.x_max - arena.x_min, arena.y_max - arena.y_min)
    cam.distance, cam.elevation, cam.azimuth = 1.35 * span, -65.0, 90.0
    return cam


def _add_geom(mujoco, scene, geom_type, size, pos, rgba) -> None:
    if scene.ngeom >= scene.maxgeom:
        return
    mujoco.mjv_initGeom(scene.geoms[scene.ngeom], geom_type, np.asarray(size, np.float64),
                        np.asarray(pos, np.float64), np.eye(3).reshape(-1), np.asarray(rgba, np.float32))
    scene.ngeom += 1


def mujoco_frames(model, states: Sequence[np.ndarray], arena: Arena, width: int = 640,
                  height: int = 480, trail_points: int = 150) -> list[np.ndarray]:
    """Render an episode from its recorded qpos states: fixed camera over the arena, the goal
    disc, and the trunk's path so far (at most trail_points markers).
    RendererUnavailable where no OpenGL context can be made (set MUJOCO_GL before mujoco is
    first imported)."""
    import mujoco

    try:
        renderer = mujoco.Renderer(model, height, width)
    except Exception as exc:  # no GL platform or library: the caller falls back
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RendererUnavailable(f"MuJoCo offscreen rendering unavailable "
                                  f"(MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r}): {msg}") from None
    try:
        data = mujoco.MjData(model)
        cam = _arena_camera(mujoco, arena)
        free = int(np.flatnonzero(model.jnt_type == mujoco.mjtJoint.mjJNT_FREE)[0])
        adr = int(model.jnt_qposadr[free])
        trunk = np.array([q[adr:adr + 2] for q in states])
        frames = []
        for k, qpos in enumerate(states):
            data.qpos[:] = qpos
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=cam)
            scene = renderer.scene
            _add_geom(mujoco, scene, mujoco.mjtGeom.mjGEOM_CYLINDER, [arena.goal_radius, 0.003, 0],
                      [*arena.goal, 0.003], [1.0, 0.84, 0.0, 0.7])
            step = max(1, int(math.ceil((k + 1) / trail_points)))
            for x, y in trunk[:k + 1:step]:
                _add_geom(mujoco, scene, mujoco.mjtGeom.mjGEOM_SPHERE, [0.025, 0, 0], [x, y, 0.03],
                          [0.1, 0.4, 1.0, 0.9])
            frames.append(renderer.render().copy())
        return frames
    finally:
        renderer.close()


# ---------------------------------------------------------------------------------- top-down
def topdown_frames(arena: Arena, episode: Any, stride: int, control_dt: float = 0.02,
                   title: str = "", width: int = 640,
                   inflation: np.ndarray | float | None = None,
                   wall_margin: float | None = None) -> list[np.ndarray]:
    """Top-down animation of an evaluation.Episode with a trajectory (T + 1, 2): one frame
    every `stride` steps plus the final position; about `width` pixels wide."""
    from matplotlib.patches import Circle

    if episode.trajectory is None or len(episode.trajectory) == 0:
        raise ValueError("topdown_frames needs an episode recorded with trajectories=True")
    tr = np.asarray(episode.trajectory, np.float64).reshape(-1, 2)
    plt = plotting._pyplot()
    dpi = width / plotting.figure_size(arena, 1)[0]
    fig, (ax,) = plotting.trajectory_figure(arena, 1, dpi=dpi)
    try:
        plotting.draw_arena(ax, arena, inflation, wall_margin,
                            arenas=[getattr(episode, "arena", None)])
        color = plotting.OUTCOME_COLORS.get(episode.outcome, "tab:gray")
        ax.plot(tr[:, 0], tr[:, 1], color=color, lw=0.8, alpha=0.25, zorder=5)
        (trail,) = ax.plot([], [], color=color, lw=1.6, zorder=6)
        robot = Circle(tuple(tr[0]), arena.robot_radius, color=ROBOT_COLOR, zorder=8)
        ax.add_patch(robot)
        label = OUTCOME_NAMES.get(episode.outcome, "")
        index = list(range(0, len(tr), stride))
        if index[-1] != len(tr) - 1:
            index.append(len(tr) - 1)
        frames = []
        for k in index:
            trail.set_data(tr[:k + 1, 0], tr[:k + 1, 1])
            robot.center = (float(tr[k, 0]), float(tr[k, 1]))
            end = f" ({label})" if k == len(tr) - 1 and label else ""
            ax.set_title(f"{title}  t = {k * control_dt:5.2f} s{end}".strip(), fontsize=9)
            fig.canvas.draw()
            frames.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
        return frames
    finally:
        plt.close(fig)


# ---------------------------------------------------------------------------------- files
def write_video(frames: Sequence[np.ndarray], path: str | os.PathLike, fps: float) -> Path:
    """Write frames as MP4 (H.264, sides padded to multiples of 16) or GIF, by the suffix."""
    path = Path(path)
    if not frames:
        raise ValueError("no frames to write")
    path.parent.mkdir(parents=True, exist_ok=True)
    suffix = path.suffix.lower().lstrip(".")
    if suffix == "mp4":
        import imageio_ffmpeg

        h, w = frames[0].shape[:2]
        ph, pw = -h % 16, -w % 16
        writer = imageio_ffmpeg.write_frames(str(path), (w + pw, h + ph), fps=fps, macro_block_size=16,
                                             ffmpeg_log_level="error")
        writer.send(None)
        try:
            for f in frames:
                f = np.pad(f, ((0, ph), (0, pw), (0, 0)), mode="edge") if ph or pw else f
                writer.send(np.ascontiguousarray(f, np.uint8))
        finally:
            writer.close()
    elif suffix == "gif":
        from PIL import Image

        images = [Image.fromarray(np.asarray(f, np.uint8)) for f in frames]
        images[0].save(path, save_all=True, append_images=images[1:],
                       duration=max(20, int(round(1000.0 / fps))), loop=0)
    else:
        raise ValueError(f"{path}: video format must be one of {', '.join(VIDEO_FORMATS)}")
    return path


def read_video(path: str | os.PathLike) -> np.ndarray:
    """All frames of an MP4 or GIF as (N, H, W, 3) uint8."""
    path = Path(path)
    if path.suffix.lower() == ".mp4":
        import imageio_ffmpeg

        gen = imageio_ffmpeg.read_frames(str(path))
        meta = next(gen)
        w, h = meta["size"]
        return np.stack([np.frombuffer(b, np.uint8).reshape(h, w, 3) for b in gen])
    from PIL import Image, ImageSequence

    with Image.open(path) as im:
        return np.stack([np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(im)])


def select_episodes(spec: str, outcomes: Sequence[int | None]) -> list[int]:
    """Episode indices from --video's argument: "auto" (the first episode and the first crash,
    a collision or fall) or a comma-separated list of indices. ValueError on a bad index."""
    n = len(outcomes)
    if spec == "auto":
        chosen = [0]
        crash = next((k for k, o in enumerate(outcomes) if o in (COLLISION, FALL)), None)
        if crash is not None and crash != 0:
            chosen.append(crash)
        return chosen
    try:
        chosen = [int(s) for s in spec.split(",") if s.strip()]
    except ValueError:
        raise ValueError(f"--video {spec!r}: give 'auto' or episode numbers like 0,3,7") from None
    bad = [k for k in chosen if not 0 <= k < n]
    if bad or not chosen:
        raise ValueError(f"--video {spec!r}: episodes are numbered 0..{n - 1}")
    return list(dict.fromkeys(chosen))

