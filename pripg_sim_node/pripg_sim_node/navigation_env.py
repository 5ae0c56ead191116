"""One navigation episode as a gymnasium.Env: the entry point of the sim's Gymnasium ids.

`gym.make("pripg_sim_node:PriPG/KinematicArena-v0")` (or Go2Arena-v0) builds this env, and
`gym.make_vec(id, n, vectorization_mode="sync" | "async")` runs n of them in Gymnasium's own
vector envs. It is the vector env of vector_env.py with one env and autoreset DISABLED, so both
step the same model: s_t = [x, y, x_goal, y_goal] (eq. sObs), u_t = body-frame (v_x, v_y) in
[-0.7, 0.7]^2 m/s, the reward and outcome of Section VI-B. np_random is that vector env's
generator (reset(seed=k) reseeds it). info carries "outcome" (pripg_core.task.Outcome, 0 while
running) on every step and, on the step an episode ends, "episode_return", "episode_length",
"path_length" and "spawn"; reset's info has "spawn". options={"spawn": (x, y)} fixes the
spawn of one reset. privileged() gives z_t, yaw and the backend state (eq. zObs), which the
observation leaves out.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

from .vector_env import EPISODE_KEYS, RENDER_MODES, NavigationVectorEnv, make_vector_env


class NavigationEnv(gym.Env):
    """The navigation task, one robot, on the "kinematic" or "mujoco" backend."""

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 50}

    def __init__(self, backend: str = "kinematic", render_mode: str | None = None,
                 **kwargs: Any) -> None:
        """kwargs go to vector_env.make_vector_env (config=TaskConfig, seed, render_camera,
        the backend's own); num_envs and autoreset_mode are this env's."""
        for key in ("num_envs", "autoreset_mode"):
            if key in kwargs:
                raise ValueError(f"{key} is not an argument of the single env "
                                 "(gymnasium.make_vec makes several)")
        self.vector_env: NavigationVectorEnv = make_vector_env(
            backend, 1, render_mode=render_mode, autoreset_mode=AutoresetMode.DISABLED, **kwargs)
        self.metadata = {**type(self).metadata,
                         "render_fps": self.vector_env.metadata["render_fps"]}
        self.render_mode = render_mode
        self.observation_space = self.vector_env.single_observation_space
        self.action_space = self.vector_env.single_action_space
        self.config = self.vector_env.config

    # np_random is the vector env's generator: the one that draws spawns and backend noise
    @property
    def _np_random(self) -> np.random.Generator | None:
        return self.vector_env._np_random

    @_np_random.setter
    def _np_random(self, value: np.random.Generator | None) -> None:
        self.vector_env._np_random = value

    @property
    def _np_random_seed(self) -> int | None:
        return self.vector_env._np_random_seed

    @_np_random_seed.setter
    def _np_random_seed(self, value: int | None) -> None:
        self.vector_env._np_random_seed = value

    @property
    def arena(self):
        """The arena of the current episode (its own cylinders when they are randomized)."""
        return self.vector_env.arenas[0]

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        vector_options = None
        if options and options.get("spawn") is not None:
            spawn = np.asarray(options["spawn"], dtype=np.float64)
            if spawn.shape != (2,):
                raise ValueError(f"options['spawn'] must be (x, y), got shape {spawn.shape}")
            vector_options = {"spawns": spawn[None]}
        obs, info = self.vector_env.reset(seed=seed, options=vector_options)
        return obs[0], {"spawn": info["spawn"][0]}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        u = np.asarray(action, dtype=np.float64)
        if u.shape != (2,):
            raise ValueError(f"action must have shape (2,), got {u.shape}")
        obs, reward, terminated, truncated, vinfo = self.vector_env.step(u[None])
        info: dict[str, Any] = {"outcome": int(vinfo["outcome"][0])}
        if vinfo["ended"][0]:
            for key in EPISODE_KEYS[1:]:
                value = vinfo[key][0]
                info[key] = value.copy() if isinstance(value, np.ndarray) else value.item()
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), info

    def render(self) -> np.ndarray | None:
        """render_mode "rgb_array": the (H, W, 3) uint8 frame of the robot in its arena."""
        frames = self.vector_env.render()
        return None if frames is None else frames[0]

    def privileged(self):
        """z_t, yaw and the backend's state now (pripg_core.privileged.PrivilegedState, one env)."""
        return self.vector_env.privileged()

    def close(self) -> None:
        self.vector_env.close()


def make_kinematic_env(**kwargs: Any) -> NavigationEnv:
    """Entry point of PriPG/KinematicArena-v0 (the kinematic backend)."""
    return NavigationEnv("kinematic", **kwargs)


def make_mujoco_env(**kwargs: Any) -> NavigationEnv:
    """Entry point of PriPG/Go2Arena-v0 (the MuJoCo Go2 backend)."""
    return NavigationEnv("mujoco", **kwargs)


# gymnasium.make reads the creator's render modes from its metadata
make_kinematic_env.metadata = make_mujoco_env.metadata = NavigationEnv.metadata  # type: ignore[attr-defined]
