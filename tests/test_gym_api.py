"""The sim's Gymnasium ids as Gymnasium users meet them: gym.make, make_vec in every mode,
check_env, the vector autoreset conventions, Gymnasium's vector wrappers, rgb_array rendering,
and training loops (CleanRL's shape always; SB3's SAC where it is installed)."""

import os
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode
from gymnasium.wrappers.vector import (
    DtypeObservation,
    NormalizeObservation,
    RecordEpisodeStatistics,
    TransformObservation,
)

from pripg_core.task import ENV_IDS, Outcome
from pripg_sim_node.go2_assets import Go2AssetsError, find_go2_assets
from pripg_sim_node.render import GOAL, ROBOT, TopDown

KIN = "pripg_sim_node:" + ENV_IDS["kinematic"]
GO2 = "pripg_sim_node:" + ENV_IDS["mujoco"]


def _go2_available() -> bool:
    try:
        import mujoco  # noqa: F401
        import onnxruntime  # noqa: F401

        find_go2_assets()
        return True
    except (ImportError, Go2AssetsError):
        return False


needs_go2 = pytest.mark.skipif(not _go2_available(), reason="MuJoCo Go2 backend not installed")


def _check_env(env_id: str) -> None:
    with warnings.catch_warnings():
        # the observation box is unbounded (positions), which check_env only warns about
        warnings.filterwarnings("ignore", message=".*Box observation space m.*infinity.*")
        warnings.filterwarnings("ignore", message=".*rendering the top-down frame.*")
        env = gym.make(env_id)
        try:
            check_env(env.unwrapped)
        finally:
            env.close()


def test_check_env_kinematic():
    _check_env(KIN)


@needs_go2
def test_check_env_go2():
    _check_env(GO2)


def test_single_env_steps_the_vector_envs_model():
    """gym.make's env and make_vec's env of one robot give the same trajectory for a seed."""
    single = gym.make(KIN)
    vector = gym.make_vec(KIN, 1, vectorization_mode="vector_entry_point")
    obs_s, info_s = single.reset(seed=11)
    obs_v, info_v = vector.reset(seed=11)
    np.testing.assert_array_equal(obs_s, obs_v[0])
    np.testing.assert_array_equal(info_s["spawn"], info_v["spawn"][0])
    rng = np.random.default_rng(0)
    for _ in range(200):
        u = rng.uniform(-0.7, 0.7, 2).astype(np.float32)
        obs_s, r_s, term_s, trunc_s, _ = single.step(u)
        obs_v, r_v, term_v, trunc_v, _ = vector.step(u[None])
        np.testing.assert_array_equal(obs_s, obs_v[0])
        assert r_s == pytest.approx(float(r_v[0]), abs=0) and term_s == term_v[0]
        if term_s or trunc_s:
            break
    assert single.unwrapped.np_random is single.unwrapped.vector_env.np_random


@pytest.mark.parametrize("mode", ["sync", "async", "vector_entry_point"])
def test_make_vec_modes_step(mode):
    env = gym.make_vec(KIN, 3, vectorization_mode=mode, max_episode_steps=30)
    try:
        assert env.metadata["autoreset_mode"] in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)
        obs, _ = env.reset(seed=4)
        assert obs.shape == (3, 4) and obs.dtype == np.float32
        env.action_space.seed(0)
        done = np.zeros(3, bool)
        for _ in range(40):
            obs, reward, term, trunc, _ = env.step(env.action_space.sample())
            assert obs.shape == (3, 4) and reward.shape == (3,) and np.isfinite(reward).all()
            done |= term | trunc
        assert done.all()  # every env reached its 30-step timeout (or ended sooner)
    finally:
        env.close()


def test_same_step_conventions():
    """final_obs with its _final_obs mask and final_info, as SyncVectorEnv's same-step mode."""
    env = gym.make_vec(KIN, 2, max_episode_steps=5)
    assert env.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        prev = obs
        obs, _, term, trunc, info = env.step(np.full((2, 2), 0.3, np.float32))
        ended = term | trunc
        np.testing.assert_array_equal(info["_final_obs"], ended)
        np.testing.assert_array_equal(info["_final_info"], ended)
    assert ended.all() and trunc.all()
    fo = info["final_obs"]
    assert np.all(np.abs(fo[:, :2] - prev[:, :2]) < 0.05)  # s_{t+1}: one step from s_t
    assert not np.allclose(obs[:, :2], fo[:, :2])  # obs: the next episode's first observation
    final_info = info["final_info"]
    np.testing.assert_array_equal(final_info["episode_length"], [5, 5])
    np.testing.assert_array_equal(final_info["_episode_length"], [True, True])
    np.testing.assert_array_equal(final_info["outcome"], [Outcome.TIMEOUT] * 2)
    # Gymnasium's episode statistics agree with the env's own
    stats = RecordEpisodeStatistics(gym.make_vec(KIN, 2, max_episode_steps=5))
    stats.reset(seed=0)
    for _ in range(5):
        *_, info = stats.step(np.full((2, 2), 0.3, np.float32))
    np.testing.assert_array_equal(info["episode"]["l"], info["episode_length"])
    np.testing.assert_allclose(info["episode"]["r"], info["episode_return"], rtol=1e-5)


def test_next_step_and_disabled_autoreset():
    env = gym.make_vec(KIN, 2, max_episode_steps=3, autoreset_mode="NextStep")
    assert env.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    env.reset(seed=0)
    u = np.full((2, 2), 0.3, np.float32)
    for _ in range(3):
        obs, _, term, trunc, info = env.step(u)
    assert trunc.all() and "final_obs" not in info
    np.testing.assert_array_equal(info["episode_length"], [3, 3])
    last = obs
    obs, reward, term, trunc, info = env.step(u)  # the reset step: not stepped
    np.testing.assert_array_equal(reward, [0.0, 0.0])
    assert not (term | trunc).any() and not np.allclose(obs[:, :2], last[:, :2])
    obs2, *_ = env.step(u)
    assert np.all(np.abs(obs2[:, :2] - obs[:, :2]) < 0.05)  # the new episode's first step

    off = gym.make_vec(KIN, 2, max_episode_steps=2, autoreset_mode="Disabled")
    obs, _ = off.reset(seed=1)
    for _ in range(2):
        obs, *_ = off.step(u)
    with pytest.raises(RuntimeError, match="reset_mask"):
        off.step(u)
    again, _ = off.reset(options={"reset_mask": np.array([True, False])})
    np.testing.assert_array_equal(again[1], obs[1])  # env 1 untouched
    assert not np.array_equal(again[0], obs[0])
    with pytest.raises(ValueError, match="autoreset_mode must be one of"):
        gym.make_vec(KIN, 2, autoreset_mode="later")


def test_np_random_is_the_envs_generator():
    """The generator behind np_random draws the spawns: setting it is seeding."""
    env = gym.make_vec(KIN, 4)
    seeded, _ = env.reset(seed=9)
    assert env.np_random_seed == 9
    env.np_random = np.random.default_rng(9)
    again, _ = env.reset()
    np.testing.assert_array_equal(seeded, again)
    other, _ = env.reset(seed=10)
    assert not np.array_equal(seeded, other)


def test_gymnasium_vector_observation_wrappers():
    """NormalizeObservation, TransformObservation and DtypeObservation (they take NEXT_STEP or
    DISABLED autoreset) across episode ends."""
    make = lambda: gym.make_vec(KIN, 4, max_episode_steps=25, autoreset_mode="NextStep")  # noqa: E731
    norm = NormalizeObservation(make())
    norm.reset(seed=0)
    norm.action_space.seed(0)
    for _ in range(100):
        obs, *_ = norm.step(norm.action_space.sample())
    assert norm.obs_rms.count > 400 and np.all(np.abs(obs[:, :2]) < 5)

    relative = TransformObservation(make(), lambda o: o[:, 2:] - o[:, :2],  # goal - position
                                    single_observation_space=gym.spaces.Box(-np.inf, np.inf, (2,), np.float32))
    as64 = DtypeObservation(relative, np.float64)
    raw = make()
    obs, _ = as64.reset(seed=3)
    ref, _ = raw.reset(seed=3)
    u = np.full((4, 2), 0.2, np.float32)
    for _ in range(30):
        obs, *_ = as64.step(u)
        ref, *_ = raw.step(u)
    assert obs.dtype == np.float64 and obs.shape == (4, 2)
    np.testing.assert_allclose(obs, ref[:, 2:] - ref[:, :2], rtol=1e-6)


def test_render_rgb_array_topdown():
    env = gym.make(KIN, render_mode="rgb_array")
    arena = env.unwrapped.arena
    raster = TopDown(arena)

    def color(frame, x, y):
        return tuple(frame[raster.pixel(x, y)].tolist())

    first = env.unwrapped.render()  # before reset (OrderEnforcing refuses it): the arena alone
    assert first.shape == (raster.height, raster.width, 3) and first.dtype == np.uint8
    assert color(first, *arena.goal) == GOAL
    env.reset(seed=0, options={"spawn": (-0.65, -1.0)})
    frame = env.render()
    assert frame.shape == first.shape
    assert color(frame, -0.65 + 0.2, -1.0) == ROBOT and color(first, -0.65 + 0.2, -1.0) != ROBOT
    vec = gym.make_vec(KIN, 3, render_mode="rgb_array")
    vec.reset(seed=0)
    frames = vec.render()
    assert len(frames) == 3 and all(f.shape == first.shape and f.dtype == np.uint8 for f in frames)
    assert gym.make(KIN).unwrapped.render() is None


@needs_go2
def test_render_rgb_array_go2_mujoco_camera():
    """MuJoCo's camera where an EGL context can be made (a fresh process: MUJOCO_GL is read at
    import); skipped with the reason otherwise."""
    code = ("import gymnasium as gym, numpy as np\n"
            "from pripg_sim_node.render import RenderUnavailable\n"
            "try:\n"
            f"    env = gym.make({GO2!r}, render_mode='rgb_array', render_camera='mujoco')\n"
            "except RenderUnavailable as exc:\n"
            "    print('SKIP', exc); raise SystemExit(0)\n"
            "env.reset(seed=0)\n"
            "f = env.render()\n"
            "print('FRAME', f.shape, f.dtype, int(f.std() > 5))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         env={**os.environ, "MUJOCO_GL": "egl"})
    assert out.returncode == 0, out.stderr[-2000:]
    if "SKIP" in out.stdout:
        pytest.skip(out.stdout.split("SKIP", 1)[1].strip().splitlines()[0])
    assert "FRAME (619, 480, 3) uint8 1" in out.stdout, out.stdout


def test_cleanrl_style_loop_reports_episodes():
    """CleanRL's loop on Gymnasium's own API: SyncVectorEnv of gym.make envs with
    RecordEpisodeStatistics, same-step autoreset, real_next_obs from final_obs, a replay
    buffer, and a policy that improves on nothing but must see every episode end."""
    def make_env(seed):
        def thunk():
            env = gym.wrappers.RecordEpisodeStatistics(gym.make(KIN, max_episode_steps=100))
            env.action_space.seed(seed)
            return env
        return thunk

    envs = gym.vector.SyncVectorEnv([make_env(i) for i in range(4)],
                                    autoreset_mode=AutoresetMode.SAME_STEP)
    obs, _ = envs.reset(seed=1)
    buffer, episodes = [], []
    for _ in range(3000 // 4):
        actions = envs.action_space.sample()
        next_obs, rewards, term, trunc, infos = envs.step(actions)
        real_next_obs = next_obs.copy()
        if "final_info" in infos:
            done = infos["_final_info"]
            for i in np.flatnonzero(done):
                real_next_obs[i] = infos["final_obs"][i]
                episodes.append((float(infos["final_info"]["episode"]["r"][i]),
                                 int(infos["final_info"]["episode"]["l"][i]),
                                 int(infos["final_info"]["outcome"][i])))
        buffer.append((obs, actions, rewards, real_next_obs, term))
        obs = next_obs
    assert len(buffer) * 4 == 3000
    assert len(episodes) >= 4 * (750 // 100)  # each env ends at least every 100 of its 750 steps
    assert all(1 <= length <= 100 and np.isfinite(ret) for ret, length, _ in episodes)
    # each stored transition moves at most one control step (0.7 m/s * 0.02 s, and a reset
    # never leaks into s_{t+1})
    steps = np.concatenate([np.linalg.norm(n[:, :2] - o[:, :2], axis=1) for o, _, _, n, _ in buffer])
    assert steps.max() < 0.02


def test_sb3_sac_smoke():
    sb3 = pytest.importorskip("stable_baselines3", reason="stable-baselines3 not installed")
    env = gym.make(KIN, max_episode_steps=200)
    model = sb3.SAC("MlpPolicy", env, learning_starts=1000, batch_size=64, train_freq=10,
                    policy_kwargs={"net_arch": [32, 32]}, seed=0, device="cpu")
    model.learn(total_timesteps=2000)
    action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    assert action.shape == (2,) and np.all(np.abs(action) <= 0.7 + 1e-6)
    assert model.num_timesteps == 2000
