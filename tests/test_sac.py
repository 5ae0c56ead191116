"""SAC: squashed Gaussian actor, batched twin critics, temperature, Polyak, determinism; the
autograd update of sac.py against the paper's losses, and the fast updates against it."""

import copy
import math

import numpy as np
import pytest
import torch
from torch import distributions as D

from pripg_learner_node.algorithms.sac import SACAgent, resolve_device
from pripg_learner_node.config import RunConfig
from pripg_learner_node.modules.networks import SquashedGaussianActor, TwinQCritic
from pripg_learner_node.storage.replay import TransitionBatch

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
    # The reparameterized sample (SAC's path): same density at u~ = squash(mu + std noise).
    noise = torch.randn(500, 2)
    u, log_pi, std, tanh_raw = actor.sample_given_noise(mu, log_std, noise)
    raw = mu + log_std.exp() * noise
    torch.testing.assert_close(u, actor.squash(raw))
    torch.testing.assert_close(std, log_std.exp())
    torch.testing.assert_close(tanh_raw, torch.tanh(raw))
    torch.testing.assert_close(log_pi, actor._log_prob(raw, mu, log_std), atol=1e-4, rtol=1e-5)
    want = ref.log_prob(u).sum(-1)  # inverts u in float32: inexact (or nan) near a bound
    ok = (tanh_raw.abs() < 0.99).all(-1)
    assert ok.float().mean() > 0.5
    torch.testing.assert_close(log_pi[ok], want[ok], atol=1e-3, rtol=1e-4)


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


@pytest.mark.parametrize("kernel", ["autograd", "manual", "compiled"])
def test_update_polyak_temperature_and_frozen_critic_in_actor_step(kernel):
    torch.manual_seed(0)
    cfg = small_config()
    cfg.sac.update_kernel = kernel
    agent = SACAgent(4, 2, [-1, -1], [1, 1], cfg, "cpu", seed=0)
    assert agent.target_entropy == -2.0  # -dim(U)
    assert agent.update_kernel_in_use == kernel
    agent.observe(random_batch(np.random.default_rng(0)))
    with torch.no_grad():  # targets away from the critics: the Polyak step is then large
        for t in agent.critic_target.parameters():
            t.add_(0.1 * torch.randn_like(t))
    target_before = [p.clone() for p in agent.critic_target.parameters()]
    alpha_before = agent.alpha
    m = agent.update()
    rho = agent.cfg.polyak
    for t0, t1, p in zip(target_before, agent.critic_target.parameters(),
                         agent.critic.parameters()):
        torch.testing.assert_close(t1 - t0, (1 - rho) * (p.detach() - t0), rtol=1e-3,
                                   atol=1e-7)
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


# ---------------------------------------------------------------------- the three kernels
class _ExtraLossOnly(SACAgent):
    """A subclass with an extra actor loss but no closed-form gradient: the fast kernels run
    autograd over it at the head outputs (u~ and log pi here, not only mu)."""

    algo = "sac"

    def actor_extra_loss(self, batch, mu, action, log_pi, q_pi, alpha):
        loss = (action - batch["planner_action"]).pow(2).mean() + 0.01 * (log_pi * q_pi).mean()
        return loss, {"loss/custom": loss.detach()}


def _agent_for(kind, hidden=(64, 64), activation="relu", kernel="autograd"):
    from pripg_learner_node.algorithms.accel_sac import AccelSACAgent
    from pripg_learner_node.algorithms.p2p_sac import P2PSACAgent
    algo = kind.split("-")[0]
    cfg = RunConfig(algo={"custom": "sac", "p2p_own": "p2p_sac"}.get(algo, algo))
    cfg.sac.update_kernel = kernel
    cfg.network.hidden_sizes, cfg.network.activation = hidden, activation
    cfg.sac.batch_size, cfg.sac.learning_starts, cfg.sac.buffer_capacity = 128, 0, 2000
    low, high = [-1.0, 0.0], [3.0, 0.5]  # asymmetric: scale and bias matter
    if algo == "p2p_sac":
        cfg.p2p.planner_capacity = 1000
        cfg.p2p.schedule.plateau_steps = 0 if "mature" in kind.split("-") else 10_000
        cfg.p2p.gate_value = "q" if kind.endswith("-q") else "soft"
        agent = P2PSACAgent(4, 2, low, high, cfg, "cpu", seed=0)
    elif algo == "p2p_own":  # mature: the gate's critic forward in autograd too
        cfg.p2p.planner_capacity, cfg.p2p.schedule.plateau_steps = 1000, 0

        class OwnLoss(P2PSACAgent):  # not the anchor of the C code or the closed form
            def actor_extra_loss(self, batch, mu, action, log_pi, q_pi, alpha):
                loss, metrics = super().actor_extra_loss(batch, mu, action, log_pi, q_pi, alpha)
                return 2.0 * loss, metrics
        agent = OwnLoss(4, 2, low, high, cfg, "cpu", seed=0)
        assert agent.anchor_settings() is None
    elif algo == "accel_sac":
        cfg.accel.schedule.beta_0 = 0.0 if kind.endswith("beta0") else 10.0
        agent = AccelSACAgent(4, 2, low, high, cfg, "cpu", seed=0)
    else:
        agent = (_ExtraLossOnly if algo == "custom" else SACAgent)(4, 2, low, high, cfg, "cpu",
                                                                   seed=0)
    rng = np.random.default_rng(0)
    for _ in range(4):
        b = random_batch(rng, 128)
        b.action = rng.uniform(low, high, (128, 2)).astype(np.float32)
        b.planner_action = rng.uniform(low, high, (128, 2)).astype(np.float32)
        b.planner_valid = rng.random(128) < 0.7
        b.terminated = rng.random(128) < 0.2
        agent.observe(b)
    return agent


def _assert_grads_close(got, want, what):
    for i, (g, w) in enumerate(zip(got, want)):
        scale = float(w.abs().max()) + 1e-12
        torch.testing.assert_close(g, w, rtol=1e-5, atol=1e-5 * scale,
                                   msg=lambda m, i=i: f"{what}[{i}]: {m}")


def _normal_log_prob(x, mean, std):
    return -0.5 * ((x - mean) / std) ** 2 - torch.log(std) - 0.5 * math.log(2 * math.pi)


def test_autograd_update_computes_the_papers_losses():
    """sac.py's reference update: its losses, recomputed here from the networks' forward on
    the same noise with the paper's formulas (Section II-E, eqs. SACactor and L_alpha), and
    its Polyak step."""
    torch.manual_seed(0)
    agent = _agent_for("sac", kernel="autograd")
    for _ in range(3):
        agent.update()
    before = copy.deepcopy(agent)
    batch = agent.sample_batch()
    torch.manual_seed(1)
    m = agent.update_step(batch)
    torch.manual_seed(1)
    n = batch["obs"].shape[0]
    eps_next, eps = torch.randn(n, 2), torch.randn(n, 2)  # drawn in the order s', s
    scale, bias = before.actor.action_scale, before.actor.action_bias
    alpha = before.log_alpha.exp().detach()

    def sample(actor, obs, noise):  # u~ = scale tanh(mu + std eps) + bias and log pi(u~|s)
        mu, log_std = actor(obs)
        raw = mu + log_std.exp() * noise
        log_pi = (_normal_log_prob(raw, mu, log_std.exp())
                  - torch.log(scale * (1 - torch.tanh(raw) ** 2))).sum(-1)
        return scale * torch.tanh(raw) + bias, log_pi

    with torch.no_grad():
        u_next, log_pi_next = sample(before.actor, batch["next_obs"], eps_next)
        q_targ = torch.minimum(*before.critic_target(batch["next_obs"], u_next))
        y = batch["reward"] + 0.99 * (1 - batch["terminated"]) * (q_targ - alpha * log_pi_next)
        q1, q2 = before.critic(batch["obs"], batch["action"])
        u, log_pi = sample(before.actor, batch["obs"], eps)
        q_pi = torch.minimum(*agent.critic(batch["obs"], u))  # the critics after their step
    assert agent.cfg.gamma == 0.99
    want = {"loss/critic": ((q1 - y) ** 2).mean() + ((q2 - y) ** 2).mean(),
            "loss/sac": (alpha * log_pi - q_pi).mean(),
            "loss/alpha": (-alpha * (log_pi + agent.target_entropy)).mean(),
            "entropy": -log_pi.mean(), "q_mean": (q1.mean() + q2.mean()) / 2}
    for k, v in want.items():
        torch.testing.assert_close(torch.as_tensor(m[k]), v, rtol=1e-4, atol=1e-5, msg=k)
    assert m["loss/actor"] == m["loss/sac"]
    rho = agent.cfg.polyak
    for t0, t1, p in zip(before.critic_target.parameters(), agent.critic_target.parameters(),
                         agent.critic.parameters()):
        torch.testing.assert_close(t1, rho * t0 + (1 - rho) * p.detach())
    # every parameter took a step, with its own gradient
    for module in ("actor", "critic"):
        for p0, p1 in zip(getattr(before, module).parameters(),
                          getattr(agent, module).parameters()):
            assert not torch.equal(p0, p1)
    assert agent.log_alpha != before.log_alpha


@pytest.mark.parametrize("kernel", ["manual", "compiled"])
@pytest.mark.parametrize("kind,hidden,activation", [
    ("sac", (64, 64), "relu"), ("sac", (32, 48, 40), "tanh"), ("sac", (48,), "elu"),
    ("sac", (), "relu"),
    ("p2p_sac-immature", (64, 64), "relu"), ("p2p_sac-mature", (64, 64), "relu"),
    ("p2p_sac-mature-q", (64, 64), "relu"),
    ("accel_sac", (64, 64), "relu"), ("accel_sac-beta0", (64, 64), "relu"),
    ("custom", (64, 64), "relu"), ("p2p_own", (64, 64), "relu")])
def test_fast_update_matches_autograd(kind, hidden, activation, kernel):
    """One update of a fast kernel (fast/manual.py's hand-written backward, or fast/kernel.py's
    compiled one) == sac.py's autograd update: same start (after a few updates, so Adam's
    moments are not trivial), batch and noise; gradients of critic, actor and log_alpha, every
    metric (the subclass's too) and every parameter afterwards."""
    torch.manual_seed(0)
    agent = _agent_for(kind, hidden, activation, kernel)
    assert agent.update_kernel_in_use == kernel
    if kind.startswith("p2p_sac"):
        assert agent.maturity == (1 if "mature" in kind.split("-") else 0)
    # the extra loss by closed form (P2P-SAC's in C), or by autograd (the custom one)
    assert agent.has_actor_extra_grad == kind.startswith(("p2p_sac", "accel_sac"))
    for _ in range(3):
        agent.update()
    ref = copy.deepcopy(agent)
    batch = agent.sample_batch()
    assert batch["planner_valid"].sum() > 0
    torch.manual_seed(1)
    metrics = agent.update_step(batch)
    torch.manual_seed(1)
    want = ref.autograd_update(batch)
    for what in ("critic", "actor", "log_alpha"):
        assert len(agent.grads[what]) == len(ref.grads[what]) > 0, what
        _assert_grads_close(agent.grads[what], ref.grads[what], what)
    assert set(metrics) == set(want)
    for what, value in want.items():
        torch.testing.assert_close(torch.as_tensor(metrics[what], dtype=torch.float32),
                                   torch.as_tensor(value, dtype=torch.float32), rtol=1e-5,
                                   atol=1e-6, msg=what)
    if kind.startswith("p2p_sac"):
        assert float(metrics["loss/anchor"]) > 0
    if kind == "accel_sac":
        assert float(metrics["loss/pseudo_label"]) > 0
    for module in ("actor", "critic", "critic_target"):
        for (name, p), q in zip(getattr(agent, module).named_parameters(),
                                getattr(ref, module).parameters()):
            torch.testing.assert_close(p, q, rtol=1e-5, atol=1e-6, msg=f"{module}.{name}")
    torch.testing.assert_close(agent.log_alpha, ref.log_alpha)
