"""SAC: squashed Gaussian actor, batched twin critics, temperature, Polyak, determinism."""

import math

import numpy as np
import pytest
import torch
from torch import distributions as D

from pripg_learner_node.config import RunConfig
from pripg_learner_node.networks import SquashedGaussianActor, TwinQCritic
from pripg_learner_node.replay import TransitionBatch
from pripg_learner_node.sac import SACAgent, resolve_device

torch.set_num_threads(1)  # small networks: threads only add overhead


def small_config(**sac):
    cfg = RunConfig(algo="sac")
    cfg.network.hidden_sizes = (32, 32)
    cfg.sac.batch_size = 64
    cfg.sac.learning_starts = 0
    cfg.sac.buffer_capacity = 2000
    for k, v in sac.items():
        setattr(cfg.sac, k, v)
    return cfg


def test_actor_respects_asymmetric_bounds_and_log_prob_is_exact():
    torch.manual_seed(0)
    low, high = [-1.0, 0.0], [3.0, 0.5]
    actor = SquashedGaussianActor(4, 2, low, high, (16,))
    obs = torch.randn(500, 4) * 3
    u, log_pi, mu = actor.sample(obs)
    assert torch.all(u >= torch.tensor(low)) and torch.all(u <= torch.tensor(high))
    torch.testing.assert_close(actor.act_deterministic(obs),
                               torch.tanh(mu) * torch.tensor([2.0, 0.25]) +
                               torch.tensor([1.0, 0.25]))
    # Reference density: Normal -> tanh -> affine, with torch.distributions.
    raw = torch.randn(500, 2) * 0.5
    mu, log_std = actor(obs)
    ref = D.TransformedDistribution(D.Normal(mu, log_std.exp()), [
        D.TanhTransform(), D.AffineTransform(torch.tensor([1.0, 0.25]), torch.tensor([2.0, 0.25]))])
    expected = ref.log_prob(actor.squash(raw)).sum(-1)
    got = actor._log_prob(raw, mu, log_std)
    torch.testing.assert_close(got, expected, atol=1e-3, rtol=1e-4)


def test_twin_critic_is_two_independent_mlps():
    torch.manual_seed(0)
    critic = TwinQCritic(4, 2, (16, 8))
    obs, act = torch.randn(5, 4), torch.randn(5, 2)
    q = critic(obs, act)
    assert q.shape == (2, 5)
    assert not torch.allclose(q[0], q[1])
    x = torch.cat([obs, act], -1)
    for j in range(2):
        h = x
        for i, (w, b) in enumerate(zip(critic.weights, critic.biases)):
            h = h @ w[j] + b[j]
            if i < len(critic.weights) - 1:
                h = torch.relu(h)
        torch.testing.assert_close(q[j], h.squeeze(-1))


def random_batch(rng, n=256, terminated=False):
    return TransitionBatch(rng.normal(size=(n, 4)).astype(np.float32),
                           rng.uniform(-1, 1, (n, 2)).astype(np.float32),
                           rng.normal(size=n).astype(np.float32),
                           rng.normal(size=(n, 4)).astype(np.float32),
                           np.full(n, terminated), np.zeros(n, bool),
                           np.zeros((n, 2), np.float32), np.zeros(n, bool))


def test_update_polyak_temperature_and_frozen_critic_in_actor_step():
    torch.manual_seed(0)
    agent = SACAgent(4, 2, [-1, -1], [1, 1], small_config(), "cpu", seed=0)
    assert agent.target_entropy == -2.0  # -dim(U)
    agent.observe(random_batch(np.random.default_rng(0)))
    target_before = [p.clone() for p in agent.critic_target.parameters()]
    alpha_before = agent.alpha
    m = agent.update()
    rho = agent.cfg.polyak
    for t0, t1, p in zip(target_before, agent.critic_target.parameters(),
                         agent.critic.parameters()):
        torch.testing.assert_close(t1, rho * t0 + (1 - rho) * p.detach())
    assert agent.alpha != alpha_before
    assert all(p.requires_grad for p in agent.critic.parameters())
    assert not any(p.requires_grad for p in agent.critic_target.parameters())
    assert all(math.isfinite(v) for v in m.values())
    assert m["loss/actor"] == m["loss/sac"]  # plain SAC: no extra term


def test_warmup_actions_are_uniform_random_in_bounds():
    agent = SACAgent(4, 2, [-0.7, -0.7], [0.7, 0.7], small_config(learning_starts=100), "cpu")
    u = agent.act(np.zeros((1000, 4), np.float32))
    assert np.all(np.abs(u) <= 0.7) and u.std() > 0.3
    assert agent.update() == {}
    with pytest.raises(ValueError):
        agent.act(np.zeros((3, 5), np.float32))


def test_same_seed_same_training():
    def run():
        torch.manual_seed(3)
        agent = SACAgent(4, 2, [-1, -1], [1, 1], small_config(), "cpu", seed=3)
        agent.observe(random_batch(np.random.default_rng(3)))
        for _ in range(5):
            agent.update()
        return agent.actor.state_dict()
    a, b = run(), run()
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0)


def test_sac_solves_a_one_step_bandit():
    # r = -10 ||u - target||^2, episodes of one step: the optimal deterministic action is target.
    torch.manual_seed(0)
    target = np.array([0.3, -0.5], np.float32)
    cfg = small_config(init_alpha=0.05, batch_size=128, lr=3e-3, learning_starts=1280)
    cfg.network.hidden_sizes = (64, 64)
    agent = SACAgent(4, 2, [-1, -1], [1, 1], cfg, "cpu", seed=0)
    obs = np.zeros((64, 4), np.float32)
    for _ in range(50):  # 20 vector steps of uniform warm-up, then 300 updates
        u = agent.act(obs)
        r = -10 * ((u - target) ** 2).sum(1)
        agent.observe(TransitionBatch(obs, u, r.astype(np.float32), obs, np.ones(64, bool),
                                      np.zeros(64, bool), np.zeros((64, 2), np.float32),
                                      np.zeros(64, bool)))
        for _ in range(10):
            agent.update()
    got = agent.act(obs[:1], deterministic=True)[0]
    np.testing.assert_allclose(got, target, atol=0.1)


def test_device_selection():
    assert resolve_device("cpu").type == "cpu"
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError):
            resolve_device("cuda")
