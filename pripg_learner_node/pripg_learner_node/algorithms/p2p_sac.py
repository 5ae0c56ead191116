"""P2P-SAC: Planner-to-Policy Soft Actor-Critic (Section V, Algorithm P2P-SAC).

Four mechanisms on top of SAC (sac.py):
  (i)   dual replay buffer D = (D_P, D_O), Definition (DualBuffer), eq. (MixedSampling): replay.py
  (ii)  three-phase maturity schedule (beta_t, M_t), Definition (Schedule): schedule.py
  (iii) logit-space imitation anchor, eqs. (PlannerLogit), (ImitationLoss): below
  (iv)  advantage-based sigmoid gate, eqs. (SoftValue), (PlannerAdvantage), (SigmoidGate),
        (CompositeGate): below
combined in the composite actor loss eq. (TotalActorLoss) L_pi = L_SAC + L_anchor with

    L_anchor = E_B[ beta_t * G_phi(s, u_dagger; M_t) * h * ell(s, u_dagger) ].

Note: the paper's eq. (AnchorLoss) prints E[beta_t G h] without the imitation loss ell; that is a
typo (without ell the term does not depend on theta at all). The proof of Theorem
(P2P_objective) and Algorithm line 12 use beta_t G h ell, which is what is implemented.
Transitions with h = 0 (no valid planner answer) carry no anchor.
"""

from __future__ import annotations

import numpy as np
import torch

from pripg_learner_node.algorithms.sac import SACAgent
from pripg_learner_node.algorithms.schedule import MaturitySchedule
from pripg_learner_node.config import RunConfig
from pripg_learner_node.storage.replay import DualReplayBuffer, TransitionBatch


# ---------------------------------------------------------------------- the paper's equations
def planner_logit(u_dagger: torch.Tensor, u_low: torch.Tensor, u_high: torch.Tensor,
                  margin: float = 1e-4) -> torch.Tensor:
    """eq. (PlannerLogit): xi = atanh(clip(2 (u - u_low) / (u_high - u_low) - 1, -L, L)),
    L = 1 - margin. Finite for every u_dagger, also on and beyond the bounds."""
    if not 0.0 < margin < 1.0:
        raise ValueError(f"logit margin must be in (0, 1), got {margin}")
    limit = 1.0 - margin
    normalized = 2.0 * (u_dagger - u_low) / (u_high - u_low) - 1.0
    return torch.atanh(normalized.clamp(-limit, limit))


def imitation_loss(mu: torch.Tensor, xi: torch.Tensor) -> torch.Tensor:
    """eq. (ImitationLoss): ell(s, u_dagger) = (1/p) ||mu_theta(s) - xi_dagger||^2, per sample."""
    return (mu - xi).pow(2).mean(-1)


def soft_value(q_pi: torch.Tensor, log_pi: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
    """eq. (SoftValue): V(s) = min_j Q_j(s, u~) - alpha log pi(u~|s), u~ ~ pi(.|s)."""
    return q_pi - alpha * log_pi


def planner_advantage(q_dagger: torch.Tensor, value: torch.Tensor) -> torch.Tensor:
    """eq. (PlannerAdvantage): A_dagger(s, u_dagger) = min_j Q_j(s, u_dagger) - V(s)."""
    return q_dagger - value


def sigmoid_gate(advantage: torch.Tensor, temperature: float = 1.0) -> torch.Tensor:
    """eq. (SigmoidGate): m = sigma(A_dagger / tau_g)."""
    if temperature <= 0:
        raise ValueError(f"gate temperature tau_g must be > 0, got {temperature}")
    return torch.sigmoid(advantage / temperature)


def composite_gate(m: torch.Tensor, maturity: int) -> torch.Tensor:
    """eq. (CompositeGate): G = (1 - M_t) + M_t m."""
    return (1 - maturity) + maturity * m


def advantage_gate(q_dagger: torch.Tensor, q_pi: torch.Tensor, log_pi: torch.Tensor,
                   alpha: torch.Tensor, maturity: int, temperature: float = 1.0,
                   value: str = "soft") -> torch.Tensor:
    """G_phi(s, u_dagger; M_t) under stop-gradient (Algorithm line 13). While immature (M_t = 0)
    this is exactly 1 and the critics are not needed. value "soft" takes the advantage against
    eq. (SoftValue), the paper's; "q" against min_j Q_j(s, u~) alone, the authors' code's
    (P2PSACConfig.gate_value)."""
    if maturity == 0:
        return torch.ones_like(q_pi).detach()
    with torch.no_grad():
        if value == "soft":
            value_s = soft_value(q_pi.detach(), log_pi.detach(), alpha.detach())
        elif value == "q":
            value_s = q_pi.detach()
        else:
            raise ValueError(f"gate value must be 'soft' or 'q', got {value!r}")
        m = sigmoid_gate(planner_advantage(q_dagger.detach(), value_s), temperature)
        return composite_gate(m, maturity)


def anchor_loss(mu: torch.Tensor, xi: torch.Tensor, gate: torch.Tensor,
                planner_valid: torch.Tensor, beta: float) -> torch.Tensor:
    """L_anchor = E_B[beta_t G h ell] (eq. AnchorLoss with ell, see module docstring)."""
    return (beta * gate.detach() * planner_valid * imitation_loss(mu, xi)).mean()


def anchor_loss_and_grad(mu: torch.Tensor, xi: torch.Tensor, gate: torch.Tensor,
                         planner_valid: torch.Tensor, beta: float
                         ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """L_anchor as anchor_loss, its gradient w.r.t. mu in closed form and ell per sample:
    with G and h constants (Algorithm line 13's stop-gradient) and ell_b = (1/p)||mu_b - xi_b||^2,
    dL_anchor/dmu_b = beta_t G_b h_b (2/p) (mu_b - xi_b) / B."""
    n, p = mu.shape
    diff = mu - xi
    ell = diff.pow(2).mean(-1)
    weight = beta * gate * planner_valid
    return (weight * ell).mean(), diff * (weight * (2.0 / (n * p))).unsqueeze(-1), ell


def behavior_substitution(policy_action: np.ndarray, planner_action: np.ndarray | None,
                          planner_valid: np.ndarray | None, maturity: int) -> np.ndarray:
    """eq. (BehaviorSubstitution): u = u_dagger if M_t = 0 and h = 1, else u~ (batched)."""
    if planner_action is None or planner_valid is None or maturity:
        return policy_action
    planner_action = np.asarray(planner_action, np.float32)
    if planner_action.shape != policy_action.shape:
        raise ValueError(f"planner action shape {planner_action.shape} != {policy_action.shape}")
    h = np.asarray(planner_valid, bool).reshape(-1, 1)
    return np.where(h, planner_action, policy_action)


def substitutes_every_env(planner_action: np.ndarray | None, planner_valid: np.ndarray | None,
                          maturity: int) -> bool:
    """Whether eq. (BehaviorSubstitution) executes u_dagger in every env: M_t = 0, h = 1 for all."""
    return (planner_action is not None and planner_valid is not None and not maturity
            and bool(np.all(planner_valid)))


# ---------------------------------------------------------------------- the agent
class P2PSACAgent(SACAgent):
    """Algorithm P2P-SAC. planner_action/planner_valid come from outside (planner_fn or the
    planner node); the schedule time t is agent.env_steps."""

    algo = "p2p_sac"

    def __init__(self, obs_dim: int, action_dim: int, action_low, action_high,
                 config: RunConfig | None = None, device: str | torch.device = "cpu",
                 seed: int = 0) -> None:
        config = config or RunConfig(algo=self.algo)
        self.p2p = config.p2p
        self.schedule = MaturitySchedule(self.p2p.schedule)
        super().__init__(obs_dim, action_dim, action_low, action_high, config, device, seed)
        self._u_low = torch.as_tensor(self.action_low, device=self.device)
        self._u_high = torch.as_tensor(self.action_high, device=self.device)

    @property
    def maturity(self) -> int:
        return self.schedule.maturity()

    @property
    def beta(self) -> float:
        return self.schedule.beta()

    def make_buffer(self) -> DualReplayBuffer:
        return DualReplayBuffer(self.cfg.buffer_capacity, self.p2p.planner_capacity,
                                self.obs_dim, self.action_dim)

    def substitute(self, policy_action, planner_action, planner_valid):
        return behavior_substitution(policy_action, planner_action, planner_valid, self.maturity)

    def replaces_every_action(self, planner_action, planner_valid):
        return substitutes_every_env(planner_action, planner_valid, self.maturity)

    def store(self, batch: TransitionBatch) -> None:
        # Routing by M_t of this vector step (Definition Schedule): 0 -> D_P, 1 -> D_O.
        self.buffer.add(batch, mature=bool(self.maturity))

    def observe(self, batch: TransitionBatch) -> None:
        super().observe(batch)
        self.schedule.advance(len(batch))

    def actor_extra_loss(self, batch, mu, action, log_pi, q_pi, alpha):
        if self.maturity:
            with torch.no_grad():
                q_dagger = self.critic(batch["obs"], batch["planner_action"]).min(0).values
        else:
            q_dagger = None  # G == 1 while immature
        xi, gate = self._logit_and_gate(batch, log_pi, q_pi, alpha, q_dagger)
        anchor = anchor_loss(mu, xi, gate, batch["planner_valid"], self.beta)
        return anchor, self._anchor_metrics(anchor, gate, batch["planner_valid"],
                                            imitation_loss(mu.detach(), xi))

    @property
    def extra_grad_needs_planner_q(self) -> bool:  # the gate reads Q(s, u_dagger) once mature
        return bool(self.maturity)

    def actor_extra_grad(self, batch, mu, log_pi, q_pi, alpha, q_dagger):
        """actor_extra_loss's anchor with its gradient in closed form (anchor_loss_and_grad)."""
        xi, gate = self._logit_and_gate(batch, log_pi, q_pi, alpha, q_dagger)
        h = batch["planner_valid"]
        anchor, g_mu, ell = anchor_loss_and_grad(mu, xi, gate, h, self.beta)
        return anchor, g_mu, self._anchor_metrics(anchor, gate, h, ell)

    def anchor_settings(self) -> dict | None:
        """What the compiled update (fast/kernel.py) needs to compute the anchor in C, the same
        math as actor_extra_grad: beta_t, M_t, tau_g, the gate's value (soft_value: 1 for
        eq. SoftValue, 0 for min_j Q_j alone), the logit margin, the action bounds.
        None for a subclass with its own actor_extra_loss (not the anchor the C code has)."""
        if type(self).actor_extra_loss is not P2PSACAgent.actor_extra_loss:
            return None
        return {"beta": self.beta, "maturity": self.maturity,
                "gate_temperature": self.p2p.gate_temperature,
                "soft_value": self.p2p.gate_value == "soft",
                "logit_margin": self.p2p.logit_margin, "u_low": self._u_low, "u_high": self._u_high}

    def _logit_and_gate(self, batch, log_pi, q_pi, alpha, q_dagger):
        """xi_dagger (eq. PlannerLogit) and G (eq. CompositeGate) of a mini-batch."""
        xi = planner_logit(batch["planner_action"], self._u_low, self._u_high,
                           self.p2p.logit_margin)
        maturity = self.maturity
        if maturity and q_dagger is None:
            raise ValueError("the gate of a mature P2P-SAC needs q_dagger = min_j Q_j(s, u_dagger)")
        gate = advantage_gate(q_pi if q_dagger is None else q_dagger, q_pi, log_pi, alpha,
                              maturity, self.p2p.gate_temperature, self.p2p.gate_value)
        return xi, gate

    @staticmethod
    def _anchor_metrics(anchor, gate, h, ell) -> dict[str, torch.Tensor]:
        h_sum = h.sum().clamp_min(1.0)
        return {"loss/anchor": anchor.detach(),
                "gate/mean": (gate * h).sum() / h_sum,  # mean G over h = 1 samples
                "planner/valid_fraction": h.mean(),
                "imitation/logit_mse": (ell.detach() * h).sum() / h_sum}

    def train_metrics(self) -> dict[str, float]:
        return {"schedule/beta": self.beta, "schedule/maturity": float(self.maturity),
                "buffer/planner_size": float(len(self.buffer.planner_buffer)),
                "buffer/online_size": float(len(self.buffer.online_buffer))}

    def state_dict(self) -> dict:
        state = super().state_dict()
        state["schedule"] = self.schedule.state_dict()
        return state

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.schedule.load_state_dict(state["schedule"])
