"""MODEL_CARD.md: what a run's policy file is, what it was trained on, and how well it does.

Written by `train` at the end of a run next to its policy files (<run>/checkpoints/): the
algorithm, the arena (backend, task), the protocol and its key settings, the env steps, the
seed, the code's commit, the policy's evaluation (the paper's metrics, Section VI-D) with the
`evaluate` command that reproduces those numbers, and the best in-training evaluation.
"""

from __future__ import annotations

import math
import subprocess
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pripg_core.atomic_file import write_text_atomically

FILE_NAME = "MODEL_CARD.md"
# (key of an evaluation summary, column title, digits)
METRICS = (("success_rate", "success %", 1), ("crash_rate", "crash %", 1), ("timeout_rate", "timeout %", 1),
           ("path_optimality", "path optimality", 3), ("runtime_s", "runtime s", 2),
           ("average_velocity", "velocity m/s", 3), ("mean_return", "return", 1))


@dataclass
class ModelCard:
    """The facts a card states (every number from the run itself)."""

    policy: str  # file name, in the card's folder
    algo: str
    backend: str
    protocol: str
    total_steps: int
    env_steps: int  # of the policy file
    seed: int
    num_envs: int
    commit: str
    evaluation: dict[str, float]
    evaluation_episodes: int
    evaluate_command: str
    train_command: str
    settings: dict[str, Any] = field(default_factory=dict)  # key settings of the run, shown as they are
    training_eval: dict[str, float] | None = None  # the best in-training evaluation
    training_eval_episodes: int = 0
    wall_time_s: float = float("nan")
    arena: str = ""  # the arena the policy was trained in (arena_text), which its file records


def arena_text(arena: Any) -> str:
    """One line of an arena (pripg_core.arena.Arena): its walls, cylinders and goal."""
    radii = arena.obstacle_radii()
    sizes = f"r {radii[0]:g} m" if len(set(radii.tolist())) <= 1 and len(radii) else \
        "r " + ", ".join(f"{r:g}" for r in radii) + " m"
    return (f"walls x [{arena.x_min:g}, {arena.x_max:g}], y [{arena.y_min:g}, {arena.y_max:g}] m; "
            f"{len(arena.obstacles)} cylinders ({sizes}); goal ({arena.goal[0]:g}, {arena.goal[1]:g}) "
            f"within {arena.goal_radius:g} m")


def git_commit(path: str | Path) -> str:
    """The commit of the git checkout holding `path` ("+ uncommitted changes" when it has any),
    or "unknown (not a git checkout)"."""
    folder = Path(path).resolve()
    folder = folder if folder.is_dir() else folder.parent
    try:
        head = subprocess.run(["git", "-C", str(folder), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=10)
        if head.returncode != 0:
            return "unknown (not a git checkout)"
        dirty = subprocess.run(["git", "-C", str(folder), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return "unknown (git not available)"
    return head.stdout.strip() + (" (+ uncommitted changes)" if dirty.stdout.strip() else "")


def _cell(summary: dict[str, float], key: str, digits: int) -> str:
    value = summary.get(key, float("nan"))
    return "-" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.{digits}f}"


def _table(rows: list[tuple[str, dict[str, float]]]) -> list[str]:
    keys = [m for m in METRICS if any(m[0] in summary for _, summary in rows)]
    lines = ["| evaluation | " + " | ".join(title for _, title, _ in keys) + " |",
             "|---|" + "---|" * len(keys)]
    for label, summary in rows:
        lines.append(f"| {label} | " + " | ".join(_cell(summary, key, digits) for key, _, digits in keys) + " |")
    return lines


def render(card: ModelCard) -> str:
    """The card as Markdown."""
    rows = [(f"`evaluate`, {card.evaluation_episodes} episodes", card.evaluation)]
    if card.training_eval:
        at = card.training_eval.get("env_steps")
        rows.append((f"in training, {card.training_eval_episodes} episodes"
                     + (f" at {int(at)} env steps" if at is not None else ""), card.training_eval))
    lines = [
        f"# Model card: {card.algo} on the {card.backend} Go2 arena ({card.policy})",
        "",
        f"A reactive navigation policy for the PriPG-RL arena (paper Section VI): observation "
        f"s_t = [x, y, x_goal, y_goal], action u_t = body-frame [v_x, v_y] in m/s; deploy it with "
        f"`ros2 run pripg_deploy_node go2 --policy {card.policy}`.",
        "",
        "| | |",
        "|---|---|",
        f"| algorithm | {card.algo} |",
        f"| arena | {card.arena or '-'} (recorded in the policy file) |",
        f"| simulator | {card.backend} backend (Gymnasium id of pripg_sim_node) |",
        f"| protocol | {card.protocol} |",
        f"| env steps | {card.env_steps} of this policy file, {card.total_steps} in the run |",
        f"| envs | {card.num_envs} |",
        f"| seed | {card.seed} |",
        f"| commit | {card.commit} |",
    ]
    if not math.isnan(card.wall_time_s):
        lines.append(f"| training wall time | {card.wall_time_s / 60:.1f} min |")
    for key, value in card.settings.items():
        lines.append(f"| {key} | {value} |")
    lines += [
        "",
        "## Evaluation",
        "",
        "Deterministic actions (scale * tanh(mu) + bias) on the arena's drawn spawns; success: the goal "
        "reached, crash: a cylinder or wall touched, path optimality: path length over the straight line "
        "(successful episodes).",
        "",
        *_table(rows),
        "",
        "Reproduce the first row (from this folder; another CPU may differ in the last digits):",
        "",
        "```bash",
        card.evaluate_command,
        "```",
        "",
        "## Training",
        "",
        "```bash",
        card.train_command,
        "```",
        "",
    ]
    return "\n".join(lines)


def write(folder: str | Path, card: ModelCard) -> Path:
    """<folder>/MODEL_CARD.md (atomically); returns its path."""
    path = Path(folder) / FILE_NAME
    write_text_atomically(path, render(card))
    return path
