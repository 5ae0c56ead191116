"""Gymnasium vector env of the navigation task (Section VI-A/B), kinematic or MuJoCo backend.

Observation s_t = [x, y, x_goal, y_goal] (eq. sObs), float32; action u_t = body-frame (v_x, v_y)
in [-0.7, 0.7]^2 m/s (the agent's action bounds of Section VI-C). Obstacles and heading are not
in s_t: they are privileged (privileged(), eq. zObs), for the planner agent only.

Autoreset (Gymnasium 1.x, metadata["autoreset_mode"]), chosen with autoreset_mode=:
- SAME_STEP (the default; the learner's and the sim node's contract): when an env ends, the obs
  returned by step() is the first observation of its next episode; info["final_obs"] holds
  s_{t+1} of every env (a dense (B, 4) array, so rows of envs that did not end equal obs),
  info["_final_obs"] marks the envs that ended, and info["final_info"] / info["_final_info"]
  hold the ended episodes' info (outcome, episode_*, path_length, spawn) as SyncVectorEnv does.
- NEXT_STEP: the ending step returns s_{t+1}; the env's next step() starts its next episode
  instead of stepping it (obs its first observation, reward 0, not terminated or truncated).
  Gymnasium's vector observation wrappers need it (NormalizeObservation: only this mode;
  TransformObservation, DtypeObservation and the others: this or DISABLED).
- DISABLED: an env that ended stays ended until reset(options={"reset_mask": mask}) (the
  single env of navigation_env.py runs on this mode).
Seeding: reset(seed=k) reseeds the single generator (np_random) that draws spawns, obstacle
randomization and backend noise, so the same seed and actions give identical trajectories.
render_mode="rgb_array": render() returns one (H, W, 3) uint8 frame per env (render.py: the
top-down raster; on the MuJoCo backend its camera where an OpenGL platform is configured).
"""

from __future__ import annotations

import logging
import math
from dataclasses import replace
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv

from pripg_core.arena import Arena
from pripg_core.privileged import PrivilegedState
from pripg_core.task import ACTION_LIMIT, TIMEOUT, TaskConfig

from . import env_state
from .env_state import EnvStateError

logger = logging.getLogger(__name__)

RENDER_MODES = ("rgb_array",)
# info keys of an ended episode: final_info's in SAME_STEP mode, and the single env's on its last step
EPISODE_KEYS = ("outcome", "episode_return", "episode_length", "path_length", "spawn")


def autoreset_mode_of(value: AutoresetMode | str) -> AutoresetMode:
    """An AutoresetMode from itself or its value ("SameStep", "NextStep", "Disabled")."""
    try:
        return AutoresetMode(value)
    except ValueError:
        names = ", ".join(m.value for m in AutoresetMode)
        raise ValueError(f"autoreset_mode must be one of {names}, got {value!r}") from None


class NavigationVectorEnv(VectorEnv):
    """B navigation episodes stepped in lock-step on one backend."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": list(RENDER_MODES),
                "render_fps": 50}

    def __init__(self, backend: Any, config: TaskConfig, seed: int | None = None,
                 render_mode: str | None = None,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.SAME_STEP,
                 render_camera: str = "auto", render_width: int = 480) -> None:
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be None or one of {', '.join(RENDER_MODES)}, "
                             f"got {render_mode!r}")
        self.backend = backend
        self.config = config
        self.autoreset_mode = autoreset_mode_of(autoreset_mode)
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode,
                         "render_fps": round(1.0 / config.control_dt)}
        self.render_mode = render_mode
        self._renderer = None
        if render_mode is not None:
            from .render import ArenaRenderer

            self._renderer = ArenaRenderer(backend, config.arena, camera=render_camera,
                                           width=render_width)
        self.closed = False
        self.num_envs = int(backend.num_envs)
        self.single_observation_space = gym.spaces.Box(-np.inf, np.inf, (4,), np.float32)
        self.single_action_space = gym.spaces.Box(-ACTION_LIMIT, ACTION_LIMIT, (2,), np.float32)
        self.observation_space = gym.vector.utils.batch_space(
            self.single_observation_space, self.num_envs
        )
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self.arena: Arena = config.arena
        self.arenas: list[Arena] = [config.arena] * self.num_envs
        self._goal = np.asarray(config.arena.goal, dtype=np.float32)
        self._np_random = np.random.default_rng(seed)
        self._np_random_seed = seed
        b = self.num_envs
        self._return = np.zeros(b)
        self._length = np.zeros(b, dtype=np.int64)
        self._path = np.zeros(b)
        self._spawn = np.zeros((b, 2))
        self._pos = np.zeros((b, 2))
        # per-step info templates, copied (faster than np.full/np.zeros with a fill each step)
        self._nan_b, self._nan_b2 = np.full(b, np.nan), np.full((b, 2), np.nan)
        self._zero_i8, self._false = np.zeros(b, dtype=np.int8), np.zeros(b, dtype=bool)
        self._needs_reset = True
        self._ended = np.zeros(b, dtype=bool)  # NEXT_STEP / DISABLED: ended and not yet reset

    @property
    def _rng(self) -> np.random.Generator:
        """The env's generator, np_random (spawns, obstacles, backend noise)."""
        return self.np_random

    # ------------------------------------------------------------------------- helpers
    def _obs(self, pos: np.ndarray) -> np.ndarray:
        obs = np.empty((len(pos), 4), dtype=np.float32)
        obs[:, :2] = pos
        obs[:, 2:] = self._goal
        return obs

    def _reset_envs(self, index: np.ndarray, spawns: np.ndarray | None = None) -> None:
        """Start new episodes in envs `index`; spawns (len(index), 2) fixes their positions
        instead of drawing them (obstacles are still randomized when configured)."""
        cfg = self.config
        arenas = None
        fixed = spawns is not None
        spawns = np.array(spawns, dtype=np.float64) if fixed else np.empty((len(index), 2))
        if cfg.randomize_obstacles:
            arenas = [cfg.arena.randomized(self._rng, cfg.obstacle_jitter) for _ in index]
            for k, (i, a) in enumerate(zip(index.tolist(), arenas)):
                self.arenas[i] = a
                if not fixed:
                    spawns[k] = a.sample_spawns(self._rng, 1)[0]
        elif not fixed:
            spawns[:] = cfg.arena.sample_spawns(self._rng, len(index))
        yaws = np.full(len(index), cfg.arena.spawn_yaw)
        self.backend.reset_envs(index, spawns, yaws, self._rng, arenas)
        self._return[index] = 0.0
        self._length[index] = 0
        self._path[index] = 0.0
        self._spawn[index] = spawns

    # --------------------------------------------------------------------------- API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """options={"spawns": (B, 2) array}: fixed spawn positions for this reset (the same
        spawns for several policies); episodes after an autoreset draw theirs as usual.
        options={"reset_mask": (B,) bool array}: reset only those envs (Gymnasium's DISABLED
        autoreset convention; spawns then has one row per True)."""
        if seed is not None:
            self._np_random = np.random.default_rng(seed)
            self._np_random_seed = seed
        options = options or {}
        index = np.arange(self.num_envs)
        if options.get("reset_mask") is not None:
            mask = np.asarray(options["reset_mask"])
            if mask.shape != (self.num_envs,) or mask.dtype != np.bool_ or not mask.any():
                raise ValueError(f"options['reset_mask'] must be a bool array of shape ({self.num_envs},) "
                                 "with at least one True")
            if self._needs_reset and not mask.all():
                raise ValueError("the first reset() must reset every env (no reset_mask)")
            index = np.flatnonzero(mask)
        spawns = None if options.get("spawns") is None else \
            np.asarray(options["spawns"], dtype=np.float64)
        if spawns is not None and spawns.shape != (len(index), 2):
            raise ValueError(f"options['spawns'] must have shape ({len(index)}, 2), got {spawns.shape}")
        self._reset_envs(index, spawns)
        self._pos = self.backend.position()
        self._ended[index] = False
        self._needs_reset = False
        return self._obs(self._pos), {"spawn": self._spawn.copy()}

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if self._needs_reset:
            raise RuntimeError("call reset() before step()")
        u = np.asarray(actions, dtype=np.float64)
        if u.shape != (self.num_envs, 2):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2), got {u.shape}")
        if not math.isfinite(float(u.sum())):  # NaN or inf anywhere makes the sum non-finite
            raise ValueError("actions contain NaN or inf")
        u = np.minimum(np.maximum(u, -ACTION_LIMIT), ACTION_LIMIT)
        cfg = self.config
        mode = self.autoreset_mode
        restart = None  # NEXT_STEP: envs that ended last step start their next episode now
        if mode is not AutoresetMode.SAME_STEP and self._ended.any():
            if mode is AutoresetMode.DISABLED:
                raise RuntimeError(f"envs {np.flatnonzero(self._ended).tolist()} ended: reset them "
                                   "(reset(options={'reset_mask': mask})) before step()")
            restart = np.flatnonzero(self._ended)

        self.backend.step(u)
        pos, collided, fallen = self.backend.readings()
        if restart is not None:  # their step is discarded: new episodes from their spawns
            self._reset_envs(restart)
            pos = self.backend.position()
            collided[restart] = fallen[restart] = False
            self._pos[restart] = pos[restart]
        delta = pos - self._pos
        self._path += np.hypot(delta[:, 0], delta[:, 1])
        self._length += 1
        success = cfg.arena.at_goal(pos)  # the goal is never randomized
        b = self.num_envs
        reward = cfg.step_reward(u)
        ended = success | collided | fallen | (self._length >= cfg.t_max)
        if restart is not None:
            self._length[restart] = 0
            reward[restart] = 0.0
            success[restart] = ended[restart] = False
        any_ended = bool(ended.any())
        if any_ended:
            outcome = cfg.outcome(success, collided, fallen, self._length)
            truncated = outcome == TIMEOUT
            terminated = ended & ~truncated
            reward += cfg.terminal_reward(outcome)
        else:  # the common step: nothing ended (outcome RUNNING everywhere)
            outcome = self._zero_i8.copy()
            truncated = self._false.copy()
            terminated = self._false.copy()
        self._return += reward

        if mode is not AutoresetMode.SAME_STEP:
            return self._step_without_autoreset(pos, reward, terminated, truncated, outcome, ended)

        final_obs = self._obs(pos)
        ep_return = self._nan_b.copy()
        ep_length = np.zeros(b, dtype=np.int64)
        ep_path = self._nan_b.copy()
        ep_spawn = self._nan_b2.copy()
        if any_ended:
            ep_return[ended] = self._return[ended]
            ep_length[ended] = self._length[ended]
            ep_path[ended] = self._path[ended]
            ep_spawn[ended] = self._spawn[ended]
            self._reset_envs(np.flatnonzero(ended))
            pos = self.backend.position()
            obs = self._obs(pos)
        else:
            obs = final_obs.copy()
        # Every key is present on every step; episode_* and spawn are NaN/0 where not ended.
        info: dict[str, Any] = {"final_obs": final_obs, "outcome": outcome,
                                "episode_return": ep_return, "episode_length": ep_length,
                                "path_length": ep_path, "spawn": ep_spawn}
        info["ended"] = ended
        # Gymnasium's same-step keys: the mask of final_obs, and the ended episodes' info
        info["_final_obs"] = ended.copy()
        final_info: dict[str, Any] = {}
        if any_ended:
            for key in EPISODE_KEYS:
                final_info[key] = info[key].copy()
                final_info[f"_{key}"] = ended.copy()
        info["final_info"], info["_final_info"] = final_info, ended.copy()
        self._pos = pos
        return obs, reward.astype(np.float32), terminated, truncated, info

    def _step_without_autoreset(self, pos, reward, terminated, truncated, outcome, ended):
        """step()'s end in NEXT_STEP / DISABLED mode: obs is s_{t+1} of every env; the envs
        that ended are marked (restarted on the next step, or by a reset)."""
        b = self.num_envs
        info: dict[str, Any] = {"outcome": outcome, "ended": ended}
        ep_return, ep_length = self._nan_b.copy(), np.zeros(b, dtype=np.int64)
        ep_path, ep_spawn = self._nan_b.copy(), self._nan_b2.copy()
        if ended.any():
            ep_return[ended] = self._return[ended]
            ep_length[ended] = self._length[ended]
            ep_path[ended] = self._path[ended]
            ep_spawn[ended] = self._spawn[ended]
        info.update(episode_return=ep_return, episode_length=ep_length, path_length=ep_path,
                    spawn=ep_spawn)
        self._ended = ended.copy()
        self._pos = pos
        return self._obs(pos), reward.astype(np.float32), terminated, truncated, info

    def render(self) -> tuple[np.ndarray, ...] | None:
        """render_mode "rgb_array": one (H, W, 3) uint8 frame per env (a tuple, as Gymnasium's
        vector envs return); None without a render mode."""
        if self._renderer is None:
            return None
        return tuple(self._renderer.frame(i, self.arenas[i], None if self._needs_reset else self._pos[i])
                     for i in range(self.num_envs))

    def privileged(self) -> PrivilegedState:
        """z_t (position), yaw and the backend's full state of the CURRENT (post-reset) state."""
        return PrivilegedState(self.backend.position(), self.backend.yaw(),
                               self.backend.full_state())

    def observation(self) -> np.ndarray:
        """s_t of every env now (what the last step() or reset() returned as obs)."""
        return self._obs(self._pos)

    # ------------------------------------------------------------------- save / restore
    def snapshot(self) -> dict[str, Any]:
        """Everything the next steps depend on, as copies: the backend's robots, the episode
        counters (return, length, path, spawn, last position), the per-env obstacles when they
        are randomized, and the generator's state. restore() puts it back: the same actions
        then give the same trajectories as from the moment of the snapshot."""
        return {"num_envs": self.num_envs, "backend": type(self.backend).__name__,
                "rng": self._rng.bit_generator.state, "needs_reset": self._needs_reset,
                "ended": self._ended.copy(),
                "return": self._return.copy(), "length": self._length.copy(), "path": self._path.copy(),
                "spawn": self._spawn.copy(), "pos": self._pos.copy(),
                "obstacles": ([a.obstacle_centers() for a in self.arenas]
                              if self.config.randomize_obstacles else None),
                "robots": self.backend.snapshot()}

    def restore(self, snap: dict[str, Any]) -> None:
        """Put a snapshot() back (of an env with the same backend and number of envs)."""
        if snap.get("num_envs") != self.num_envs or snap.get("backend") != type(self.backend).__name__:
            raise EnvStateError(f"state of {snap.get('num_envs')} {snap.get('backend')} envs, this env has "
                                f"{self.num_envs} {type(self.backend).__name__}")
        if (snap["obstacles"] is None) == bool(self.config.randomize_obstacles):
            raise EnvStateError("state and env differ in obstacle randomization")
        try:
            b = self.num_envs
            arrays = {k: np.array(snap[k], dtype=d) for k, d in
                      (("return", np.float64), ("length", np.int64), ("path", np.float64),
                       ("spawn", np.float64), ("pos", np.float64))}
            if any(a.shape[:1] != (b,) for a in arrays.values()):
                raise EnvStateError(f"state arrays are not of {b} envs")
            self.backend.restore(snap["robots"], self._rng)
            self._rng.bit_generator.state = snap["rng"]
        except (KeyError, TypeError, ValueError) as exc:
            raise EnvStateError(f"inconsistent env state: {str(exc).splitlines()[0]}") from None
        self._return, self._length, self._path = arrays["return"], arrays["length"], arrays["path"]
        self._spawn, self._pos = arrays["spawn"], arrays["pos"]
        if snap["obstacles"] is not None:
            self.arenas = [replace(self.config.arena, obstacles=tuple(map(tuple, np.asarray(c).tolist())))
                           for c in snap["obstacles"]]
        self._needs_reset = bool(snap["needs_reset"])
        ended = np.array(snap.get("ended", np.zeros(self.num_envs, dtype=bool)), dtype=bool)
        self._ended = ended if ended.shape == (self.num_envs,) else np.zeros(self.num_envs, dtype=bool)

    def get_state(self) -> dict[str, Any]:
        """The snapshot packed as bytes (env_state.pack), plain data a checkpoint can hold."""
        return {"sim_state": env_state.pack(self.snapshot())}

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore get_state()'s result; EnvStateError if it does not fit this env."""
        self.restore(env_state.unpack(state["sim_state"]))

    def close(self, **kwargs: Any) -> None:
        if not self.closed:
            if self._renderer is not None:
                self._renderer.close()
            self.backend.close()
            self.closed = True


def make_vector_env(
    backend: str = "kinematic",
    num_envs: int = 1,
    seed: int | None = None,
    config: TaskConfig | None = None,
    render_mode: str | None = None,
    autoreset_mode: AutoresetMode | str = AutoresetMode.SAME_STEP,
    max_episode_steps: int | None = None,
    render_camera: str = "auto",
    render_width: int = 480,
    **backend_kwargs: Any,
) -> NavigationVectorEnv:
    """The navigation vector env on the "kinematic" or "mujoco" backend.

    max_episode_steps replaces TaskConfig.t_max (the timeout, a truncation); render_camera
    "auto" | "topdown" | "mujoco" (render.ArenaRenderer). backend_kwargs go to the backend
    (kinematic: fit=KinematicFit; mujoco: see go2_mujoco.Go2MujocoBackend).
    """
    config = config or TaskConfig()
    if max_episode_steps is not None:
        if int(max_episode_steps) < 1:
            raise ValueError(f"max_episode_steps must be >= 1, got {max_episode_steps}")
        config = replace(config, t_max=int(max_episode_steps))
    if int(num_envs) < 1:
        raise ValueError(f"num_envs must be >= 1, got {num_envs}")
    if backend == "kinematic":
        from .kinematic import KinematicBackend

        impl = KinematicBackend(int(num_envs), config, **backend_kwargs)
    elif backend == "mujoco":
        from .go2_mujoco import Go2MujocoBackend

        impl = Go2MujocoBackend(int(num_envs), config, **backend_kwargs)
    else:
        raise ValueError(f"backend must be 'kinematic' or 'mujoco', got {backend!r}")
    return NavigationVectorEnv(impl, config, seed=seed, render_mode=render_mode,
                               autoreset_mode=autoreset_mode, render_camera=render_camera,
                               render_width=render_width)


def make_mujoco_vector_env(num_envs: int = 1, **kwargs: Any) -> NavigationVectorEnv:
    """Vector entry point of PriPG/Go2Arena-v0 (the MuJoCo Go2 backend)."""
    return make_vector_env("mujoco", num_envs, **kwargs)


def make_kinematic_vector_env(num_envs: int = 1, **kwargs: Any) -> NavigationVectorEnv:
    """Vector entry point of PriPG/KinematicArena-v0 (the kinematic backend)."""
    return make_vector_env("kinematic", num_envs, **kwargs)
