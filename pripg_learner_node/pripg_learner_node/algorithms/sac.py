"""Soft Actor-Critic (Haarnoja et al. 2018), Section II-E of the paper; the base of P2P-SAC.

Agent interface shared by every learner (sac, p2p_sac, accel_sac, ppo), so that the in-process
Runner and the ROS learner node drive the same code:

    actions = agent.act(obs, planner_action, planner_valid)   # (B, p) actions to execute
    agent.observe(TransitionBatch(...))                        # store the vector step
    metrics = agent.update()                                   # gradient step(s), may be {}

act() never sees privileged state: the planner's answer (u_dagger, h) is passed in, plain SAC
ignores it. One update of a mini-batch (SACAgent.autograd_update, Algorithm P2P-SAC lines 6-16):

    y       = r + gamma (1 - d) (min_j Q_targ_j(s', u~') - alpha log pi(u~'|s')),  u~' ~ pi(.|s')
    L_Q     = sum_j E[(Q_j(s, u) - y)^2]                              (Section II-E)
    L_pi    = E[alpha log pi(u~|s) - min_j Q_j(s, u~)]  + actor_extra_loss
                                                  (eqs. SACactor / SACLoss, TotalActorLoss)
    L_alpha = E[-alpha (log pi(u~|s) + H_bar)],  H_bar = -dim(U)      (Section V-E)
    phi_targ <- rho phi_targ + (1 - rho) phi                          (Polyak)

autograd_update below is that update in plain autograd, the reference. SACConfig.update_kernel
picks who runs it: "autograd" (this one), "manual" (fast/manual.py: hand-written backward, no
autograd graph) or "compiled" (fast/kernel.py: the whole update in C), "auto" (the default:
compiled on a CPU where it applies, else manual). All three draw the same noise in the same
order and agree to float32 rounding (tests/test_sac.py). On the 2-core development CPU (2x256
networks, batch 256) the manual one runs ~1.25x and the compiled one ~1.5x as many updates
per second as this one (benchmarks/bench_sac_update.py).
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch.nn import functional as F

from pripg_learner_node.algorithms.fast.adam import FusedAdam
from pripg_learner_node.algorithms.fast.choice import choose_update
from pripg_learner_node.config import NetworkConfig, RunConfig, SACConfig
from pripg_learner_node.modules.networks import SquashedGaussianActor, TwinQCritic
from pripg_learner_node.storage.replay import ReplayBuffer, TransitionBatch
from pripg_learner_node.storage.replay import split as split_rows


def make_adam(params, lr: float) -> FusedAdam:
    """Adam with the paper's learning rate (3e-4 by default), see FusedAdam."""
    return FusedAdam(params, lr)


def resolve_device(device: str) -> torch.device:
    """"auto" -> CUDA when present, else CPU. Asking for CUDA without one is a ValueError."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if str(device).startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device {device!r} requested but CUDA is not available")
    return torch.device(device)


class SACAgent:
    """SAC on any Box action space; `action_low/high` are the env bounds."""

    algo = "sac"
    # update() reads only the replay buffer (Runner.step may run it while the env steps)
    update_reads_replay_only = True

    def __init__(self, obs_dim: int, action_dim: int, action_low, action_high,
                 config: RunConfig | None = None, device: str | torch.device = "cpu",
                 seed: int = 0) -> None:
        self.config = config or RunConfig(algo=self.algo)
        self.cfg: SACConfig = self.config.sac
        net: NetworkConfig = self.config.network
        self.device = resolve_device(device) if isinstance(device, str) else device
        self.obs_dim, self.action_dim = int(obs_dim), int(action_dim)
        self.action_low = np.asarray(action_low, np.float32).reshape(action_dim)
        self.action_high = np.asarray(action_high, np.float32).reshape(action_dim)
        self.actor = SquashedGaussianActor(obs_dim, action_dim, self.action_low, self.action_high,
                                           tuple(net.hidden_sizes), net.activation,
                                           net.log_std_min, net.log_std_max).to(self.device)
        self.critic = TwinQCritic(obs_dim, action_dim, tuple(net.hidden_sizes),
                                  net.activation).to(self.device)
        self.critic_target = TwinQCritic(obs_dim, action_dim, tuple(net.hidden_sizes),
                                         net.activation).to(self.device)
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.requires_grad_(False)
        self.log_alpha = torch.tensor(math.log(self.cfg.init_alpha), device=self.device,
                                      requires_grad=True)
        self.target_entropy = float(-action_dim if self.cfg.target_entropy is None
                                    else self.cfg.target_entropy)
        self.actor_opt = make_adam(self.actor.parameters(), self.cfg.lr)
        self.critic_opt = make_adam(self.critic.parameters(), self.cfg.lr)
        self.alpha_opt = make_adam([self.log_alpha], self.cfg.lr)
        # The gradients of the last update, in the optimizers' parameter order.
        self.grads: dict[str, list[torch.Tensor]] = {"critic": [], "actor": [], "log_alpha": []}
        self._fast = None  # the faster update that runs instead of autograd_update, if any
        self._autograd = False  # update_kernel chose autograd_update (see fast_update)
        self.rng = np.random.default_rng(seed)  # replay sampling and warm-up actions
        self.buffer = self.make_buffer()
        self.env_steps = 0  # t: env steps summed over envs
        self.num_updates = 0

    # ------------------------------------------------------------------ hooks for subclasses
    def make_buffer(self):
        return ReplayBuffer(self.cfg.buffer_capacity, self.obs_dim, self.action_dim)

    def store(self, batch: TransitionBatch) -> None:
        self.buffer.add(batch)

    def sample_batch(self) -> dict[str, torch.Tensor]:
        """A mini-batch as views of one packed (B, width) tensor (one gather, one transfer)."""
        rows = torch.from_numpy(self.buffer.sample_rows(self.cfg.batch_size, self.rng))
        return split_rows(rows.to(self.device, non_blocking=True), self.buffer.layout)

    def actor_extra_loss(self, batch: dict[str, torch.Tensor], mu: torch.Tensor,
                         action: torch.Tensor, log_pi: torch.Tensor, q_pi: torch.Tensor,
                         alpha: torch.Tensor) -> tuple[torch.Tensor | None, dict]:
        """Extra actor loss term (P2P-SAC: L_anchor); None for plain SAC."""
        return None, {}

    # Optional, for the fast kernels: the same term with its gradient in closed form.
    extra_grad_needs_planner_q = False  # actor_extra_grad reads q_dagger

    def actor_extra_grad(self, batch: dict[str, torch.Tensor], mu: torch.Tensor,
                         log_pi: torch.Tensor, q_pi: torch.Tensor, alpha: torch.Tensor,
                         q_dagger: torch.Tensor | None
                         ) -> tuple[torch.Tensor, torch.Tensor, dict]:
        """actor_extra_loss where it depends on the actor's parameters only through mu (its
        other inputs under stop-gradient): (its value, its gradient w.r.t. mu (B, p), the
        metrics of actor_extra_loss), no autograd. q_dagger = min_j Q_j(s, u_dagger) through
        the updated critics where extra_grad_needs_planner_q, else None. The fast updates use
        it where a subclass defines it (the compiled one computes P2P-SAC's anchor in C
        instead: P2PSACAgent.anchor_settings); sac.py's update always runs actor_extra_loss."""
        raise NotImplementedError

    def substitute(self, policy_action: np.ndarray, planner_action: np.ndarray | None,
                   planner_valid: np.ndarray | None) -> np.ndarray:
        """Behaviour substitution; plain SAC always executes its own action."""
        return policy_action

    def replaces_every_action(self, planner_action: np.ndarray | None,
                              planner_valid: np.ndarray | None) -> bool:
        """Whether substitute() executes the planner's action in every env (act() then draws
        pi's noise but computes no sample); plain SAC never does."""
        return False

    # ------------------------------------------------------------------ agent interface
    @property
    def alpha(self) -> float:
        return float(self.log_alpha.detach().exp())

    @property
    def learning_started(self) -> bool:
        return self.env_steps >= self.cfg.learning_starts

    def policy_action(self, obs: np.ndarray, deterministic: bool = False,
                      draws_only: bool = False) -> np.ndarray:
        """pi_theta's action (B, p), in the env bounds. Before learning_starts (and not
        deterministic) a uniform random action. draws_only: the same random draws, in the same
        order, but zeros instead of the action (no forward pass; for a sampled action)."""
        obs = np.asarray(obs, np.float32)
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim:
            raise ValueError(f"obs must have shape (B, {self.obs_dim}), got {obs.shape}")
        if not deterministic and not self.learning_started:
            u = self.rng.uniform(self.action_low, self.action_high,
                                 size=(obs.shape[0], self.action_dim)).astype(np.float32)
            return np.zeros_like(u) if draws_only else u
        fast = self.fast_update()  # the compiled update also acts (a resumed run as the first)
        if draws_only:
            torch.randn(obs.shape[0], self.action_dim, device=self.device)  # either path's draw
            return np.zeros((obs.shape[0], self.action_dim), np.float32)
        with torch.no_grad():
            o = torch.from_numpy(obs).to(self.device)
            if fast is not None and fast.name == "compiled":
                return fast.act(o, deterministic).numpy().copy()  # the same math in one C call
            a = self.actor.act_deterministic(o) if deterministic else self.actor.sample_action(o)
        return a.cpu().numpy()

    def act(self, obs: np.ndarray, planner_action: np.ndarray | None = None,
            planner_valid: np.ndarray | None = None, deterministic: bool = False) -> np.ndarray:
        """Actions to execute for B envs (eq. BehaviorSubstitution in the planner-guided
        subclasses)."""
        if deterministic:
            return self.policy_action(obs, deterministic=True)
        # where u_dagger replaces every env's action, pi's sample would be discarded: only its
        # noise is drawn (a seeded run stays the same) and the forward pass is skipped
        u = self.policy_action(obs, draws_only=self.replaces_every_action(planner_action, planner_valid))
        return self.substitute(u, planner_action, planner_valid)

    def observe(self, batch: TransitionBatch) -> None:
        """Store one vector step and advance t by its B transitions."""
        self.store(batch)
        self.env_steps += len(batch)

    def update(self) -> dict[str, float]:
        """cfg.gradient_steps updates once learning has started; metrics of the last one."""
        if not self.learning_started or len(self.buffer) == 0:
            return {}
        out: dict[str, torch.Tensor] = {}
        for _ in range(self.cfg.gradient_steps):
            out = self.update_step(self.sample_batch())
        return {k: float(v) for k, v in out.items()}

    # ------------------------------------------------------------------ one gradient update
    @property
    def has_actor_extra_loss(self) -> bool:
        """Whether a subclass adds a term to the actor loss (eq. TotalActorLoss)."""
        return type(self).actor_extra_loss is not SACAgent.actor_extra_loss

    @property
    def has_actor_extra_grad(self) -> bool:
        """Whether a subclass gives that term's gradient in closed form (actor_extra_grad),
        defined with the actor_extra_loss it differentiates or below it (a subclass that
        redefines only actor_extra_loss goes through autograd)."""
        def owner(name: str) -> type:
            return next(c for c in type(self).__mro__ if name in c.__dict__)
        grad_owner = owner("actor_extra_grad")
        return grad_owner is not SACAgent and issubclass(grad_owner, owner("actor_extra_loss"))

    def fast_update(self):
        """The faster update (fast/) that runs instead of autograd_update, bound to this agent,
        or None: SACConfig.update_kernel, chosen on first use (fast/choice.py)."""
        fast = self._fast
        if fast is not None and fast.bound(self):
            return fast
        if self._autograd:
            return None
        self._fast = choose_update(self, first=fast is None)
        self._autograd = self._fast is None
        return self._fast

    @property
    def update_kernel_in_use(self) -> str:
        """"autograd", "manual" or "compiled": the update that update_step runs."""
        fast = self.fast_update()
        return "autograd" if fast is None else fast.name

    def update_step(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor | float]:
        """One update of one mini-batch, by autograd_update or the faster one that
        fast_update() chose (the same update to float32 rounding)."""
        fast = self.fast_update()
        if fast is None:
            metrics = self.autograd_update(batch)
        else:
            metrics = fast.step(batch)
            self.grads = fast.grads
        self.num_updates += 1
        return metrics

    def autograd_update(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor | float]:
        """The SAC update in plain autograd (Algorithm P2P-SAC lines 6-16, the module
        docstring's equations): critic, actor, temperature and Polyak steps."""
        obs, actions, rewards = batch["obs"], batch["action"], batch["reward"]
        next_obs, dones = batch["next_obs"], batch["terminated"]
        alpha = self.log_alpha.detach().exp()

        # Soft Bellman target, Section II-E: y = r + gamma (1 - d) (min_j Q_targ_j(s', u~')
        # - alpha log pi(u~'|s')), u~' ~ pi(.|s').
        with torch.no_grad():
            next_pi, next_log_pi, _ = self.actor.sample(next_obs)
            qf1_next_target, qf2_next_target = self.critic_target(next_obs, next_pi)
            min_qf_next_target = torch.min(qf1_next_target, qf2_next_target) - alpha * next_log_pi
            next_q_value = rewards + self.cfg.gamma * (1.0 - dones) * min_qf_next_target

        # Critic step: L_Q = sum_j E[(Q_j(s, u) - y)^2], both critics at once (lines 7-11).
        qf1_a_values, qf2_a_values = self.critic(obs, actions)
        qf1_loss = F.mse_loss(qf1_a_values, next_q_value)
        qf2_loss = F.mse_loss(qf2_a_values, next_q_value)
        qf_loss = qf1_loss + qf2_loss
        self.critic_opt.zero_grad()
        qf_loss.backward()
        self.critic_opt.step()

        # Actor step, eq. (SACactor) / (SACLoss) through the updated critics, plus the
        # subclass's term: L_pi = L_SAC + actor_extra_loss (eq. TotalActorLoss, line 14). The
        # critics are frozen here: the gradient goes to the actor's parameters only.
        pi, log_pi, mu = self.actor.sample(obs)
        qf1_pi, qf2_pi = self.critic(obs, pi)
        min_qf_pi = torch.min(qf1_pi, qf2_pi)
        sac_loss = (alpha * log_pi - min_qf_pi).mean()
        extra, metrics = self.actor_extra_loss(batch, mu, pi, log_pi, min_qf_pi, alpha)
        actor_loss = sac_loss if extra is None else sac_loss + extra
        self.actor_opt.zero_grad()
        actor_loss.backward(inputs=self.actor_opt.params)
        self.actor_opt.step()

        # Temperature step, L_alpha = E[-alpha (log pi(u~|s) + H_bar)] (line 15).
        alpha_loss = (-self.log_alpha.exp() * (log_pi.detach() + self.target_entropy)).mean()
        if self.cfg.autotune_alpha:
            self.alpha_opt.zero_grad()
            alpha_loss.backward()
            self.alpha_opt.step()
        else:
            alpha_loss = torch.zeros((), device=self.device)

        # Polyak: phi_targ <- rho phi_targ + (1 - rho) phi (line 16).
        with torch.no_grad():
            for param, target_param in zip(self.critic.parameters(),
                                           self.critic_target.parameters()):
                target_param.lerp_(param, 1.0 - self.cfg.polyak)

        self.grads = {"critic": [p.grad for p in self.critic_opt.params],
                      "actor": [p.grad for p in self.actor_opt.params],
                      "log_alpha": [self.log_alpha.grad] if self.cfg.autotune_alpha else []}
        metrics.update({"loss/critic": qf_loss.detach(), "loss/actor": actor_loss.detach(),
                        "loss/sac": sac_loss.detach(), "loss/alpha": alpha_loss.detach(),
                        "alpha": alpha, "entropy": -log_pi.detach().mean(),
                        "q_mean": (qf1_a_values.mean() + qf2_a_values.mean()).detach() / 2})
        return metrics

    # ------------------------------------------------------------------ checkpointing
    def state_dict(self) -> dict:
        """Everything needed for an exact resume; plain types and tensors only."""
        return {
            "algo": self.algo,
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "log_alpha": self.log_alpha.detach().clone(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "alpha_opt": self.alpha_opt.state_dict(),
            "buffer": self.buffer.state_dict(),
            "rng": _rng_state_to_plain(self.rng),
            "env_steps": self.env_steps,
            "num_updates": self.num_updates,
        }

    def load_state_dict(self, state: dict) -> None:
        if state.get("algo") != self.algo:
            raise ValueError(f"checkpoint is for algo {state.get('algo')!r}, not {self.algo!r}")
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.critic_target.load_state_dict(state["critic_target"])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.alpha_opt.load_state_dict(state["alpha_opt"])
        self.buffer.load_state_dict(state["buffer"])
        self.rng.bit_generator.state = _rng_state_from_plain(state["rng"])
        self.env_steps = int(state["env_steps"])
        self.num_updates = int(state["num_updates"])

    def train_metrics(self) -> dict[str, float]:
        """Per-step quantities worth logging besides the losses."""
        return {"buffer/size": float(len(self.buffer))}


def _rng_state_to_plain(rng: np.random.Generator) -> dict:
    """numpy Generator state as strings (its 128-bit ints as decimal text)."""
    return _stringify(rng.bit_generator.state)


def _rng_state_from_plain(state: dict) -> dict:
    return _destringify(state)


def _stringify(value):
    if isinstance(value, dict):
        return {k: _stringify(v) for k, v in value.items()}
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return f"int:{int(value)}"
    return value


def _destringify(value):
    if isinstance(value, dict):
        return {k: _destringify(v) for k, v in value.items()}
    if isinstance(value, str) and value.startswith("int:"):
        return int(value[4:])
    return value
