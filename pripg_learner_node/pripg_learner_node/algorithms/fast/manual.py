"""sac.py's update with hand-written gradients: no autograd graph over the networks.

SACConfig.update_kernel "manual" (and "auto" where the compiled kernel does not apply, e.g. on
CUDA). The same update as SACAgent.autograd_update (sac.py), the same noise draws, results to
float32 rounding (tests/test_sac.py checks one update of every algorithm against it). It runs
under torch.no_grad() with hand-written backward passes (networks.py has the per-layer rules)
into preallocated gradient buffers and activation workspaces, Adam as one fused kernel per
step (adam.py) and the Polyak step as one torch._foreach_lerp_. The gradients, with B the
batch size and u~ = scale tanh(raw) + bias, raw = mu + exp(log_std) eps (eps fixed, drawn as
torch.randn in the order s', s):

    critic step:  dL_Q/dq_j = 2 (q_j - y) / B, back through both critics to their parameters
                  (no gradient w.r.t. the batch)
    actor step:   dL_pi/d log pi = alpha / B,  dL_pi/d q_pi = -1 / B,  q_pi = min_j Q_j: the
                  gradient goes to the critic that is the minimum (torch's min subgradient),
                  through it (updated, frozen: no critic weight gradients) down to the action
                  only, then through the squashed sample (SquashedGaussianActor.sample_jacobian:
                  du~/draw = scale (1 - tanh^2 raw), dlog pi/draw = 2 tanh raw, draw/dmu = 1,
                  draw/dlog_std = std eps, dlog pi/dlog_std = -1 direct, dlog_std/dz = c (1 -
                  tanh^2 z) for the log_std head's pre-activation z) and the heads and trunk
    temperature:  dL_alpha/d log_alpha = -alpha (E[log pi] + H_bar) = L_alpha itself

A subclass's extra actor loss (P2P-SAC's anchor, Accelerated SAC's pseudo-label loss) adds
its closed-form dL/dmu (actor_extra_grad) to the actor step's. Without one, actor_extra_loss gets
mu, u~, log pi and q_pi as tensors of a small autograd graph: mu and z are leaves, and
(u~, log pi, q_pi) come from one autograd.Function whose backward is the manual one above, so
autograd only runs over the loss terms at the head outputs; its d/d(mu, z) then goes through
the actor's manual backward. Plain SAC (no extra term) skips autograd altogether. The actor
forward for s' (target) and s (actor step) is one pass over both (the actor does not change
between them).
"""

from __future__ import annotations

import torch

from pripg_learner_node.modules.networks import ActorGrads, ActorWorkspace, CriticGrads, CriticWorkspace


class ManualSACUpdate:
    """The hand-written update of one SACAgent; step(batch) -> metrics, grads: the gradients
    the last step applied (critic, actor, log_alpha; in the optimizers' parameter order)."""

    name = "manual"

    def __init__(self, agent) -> None:
        self.agent = agent
        # Gradient buffers, reused by every update.
        self.critic_grads = CriticGrads(agent.critic)
        self.actor_grads = ActorGrads(agent.actor)
        self.grads = {"critic": self.critic_grads.grads, "actor": self.actor_grads.grads,
                      "log_alpha": []}
        self._critic_params = list(agent.critic.parameters())
        self._target_params = list(agent.critic_target.parameters())
        self._workspaces: dict[int, tuple[ActorWorkspace, CriticWorkspace]] = {}

    def bound(self, agent) -> bool:
        """Still this agent's update (see kernel.CompiledSACUpdate.bound)."""
        return agent is self.agent

    @torch.no_grad()
    def step(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor | float]:
        """One update (critic, actor, temperature, Polyak); the metrics of autograd_update."""
        agent = self.agent
        obs, action, reward = batch["obs"], batch["action"], batch["reward"]
        next_obs, terminated = batch["next_obs"], batch["terminated"]
        n, p = obs.shape[0], agent.action_dim
        actor, critic = agent.actor, agent.critic
        alpha = agent.log_alpha.exp()
        if n not in self._workspaces:
            self._workspaces[n] = (ActorWorkspace(actor, 2 * n, n), CriticWorkspace(critic, n))
        actor_ws, critic_ws = self._workspaces[n]  # critic_ws: target, critic step, actor step

        # One actor forward for s' (the target) and s (the actor step): the actor does not
        # change in between. The noise is drawn in the order of the two samples. Small
        # elementwise ops are grouped between the matmuls where the data allows it (right after
        # a large matmul each op measured ~2x slower: cold caches).
        noise = torch.empty(2 * n, p, device=agent.device)
        noise[:n].normal_()
        noise[n:].normal_()
        mu_all, z_all, actor_acts = actor.forward_with_activations(torch.cat([next_obs, obs]),
                                                                   actor_ws)
        log_std, tanh_z = actor.squash_log_std(z_all)
        u_all, log_pi_all, std, tanh_raw = actor.sample_given_noise(mu_all, log_std, noise)
        s = slice(n, 2 * n)  # the rows of s
        mu, log_pi = mu_all[s], log_pi_all[s]
        jacobian = actor.sample_jacobian(noise[s], std[s], tanh_raw[s], tanh_z[s])
        entropy = -log_pi.mean()
        # Temperature loss (its step comes after the actor's): L_alpha = E[-alpha (log pi +
        # H_bar)]; with alpha = exp(log_alpha) its gradient dL_alpha/d log_alpha is L_alpha.
        alpha_loss = (entropy - agent.target_entropy).mul_(alpha)
        soft_next = log_pi_all[:n] * alpha.neg()  # -alpha log pi(u~'|s')
        discount = (1.0 - terminated).mul_(agent.cfg.gamma)

        # Critic: soft Bellman residual of both critics, dL_Q/dq_j = 2 (q_j - y) / B.
        q_next = agent.critic_target.forward_with_activations(next_obs, u_all[:n], critic_ws)[0]
        y = torch.addcmul(reward, discount, soft_next.add_(q_next.amin(0)))
        q, critic_acts = critic.forward_with_activations(obs, action, critic_ws)  # (2, B)
        q_mean = q.mean()
        residual = q - y
        critic_loss = residual.pow(2).sum() / n
        critic.backward(critic_acts, residual.mul_(2.0 / n), self.critic_grads, ws=critic_ws)
        agent.critic_opt.step(self.critic_grads.grads)

        # Actor: eq. (SACactor) / (SACLoss) through the updated, frozen critics, plus the
        # subclass's term (eq. TotalActorLoss).
        head_out = _PolicyHead(agent, critic_ws, obs, jacobian, u_all[s], log_pi)
        if not agent.has_actor_extra_loss or agent.has_actor_extra_grad:
            # dL/d log pi = alpha / B, dL/dq_pi = -1 / B, plus the extra term's closed-form dL/dmu
            sac_loss = torch.sub(alpha * log_pi, head_out.q_pi).mean()
            actor_loss, metrics = sac_loss, {}
            g_mu, g_z = head_out.backward(None, alpha / n, -1.0 / n)
            if agent.has_actor_extra_loss:
                q_dagger = (critic(obs, batch["planner_action"]).amin(0)
                            if agent.extra_grad_needs_planner_q else None)
                extra, g_extra, metrics = agent.actor_extra_grad(batch, mu, log_pi,
                                                                 head_out.q_pi, alpha, q_dagger)
                actor_loss, g_mu = sac_loss + extra, g_mu + g_extra
        else:  # autograd over the loss at the head outputs only, see _PolicyHead
            with torch.enable_grad():
                mu_leaf = mu.detach().requires_grad_(True)
                z_leaf = z_all[s].detach().requires_grad_(True)
                pi_action, log_pi_g, q_pi = _PolicyHeadFunction.apply(mu_leaf, z_leaf, head_out)
                sac_loss = (alpha * log_pi_g - q_pi).mean()
                extra, metrics = agent.actor_extra_loss(batch, mu_leaf, pi_action, log_pi_g,
                                                        q_pi, alpha)
                actor_loss = sac_loss if extra is None else sac_loss + extra
                g_mu, g_z = torch.autograd.grad(actor_loss, [mu_leaf, z_leaf])
            sac_loss, actor_loss = sac_loss.detach(), actor_loss.detach()
        actor.params_backward([a[s] for a in actor_acts], g_mu, g_z, self.actor_grads, actor_ws)
        agent.actor_opt.step(self.actor_grads.grads)

        # Temperature step.
        if agent.cfg.autotune_alpha:
            self.grads["log_alpha"] = [alpha_loss]
            agent.alpha_opt.step([alpha_loss])
        else:
            alpha_loss = torch.zeros((), device=agent.device)

        # Polyak: phi_targ <- rho phi_targ + (1 - rho) phi.
        torch._foreach_lerp_(self._target_params, self._critic_params, 1.0 - agent.cfg.polyak)
        metrics.update({"loss/critic": critic_loss, "loss/actor": actor_loss,
                        "loss/sac": sac_loss, "loss/alpha": alpha_loss,
                        "alpha": alpha, "entropy": entropy, "q_mean": q_mean})
        return metrics


class _PolicyHead:
    """The actor step from the head outputs (mu, z) on: u~, log pi (already sampled) and
    q_pi = min_j Q_j(s, u~) through the updated critics, with the backward of all three.

    backward(g_action, g_log_pi, g_q_pi) -> dL/d[mu | z] for the upstream gradients of u~,
    log pi and q_pi: dL/dq_j = g_q_pi where critic j is the minimum (the min's subgradient,
    as torch's), back through the critics to the action only (TwinQCritic.backward with
    input_cols), then SquashedGaussianActor.sample_backward over the sample's jacobian.
    """

    def __init__(self, agent, ws: CriticWorkspace, obs: torch.Tensor,
                 jacobian: tuple[torch.Tensor, ...], action: torch.Tensor, log_pi: torch.Tensor):
        self.agent, self.ws, self.jacobian = agent, ws, jacobian
        self.action, self.log_pi = action, log_pi
        q, self.critic_acts = agent.critic.forward_with_activations(obs, action, ws)
        self.q_pi, self.argmin = q.min(0)

    def backward(self, g_action, g_log_pi, g_q_pi) -> tuple[torch.Tensor, torch.Tensor]:
        agent = self.agent
        dq = torch.zeros((agent.critic.num_critics, self.argmin.shape[0]),
                         device=self.argmin.device)
        if isinstance(g_q_pi, torch.Tensor):
            dq.scatter_(0, self.argmin.unsqueeze(0), g_q_pi.unsqueeze(0))
        else:
            dq.scatter_(0, self.argmin.unsqueeze(0), g_q_pi)
        g_u = agent.critic.backward(self.critic_acts, dq, input_cols=slice(agent.obs_dim, None),
                                    ws=self.ws)
        if g_action is not None:
            g_u = g_u + g_action
        if isinstance(g_log_pi, torch.Tensor) and g_log_pi.dim() == 1:
            g_log_pi = g_log_pi.unsqueeze(-1)
        return agent.actor.sample_backward(self.jacobian, g_u, g_log_pi)


class _PolicyHeadFunction(torch.autograd.Function):
    """(mu, z) -> (u~, log pi, q_pi) as one autograd node whose backward is _PolicyHead's, for
    subclasses' actor_extra_loss: autograd then only runs over the loss terms at the head
    outputs (B x dim(U) tensors), never over the networks. The outputs were computed by the
    _PolicyHead from these same (detached) mu and z."""

    @staticmethod
    def forward(ctx, mu, z, head: _PolicyHead):
        ctx.head = head
        return head.action.clone(), head.log_pi.clone(), head.q_pi.clone()

    @staticmethod
    def backward(ctx, g_action, g_log_pi, g_q_pi):
        g_mu, g_z = ctx.head.backward(g_action, g_log_pi, g_q_pi)
        return g_mu, g_z, None
