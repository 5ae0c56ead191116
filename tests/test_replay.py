"""Replay buffers: FIFO, write-once planner buffer, dual-buffer routing and eq. (MixedSampling)."""

import numpy as np
import pytest

from pripg_learner_node.storage.replay import DualReplayBuffer, ReplayBuffer, TransitionBatch


def batch(n, marker=0.0, start=0):
    idx = np.arange(start, start + n, dtype=np.float32)
    return TransitionBatch(
        obs=np.stack([idx] * 4, 1), action=np.stack([idx, -idx], 1) * 0.01,
        reward=np.full(n, marker, np.float32), next_obs=np.stack([idx + 1] * 4, 1),
        terminated=(np.arange(n) % 3 == 0), truncated=(np.arange(n) % 5 == 0),
        planner_action=np.stack([idx, idx], 1) * 0.001, planner_valid=(np.arange(n) % 2 == 0))


def test_fifo_overwrites_oldest():
    buf = ReplayBuffer(5, 4, 2)
    buf.add(batch(3, start=0))
    buf.add(batch(4, start=3))
    assert len(buf) == 5 and buf.full
    assert sorted(buf.data["obs"][:, 0].tolist()) == [2, 3, 4, 5, 6]


def test_fifo_batch_larger_than_capacity_keeps_last_rows():
    buf = ReplayBuffer(4, 4, 2)
    buf.add(batch(10))
    assert sorted(buf.data["obs"][:, 0].tolist()) == [6, 7, 8, 9]


def test_write_once_never_overwrites():
    buf = ReplayBuffer(4, 4, 2, write_once=True)
    assert buf.add(batch(3, start=0)) == 3
    assert buf.add(batch(3, start=3)) == 1  # only one free slot
    assert buf.add(batch(3, start=6)) == 0
    assert buf.data["obs"][:, 0].tolist() == [0, 1, 2, 3]


def test_augmented_tuple_is_stored_exactly():
    buf = ReplayBuffer(10, 4, 2)
    b = batch(6)
    buf.add(b)
    got = buf.gather(np.arange(6))
    for name in ("obs", "action", "reward", "next_obs", "planner_action"):
        np.testing.assert_array_equal(got[name], getattr(b, name))
    np.testing.assert_array_equal(got["terminated"], b.terminated.astype(np.float32))
    np.testing.assert_array_equal(got["truncated"], b.truncated.astype(np.float32))
    np.testing.assert_array_equal(got["planner_valid"], b.planner_valid.astype(np.float32))


def test_routing_by_maturity():
    dual = DualReplayBuffer(capacity=20, planner_capacity=8, obs_dim=4, action_dim=2)
    assert dual.add(batch(5, marker=1.0), mature=False) == (5, 0)
    # D_P full while still immature: the overflow goes to D_O, D_P is not overwritten.
    assert dual.add(batch(5, marker=1.0, start=5), mature=False) == (3, 2)
    before = dual.planner_buffer.data["obs"].copy()
    assert dual.add(batch(4, marker=2.0), mature=True) == (0, 4)
    np.testing.assert_array_equal(dual.planner_buffer.data["obs"], before)
    assert len(dual.planner_buffer) == 8 and len(dual.online_buffer) == 6
    assert dual.online_buffer.capacity == 12  # C - C_P


@pytest.mark.parametrize("batch_size", [256, 257, 1, 2])
def test_mixed_sampling_ratio(batch_size):
    dual = DualReplayBuffer(capacity=300, planner_capacity=100, obs_dim=4, action_dim=2)
    dual.add(batch(50, marker=1.0), mature=False)
    dual.add(batch(70, marker=2.0), mature=True)
    s = dual.sample(batch_size, np.random.default_rng(0))
    assert s["obs"].shape == (batch_size, 4)
    assert int((s["reward"] == 1.0).sum()) == batch_size // 2  # B_P = floor(B / 2)
    assert int((s["reward"] == 2.0).sum()) == batch_size - batch_size // 2


def test_sampling_from_one_buffer_when_other_is_empty():
    rng = np.random.default_rng(0)
    dual = DualReplayBuffer(capacity=300, planner_capacity=100, obs_dim=4, action_dim=2)
    with pytest.raises(ValueError):
        dual.sample(8, rng)
    dual.add(batch(10, marker=1.0), mature=False)
    assert np.all(dual.sample(64, rng)["reward"] == 1.0)
    only_online = DualReplayBuffer(capacity=300, planner_capacity=100, obs_dim=4, action_dim=2)
    only_online.add(batch(10, marker=2.0), mature=True)
    assert np.all(only_online.sample(64, rng)["reward"] == 2.0)


def test_sampling_is_uniform_within_a_buffer():
    buf = ReplayBuffer(10, 4, 2)
    buf.add(batch(10))
    counts = np.bincount(buf.sample(20_000, np.random.default_rng(1))["obs"][:, 0].astype(int),
                         minlength=10)
    assert counts.min() > 1700 and counts.max() < 2300


def test_bad_input_is_a_value_error():
    with pytest.raises(ValueError):
        DualReplayBuffer(capacity=10, planner_capacity=10, obs_dim=4, action_dim=2)
    b = batch(3)
    with pytest.raises(ValueError):
        TransitionBatch(b.obs, b.action, np.array([0.0, np.nan, 0.0]), b.next_obs, b.terminated,
                        b.truncated, b.planner_action, b.planner_valid)
    with pytest.raises(ValueError):
        TransitionBatch(b.obs, b.action[:2], b.reward, b.next_obs, b.terminated, b.truncated,
                        b.planner_action, b.planner_valid)


def test_state_dict_round_trip():
    dual = DualReplayBuffer(capacity=30, planner_capacity=10, obs_dim=4, action_dim=2)
    dual.add(batch(12, marker=1.0), mature=False)
    dual.add(batch(25, marker=2.0), mature=True)
    other = DualReplayBuffer(capacity=30, planner_capacity=10, obs_dim=4, action_dim=2)
    other.load_state_dict(dual.state_dict())
    for a, b in ((dual.planner_buffer, other.planner_buffer),
                 (dual.online_buffer, other.online_buffer)):
        assert (a.size, a.ptr) == (b.size, b.ptr)
        for k in a.data:
            np.testing.assert_array_equal(a.data[k][: a.size], b.data[k][: b.size])
    wrong = DualReplayBuffer(capacity=40, planner_capacity=10, obs_dim=4, action_dim=2)
    with pytest.raises(ValueError):
        wrong.load_state_dict(dual.state_dict())
