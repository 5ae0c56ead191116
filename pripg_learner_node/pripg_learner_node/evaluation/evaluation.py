"""Deterministic evaluation with the paper's metrics (Section VI-D).

Per episode, from the vector env's info fields: outcome (1 success, 2 collision, 3 fall,
4 timeout), episode length, path length and spawn; the goal and the robot's position are read
from the observation s = [x, y, x_goal, y_goal] (eq. sObs), so evaluation needs nothing
privileged. Each episode is an `Episode`; its own values and the means below come from the
same properties (one implementation for Table I, the training evaluation and `evaluate`):

    success %          episodes with outcome 1
    crash %            outcome 2 (collision) or 3 (fall); collision % and fall % also reported
    path optimality    path length / ||p_goal - p_spawn||, mean over successful episodes
    runtime (s)        episode steps * control_dt (0.02 s), mean over successful episodes
    average velocity   path length / runtime (m/s), mean over successful episodes
    return             mean episodic return over all episodes

Envs without these info fields (e.g. Pendulum) give return and length only (others NaN).

Two ways to pick the episodes:
- drawn spawns (the training evaluation): the env draws them; episodes are spread evenly over
  the B envs (ceil(n / B) per env, the first n used in env order), so short episodes do not
  crowd out long ones;
- fixed spawns (`spawns`, the `evaluate` command): episode k starts at spawns[k]. They run in
  rounds of B: round r resets the env with seed + r and spawns[rB : rB + B] and lasts until
  each of its episodes has ended once, so episode k does not depend on how long the others took
  (the spawns and each round's seed are the same for every policy evaluated on them).

With trajectories=True each Episode also keeps its path (the observed positions, spawn to final
position) and, from env.arenas when the env has it, the arena it ran in (for the pictures only).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

SUCCESS, COLLISION, FALL, TIMEOUT = 1, 2, 3, 4
OUTCOME_NAMES = {0: "running", SUCCESS: "success", COLLISION: "collision", FALL: "fall",
                 TIMEOUT: "timeout"}


@dataclass
class Episode:
    """One evaluation episode. final_position is the robot's position when it ended (the crash
    point of a collision or fall); trajectory (T + 1, 2) and arena only with trajectories=True."""

    index: int
    episode_return: float
    steps: int
    outcome: int | None
    path_length: float = math.nan
    straight_line: float = math.nan  # ||p_goal - p_spawn||
    spawn: np.ndarray | None = None
    final_position: np.ndarray | None = None
    trajectory: np.ndarray | None = None
    arena: Any = None

    @property
    def crashed(self) -> bool:
        return self.outcome in (COLLISION, FALL)

    @property
    def crash_point(self) -> np.ndarray | None:
        return self.final_position if self.crashed else None

    def runtime_s(self, control_dt: float) -> float:
        return self.steps * control_dt

    def path_optimality(self) -> float:
        """Path length over the straight spawn-goal distance (1 = straight line)."""
        ok = self.straight_line > 0 and math.isfinite(self.path_length)
        return self.path_length / self.straight_line if ok else math.nan

    def average_velocity(self, control_dt: float) -> float:
        runtime = self.runtime_s(control_dt)
        return self.path_length / runtime if runtime > 0 else math.nan

    def row(self, control_dt: float) -> dict[str, Any]:
        """The episode's values as plain types (one CSV/JSON row)."""
        xy = lambda p: (math.nan, math.nan) if p is None else (float(p[0]), float(p[1]))
        crash = xy(self.crash_point)
        return {"episode": self.index, "spawn_x": xy(self.spawn)[0], "spawn_y": xy(self.spawn)[1],
                "outcome": -1 if self.outcome is None else self.outcome,
                "outcome_name": OUTCOME_NAMES.get(self.outcome, "unknown"),
                "success": float(self.outcome == SUCCESS), "crash": float(self.crashed),
                "return": self.episode_return, "steps": self.steps,
                "runtime_s": self.runtime_s(control_dt), "path_length": self.path_length,
                "straight_line_m": self.straight_line, "path_optimality": self.path_optimality(),
                "average_velocity": self.average_velocity(control_dt),
                "crash_x": crash[0], "crash_y": crash[1]}


@dataclass
class EvalResult:
    episodes: int
    mean_return: float
    mean_length: float
    success_rate: float = math.nan  # percent
    crash_rate: float = math.nan
    collision_rate: float = math.nan
    fall_rate: float = math.nan
    timeout_rate: float = math.nan
    path_optimality: float = math.nan
    runtime_s: float = math.nan
    average_velocity: float = math.nan
    returns: list[float] = field(default_factory=list)
    episode_records: list[Episode] = field(default_factory=list)
    control_dt: float = 0.02

    def summary(self) -> dict[str, float]:
        """The mean metrics (the eval.csv columns)."""
        skip = {"returns", "episode_records", "control_dt"}
        return {f.name: float(getattr(self, f.name)) for f in fields(self) if f.name not in skip}

    def episode_rows(self) -> list[dict[str, Any]]:
        """Per-episode values, in episode order."""
        return [e.row(self.control_dt) for e in self.episode_records]


def better(a: EvalResult | dict | None, b: EvalResult | dict) -> bool:
    """Is b better than a (strictly)? The best checkpoint's rule, lexicographic:

        1. higher success %                      (the authors' rule,
        2. shorter runtime over the successes      their code's
        3. lower path optimality                   order)
        4. lower crash %                         (ties at 0 % success: the authors' rule says
        5. higher mean return                     nothing; this project's choice)

    Without a success (runtime and path are NaN) 2 and 3 tie, so two evaluations with no
    success are ranked by crash %, then return. For envs without outcomes (success NaN), higher
    return. An equal evaluation is not better: the earlier one stays best."""
    if a is None:
        return True
    return best_key(b) > best_key(a)


def best_key(result: EvalResult | dict) -> tuple:
    """The sort key of `better` (greater is better), from an EvalResult or its summary (an
    eval.csv row with float values)."""
    r = result.summary() if isinstance(result, EvalResult) else result
    succ = float(r["success_rate"])
    if math.isnan(succ):
        return (float(r["mean_return"]),)
    neg = lambda x: -math.inf if math.isnan(float(x)) else -float(x)  # noqa: E731  NaN ranks last
    return (succ, neg(r["runtime_s"]), neg(r["path_optimality"]), neg(r["crash_rate"]),
            -math.inf if math.isnan(float(r["mean_return"])) else float(r["mean_return"]))


BEST_RULE = ("success %, then shorter runtime, then lower path optimality (the authors' rule); "
             "at equal success without a success: lower crash %, then higher return")


# on_step(env, episode_ids): before every env.step, episode_ids (B,) is the index of the episode
# each env is running (-1: none counted); fixed spawns only (e.g. to render video frames).
StepHook = Callable[[Any, np.ndarray], None]


def evaluate(act: Callable[[np.ndarray], np.ndarray], env, num_episodes: int = 10,
             seed: int | None = None, control_dt: float = 0.02,
             max_steps: int | None = None, spawns: Sequence | np.ndarray | None = None,
             trajectories: bool = False, on_step: StepHook | None = None,
             on_episode: Callable[[Episode], None] | None = None,
             on_reset: Callable[[np.ndarray | None], None] | None = None) -> EvalResult:
    """Run `act` (obs (B, n) -> actions (B, p), deterministic) on the vector env `env` for
    num_episodes episodes and return the metrics (module docstring).

    seed: the env is reset with it first (with spawns: round r with seed + r).
    max_steps: stop after this many vector steps (unfinished episodes are not counted).
    spawns: (n, 2) fixed spawn positions, the first num_episodes used (the env must accept
        reset(options={"spawns": ...}), like pripg_sim_node's NavigationVectorEnv).
    trajectories: keep each episode's path (and arena) in the Episode records.
    on_episode(episode): called as each counted episode ends (e.g. a progress bar).
    on_reset(mask): called with None when the env is reset and with the mask of the envs whose
        episode ended after a step (a planner drops its warm starts there).
    """
    if num_episodes < 1:
        raise ValueError(f"num_episodes must be >= 1, got {num_episodes}")
    if spawns is None:
        if on_step is not None:
            raise ValueError("on_step needs fixed spawns (episode ids are known only then)")
        episodes = _run_drawn(act, env, num_episodes, seed, max_steps, trajectories, on_episode, on_reset)
    else:
        spawns = np.asarray(spawns, dtype=np.float64).reshape(-1, 2)
        if len(spawns) < num_episodes:
            raise ValueError(f"{num_episodes} episodes need as many spawns, got {len(spawns)}")
        episodes = _run_fixed(act, env, spawns[:num_episodes], seed, max_steps, trajectories,
                              on_step, on_episode, on_reset)
    return _summarize(episodes, control_dt)


class _Recorder:
    """Turns a stream of vector steps into Episode records: returns, lengths, and (with
    trajectories) every env's positions since its episode started."""

    def __init__(self, env, obs: np.ndarray, trajectories: bool,
                 on_reset: Callable[[np.ndarray | None], None] | None = None) -> None:
        self.env, self.on_reset = env, None
        self.num_envs = obs.shape[0]
        self.trajectories = trajectories and obs.shape[1] >= 2
        self.ep_return = np.zeros(self.num_envs)
        self.ep_len = np.zeros(self.num_envs, int)
        self.history: list[np.ndarray] = []  # positions (B, 2) at the start of each step
        self.arenas: list = [None] * self.num_envs
        self.restart(obs, np.ones(self.num_envs, bool))
        self.on_reset = on_reset  # on_reset(mask) from here on: episodes that end after a step
        if on_reset is not None:
            on_reset(None)  # the env was just reset: every env starts an episode

    def restart(self, obs: np.ndarray, mask: np.ndarray) -> None:
        """Episodes begin in the envs of `mask` (obs: their first observations)."""
        if self.on_reset is not None and mask.any():
            self.on_reset(mask)
        self.ep_return[mask] = 0.0
        self.ep_len[mask] = 0
        if self.trajectories:
            env_arenas = getattr(self.env, "arenas", None)
            for i in np.flatnonzero(mask):
                self.arenas[i] = env_arenas[i] if env_arenas is not None else None

    def before_step(self, obs: np.ndarray) -> None:
        if self.trajectories:
            self.history.append(np.asarray(obs, np.float64)[:, :2].copy())
            longest = int(self.ep_len.max()) + 1  # what the running episodes still need
            if len(self.history) > max(4096, 2 * longest):
                del self.history[:len(self.history) - longest]

    def after_step(self, reward, terminated, truncated, info, obs) -> tuple[np.ndarray, np.ndarray]:
        """(ended mask, final observations) of this step; updates returns and lengths."""
        self.ep_return += np.asarray(reward, np.float64)
        self.ep_len += 1
        ended = np.asarray(terminated, bool) | np.asarray(truncated, bool)
        final_obs = np.asarray(info.get("final_obs", obs)) if ended.any() else obs
        return ended, final_obs

    def episode(self, i: int, index: int, info: dict, final_obs: np.ndarray) -> Episode:
        """The record of env i's episode that ended at this step."""
        ep = _episode_record(info, i, self.ep_return[i], self.ep_len[i], final_obs[i], index)
        if self.trajectories:
            start = len(self.history) - int(self.ep_len[i])
            path = np.stack([h[i] for h in self.history[start:]])
            ep.trajectory = np.vstack([path, np.asarray(final_obs[i][:2], np.float64)[None]])
            ep.arena = self.arenas[i]
        return ep


def _run_drawn(act, env, num_episodes, seed, max_steps, trajectories, on_episode, on_reset) -> list[Episode]:
    obs, _ = env.reset(seed=seed)
    rec = _Recorder(env, obs, trajectories, on_reset)
    num_envs = rec.num_envs
    quota = np.full(num_envs, -(-num_episodes // num_envs))
    done_count = np.zeros(num_envs, int)
    records: list[list[Episode]] = [[] for _ in range(num_envs)]
    steps = 0
    while np.any(done_count < quota):
        rec.before_step(obs)
        actions = act(obs)
        obs, reward, terminated, truncated, info = env.step(actions)
        ended, final_obs = rec.after_step(reward, terminated, truncated, info, obs)
        for i in np.flatnonzero(ended):
            if done_count[i] < quota[i]:
                ep = rec.episode(i, -1, info, final_obs)
                records[i].append(ep)
                done_count[i] += 1
                if on_episode is not None:
                    on_episode(ep)
        rec.restart(obs, ended)
        steps += 1
        if max_steps is not None and steps >= max_steps:
            break
    # Round-robin over envs (k-th episode of every env, then the (k+1)-th), first n kept.
    flat = [recs[k] for k in range(int(quota.max())) for recs in records if k < len(recs)]
    flat = flat[:num_episodes]
    for k, ep in enumerate(flat):
        ep.index = k
    return flat


def _run_fixed(act, env, spawns, seed, max_steps, trajectories, on_step, on_episode, on_reset) -> list[Episode]:
    num_envs = int(env.num_envs)
    episodes: list[Episode] = []
    steps = 0
    for r, first in enumerate(range(0, len(spawns), num_envs)):
        chunk = spawns[first:first + num_envs]
        ids = np.full(num_envs, -1)
        ids[:len(chunk)] = np.arange(first, first + len(chunk))
        padded = np.vstack([chunk, np.repeat(chunk[-1:], num_envs - len(chunk), axis=0)])
        obs, _ = env.reset(seed=None if seed is None else seed + r, options={"spawns": padded})
        rec = _Recorder(env, obs, trajectories, on_reset)
        while np.any(ids >= 0):
            if max_steps is not None and steps >= max_steps:
                return sorted(episodes, key=lambda e: e.index)
            if on_step is not None:
                on_step(env, ids.copy())
            rec.before_step(obs)
            actions = act(obs)
            obs, reward, terminated, truncated, info = env.step(actions)
            ended, final_obs = rec.after_step(reward, terminated, truncated, info, obs)
            for i in np.flatnonzero(ended & (ids >= 0)):
                ep = rec.episode(i, int(ids[i]), info, final_obs)
                episodes.append(ep)
                ids[i] = -1
                if on_episode is not None:
                    on_episode(ep)
            rec.restart(obs, ended)
            steps += 1
    return sorted(episodes, key=lambda e: e.index)


def _info_value(info: dict, key: str, i: int):
    if key not in info:
        return None
    value = np.asarray(info[key])
    return value[i] if value.ndim >= 1 and value.shape[0] > i else None


def _episode_record(info, i, ret, length, final_obs, index) -> Episode:
    outcome = _info_value(info, "outcome", i)
    path = _info_value(info, "path_length", i)
    spawn = _info_value(info, "spawn", i)
    length_info = _info_value(info, "episode_length", i)
    length = int(length_info) if length_info is not None and length_info > 0 else int(length)
    final_obs = np.asarray(final_obs, np.float64)
    goal = final_obs[2:4] if final_obs.shape[0] >= 4 else None
    straight = math.nan
    if spawn is not None and goal is not None:
        straight = float(np.linalg.norm(goal - np.asarray(spawn, np.float64)))
    return Episode(index=index, episode_return=float(ret), steps=length,
                   outcome=None if outcome is None else int(outcome),
                   path_length=math.nan if path is None else float(path), straight_line=straight,
                   spawn=None if spawn is None else np.asarray(spawn, np.float64).copy(),
                   final_position=final_obs[:2].copy() if final_obs.shape[0] >= 4 else None)


def _summarize(episodes: list[Episode], control_dt: float) -> EvalResult:
    returns = [e.episode_return for e in episodes]
    res = EvalResult(episodes=len(episodes),
                     mean_return=float(np.mean(returns)) if returns else math.nan,
                     mean_length=float(np.mean([e.steps for e in episodes])) if episodes else math.nan,
                     returns=returns, episode_records=episodes, control_dt=control_dt)
    outcomes = [e.outcome for e in episodes if e.outcome is not None]
    if not outcomes or len(outcomes) != len(episodes):
        return res
    o = np.asarray(outcomes)
    res.success_rate = 100.0 * float(np.mean(o == SUCCESS))
    res.collision_rate = 100.0 * float(np.mean(o == COLLISION))
    res.fall_rate = 100.0 * float(np.mean(o == FALL))
    res.crash_rate = res.collision_rate + res.fall_rate
    res.timeout_rate = 100.0 * float(np.mean(o == TIMEOUT))
    succ = [e for e in episodes if e.outcome == SUCCESS]
    if succ:
        res.runtime_s = float(np.mean([e.runtime_s(control_dt) for e in succ]))
        res.path_optimality = _nanmean([e.path_optimality() for e in succ])
        res.average_velocity = _nanmean([e.average_velocity(control_dt) for e in succ])
    return res


def _nanmean(values: list[float]) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return float(np.mean(finite)) if finite else math.nan


def evaluate_planner(planner, env, num_episodes: int = 10, seed: int | None = None,
                     **kwargs) -> EvalResult:
    """The planner agent alone (REAP's row of Table I): at every step it reads the privileged
    state of the same env (env.privileged(): position and yaw) and its body-frame u_dagger is
    executed. `planner` has plan(position, yaw) -> PlanResult (pripg_planner_node.reap) and
    reset(mask): it starts cold at every episode, as in training (the runner and the reap node
    reset it where an episode ended). kwargs: those of evaluate (spawns, trajectories, ...)."""
    def act(_obs: np.ndarray) -> np.ndarray:
        p = env.privileged()
        return planner.plan(p.position, p.yaw).u_body.astype(np.float32)
    return evaluate(act, env, num_episodes, seed=seed, on_reset=planner.reset, **kwargs)
