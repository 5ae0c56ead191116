"""P2P-SAC: eqs. (PlannerLogit), (ImitationLoss), (SoftValue)-(CompositeGate), (AnchorLoss),
(BehaviorSubstitution) and the agent's routing and update."""

import numpy as np
import pytest
import torch

from pripg_learner_node.algorithms.accel_sac import pseudo_label_loss
from pripg_learner_node.algorithms.p2p_sac import (
    P2PSACAgent,
    advantage_gate,
    anchor_loss,
    behavior_substitution,
    composite_gate,
    imitation_loss,
    planner_logit,
    sigmoid_gate,
)
from pripg_learner_node.config import RunConfig, validate
from pripg_learner_node.modules.networks import SquashedGaussianActor
from pripg_learner_node.runners.runner import AGENTS
from pripg_learner_node.storage.replay import TransitionBatch

LOW, HIGH = torch.tensor([-0.7, -0.7]), torch.tensor([0.7, 0.7])

torch.set_num_threads(1)  # small networks: threads only add overhead


def test_planner_logit_of_boundary_actions_is_finite():
    u = torch.tensor([[-0.7, 0.7], [0.7, -0.7], [-5.0, 5.0], [0.0, 0.0]])
    xi = planner_logit(u, LOW, HIGH, margin=1e-4)
    assert torch.all(torch.isfinite(xi))
    limit = float(np.arctanh(1 - 1e-4))
    assert xi[0].tolist() == pytest.approx([-limit, limit], rel=1e-4)
    assert xi[2].tolist() == pytest.approx([-limit, limit], rel=1e-4)  # clipped beyond bounds
    assert xi[3].tolist() == [0.0, 0.0]


def test_planner_logit_inverts_the_actor_squashing():
    actor = SquashedGaussianActor(4, 2, [-1.0, 0.0], [3.0, 0.5], (8,))
    u = torch.tensor([[-0.5, 0.1], [2.9, 0.45], [1.0, 0.25]])
    xi = planner_logit(u, torch.tensor([-1.0, 0.0]), torch.tensor([3.0, 0.5]))
    torch.testing.assert_close(actor.squash(xi), u, atol=1e-5, rtol=1e-5)
    with pytest.raises(ValueError):
        planner_logit(u, LOW, HIGH, margin=0.0)


def test_imitation_loss_is_mean_squared_logit_error():
    mu = torch.tensor([[1.0, -2.0]])
    xi = torch.tensor([[0.0, 1.0]])
    assert imitation_loss(mu, xi).item() == pytest.approx((1.0 + 9.0) / 2)


def test_gate_is_one_while_immature():
    q_dagger = torch.tensor([-1e3, 0.0, 5.0])
    q_pi = torch.tensor([1e3, 3.0, -5.0])
    log_pi = torch.tensor([0.1, -0.2, 0.3])
    gate = advantage_gate(q_dagger, q_pi, log_pi, torch.tensor(0.2), maturity=0)
    assert gate.tolist() == [1.0, 1.0, 1.0]


def test_mature_gate_is_sigmoid_of_planner_advantage_without_gradient():
    q_dagger = torch.tensor([1.0, 0.0, -2.0], requires_grad=True)
    q_pi = torch.tensor([0.5, 0.5, 0.5], requires_grad=True)
    log_pi = torch.tensor([-1.0, 0.0, 1.0])
    alpha, tau = torch.tensor(0.5), 2.0
    gate = advantage_gate(q_dagger, q_pi, log_pi, alpha, maturity=1, temperature=tau)
    value = q_pi.detach() - alpha * log_pi  # eq. (SoftValue)
    expected = torch.sigmoid((q_dagger.detach() - value) / tau)  # eqs. (PlannerAdvantage, Gate)
    torch.testing.assert_close(gate, expected)
    assert not gate.requires_grad  # stop-gradient
    assert composite_gate(torch.tensor(0.3), 0).item() == 1.0
    assert composite_gate(torch.tensor(0.3), 1).item() == pytest.approx(0.3)
    with pytest.raises(ValueError):
        sigmoid_gate(torch.tensor(0.0), temperature=0.0)


def test_gate_value_q_drops_the_entropy_term_as_the_authors_code():
    """p2p.gate_value "q": A = min_j Q_j(s, u_dagger) - min_j Q_j(s, u~) (the authors' code),
    "soft": against eq. (SoftValue); they differ exactly by alpha log pi inside the sigmoid."""
    q_dagger, q_pi = torch.tensor([1.0, 0.0, -2.0]), torch.tensor([0.5, 0.5, 0.5])
    log_pi, alpha = torch.tensor([-1.0, 0.0, 1.0]), torch.tensor(0.5)
    q_gate = advantage_gate(q_dagger, q_pi, log_pi, alpha, maturity=1, value="q")
    torch.testing.assert_close(q_gate, torch.sigmoid(q_dagger - q_pi))
    soft = advantage_gate(q_dagger, q_pi, log_pi, alpha, maturity=1, value="soft")
    torch.testing.assert_close(soft, torch.sigmoid(q_dagger - q_pi + alpha * log_pi))
    assert advantage_gate(q_dagger, q_pi, log_pi, alpha, maturity=0, value="q").tolist() == [1.0] * 3
    with pytest.raises(ValueError):
        advantage_gate(q_dagger, q_pi, log_pi, alpha, maturity=1, value="v")
    cfg = RunConfig(algo="p2p_sac")
    cfg.p2p.gate_value = "advantage"
    with pytest.raises(ValueError, match="gate_value"):
        validate(cfg)


def test_anchor_gradient_does_not_vanish_at_large_logits():
    # Planner near the lower bound, actor saturated at the upper one (large logit).
    mu = torch.full((1, 2), 6.0, requires_grad=True)
    u_dagger = torch.tensor([[-0.69, -0.69]])
    h, gate, beta = torch.ones(1), torch.ones(1), 10.0
    xi = planner_logit(u_dagger, LOW, HIGH)
    (g_logit,) = torch.autograd.grad(anchor_loss(mu, xi, gate, h, beta), mu)
    actor = SquashedGaussianActor(4, 2, LOW, HIGH, (8,))
    (g_output,) = torch.autograd.grad(pseudo_label_loss(actor.squash(mu), u_dagger, h, beta), mu)
    # logit space: beta (2/p)(mu - xi) per component, bounded away from zero
    torch.testing.assert_close(g_logit, beta * 2.0 / 2 * (mu - xi).detach())
    assert g_logit.abs().min() > 10.0
    assert g_output.abs().max() < 1e-2 * g_logit.abs().min()  # output space: ~(1 - tanh^2)


def test_h_zero_transitions_carry_no_anchor():
    mu = torch.randn(4, 2, requires_grad=True)
    xi = torch.randn(4, 2)
    loss = anchor_loss(mu, xi, torch.ones(4), torch.zeros(4), beta=10.0)
    assert loss.item() == 0.0
    (g,) = torch.autograd.grad(loss, mu)
    assert torch.all(g == 0)
    h = torch.tensor([1.0, 0.0, 1.0, 0.0])
    (g,) = torch.autograd.grad(anchor_loss(mu, xi, torch.ones(4), h, 10.0), mu)
    assert torch.all(g[1] == 0) and torch.all(g[3] == 0) and torch.any(g[0] != 0)


def test_behavior_substitution():
    pi = np.zeros((3, 2), np.float32)
    planner = np.ones((3, 2), np.float32)
    h = np.array([True, False, True])
    np.testing.assert_array_equal(behavior_substitution(pi, planner, h, maturity=0)[:, 0],
                                  [1.0, 0.0, 1.0])
    np.testing.assert_array_equal(behavior_substitution(pi, planner, h, maturity=1), pi)
    np.testing.assert_array_equal(behavior_substitution(pi, None, None, maturity=0), pi)


def _agent(plateau=64):
    cfg = RunConfig(algo="p2p_sac")
    cfg.network.hidden_sizes = (32, 32)
    cfg.sac.batch_size = 32
    cfg.sac.learning_starts = 0
    cfg.sac.buffer_capacity = 1000
    cfg.p2p.planner_capacity = 500
    cfg.p2p.schedule.plateau_steps = plateau
    return P2PSACAgent(4, 2, [-0.7] * 2, [0.7] * 2, cfg, "cpu", seed=0)


def _step(agent, rng, n=16):
    obs = rng.normal(size=(n, 4)).astype(np.float32)
    u_dagger = rng.uniform(-0.5, 0.5, (n, 2)).astype(np.float32)
    h = rng.random(n) < 0.75
    u = agent.act(obs, u_dagger, h)
    agent.observe(TransitionBatch(obs, u, rng.normal(size=n).astype(np.float32),
                                  rng.normal(size=(n, 4)).astype(np.float32), np.zeros(n, bool),
                                  np.zeros(n, bool), u_dagger, h))
    return u, u_dagger, h


def test_agent_substitutes_and_routes_by_maturity():
    torch.manual_seed(0)
    agent, rng = _agent(plateau=64), np.random.default_rng(0)
    for _ in range(4):  # t = 0, 16, 32, 48: plateau
        u, u_dagger, h = _step(agent, rng)
        np.testing.assert_array_equal(u[h], u_dagger[h])
        assert np.all(np.abs(u[~h]) <= 0.7)
    u, u_dagger, h = _step(agent, rng)  # t = 64 = T_p: still immature
    np.testing.assert_array_equal(u[h], u_dagger[h])
    assert len(agent.buffer.planner_buffer) == 80 and len(agent.buffer.online_buffer) == 0
    assert agent.maturity == 1  # t = 80 > T_p
    u, u_dagger, h = _step(agent, rng)
    assert not np.any(np.all(u[h] == u_dagger[h], axis=1))  # own actions now
    assert len(agent.buffer.planner_buffer) == 80 and len(agent.buffer.online_buffer) == 16


@pytest.mark.parametrize("algo", ["p2p_sac", "accel_sac"])
@pytest.mark.parametrize("learning", [False, True])
def test_act_where_the_planner_replaces_every_action_draws_the_same_noise(algo, learning):
    """act() skips pi's forward pass where u_dagger replaces every action, but makes the draws
    of a full act: the actions and everything drawn after them stay those of a seeded run."""
    cfg = RunConfig(algo=algo)  # default sizes: the compiled act where it is built
    cfg.sac.learning_starts = 0 if learning else 10**6
    cfg.accel.substitute_during_plateau = True
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(8, 4)).astype(np.float32)
    u_dagger = rng.uniform(-0.5, 0.5, (8, 2)).astype(np.float32)
    every, some = np.ones(8, bool), np.arange(8) != 5
    outputs = []
    for skip in (True, False):
        torch.manual_seed(1)  # the weights, then the noise, as a seeded run
        agent = AGENTS[algo](4, 2, [-0.7] * 2, [0.7] * 2, cfg, "cpu", seed=3)
        assert agent.replaces_every_action(u_dagger, every)
        assert not agent.replaces_every_action(u_dagger, some)
        assert not agent.replaces_every_action(None, None)
        # the old act: pi's sample, then eq. (BehaviorSubstitution)
        first = agent.act(obs, u_dagger, every) if skip else \
            agent.substitute(agent.policy_action(obs), u_dagger, every)
        outputs.append((first, agent.act(obs, u_dagger, some), torch.rand(3)))
    (a1, a2, ta), (b1, b2, tb) = outputs
    np.testing.assert_array_equal(a1, u_dagger)
    np.testing.assert_array_equal(a1, b1)
    np.testing.assert_array_equal(a2, b2)  # env 5 is pi's own sample: the same draw in both
    assert torch.equal(ta, tb)


def test_agent_update_logs_gate_and_uses_anchor():
    torch.manual_seed(0)
    agent, rng = _agent(plateau=10_000), np.random.default_rng(1)
    for _ in range(4):
        _step(agent, rng)
    m = agent.update()
    assert m["gate/mean"] == 1.0  # immature: G = 1
    assert m["loss/anchor"] > 0.0
    assert m["loss/actor"] == pytest.approx(m["loss/sac"] + m["loss/anchor"], rel=1e-5)
    mature = _agent(plateau=0)
    for _ in range(4):
        _step(mature, rng)
    m = mature.update()
    assert 0.0 < m["gate/mean"] < 1.0
    assert all(np.isfinite(v) for v in m.values())


def test_anchor_pulls_policy_mean_to_planner_logit():
    torch.manual_seed(0)
    agent = _agent(plateau=10_000)
    agent.cfg.lr = 1e-3
    obs = np.tile(np.array([[0.5, -0.5, 0.0, 2.8]], np.float32), (64, 1))
    u_dagger = np.tile(np.array([[0.69, -0.69]], np.float32), (64, 1))  # near the bound
    agent.observe(TransitionBatch(obs, u_dagger, np.zeros(64, np.float32), obs,
                                  np.ones(64, bool), np.zeros(64, bool), u_dagger,
                                  np.ones(64, bool)))
    for _ in range(300):
        agent.update()
    got = agent.policy_action(obs[:1], deterministic=True)[0]
    assert got[0] > 0.6 and got[1] < -0.6
