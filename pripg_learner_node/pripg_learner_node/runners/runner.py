"""The training loop (rsl_rl's runner): a vector env, an optional planner_fn and an agent.

The Runner owns the run folder, logging, evaluation and checkpoints; the algorithm lives in the
agent (algorithms/: SAC, P2P-SAC, Accelerated SAC, PPO) behind act / observe / update, so the
same loop trains in-process and through the ROS graph. One iteration is one vector step of B
envs, batched end to end:

    u_dagger, h = planner_fn(env)                     # or zeros / False without a planner
    u = agent.act(s, u_dagger, h)                      # eq. (BehaviorSubstitution) inside
    env.step_async(u); planner_fn.request(env)         # where the env and planner_fn have them
    agent.update()                                     # SAC family: while the env steps
    s', r, terminated, truncated, info = env.step(u)
    agent.observe((s, u, r, s'_final, terminated, truncated, u_dagger, h))

The SAC family's update samples the buffer as it stood before this step, so it overlaps the
env's step (through ROS the sims step in their processes; in-process on a second thread,
runners/update_thread.py); the transitions are the same either way. The env is a Gymnasium
VectorEnv with same-step autoreset (info["final_obs"]); exact resume also restores an env and a
planner_fn that offer get_state() / set_state() (REAP's warm starts: the planner first).
Ctrl-C finishes the step, writes the checkpoints and returns.
"""

from __future__ import annotations

import collections
import json
import logging
import math
import random
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pripg_core.atomic_file import write_text_atomically
from pripg_learner_node.algorithms.accel_sac import AccelSACAgent
from pripg_learner_node.algorithms.p2p_sac import P2PSACAgent
from pripg_learner_node.algorithms.ppo import PPOAgent
from pripg_learner_node.algorithms.sac import SACAgent, resolve_device
from pripg_learner_node.config import RunConfig, validate
from pripg_learner_node.evaluation.evaluation import better, evaluate
from pripg_learner_node.modules.policy_file import CheckpointError, save_policy
from pripg_learner_node.runners.checkpoint import load_checkpoint, restore_agent, save_checkpoint, set_rng_states
from pripg_learner_node.runners.metrics import MetricsWriter
from pripg_learner_node.runners.step_times import StepTimes
from pripg_learner_node.runners.update_thread import UpdateThread
from pripg_learner_node.storage.replay import TransitionBatch

log = logging.getLogger(__name__)

PlannerFn = Callable[[Any], tuple[np.ndarray, np.ndarray]]
AGENTS = {"sac": SACAgent, "p2p_sac": P2PSACAgent, "accel_sac": AccelSACAgent, "ppo": PPOAgent}
OUTCOME_SUCCESS, OUTCOME_COLLISION, OUTCOME_FALL = 1, 2, 3


def seed_everything(seed: int) -> None:
    """python, numpy (legacy global) and torch (CPU and CUDA) RNGs."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def make_agent(config: RunConfig, obs_dim: int, action_dim: int, action_low, action_high,
               num_envs: int = 1):
    """The agent of config.algo on config.device, seeded with config.seed."""
    cls = AGENTS[config.algo]
    device = resolve_device(config.device)
    kwargs = {"num_envs": num_envs} if cls is PPOAgent else {}
    return cls(obs_dim, action_dim, action_low, action_high, config, device, config.seed,
               **kwargs)


def make_gym_vector_env(env_id: str, num_envs: int = 1, **kwargs):
    """A Gymnasium vector env with same-step autoreset, the contract the Runner expects."""
    import gymnasium as gym
    return gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP},
                        **kwargs)


class InProcessPlanner:
    """planner_fn of a planner object in this process: pripg_planner_node's PlannerAgent, the
    one the planner node plans with (act(position, yaw) -> (u_dagger, h), the same answer on both
    paths), reading the env's privileged() view; get_state / set_state carry its warm starts in
    the resume checkpoint."""

    def __init__(self, planner) -> None:
        self.planner = planner

    def __call__(self, env) -> tuple[np.ndarray, np.ndarray]:
        privileged = env.privileged()
        return self.planner.act(privileged.position, privileged.yaw)

    def get_state(self) -> dict:
        return {"planner_state": self.planner.state()}

    def set_state(self, state: dict) -> bool:
        """Restore get_state()'s result; False (logged) where it does not fit this planner."""
        try:
            self.planner.set_state(state["planner_state"])
        except (KeyError, TypeError, ValueError) as exc:
            log.warning("the checkpoint's planner state does not fit this planner (%s): it starts cold", exc)
            self.planner.reset()
            return False
        return True


def reap_planner_fn(planner) -> InProcessPlanner:
    """planner_fn of a pripg_planner_node.planner_agent.PlannerAgent (InProcessPlanner)."""
    return InProcessPlanner(planner)


def final_next_obs(next_obs: np.ndarray, info: dict, ended: np.ndarray) -> np.ndarray:
    """s_{t+1} of every env: info["final_obs"] where an env ended (same-step autoreset)."""
    if not ended.any() or "final_obs" not in info:
        return next_obs
    final = info["final_obs"]
    if isinstance(final, np.ndarray) and final.dtype != object:
        return np.where(ended[:, None], final, next_obs).astype(np.float32)
    out = np.array(next_obs, dtype=np.float32, copy=True)
    for i in np.flatnonzero(ended):  # gymnasium's object array: only at episode ends
        if final[i] is not None:
            out[i] = final[i]
    return out


class Runner:
    """Trains `config.algo` on `env` (and evaluates on `eval_env`, default: no evaluation).

    planner_fn(env) -> (u_dagger (B, p) float32 in the action frame, h (B,) bool);
    planner_reset(mask) is called with the envs that ended (to drop planner warm starts).
    sections: more of the resolved configuration for config.json, beside the RunConfig's
    fields (train adds the planner's and the task's: {"reap": {...}, "task": {...}}).
    """

    def __init__(self, config: RunConfig, env, planner_fn: PlannerFn | None = None,
                 eval_env=None, planner_reset: Callable[[np.ndarray], None] | None = None,
                 metrics_sinks: tuple = (), sections: dict[str, dict] | None = None) -> None:
        validate(config)  # fields may have been changed after construction
        self.config = config
        self.sections = dict(sections or {})
        self.metrics_sinks = tuple(metrics_sinks)  # extra MetricsWriter sinks (the ROS publisher)
        # on_evaluation(env_steps, EvalResult with trajectories) after each evaluation, e.g.
        # plotting.trajectory_plotter (train sets it: <run>/trajectories_<step>.png)
        self.on_evaluation: Callable[[int, Any], None] | None = None
        self.env, self.eval_env = env, eval_env
        self.planner_fn, self.planner_reset = planner_fn, planner_reset
        space = env.single_action_space
        obs_space = env.single_observation_space
        if getattr(space, "shape", None) is None or len(space.shape) != 1 or \
                not np.all(np.isfinite(space.low)) or not np.all(np.isfinite(space.high)):
            raise ValueError("env.single_action_space must be a bounded 1-D Box")
        if getattr(obs_space, "shape", None) is None or len(obs_space.shape) != 1:
            raise ValueError("env.single_observation_space must be a 1-D Box")
        mode = getattr(env, "metadata", {}).get("autoreset_mode")
        if mode is not None and str(getattr(mode, "value", mode)) != "SameStep":
            raise ValueError(f"env must use same-step autoreset, got {mode}")
        self.num_envs = int(env.num_envs)
        if config.num_envs != self.num_envs:
            log.info("config.num_envs=%d but env has %d envs: using the env's", config.num_envs,
                     self.num_envs)
            config.num_envs = self.num_envs
        self.obs_dim, self.action_dim = int(obs_space.shape[0]), int(space.shape[0])
        self.run_dir = Path(config.run_dir)
        self.ckpt_dir = self.run_dir / "checkpoints"
        if config.torch_threads > 0:
            torch.set_num_threads(config.torch_threads)
        if config.flush_denormals:  # this thread's: the one that runs the updates
            torch.set_flush_denormal(True)
        seed_everything(config.seed)
        self.agent = make_agent(config, self.obs_dim, self.action_dim, space.low, space.high,
                                self.num_envs)
        self.obs: np.ndarray | None = None
        self.ep_return = np.zeros(self.num_envs)
        self.ep_length = np.zeros(self.num_envs, np.int64)
        self.recent = collections.deque(maxlen=100)  # (return, length, outcome) of episodes
        self.best_eval: dict | None = None
        self.episodes = 0
        self.wall_time = 0.0
        # transitions of envs the env lost mid-step (info["kept_envs"]: a sim node that stopped
        # answering): asked for, never answered, not stored; env_steps counts the stored ones
        self.dropped_transitions = 0
        self._stop = False
        self._last_log = (0, time.perf_counter(), 0)  # (env_steps, time, updates)
        self._last_update_metrics: dict[str, float] = {}
        self._update_thread: UpdateThread | None = None  # config.update_thread, made on first use
        self.step_times = StepTimes()  # train.csv's time/<part>_ms columns

    # ------------------------------------------------------------------ public
    @property
    def env_steps(self) -> int:
        return int(self.agent.env_steps)

    def train(self, resume: bool | str | Path = False) -> dict:
        """Train up to config.total_steps env steps. resume=True continues from
        run_dir/checkpoints/last.pt when it exists; a path resumes from that file."""
        self.run_dir.mkdir(parents=True, exist_ok=True)
        if resume:
            path = self.ckpt_dir / "last.pt" if resume is True else Path(resume)
            if path.exists() or resume is not True:
                self.load(path)
        if self.obs is None:
            self.obs, _ = self.env.reset(seed=self.config.seed)
        # atomically: a Ctrl-C during the write (or on --resume) must not leave half a config
        write_text_atomically(self.run_dir / "config.json",
                              json.dumps(self.config.to_dict() | self.sections, indent=2))
        writer = MetricsWriter(self.run_dir, tensorboard=self.config.tensorboard, sinks=self.metrics_sinks,
                               purge_step=self.env_steps + 1 if resume else None)
        if resume and (dropped := writer.truncate_after(self.env_steps)):
            log.info("dropped %d CSV rows logged after the checkpoint's %d env steps", dropped, self.env_steps)
        old_handler = self._install_sigint()
        bar = _progress(self.config.progress, self.config.total_steps, self.env_steps)
        interrupted, stopped = False, None
        start = time.perf_counter()
        self._last_log = (self.env_steps, start, self.agent.num_updates)
        try:
            while self.env_steps < self.config.total_steps and not self._stop:
                prev = self.env_steps
                self.step()
                bar.update(self.env_steps - prev)
                self._periodic(prev, writer, bar)
            interrupted = self._stop
        except KeyboardInterrupt:  # no signal handler (not the main thread): best effort
            interrupted = True
        except TimeoutError as exc:  # the env stopped answering (RosVectorEnv: every sim node
            # partitioned away or gone): nothing of this step was stored, the learner's state is
            # that of its start, so the checkpoint resumes it (the env state as get_state gives it)
            interrupted, stopped = True, str(exc)
            log.error("%s: stopping at %d env steps", exc, self.env_steps)
        finally:
            self.wall_time += time.perf_counter() - start
            bar.close()
            self._restore_sigint(old_handler)
            if self._update_thread is not None:
                self._update_thread.close()
                self._update_thread = None
        if interrupted:
            log.warning("interrupted at %d env steps: saving checkpoints", self.env_steps)
        else:
            if self.eval_env is not None and self.config.eval_every > 0:
                self._evaluate(writer)
        self.save()
        writer.close()
        return {"env_steps": self.env_steps, "interrupted": interrupted, "stopped": stopped,
                "dropped_transitions": self.dropped_transitions,
                "episodes": self.episodes, "wall_time_s": self.wall_time,
                "best_eval": self.best_eval, "recent": self._recent_stats()}

    def step(self) -> dict[str, float]:
        """One vector step: planner query, act, env step, observe, update. An agent whose
        update reads only its replay buffer (agent.update_reads_replay_only: the SAC family)
        updates before this step's transition is stored, from the transitions up to the
        previous step: on an env with step_async/step_wait (RosVectorEnv) the update then runs
        while the sim nodes compute the step, and a planner_fn with request(env) is asked for
        the next state's plan before the update. Either env gets the same order of operations."""
        obs, times = self.obs, self.step_times
        if self.planner_fn is not None:
            u_dagger, h = times.timed("planner", self.planner_fn, self.planner_fn)(self.env)
            u_dagger = np.asarray(u_dagger, np.float32)
            h = np.asarray(h, bool)
            if u_dagger.shape != (self.num_envs, self.action_dim) or h.shape != (self.num_envs,):
                raise ValueError(f"planner_fn must return ({self.num_envs}, {self.action_dim}) "
                                 f"actions and ({self.num_envs},) flags, got {u_dagger.shape}, "
                                 f"{h.shape}")
            if not np.all(np.isfinite(u_dagger[h])):
                raise ValueError("planner_fn returned a non-finite action with h = 1")
            u_dagger = np.where(h[:, None], u_dagger, 0.0).astype(np.float32)
        else:
            u_dagger = np.zeros((self.num_envs, self.action_dim), np.float32)
            h = np.zeros(self.num_envs, bool)
        action = times.timed("act", self.agent.act)(obs, u_dagger, h)
        update = times.timed("update", self.agent.update)
        early = getattr(self.agent, "update_reads_replay_only", False)
        if early:
            step_async = getattr(self.env, "step_async", None)
            if step_async is not None:
                step_async(action)
                request = getattr(self.planner_fn, "request", None)
                if request is not None:  # the plan of s' is computed while we update
                    request(self.env)
                env_work = times.timed("env", self.env.step_wait)
            else:
                env_work = times.timed("env", lambda: self.env.step(action))
            if self.config.update_thread and step_async is None:  # in-process: update_thread.py
                if self._update_thread is None:
                    self._update_thread = UpdateThread(self.config.flush_denormals)
                metrics, step = self._update_thread.run(update, env_work)
            else:
                metrics = update()
                step = env_work()
        else:
            step = times.timed("env", self.env.step)(action)
        next_obs, reward, terminated, truncated, info = step
        kept = info.get("kept_envs")
        if kept is not None:  # envs lost in this step: only the others' transitions happened
            obs, action, u_dagger, h = obs[kept], np.asarray(action)[kept], u_dagger[kept], h[kept]
            self._drop_envs(kept)
        terminated, truncated = np.asarray(terminated, bool), np.asarray(truncated, bool)
        ended = terminated | truncated
        reward = np.asarray(reward, np.float32)
        self.agent.observe(TransitionBatch(
            obs=np.asarray(obs, np.float32), action=np.asarray(action, np.float32),
            reward=reward, next_obs=final_next_obs(np.asarray(next_obs, np.float32), info, ended),
            terminated=terminated, truncated=truncated, planner_action=u_dagger,
            planner_valid=h))
        if not early:
            metrics = update()
        if metrics:
            self._last_update_metrics = metrics
        self.ep_return += reward
        self.ep_length += 1
        if ended.any():
            self._record_episodes(ended, info)
            if self.planner_reset is not None:
                self.planner_reset(ended)
        self.obs = np.asarray(next_obs, np.float32)
        times.step_done()
        return metrics

    def _drop_envs(self, kept: np.ndarray) -> None:
        """Go on with the envs `kept` (a boolean mask over the current ones) only."""
        if not getattr(self.agent, "update_reads_replay_only", False):
            raise RuntimeError(f"{self.config.algo} cannot go on with fewer envs (its rollout has a "
                               "fixed width): resume the run once every sim node is back")
        lost = int((~kept).sum())
        self.dropped_transitions += lost
        self.ep_return, self.ep_length = self.ep_return[kept], self.ep_length[kept]
        self.num_envs = self.config.num_envs = int(kept.sum())
        log.warning("the env lost %d of its envs at %d env steps: %d transitions dropped (%d so far); "
                    "training goes on with %d envs", lost, self.env_steps, lost, self.dropped_transitions,
                    self.num_envs)

    # ------------------------------------------------------------------ checkpoints
    def save(self) -> None:
        """checkpoints/last.pt (resume) and policy_last.pt (deployable), atomically."""
        cfg = self.config.to_dict()
        save_checkpoint(self.ckpt_dir / "last.pt", self.agent, self._runner_state(), cfg)
        save_policy(self.ckpt_dir / "policy_last.pt", self.agent.actor, self._policy_meta(cfg))

    def _policy_meta(self, cfg: dict, **more) -> dict:
        """What the policy file records beside the weights: the run, its arena (the task's)."""
        arena = self.sections.get("task", {}).get("arena")
        if arena is None:  # an env of this project's arena: its own
            arena = getattr(self.eval_env if self.eval_env is not None else self.env, "arena", None)
        meta = {"algo": self.config.algo, "env_steps": self.env_steps, "config": cfg, **more}
        return meta if arena is None else meta | {"arena": arena}

    def load(self, path: str | Path) -> None:
        """Restore agent, RNGs, runner counters and (when supported) the env from `path`."""
        data = load_checkpoint(path, self.agent.device)
        restore_agent(self.agent, data, path)
        set_rng_states(data["rng"])
        r = data["runner"]
        try:
            self.ep_return = r["ep_return"].numpy().astype(np.float64)
            self.ep_length = r["ep_length"].numpy().astype(np.int64)
            self.recent = collections.deque((tuple(x) for x in r["recent"]), maxlen=100)
            self.best_eval = r["best_eval"]
            self.episodes = int(r["episodes"])
            self.wall_time = float(r["wall_time"])
            self._last_update_metrics = dict(r.get("last_update_metrics", {}))
            self.dropped_transitions = int(r.get("dropped_transitions", 0))
        except (KeyError, AttributeError, TypeError) as exc:
            raise CheckpointError(f"{path}: bad runner state: {exc}") from None
        set_planner = getattr(self.planner_fn, "set_state", None)
        if set_planner is not None:  # before the env: a sim node's restore republishes its step
            if r.get("planner_state") is None:
                log.warning("the checkpoint holds no planner state: the planner's warm starts start cold")
            elif set_planner(r["planner_state"]) is False:
                log.warning("the planner's warm starts were not all restored: resumed, not exactly")
        # set_state False: the env could not restore it (RosVectorEnv: a sim lost its state)
        if r.get("env_state") is not None and hasattr(self.env, "set_state") and \
                self.env.set_state(r["env_state"]) is not False:
            self.obs = r["obs"].numpy().astype(np.float32)
        else:
            log.warning("env has no get_state/set_state (or could not restore it): resetting it on resume")
            self.obs, _ = self.env.reset(seed=self.config.seed + self.env_steps)
            self.ep_return[:] = 0.0
            self.ep_length[:] = 0
            if self.planner_reset is not None:  # new episodes everywhere
                self.planner_reset(np.ones(self.num_envs, bool))
        log.info("resumed from %s at %d env steps", path, self.env_steps)

    def _runner_state(self) -> dict:
        env_state = self.env.get_state() if hasattr(self.env, "get_state") else None
        get_planner = getattr(self.planner_fn, "get_state", None)
        return {"obs": torch.from_numpy(np.asarray(self.obs, np.float32).copy()),
                "ep_return": torch.from_numpy(self.ep_return.copy()),
                "ep_length": torch.from_numpy(self.ep_length.copy()),
                "recent": [list(x) for x in self.recent], "best_eval": self.best_eval,
                "episodes": self.episodes, "wall_time": self.wall_time,
                "env_state": env_state, "planner_state": None if get_planner is None else get_planner(),
                "last_update_metrics": self._last_update_metrics,
                "dropped_transitions": self.dropped_transitions}

    # ------------------------------------------------------------------ logging / evaluation
    def _record_episodes(self, ended: np.ndarray, info: dict) -> None:
        outcome = np.asarray(info["outcome"]) if "outcome" in info else None
        for i in np.flatnonzero(ended):  # only at episode ends
            self.recent.append((float(self.ep_return[i]), int(self.ep_length[i]),
                                -1 if outcome is None else int(outcome[i])))
        self.episodes += int(ended.sum())
        self.ep_return[ended] = 0.0
        self.ep_length[ended] = 0

    def _recent_stats(self) -> dict[str, float]:
        if not self.recent:
            return {}
        arr = np.asarray(self.recent, dtype=np.float64)
        stats = {"episode/return": float(arr[:, 0].mean()),
                 "episode/length": float(arr[:, 1].mean())}
        if np.all(arr[:, 2] >= 0):
            stats["episode/success_rate"] = 100.0 * float(np.mean(arr[:, 2] == OUTCOME_SUCCESS))
            stats["episode/crash_rate"] = 100.0 * float(np.mean(
                (arr[:, 2] == OUTCOME_COLLISION) | (arr[:, 2] == OUTCOME_FALL)))
        return stats

    def _periodic(self, prev: int, writer: MetricsWriter, bar) -> None:
        c, now = self.config, self.env_steps
        crossed = lambda every: every > 0 and now // every > prev // every  # noqa: E731
        if crossed(c.log_every) or now >= c.total_steps:
            t_now = time.perf_counter()
            steps0, t0, updates0 = self._last_log
            dt = max(t_now - t0, 1e-9)
            row = dict(self._recent_stats())
            row.update(self._last_update_metrics)
            row.update(self.agent.train_metrics())
            row.update({"rate/env_steps_per_s": (now - steps0) / dt,
                        "rate/updates_per_s": (self.agent.num_updates - updates0) / dt,
                        "updates": float(self.agent.num_updates),
                        "episodes": float(self.episodes)})
            row.update(self.step_times.row())
            writer.write("train", now, row)
            self._last_log = (now, t_now, self.agent.num_updates)
            if "episode/return" in row:
                bar.set_postfix(ret=f"{row['episode/return']:.1f}",
                                succ=f"{row.get('episode/success_rate', float('nan')):.0f}")
        if self.eval_env is not None and crossed(c.eval_every) and now < c.total_steps:
            self._evaluate(writer)
        if crossed(c.checkpoint_every) and now < c.total_steps:
            self.save()

    def _evaluate(self, writer: MetricsWriter) -> dict:
        result = evaluate(lambda o: self.agent.policy_action(o, deterministic=True),
                          self.eval_env, self.config.eval_episodes, seed=self.config.seed + 10_000,
                          control_dt=self.config.control_dt, trajectories=self.on_evaluation is not None)
        summary = result.summary()
        if self.on_evaluation is not None:
            try:
                self.on_evaluation(self.env_steps, result)
            except Exception as exc:  # a picture must not end a training run
                log.warning("on_evaluation at %d env steps failed: %s", self.env_steps, exc)
        writer.write("eval", self.env_steps, summary)
        writer.flush()
        if better(self.best_eval, summary):
            self.best_eval = dict(summary, env_steps=self.env_steps)
            save_policy(self.ckpt_dir / "policy_best.pt", self.agent.actor,
                        self._policy_meta(self.config.to_dict(), eval=summary))
        log.info("eval at %d: %s", self.env_steps,
                 {k: round(v, 3) for k, v in summary.items() if not math.isnan(v)})
        return summary

    # ------------------------------------------------------------------ Ctrl-C
    def _install_sigint(self):
        self._stop = False
        if threading.current_thread() is not threading.main_thread():
            return None

        def handler(signum, frame):
            if self._stop:  # second Ctrl-C: give up immediately
                raise KeyboardInterrupt
            self._stop = True
        return signal.signal(signal.SIGINT, handler)

    def _restore_sigint(self, old) -> None:
        if old is not None:
            signal.signal(signal.SIGINT, old)


class _NoBar:
    def update(self, n): pass
    def set_postfix(self, **kw): pass
    def close(self): pass


def _progress(enabled: bool, total: int, initial: int):
    if not enabled:
        return _NoBar()
    try:
        from tqdm import tqdm
    except ImportError:
        return _NoBar()
    return tqdm(total=total, initial=initial, unit="step", dynamic_ncols=True)
