"""Checkpoints: policy file round trip, resume checkpoint round trip, bad files."""

import pickle

import numpy as np
import pytest
import torch

from pripg_learner_node.algorithms.p2p_sac import P2PSACAgent
from pripg_learner_node.config import RunConfig
from pripg_learner_node.modules.networks import SquashedGaussianActor
from pripg_learner_node.modules.policy_file import CheckpointError, load_policy, save_policy
from pripg_learner_node.runners.checkpoint import load_checkpoint, restore_agent, rng_states, save_checkpoint, set_rng_states
from pripg_learner_node.storage.replay import TransitionBatch

torch.set_num_threads(1)  # small networks: threads only add overhead


def test_policy_round_trip(tmp_path):
    torch.manual_seed(0)
    actor = SquashedGaussianActor(4, 2, [-0.7, -0.7], [0.7, 0.7], (256, 256))
    path = tmp_path / "policy.pt"
    save_policy(path, actor, {"algo": "p2p_sac", "env_steps": 123,
                              "config": RunConfig().to_dict()})
    raw = torch.load(path, weights_only=True)
    assert raw["format"] == "pripg-policy-v1"
    assert (raw["obs_dim"], raw["action_dim"], raw["hidden_sizes"], raw["activation"]) == \
        (4, 2, [256, 256], "relu")
    assert raw["action_low"] == pytest.approx([-0.7, -0.7])
    assert raw["action_high"] == pytest.approx([0.7, 0.7])
    assert (raw["algo"], raw["env_steps"]) == ("p2p_sac", 123)
    loaded, meta = load_policy(path)
    obs = torch.randn(10, 4)
    torch.testing.assert_close(loaded.act_deterministic(obs), actor.act_deterministic(obs))
    assert "actor" not in meta and meta["env_steps"] == 123
    assert [p.name for p in tmp_path.iterdir()] == ["policy.pt"]  # no temporary files left


def test_bad_policy_files(tmp_path):
    with pytest.raises(CheckpointError, match="not found"):
        load_policy(tmp_path / "missing.pt")
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"\x00garbage" * 10)
    with pytest.raises(CheckpointError):
        load_policy(corrupt)
    actor = SquashedGaussianActor(4, 2, [-0.7, -0.7], [0.7, 0.7], (16,))
    good = tmp_path / "good.pt"
    save_policy(good, actor, {"hidden_sizes": [16]})
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(good.read_bytes()[:200])
    with pytest.raises(CheckpointError):
        load_policy(truncated)
    data = torch.load(good, weights_only=True)
    data["hidden_sizes"] = [32]
    torch.save(data, tmp_path / "inconsistent.pt")
    with pytest.raises(CheckpointError, match="inconsistent"):
        load_policy(tmp_path / "inconsistent.pt")
    torch.save({"format": "something-else"}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not a"):
        load_policy(tmp_path / "other.pt")
    with open(tmp_path / "evil.pt", "wb") as f:  # arbitrary pickled object: refused
        pickle.dump({"format": "pripg-policy-v1", "x": pickle.PicklingError("x")}, f, protocol=2)
    with pytest.raises(CheckpointError):
        load_policy(tmp_path / "evil.pt")


def _agent(seed=0):
    cfg = RunConfig(algo="p2p_sac")
    cfg.network.hidden_sizes = (16, 16)
    cfg.sac.batch_size = 16
    cfg.sac.learning_starts = 0
    cfg.sac.buffer_capacity = 300
    cfg.p2p.planner_capacity = 100
    cfg.p2p.schedule.plateau_steps = 40
    return P2PSACAgent(4, 2, [-0.7] * 2, [0.7] * 2, cfg, "cpu", seed=seed)


def _fill(agent, rng, steps):
    for _ in range(steps):
        n = 8
        obs = rng.normal(size=(n, 4)).astype(np.float32)
        u = agent.act(obs, rng.uniform(-.5, .5, (n, 2)).astype(np.float32), rng.random(n) < .5)
        agent.observe(TransitionBatch(obs, u, rng.normal(size=n).astype(np.float32),
                                      obs + 0.1, rng.random(n) < 0.1, np.zeros(n, bool),
                                      rng.uniform(-.5, .5, (n, 2)).astype(np.float32),
                                      rng.random(n) < .5))
        agent.update()


def test_resume_checkpoint_round_trip_continues_identically(tmp_path):
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    agent = _agent()
    _fill(agent, rng, 8)  # crosses maturity (t = 64 > 40)
    path = tmp_path / "last.pt"
    save_checkpoint(path, agent, {"note": "runner state"}, {"algo": "p2p_sac"})
    torch.load(path, weights_only=True)  # plain types only
    state_rng = np.random.default_rng(1)
    torch_state = torch.get_rng_state()
    _fill(agent, state_rng, 3)
    expected = {k: v.clone() for k, v in agent.actor.state_dict().items()}

    other = _agent(seed=99)
    data = load_checkpoint(path)
    restore_agent(other, data, path)
    assert data["runner"] == {"note": "runner state"}
    assert other.schedule.t == 64 and other.maturity == 1
    assert len(other.buffer.planner_buffer) == 48 and len(other.buffer.online_buffer) == 16
    torch.set_rng_state(torch_state)
    _fill(other, np.random.default_rng(1), 3)
    for k, v in other.actor.state_dict().items():
        torch.testing.assert_close(v, expected[k], rtol=0, atol=0)


def test_rng_states_round_trip():
    import random
    state = rng_states()
    a = (random.random(), np.random.rand(), torch.rand(1).item())
    set_rng_states(state)
    assert (random.random(), np.random.rand(), torch.rand(1).item()) == a


def test_bad_resume_files(tmp_path):
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "none.pt")
    torch.save({"format": "pripg-resume-v1", "algo": "p2p_sac"}, tmp_path / "partial.pt")
    with pytest.raises(CheckpointError, match="lacks"):
        load_checkpoint(tmp_path / "partial.pt")
    agent = _agent()
    save_checkpoint(tmp_path / "a.pt", agent, {}, {})
    data = load_checkpoint(tmp_path / "a.pt")
    data["agent"]["actor"]["mean.weight"] = torch.zeros(3, 3)
    with pytest.raises(CheckpointError, match="inconsistent"):
        restore_agent(_agent(), data)
    data = load_checkpoint(tmp_path / "a.pt")
    data["algo"] = "sac"
    with pytest.raises(CheckpointError):
        restore_agent(_agent(), data)
