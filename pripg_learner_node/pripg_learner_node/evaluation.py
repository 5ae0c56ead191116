"""Deterministic evaluation with the paper's metrics (Section VI-D).

Per episode, from the vector env's info fields (INTERFACES.md): outcome (1 success, 2
collision, 3 fall, 4 timeout), episode length, path length and spawn; the goal is read from the
observation s = [x, y, x_goal, y_goal] (eq. sObs), so evaluation needs nothing privileged.

    success %          episodes with outcome 1
    crash %            outcome 2 (collision) or 3 (fall); collision % and fall % also reported
    path optimality    path length / ||p_goal - p_spawn||, mean over successful episodes
    runtime (s)        episode steps * control_dt (0.02 s), mean over successful episodes
    average velocity   path length / runtime (m/s), mean over successful episodes
    return             mean episodic return over all episodes

Envs without these info fields (e.g. Pendulum) give return and length only (others NaN).
Episodes are spread evenly over the B envs (ceil(n / B) per env, the first n used in env order),
so short episodes do not crowd out long ones.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np

SUCCESS, COLLISION, FALL, TIMEOUT = 1, 2, 3, 4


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

    def summary(self) -> dict[str, float]:
        d = asdict(self)
        d.pop("returns")
        return {k: float(v) for k, v in d.items()}


def better(a: EvalResult | dict | None, b: EvalResult | dict) -> bool:
    """Is b better than a? Best model (authors' rule): higher success, then shorter runtime,
    then better (lower) path optimality; for envs without success, higher return."""
    if a is None:
        return True
    a = a.summary() if isinstance(a, EvalResult) else a
    b = b.summary() if isinstance(b, EvalResult) else b

    def key(r: dict) -> tuple:
        succ = r["success_rate"]
        if math.isnan(succ):
            return (r["mean_return"],)
        nan_inf = lambda x: math.inf if math.isnan(x) else x  # noqa: E731
        return (succ, -nan_inf(r["runtime_s"]), -nan_inf(r["path_optimality"]))
    return key(b) > key(a)


def evaluate(act: Callable[[np.ndarray], np.ndarray], env, num_episodes: int = 10,
             seed: int | None = None, control_dt: float = 0.02,
             max_steps: int | None = None) -> EvalResult:
    """Run `act` (obs (B, n) -> actions (B, p), deterministic) on the vector env `env` for
    num_episodes episodes. The env is reset with `seed` first."""
    if num_episodes < 1:
        raise ValueError(f"num_episodes must be >= 1, got {num_episodes}")
    obs, _ = env.reset(seed=seed)
    num_envs = obs.shape[0]
    quota = np.full(num_envs, -(-num_episodes // num_envs))
    done_count = np.zeros(num_envs, int)
    ep_return = np.zeros(num_envs)
    ep_len = np.zeros(num_envs, int)
    records: list[list[tuple]] = [[] for _ in range(num_envs)]
    steps = 0
    while np.any(done_count < quota):
        actions = act(obs)
        obs, reward, terminated, truncated, info = env.step(actions)
        ep_return += reward
        ep_len += 1
        ended = np.asarray(terminated) | np.asarray(truncated)
        if ended.any():
            final_obs = np.asarray(info.get("final_obs", obs))
            for i in np.flatnonzero(ended):
                if done_count[i] < quota[i]:
                    records[i].append(_episode_record(info, i, ep_return[i], ep_len[i],
                                                      final_obs[i]))
                    done_count[i] += 1
            ep_return[ended] = 0.0
            ep_len[ended] = 0
        steps += 1
        if max_steps is not None and steps >= max_steps:
            break
    # Round-robin over envs (k-th episode of every env, then the (k+1)-th), first n kept.
    flat = [recs[k] for k in range(int(quota.max())) for recs in records if k < len(recs)]
    flat = flat[:num_episodes]
    return _summarize(flat, control_dt)


def _info_value(info: dict, key: str, i: int):
    if key not in info:
        return None
    value = np.asarray(info[key])
    return value[i] if value.ndim >= 1 and value.shape[0] > i else None


def _episode_record(info, i, ret, length, final_obs) -> tuple:
    outcome = _info_value(info, "outcome", i)
    path = _info_value(info, "path_length", i)
    spawn = _info_value(info, "spawn", i)
    length_info = _info_value(info, "episode_length", i)
    length = int(length_info) if length_info is not None and length_info > 0 else int(length)
    goal = final_obs[2:4] if final_obs.shape[0] >= 4 else None
    straight = math.nan
    if spawn is not None and goal is not None:
        straight = float(np.linalg.norm(np.asarray(goal, float) - np.asarray(spawn, float)))
    return (float(ret), length, None if outcome is None else int(outcome),
            math.nan if path is None else float(path), straight)


def _summarize(records: list[tuple], control_dt: float) -> EvalResult:
    returns = [r[0] for r in records]
    res = EvalResult(episodes=len(records), mean_return=float(np.mean(returns)) if returns else
                     math.nan, mean_length=float(np.mean([r[1] for r in records]))
                     if records else math.nan, returns=returns)
    outcomes = [r[2] for r in records if r[2] is not None]
    if not outcomes or len(outcomes) != len(records):
        return res
    o = np.asarray(outcomes)
    res.success_rate = 100.0 * float(np.mean(o == SUCCESS))
    res.collision_rate = 100.0 * float(np.mean(o == COLLISION))
    res.fall_rate = 100.0 * float(np.mean(o == FALL))
    res.crash_rate = res.collision_rate + res.fall_rate
    res.timeout_rate = 100.0 * float(np.mean(o == TIMEOUT))
    succ = [r for r in records if r[2] == SUCCESS]
    if succ:
        runtime = np.array([r[1] * control_dt for r in succ])
        path = np.array([r[3] for r in succ])
        straight = np.array([r[4] for r in succ])
        res.runtime_s = float(runtime.mean())
        with np.errstate(divide="ignore", invalid="ignore"):
            res.path_optimality = float(np.nanmean(np.where(straight > 0, path / straight,
                                                            np.nan))) \
                if np.any(np.isfinite(path) & (straight > 0)) else math.nan
            res.average_velocity = float(np.nanmean(path / runtime)) \
                if np.any(np.isfinite(path)) else math.nan
    return res


def evaluate_planner(planner, env, num_episodes: int = 10, seed: int | None = None,
                     **kwargs) -> EvalResult:
    """The planner agent alone (REAP's row of Table I): at every step it reads the privileged
    state of the same env (env.privileged(): position and yaw) and its body-frame u_dagger is
    executed. `planner` has plan(position, yaw) -> PlanResult (pripg_planner_node.reap)."""
    def act(_obs: np.ndarray) -> np.ndarray:
        p = env.privileged()
        return planner.plan(p.position, p.yaw).u_body.astype(np.float32)
    return evaluate(act, env, num_episodes, seed=seed, **kwargs)
