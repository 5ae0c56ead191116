"""Pictures of navigation episodes and of training runs.

- Trajectory figures: the arena to scale (walls, cylinders at their physical radius, goal disc)
  with the planner's tightened sets (eq. TightenedSets: each cylinder inflated to its inflation
  radius, the walls moved in by the wall margin) shaded, and every episode's path coloured by
  its outcome, spawns and crash points marked. One panel per policy, side by side.
  The panels sit at fixed places in the figure (no tight layout), so `figure_pixels` tells
  where a world point lands in the saved PNG.
- Training curves: episodic reward (train.csv; without it the evaluation's return) and
  deterministic evaluation success (eval.csv) against env steps, mean +- std over the runs of
  each label.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pripg_core.arena import Arena
from pripg_learner_node.evaluation.evaluation import OUTCOME_NAMES

OUTCOME_COLORS = {0: "tab:blue", 1: "tab:green", 2: "tab:red", 3: "tab:purple", 4: "tab:orange"}
OBSTACLE_COLOR = "0.35"
MARGIN_COLOR = "tab:orange"
DPI = 120
PANEL_HEIGHT_IN = 6.0  # axes height of one panel (inches); the width follows the arena's aspect
_PAD = 0.2  # metres shown beyond the walls
_LEFT_IN, _RIGHT_IN, _TOP_IN, _BOTTOM_IN = 0.65, 0.2, 0.45, 1.15  # room for labels and legend


@dataclass
class PanelEpisodes:
    """What one panel draws: a title and episodes with .trajectory ((T, 2) or None), .outcome,
    .spawn, .crash_point and .arena (evaluation.Episode has them)."""

    title: str
    episodes: Sequence[Any]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def figure_size(arena: Arena, num_panels: int) -> tuple[float, float]:
    """(width, height) in inches of a trajectory figure."""
    return _layout(arena, num_panels)[:2]


def _layout(arena: Arena, num_panels: int) -> tuple[float, float, float, float]:
    """(figure width, figure height, panel width, axes width) in inches."""
    xspan = arena.x_max - arena.x_min + 2 * _PAD
    yspan = arena.y_max - arena.y_min + 2 * _PAD
    width = PANEL_HEIGHT_IN * xspan / yspan
    panel_w = _LEFT_IN + width + _RIGHT_IN
    return num_panels * panel_w, _BOTTOM_IN + PANEL_HEIGHT_IN + _TOP_IN, panel_w, width


def trajectory_figure(arena: Arena, num_panels: int, dpi: float = DPI):
    """A figure with `num_panels` empty arena axes side by side, each at a fixed place (inches)
    with equal aspect and the arena's limits (plus a small pad)."""
    plt = _pyplot()
    fig_w, fig_h, panel_w, width = _layout(arena, num_panels)
    fig = plt.figure(figsize=(fig_w, fig_h), dpi=dpi)
    axes = []
    for k in range(num_panels):
        ax = fig.add_axes(((k * panel_w + _LEFT_IN) / fig_w, _BOTTOM_IN / fig_h,
                           width / fig_w, PANEL_HEIGHT_IN / fig_h))
        ax.set_xlim(arena.x_min - _PAD, arena.x_max + _PAD)
        ax.set_ylim(arena.y_min - _PAD, arena.y_max + _PAD)
        ax.set_aspect("equal", adjustable="box")
        ax.set_autoscale_on(False)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        axes.append(ax)
    return fig, axes


def figure_pixels(arena: Arena, num_panels: int, panel: int, xy, dpi: float = DPI) -> np.ndarray:
    """(column, row) pixel coordinates, in the saved PNG (or a rendered frame), of world points
    xy (..., 2) drawn in panel `panel` of a trajectory figure with `num_panels` panels."""
    fig, axes = trajectory_figure(arena, num_panels, dpi)
    try:
        ax = axes[panel]
        ax.apply_aspect()
        disp = ax.transData.transform(np.asarray(xy, np.float64).reshape(-1, 2))
        height = fig.canvas.get_width_height()[1]
        out = np.stack([disp[:, 0], height - disp[:, 1]], axis=1)
        return out.reshape(np.shape(xy))
    finally:
        _pyplot().close(fig)


def draw_arena(ax, arena: Arena, inflation: np.ndarray | float | None = None,
               wall_margin: float | None = None, arenas: Sequence[Arena] | None = None) -> None:
    """Walls, the planner's tightened sets (inflated cylinders, wall band), the cylinders at
    their physical radius, the spawn region's edge and the goal disc.

    arenas: per-episode arenas (randomized cylinders), drawn faintly."""
    from matplotlib.patches import Circle, Rectangle

    x0, x1, y0, y1 = arena.x_min, arena.x_max, arena.y_min, arena.y_max
    if wall_margin is not None and wall_margin > 0:
        m = float(wall_margin)
        for (x, y, w, h) in ((x0, y0, m, y1 - y0), (x1 - m, y0, m, y1 - y0),
                             (x0 + m, y0, x1 - x0 - 2 * m, m), (x0 + m, y1 - m, x1 - x0 - 2 * m, m)):
            ax.add_patch(Rectangle((x, y), w, h, color=MARGIN_COLOR, alpha=0.12, lw=0))
    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, lw=2, ec="k"))
    ax.axhline(arena.spawn_y_max, color="0.7", ls=":", lw=1)
    centers = arena.obstacle_centers()
    if inflation is not None:
        radii = np.broadcast_to(np.asarray(inflation, np.float64), (len(centers),))
        for c, r in zip(centers, radii):
            ax.add_patch(Circle(c, r, color=MARGIN_COLOR, alpha=0.15, lw=0))
            ax.add_patch(Circle(c, r, fill=False, ls="--", ec=MARGIN_COLOR, lw=0.8))
    if arenas is not None:
        for a in arenas:
            if a is not None and a is not arena:
                for c, r in zip(a.obstacle_centers(), a.obstacle_radii()):
                    ax.add_patch(Circle(c, r, color="0.6", alpha=0.15, lw=0))
    for c, r in zip(centers, arena.obstacle_radii()):
        ax.add_patch(Circle(c, r, color=OBSTACLE_COLOR, zorder=3))
    ax.add_patch(Circle(arena.goal, arena.goal_radius, color="gold", alpha=0.6, zorder=2))
    ax.plot(*arena.goal, marker="*", color="k", ms=10, zorder=4)


def draw_episodes(ax, episodes: Sequence[Any]) -> list:
    """Each episode's path coloured by outcome, its spawn (circle) and crash point (cross).
    Returns legend handles."""
    from matplotlib.lines import Line2D

    counts: dict[int, int] = {}
    for ep in episodes:
        code = -1 if ep.outcome is None else int(ep.outcome)
        counts[code] = counts.get(code, 0) + 1
        color = OUTCOME_COLORS.get(code, "tab:gray")
        tr = None if ep.trajectory is None else np.asarray(ep.trajectory, np.float64).reshape(-1, 2)
        if tr is not None and len(tr):
            ax.plot(tr[:, 0], tr[:, 1], color=color, lw=1.2, alpha=0.85, zorder=5)
        spawn = ep.spawn if ep.spawn is not None else (tr[0] if tr is not None and len(tr) else None)
        if spawn is not None:
            ax.plot(spawn[0], spawn[1], "o", mfc="white", mec=color, mew=1.3, ms=5, zorder=6)
        crash = getattr(ep, "crash_point", None)
        if crash is not None:
            ax.plot(crash[0], crash[1], "X", color="k", mfc=color, ms=8, mew=0.6, zorder=7)
    handles = [Line2D([], [], color=OUTCOME_COLORS.get(c, "tab:gray"), lw=1.5,
                      label=f"{OUTCOME_NAMES.get(c, 'unknown')} ({n})")
               for c, n in sorted(counts.items())]
    handles.append(Line2D([], [], ls="", marker="o", mfc="white", mec="k", label="spawn"))
    if any(getattr(ep, "crash_point", None) is not None for ep in episodes):
        handles.append(Line2D([], [], ls="", marker="X", color="k", mfc="tab:red", label="crash point"))
    return handles


def _legend(ax, handles: list, margins: bool) -> None:
    from matplotlib.patches import Patch

    if margins:
        handles = handles + [Patch(color=MARGIN_COLOR, alpha=0.3, label="planner margin")]
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=3,
              fontsize=7, frameon=False)


def plot_evaluations(arena: Arena, panels: Sequence[PanelEpisodes], path: str | os.PathLike,
                     inflation: np.ndarray | float | None = None,
                     wall_margin: float | None = None) -> Path:
    """Write a PNG with one top-down panel per entry of `panels` (same arena and scale)."""
    if not panels:
        raise ValueError("plot_evaluations needs at least one panel")
    plt = _pyplot()
    fig, axes = trajectory_figure(arena, len(panels))
    try:
        for ax, panel in zip(axes, panels):
            draw_arena(ax, arena, inflation, wall_margin,
                       arenas=[getattr(ep, "arena", None) for ep in panel.episodes])
            handles = draw_episodes(ax, panel.episodes)
            ax.set_title(panel.title, fontsize=9)
            _legend(ax, handles, inflation is not None or wall_margin is not None)
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=DPI)
    finally:
        plt.close(fig)
    return path


@dataclass
class _Trajectory:
    trajectory: np.ndarray
    outcome: int | None
    spawn: np.ndarray | None = None
    crash_point: np.ndarray | None = None
    arena: Arena | None = None


def plot_episodes(
    arena: Arena,
    trajectories: Sequence[np.ndarray],
    path: str | os.PathLike,
    outcomes: Sequence[int] | None = None,
    title: str | None = None,
    arenas: Sequence[Arena] | None = None,
    inflation: np.ndarray | float | None = None,
    wall_margin: float | None = None,
) -> Path:
    """One panel of plain trajectories ((T, 2) world x, y each), coloured by outcome code if
    given; arenas (one per trajectory) draws randomized cylinders faintly."""
    if outcomes is not None and len(outcomes) != len(trajectories):
        raise ValueError("outcomes must have one entry per trajectory")
    if arenas is not None and len(arenas) != len(trajectories):
        raise ValueError("arenas must have one entry per trajectory")
    eps = [_Trajectory(np.asarray(tr, np.float64).reshape(-1, 2),
                       None if outcomes is None else int(outcomes[i]),
                       arena=None if arenas is None else arenas[i])
           for i, tr in enumerate(trajectories)]
    return plot_evaluations(arena, [PanelEpisodes(title or "", eps)], path, inflation, wall_margin)


def trajectory_plotter(arena: Arena, run_dir: str | os.PathLike,
                       inflation: np.ndarray | float | None = None,
                       wall_margin: float | None = None, title: str = ""):
    """on_evaluation(env_steps, result) for the Runner: writes run_dir/trajectories_<step>.png
    from an evaluation.EvalResult recorded with trajectories (kept per step)."""
    run_dir = Path(run_dir)

    def on_evaluation(env_steps: int, result) -> None:
        s = result.summary()
        head = f"{title} " if title else ""
        panel = PanelEpisodes(f"{head}{env_steps} steps: success {s['success_rate']:.0f}%, "
                              f"crash {s['crash_rate']:.0f}%", result.episode_records)
        plot_evaluations(arena, [panel], run_dir / f"trajectories_{env_steps}.png", inflation,
                         wall_margin)
    return on_evaluation


# ------------------------------------------------------------------------------ training curves
def _curve(path: Path, column: str) -> np.ndarray | None:
    if not path.exists():
        return None
    with open(path, newline="") as f:
        data = [(float(r["env_steps"]), float(r[column])) for r in csv.DictReader(f)
                if r.get(column) not in (None, "", "nan")]
    return np.array(data) if data else None


@dataclass
class RunCurves:
    """One run's curve files: its train.csv (or a copy with env_steps and episode/return;
    None when not kept) and its eval.csv (or a copy)."""

    train: Path | None
    eval: Path


def plot_training_curves(runs: Mapping[str, Sequence[str | os.PathLike | RunCurves]],
                         path: str | os.PathLike) -> Path | None:
    """Episodic reward (train.csv "episode/return", the last 100 episodes) and deterministic
    evaluation success (eval.csv "success_rate") against env steps: per label, the mean +- std
    over its runs (run folders, or RunCurves), interpolated onto the union of their steps.
    Where no run has a train curve, the left panel draws the deterministic evaluation's mean
    return (eval.csv "mean_return") instead, and says so. None if no run has either curve."""
    plt = _pyplot()
    runs = {label: [r if isinstance(r, RunCurves) else RunCurves(Path(r) / "train.csv", Path(r) / "eval.csv")
                    for r in items] for label, items in runs.items()}
    have_train = any(r.train is not None and r.train.exists() for items in runs.values() for r in items)
    left = (lambda r: r.train, "episode/return") if have_train else (lambda r: r.eval, "mean_return")
    fig, (ax_r, ax_s) = plt.subplots(1, 2, figsize=(11, 4))
    drawn = False
    try:
        for label, items in runs.items():
            for ax, (pick, column) in ((ax_r, left), (ax_s, (lambda r: r.eval, "success_rate"))):
                curves = [c for c in (_curve(pick(r), column) for r in items if pick(r) is not None)
                          if c is not None]
                if not curves:
                    continue
                grid = np.unique(np.concatenate([c[:, 0] for c in curves]))
                ys = np.array([np.interp(grid, c[:, 0], c[:, 1]) for c in curves])
                m, s = ys.mean(0), ys.std(0)
                ax.plot(grid, m, label=label, marker="." if len(grid) < 20 else None)
                ax.fill_between(grid, m - s, m + s, alpha=0.2)
                drawn = True
        if not drawn:
            return None
        ax_r.set(xlabel="env steps", ylabel="episodic reward (last 100 episodes)" if have_train
                 else "deterministic eval return (mean)")
        ax_s.set(xlabel="env steps", ylabel="deterministic eval success (%)", ylim=(-5, 105))
        ax_s.legend()
        fig.tight_layout()
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=DPI)
        return path
    finally:
        plt.close(fig)
