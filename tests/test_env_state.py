"""The navigation env's saved state (get_state / set_state, env_state.pack): a restored env steps
exactly as the original from the moment of the snapshot, on both backends; bad payloads are one
clear error."""

from __future__ import annotations

import numpy as np
import pytest

from pripg_core.task import TaskConfig
from pripg_sim_node.env_state import EnvStateError, pack, unpack
from pripg_sim_node.vector_env import make_vector_env


def _roll(env, actions):
    out = []
    for u in actions:
        obs, reward, terminated, truncated, info = env.step(u)
        out.append((obs, reward, terminated, truncated, info["final_obs"], info["outcome"],
                    info["episode_length"]))
    return out


def _assert_same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        for u, v in zip(x, y):
            np.testing.assert_array_equal(u, v)


@pytest.mark.parametrize("backend,randomize,envs,before,after", [
    ("kinematic", False, 4, 300, 300), ("kinematic", True, 4, 300, 300), ("mujoco", False, 2, 20, 25)])
def test_a_restored_env_continues_exactly(backend, randomize, envs, before, after):
    config = TaskConfig(randomize_obstacles=randomize, t_max=120)  # episodes end within the run
    rng = np.random.default_rng(3)
    actions = rng.uniform(-0.7, 0.7, size=(before + after, envs, 2))
    env = make_vector_env(backend, envs, seed=1, config=config)
    env.reset(seed=1)
    _roll(env, actions[:before])
    state = env.get_state()
    assert isinstance(state["sim_state"], bytes)
    expected = _roll(env, actions[before:])
    other = make_vector_env(backend, envs, seed=99, config=config)
    other.reset(seed=99)  # somewhere else entirely
    other.set_state(state)
    _assert_same(_roll(other, actions[before:]), expected)


def test_bad_states_are_one_line_errors():
    env = make_vector_env("kinematic", 3, seed=0)
    env.reset(seed=0)
    with pytest.raises(EnvStateError, match="not a packed env state"):
        env.set_state({"sim_state": b"PK\x03\x04 nothing"})
    with pytest.raises(EnvStateError, match="4 KinematicBackend envs, this env has 3"):
        four = make_vector_env("kinematic", 4, seed=0)
        four.reset(seed=0)
        env.set_state(four.get_state())
    with pytest.raises(EnvStateError, match="not a pripg-sim-state-v1"):
        unpack(_foreign())


def _foreign() -> bytes:
    import io

    buffer = io.BytesIO()
    np.savez(buffer, __plain__=np.frombuffer(b'{"format": "other"}', np.uint8))
    return buffer.getvalue()


def test_pack_round_trips_nested_plain_data():
    snap = {"a": np.arange(3.0), "b": {"c": [np.zeros((2, 2), np.int64), 5, None, 2**100], "d": "x"}, "e": True}
    back = unpack(pack(snap))
    np.testing.assert_array_equal(back["a"], snap["a"])
    np.testing.assert_array_equal(back["b"]["c"][0], snap["b"]["c"][0])
    assert back["b"]["c"][1:] == [5, None, 2**100] and back["b"]["d"] == "x" and back["e"] is True
