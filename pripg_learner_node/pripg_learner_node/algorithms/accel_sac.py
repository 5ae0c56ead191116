"""Accelerated SAC (Beikmohammadi et al. 2024), the baseline of Section VI-C.

As configured in the paper: an output-space pseudo-label loss with a plateau-then-decay
weight (T_p = 1e5, T_d = 5e4, beta_0 = 10 decaying linearly to 0) and a single replay buffer.

Our reading (the paper gives only the line above; Beikmohammadi et al. regularize the actor
toward the prior policy's action with a quadratic pseudo-label loss whose weight is annealed):
  * pseudo-label loss on the squashed deterministic action in env units,
        ell_out = (1/p) || scale * tanh(mu_theta(s)) + bias - u_dagger ||^2,
    whose gradient carries the factor (1 - tanh^2(mu)) the paper's Section V-C discusses;
  * L_pi = L_SAC + E_B[beta_t h ell_out], no advantage gate; h = 0 samples carry no loss;
  * beta_t from the same schedule object as P2P-SAC with beta_f = 0 (schedule.py);
  * one FIFO buffer of capacity C (no planner buffer);
  * the agent executes its own actions. Optionally (AccelSACConfig.substitute_during_plateau,
    off by default, not in the paper's description) behaviour substitution u = u_dagger where
    h = 1 while t <= T_p, a reading of Beikmohammadi et al.'s prior-policy data collection.
"""

from __future__ import annotations

import torch

from pripg_learner_node.algorithms.p2p_sac import behavior_substitution, substitutes_every_env
from pripg_learner_node.algorithms.sac import SACAgent
from pripg_learner_node.algorithms.schedule import PLATEAU, MaturitySchedule
from pripg_learner_node.config import RunConfig


def pseudo_label_loss(action: torch.Tensor, u_dagger: torch.Tensor,
                      planner_valid: torch.Tensor, beta: float) -> torch.Tensor:
    """E_B[beta h (1/p) ||u(s) - u_dagger||^2] with u(s) the squashed (env-unit) action."""
    return (beta * planner_valid * (action - u_dagger).pow(2).mean(-1)).mean()


class AccelSACAgent(SACAgent):
    algo = "accel_sac"

    def __init__(self, obs_dim: int, action_dim: int, action_low, action_high,
                 config: RunConfig | None = None, device: str | torch.device = "cpu",
                 seed: int = 0) -> None:
        config = config or RunConfig(algo=self.algo)
        self.accel = config.accel
        self.schedule = MaturitySchedule(self.accel.schedule)
        super().__init__(obs_dim, action_dim, action_low, action_high, config, device, seed)

    @property
    def beta(self) -> float:
        return self.schedule.beta()

    @property
    def substituting(self) -> bool:
        return self.accel.substitute_during_plateau and self.schedule.phase() == PLATEAU

    def substitute(self, policy_action, planner_action, planner_valid):
        return behavior_substitution(policy_action, planner_action, planner_valid,
                                     maturity=0 if self.substituting else 1)

    def replaces_every_action(self, planner_action, planner_valid):
        return substitutes_every_env(planner_action, planner_valid, maturity=0 if self.substituting else 1)

    def observe(self, batch) -> None:
        super().observe(batch)
        self.schedule.advance(len(batch))

    def actor_extra_loss(self, batch, mu, action, log_pi, q_pi, alpha):
        beta = self.beta
        if beta == 0.0:
            return None, {"loss/pseudo_label": torch.zeros((), device=self.device)}
        u_det = self.actor.squash(mu)
        loss = pseudo_label_loss(u_det, batch["planner_action"], batch["planner_valid"], beta)
        return loss, {"loss/pseudo_label": loss.detach()}

    def actor_extra_grad(self, batch, mu, log_pi, q_pi, alpha, q_dagger):
        """The pseudo-label loss with its gradient in closed form: u(s) = scale tanh(mu) + bias,
        dL/dmu_b = beta h_b (2/p) (u(s_b) - u_dagger_b) scale (1 - tanh^2 mu_b) / B."""
        beta = self.beta
        if beta == 0.0:
            zero = torch.zeros((), device=self.device)
            return zero, torch.zeros_like(mu), {"loss/pseudo_label": zero}
        n, p = mu.shape
        t = torch.tanh(mu)
        u_det = t * self.actor.action_scale + self.actor.action_bias  # actor.squash(mu)
        h = batch["planner_valid"]
        loss = pseudo_label_loss(u_det, batch["planner_action"], h, beta)
        weight = (beta * (2.0 / (n * p))) * h
        g_mu = (u_det - batch["planner_action"]) * (1.0 - t * t) * self.actor.action_scale
        return loss, g_mu * weight.unsqueeze(-1), {"loss/pseudo_label": loss}

    def train_metrics(self) -> dict[str, float]:
        return {"schedule/beta": self.beta, "schedule/substituting": float(self.substituting),
                "buffer/size": float(len(self.buffer))}

    def state_dict(self) -> dict:
        state = super().state_dict()
        state["schedule"] = self.schedule.state_dict()
        return state

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.schedule.load_state_dict(state["schedule"])
