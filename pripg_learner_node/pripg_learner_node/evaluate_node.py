"""`ros2 run pripg_learner_node evaluate`: evaluate policies (and REAP alone) on the same spawns.

Each --policy file, and with --planner the REAP planner agent alone (Table I's REAP row), runs
the same episodes: the spawns of --spawns, or --episodes spawns drawn with --seed; episode k
starts at spawn k in every evaluation (evaluation.py: fixed spawns, run in rounds of
--num-envs). The metrics are evaluation.py's, the implementation the training evaluation and
Table I use. In --out:

    metrics.json       per method: the mean metrics and every episode (NaN as null)
    summary.csv        one row per method: success %, crash %, path optimality, runtime (s),
                       average velocity (m/s), ...
    episodes.csv       one row per method and episode: spawn, outcome, steps, runtime, path
                       length and optimality, average velocity, crash point
    spawns.csv         the spawns (x, y), for --spawns of a later call
    trajectories.png   the arena to scale with the planner's margins, one panel per method
    videos/            with --video: <method>_ep<k>.mp4 (or .gif) of the chosen episodes

This is a composition root like train_node.py: it wires the simulator's env, the planner and
the learner's policy file; the algorithm modules import none of them. Exit status 2 with one
line on stderr for a bad policy file, spawn file or flag.
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from pripg_core.atomic_file import write_csv_atomically, write_text_atomically

log = logging.getLogger("pripg_learner_node.evaluate")

REAP_LABEL = "REAP"
METRIC_NAMES = (("success_rate", "success %", 1), ("crash_rate", "crash %", 1),
                ("path_optimality", "path optimality", 3), ("runtime_s", "runtime s", 2),
                ("average_velocity", "velocity m/s", 3))


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="ros2 run pripg_learner_node evaluate",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        description="Evaluate policy files (and REAP alone) deterministically on the same spawns "
        "with the paper's metrics; write metrics (CSV, JSON), trajectories.png and optional videos.")
    p.add_argument("--policy", action="extend", nargs="+", default=[], metavar="FILE",
                   help="policy file(s) (pripg-policy-v1, e.g. <run>/checkpoints/policy_best.pt); "
                   "repeat or list several to compare them side by side")
    p.add_argument("--planner", action="store_true", help="also evaluate the REAP planner agent alone")
    p.add_argument("--backend", choices=["mujoco", "kinematic"], default="mujoco", help="simulator backend")
    p.add_argument("--episodes", type=int, default=None,
                   help="episodes per method; unset: 10, or one per spawn of --spawns")
    p.add_argument("--seed", type=int, default=0, help="seed of the drawn spawns and of the env")
    p.add_argument("--spawns", default=None, metavar="FILE",
                   help="fixed spawns: JSON list of [x, y] or CSV with x,y columns (spawns.csv of an "
                   "earlier evaluation)")
    p.add_argument("--arena", default=None, metavar="FILE",
                   help="arena file to evaluate in; unset: the arena the (first) policy was trained in "
                   "(the paper's for --planner alone or an older policy file)")
    p.add_argument("--strict-arena", action="store_true",
                   help="an --arena that differs from a policy's own is an error, not a warning")
    p.add_argument("--num-envs", type=int, default=8, help="envs stepped together")
    p.add_argument("--t-max", type=int, default=None,
                   help="episode timeout in control steps; unset: the task's (8000)")
    p.add_argument("--out", default=None, help="output folder; unset: runs/eval-<time>")
    p.add_argument("--device", default="cpu", help="cpu, cuda or auto (CUDA when present)")
    p.add_argument("--torch-threads", type=int, default=1, help="torch threads (0: torch's default)")
    p.add_argument("--video", nargs="?", const="auto", default=None, metavar="EPISODES",
                   help="write videos of these episodes (comma-separated numbers from 0; bare "
                   "--video: the first episode and the first crash)")
    p.add_argument("--video-renderer", choices=["auto", "mujoco", "topdown"], default="auto",
                   help="mujoco: MuJoCo's offscreen renderer (MuJoCo backend, needs an OpenGL "
                   "backend: MUJOCO_GL=egl or osmesa); topdown: a matplotlib animation; auto: "
                   "mujoco where it works, else topdown")
    p.add_argument("--video-format", choices=["auto", "mp4", "gif"], default="auto",
                   help="auto: mp4 where imageio-ffmpeg is installed, else gif")
    p.add_argument("--video-fps", type=float, default=25.0, help="frames per second (real time)")
    p.add_argument("--video-width", type=int, default=640, help="frame width in pixels")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


# ------------------------------------------------------------------------------------ inputs
def load_spawns(path: str | os.PathLike) -> np.ndarray:
    """(n, 2) spawns from JSON ([[x, y], ...], [{"x", "y"}, ...] or {"spawns": [...]}) or CSV
    (columns x,y or spawn_x,spawn_y, or two unnamed columns). ValueError with one line."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"--spawns {path}: no such file")
    text = path.read_text()
    try:
        if path.suffix.lower() == ".json":
            data = json.loads(text)
            data = data["spawns"] if isinstance(data, dict) else data
            rows = [(r["x"], r["y"]) if isinstance(r, dict) else tuple(r) for r in data]
        else:
            lines = [r for r in csv.reader(text.splitlines()) if r and any(c.strip() for c in r)]
            head = [c.strip().lower() for c in lines[0]] if lines else []
            cols = next(((head.index(a), head.index(b)) for a, b in (("x", "y"), ("spawn_x", "spawn_y"))
                         if a in head and b in head), None)
            if cols is not None:
                rows = [(r[cols[0]], r[cols[1]]) for r in lines[1:]]
            else:
                rows = [tuple(r[:2]) for r in lines]
        spawns = np.array([[float(x), float(y)] for x, y in rows], dtype=np.float64)
    except (ValueError, KeyError, TypeError, IndexError, json.JSONDecodeError) as exc:
        raise ValueError(f"--spawns {path}: expected a list of x, y ({type(exc).__name__}: "
                         f"{str(exc).splitlines()[0] if str(exc) else ''})") from None
    if spawns.size == 0:
        raise ValueError(f"--spawns {path}: no spawns in it")
    if not np.all(np.isfinite(spawns)):
        raise ValueError(f"--spawns {path}: spawns must be finite numbers")
    return spawns.reshape(-1, 2)


def check_spawns(arena, spawns: np.ndarray) -> None:
    """Every spawn inside the walls and clear of the cylinders (the collision test)."""
    bad = np.flatnonzero(arena.in_collision(spawns))
    if len(bad):
        k = int(bad[0])
        raise ValueError(f"spawn {k} ({spawns[k, 0]:.3f}, {spawns[k, 1]:.3f}) touches a cylinder or "
                         f"a wall (robot radius {arena.robot_radius} m)")


def method_labels(paths: Sequence[str]) -> list[str]:
    """Short unique names: the file stem, with as many parent folders as needed to tell
    files of the same name apart (runs/a/checkpoints/policy_best.pt -> a/checkpoints/policy_best)."""
    parts = [Path(p).with_suffix("").parts for p in paths]
    depth = 1
    while True:
        labels = ["/".join(p[-depth:]) for p in parts]
        if len(set(labels)) == len(labels) or depth >= max(len(p) for p in parts):
            return labels
        depth += 1


def planner_margins(arena, config=None) -> tuple[np.ndarray, float]:
    """The REAP planner's inflated cylinder radii and wall margin (eq. TightenedSets)."""
    from pripg_planner_node.config import ReapConfig
    from pripg_planner_node.mpc_problem import MpcProblem

    problem = MpcProblem(arena, config or ReapConfig())
    return problem.inflation.copy(), float(problem.wall_margin)


def make_env(backend: str, num_envs: int, seed: int, t_max: int | None = None, arena=None):
    """The arena's vector env by its Gymnasium id (registered by pripg_sim_node); arena: an
    Arena (default: the paper's)."""
    import dataclasses

    import gymnasium

    from pripg_core.task import ENV_IDS, TaskConfig

    config = TaskConfig() if t_max is None else TaskConfig(t_max=t_max)
    if arena is not None:
        config = dataclasses.replace(config, arena=arena)
    return gymnasium.make_vec(f"pripg_sim_node:{ENV_IDS[backend]}", num_envs=num_envs, seed=seed,
                              config=config)


def choose_arena(arena_file: str | None, policy_metas: Sequence[dict], strict: bool = False):
    """(the arena to evaluate in, per policy: what differs from the arena it was trained in).
    --arena wins; else the first policy's arena (the paper's without one). A difference is a
    warning (strict: a ValueError)."""
    from pripg_core.arena import Arena, arena_differences, load_arena
    from pripg_learner_node.modules.policy_file import policy_arena

    own = [policy_arena(m) for m in policy_metas]
    arena = load_arena(arena_file) if arena_file else (own[0] if own else Arena())
    differs = [arena_differences(arena, a) for a in own]
    for meta, diff in zip(policy_metas, differs):
        if diff:
            what = (f"evaluating {meta.get('path', 'a policy')} in an arena other than the one it was trained in: "
                    + "; ".join(diff))
            if strict:
                raise ValueError(what + " (--strict-arena)")
            log.warning(what)
    return arena, differs


def policy_act(path: str, device, obs_dim: int, action_dim: int, loaded=None):
    """The deterministic action of a policy file (checkpoint.load_policy: one-line
    CheckpointError on any problem) as an evaluation act function; loaded: its (actor, meta)
    when already loaded."""
    import torch

    from pripg_learner_node.modules.policy_file import CheckpointError, load_policy

    actor, meta = loaded if loaded is not None else load_policy(path, device=device)
    if int(meta["obs_dim"]) != obs_dim or int(meta["action_dim"]) != action_dim:
        raise CheckpointError(f"{path}: policy has obs_dim {meta['obs_dim']}, action_dim "
                              f"{meta['action_dim']}; the arena env has {obs_dim} and {action_dim}")

    def act(obs: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            x = torch.as_tensor(obs, dtype=torch.float32, device=device)
            return actor.act_deterministic(x).cpu().numpy()
    return act


# ----------------------------------------------------------------------------------- outputs
def _plain(value):
    """JSON-safe: NaN/inf -> None, numpy scalars -> Python."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def write_outputs(out: Path, methods: list[dict], spawns: np.ndarray, meta: dict) -> None:
    """metrics.json, summary.csv, episodes.csv and spawns.csv."""
    out.mkdir(parents=True, exist_ok=True)
    doc = dict(meta, spawns=spawns.tolist(), methods=[
        {"label": m["label"], "policy": m["policy"], "summary": m["result"].summary(),
         "own_arena": not m.get("arena_differs"), "arena_differs": m.get("arena_differs", []),
         "episodes": m["result"].episode_rows()} for m in methods])
    write_text_atomically(out / "metrics.json", json.dumps(_plain(doc), indent=1) + "\n")
    rows = [{"method": m["label"], "policy": m["policy"] or "", **m["result"].summary()} for m in methods]
    write_csv_atomically(out / "summary.csv", rows)
    write_csv_atomically(out / "episodes.csv", [{"method": m["label"], **row} for m in methods
                                      for row in m["result"].episode_rows()])
    write_csv_atomically(out / "spawns.csv", [{"x": float(x), "y": float(y)} for x, y in spawns])


def _format_summary(label: str, s: dict) -> str:
    cells = [f"{name} {s[key]:.{digits}f}" if not math.isnan(s[key]) else f"{name} -"
             for key, name, digits in METRIC_NAMES]
    return f"{label}: " + ", ".join(cells)


# ------------------------------------------------------------------------------------- video
class _VideoPlan:
    """What --video asks for, checked before any episode runs."""

    def __init__(self, flags: argparse.Namespace, episodes: int) -> None:
        from pripg_learner_node.evaluation import video

        self.spec = flags.video
        if self.spec != "auto":
            video.select_episodes(self.spec, [None] * episodes)  # ValueError on a bad index
        if flags.video_renderer == "mujoco" and flags.backend != "mujoco":
            raise ValueError("--video-renderer mujoco needs --backend mujoco")
        self.renderer = "mujoco" if flags.backend == "mujoco" and flags.video_renderer != "topdown" \
            else "topdown"
        self.required = flags.video_renderer == "mujoco"
        fmt = flags.video_format
        if fmt == "auto":
            fmt = "mp4" if video.mp4_available() else "gif"
        elif fmt == "mp4" and not video.mp4_available():
            raise ValueError("--video-format mp4 needs imageio-ffmpeg (pip install imageio-ffmpeg); "
                             "or use --video-format gif")
        self.format, self.fps, self.width = fmt, flags.video_fps, flags.video_width
        if self.width < 64:
            raise ValueError(f"--video-width must be >= 64, got {self.width}")
        if self.renderer == "mujoco":
            os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported: headless

    def probe(self, env) -> None:
        """Fall back to top-down (auto) or fail (mujoco) where no GL context can be made."""
        if self.renderer != "mujoco":
            return
        import mujoco

        from pripg_learner_node.evaluation.video import RendererUnavailable
        try:
            mujoco.Renderer(env.backend.model, 64, 64).close()
        except Exception as exc:
            msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            reason = f"MuJoCo offscreen rendering unavailable (MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}): {msg}"
            if self.required:
                raise RendererUnavailable(reason) from None
            log.warning("%s; videos are top-down animations", reason)
            self.renderer = "topdown"

    def write(self, out: Path, method: dict, env, arena, control_dt: float, margins) -> list[Path]:
        from pripg_learner_node.evaluation import video

        result = method["result"]
        chosen = video.select_episodes(self.spec, [e.outcome for e in result.episode_records])
        stride = video.frame_stride(control_dt, self.fps)
        written = []
        for k in chosen:
            ep = result.episode_records[k]
            title = f"{method['label']}  episode {k}"
            if self.renderer == "mujoco":
                frames = video.mujoco_frames(env.backend.model, method["recorder"].states[k], arena,
                                             self.width, int(round(self.width * 0.75)))
            else:
                frames = video.topdown_frames(arena, ep, stride, control_dt, title, self.width, *margins)
            name = method["label"].replace("/", "_")
            written.append(video.write_video(frames, out / "videos" / f"{name}_ep{k}.{self.format}", self.fps))
        return written


# -------------------------------------------------------------------------------------- main
def run(flags: argparse.Namespace) -> Path:
    """Evaluate, write every output; returns the output folder."""
    if not flags.policy and not flags.planner:
        raise ValueError("nothing to evaluate: give --policy FILE and/or --planner")
    if flags.num_envs < 1:
        raise ValueError(f"--num-envs must be >= 1, got {flags.num_envs}")
    if flags.t_max is not None and flags.t_max < 1:
        raise ValueError(f"--t-max must be >= 1, got {flags.t_max}")
    import torch

    from pripg_learner_node.algorithms.sac import resolve_device
    from pripg_learner_node.modules.policy_file import load_policy

    device = resolve_device(flags.device)
    loaded = [load_policy(path, device=device) for path in flags.policy]  # every file checked first
    for path, (_, meta) in zip(flags.policy, loaded):
        meta["path"] = str(path)
    arena, differs = choose_arena(flags.arena, [meta for _, meta in loaded], flags.strict_arena)
    if flags.spawns is not None:
        spawns = load_spawns(flags.spawns)
        episodes = len(spawns) if flags.episodes is None else flags.episodes
        if not 1 <= episodes <= len(spawns):
            raise ValueError(f"--episodes {episodes}: {flags.spawns} has {len(spawns)} spawns")
        spawns = spawns[:episodes]
        check_spawns(arena, spawns)
    else:
        episodes = 10 if flags.episodes is None else flags.episodes
        if episodes < 1:
            raise ValueError(f"--episodes must be >= 1, got {episodes}")
        spawns = arena.sample_spawns(np.random.default_rng(flags.seed), episodes)
    plan = _VideoPlan(flags, episodes) if flags.video is not None else None
    out = Path(flags.out or time.strftime("runs/eval-%Y%m%d-%H%M%S"))

    from pripg_learner_node.evaluation.evaluation import evaluate, evaluate_planner
    from pripg_learner_node.evaluation.plotting import PanelEpisodes, plot_evaluations
    from pripg_learner_node.evaluation.video import MujocoStateRecorder, frame_stride

    if flags.torch_threads > 0:
        torch.set_num_threads(flags.torch_threads)
    env = make_env(flags.backend, min(flags.num_envs, episodes), flags.seed, flags.t_max, arena)
    try:
        if env.arena != arena:
            check_spawns(env.arena, spawns)
        control_dt = env.config.control_dt
        obs_dim = int(env.single_observation_space.shape[0])
        action_dim = int(env.single_action_space.shape[0])
        labels = method_labels(flags.policy)
        methods = [{"label": label, "policy": str(path), "arena_differs": diff,
                    "act": policy_act(path, device, obs_dim, action_dim, pair)}
                   for label, path, pair, diff in zip(labels, flags.policy, loaded, differs)]
        if flags.planner:
            from pripg_planner_node.reap import ReapPlanner
            methods.append({"label": REAP_LABEL, "policy": None, "planner": ReapPlanner(env.arena)})
        if plan is not None:
            plan.probe(env)
        bar = _progress(not flags.no_progress, episodes * len(methods))
        try:
            for m in methods:
                bar.set_description(m["label"])
                recorder = None
                if plan is not None and plan.renderer == "mujoco":
                    recorder = m["recorder"] = MujocoStateRecorder(frame_stride(control_dt, plan.fps))
                kwargs = dict(seed=flags.seed, control_dt=control_dt, spawns=spawns, trajectories=True,
                              on_step=recorder, on_episode=lambda _ep: bar.update(1))
                if "planner" in m:
                    m["result"] = evaluate_planner(m["planner"], env, episodes, **kwargs)
                else:
                    m["result"] = evaluate(m["act"], env, episodes, **kwargs)
        finally:
            bar.close()
        from pripg_core.arena import arena_to_dict

        meta = {"backend": flags.backend, "seed": flags.seed, "episodes": episodes,
                "num_envs": int(env.num_envs), "t_max": int(env.config.t_max), "control_dt": control_dt,
                "arena_file": flags.arena, "arena": arena_to_dict(env.arena)}
        write_outputs(out, methods, spawns, meta)
        margins = planner_margins(env.arena)
        panels = [PanelEpisodes(f"{m['label']}: success {m['result'].success_rate:.0f}%, crash "
                                f"{m['result'].crash_rate:.0f}%", m["result"].episode_records)
                  for m in methods]
        plot_evaluations(env.arena, panels, out / "trajectories.png", *margins)
        for m in methods:
            other = " (not the arena it was trained in)" if m.get("arena_differs") else ""
            print(_format_summary(m["label"], m["result"].summary()) + other)
        if plan is not None:
            for m in methods:
                for path in plan.write(out, m, env, env.arena, control_dt, margins):
                    print(f"video: {path}")
    finally:
        env.close()
    print(f"wrote {out}/ (metrics.json, summary.csv, episodes.csv, spawns.csv, trajectories.png)")
    return out


class _NoBar:
    def update(self, n): pass
    def set_description(self, s): pass
    def close(self): pass


def _progress(enabled: bool, total: int):
    if not enabled:
        return _NoBar()
    try:
        from tqdm import tqdm
    except ImportError:
        return _NoBar()
    return tqdm(total=total, unit="episode", dynamic_ncols=True)


def main(argv: Sequence[str] | None = None) -> int:
    flags = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    logging.basicConfig(level=logging.INFO, format="[%(levelname)s] [%(name)s]: %(message)s")
    logging.getLogger("OpenGL").setLevel(logging.WARNING)  # PyOpenGL's notes on loading
    from pripg_learner_node.evaluation.video import RendererUnavailable
    from pripg_learner_node.modules.policy_file import CheckpointError

    try:
        run(flags)
    except (ValueError, CheckpointError, RendererUnavailable) as err:
        msg = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        print(f"evaluate: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("evaluate: interrupted", file=sys.stderr)
        return 130
    return 0
