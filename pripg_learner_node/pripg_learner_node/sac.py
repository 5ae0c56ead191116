"""Soft Actor-Critic (Haarnoja et al. 2018), Section II-E of the paper; the base of P2P-SAC.

Agent interface shared by every learner (sac, p2p_sac, accel_sac, ppo), so that the in-process
Runner and the ROS learner node drive the same code:

    actions = agent.act(obs, planner_action, planner_valid)   # (B, p) actions to execute
    agent.observe(TransitionBatch(...))                        # store the vector step
    metrics = agent.update()                                   # gradient step(s), may be {}

act() never sees privileged state: the planner's answer (u_dagger, h) is passed in, plain SAC
ignores it. The update of one mini-batch (`update_step`) reads top to bottom:

    y       = r + gamma (1 - d) (min_j Q_targ_j(s', u~') - alpha log pi(u~'|s')),  u~' ~ pi(.|s')
    L_Q     = sum_j E[(Q_j(s, u) - y)^2]
    L_pi    = E[alpha log pi(u~|s) - min_j Q_j(s, u~)]  (+ actor_extra_loss, eq. TotalActorLoss)
    L_alpha = E[-alpha (log pi(u~|s) + H_bar)],  H_bar = -dim(U)
    phi_targ <- rho phi_targ + (1 - rho) phi

Speed: the update runs without autograd (torch.no_grad), with hand-written backward passes
(networks.py has the per-layer rules) into preallocated gradient buffers (self.grads) and
activation workspaces, then Adam as one fused kernel per step (FusedAdam) and the Polyak step
as one torch._foreach_lerp_. On a CPU the same update runs as compiled C by default
(sac_kernel.py, SACConfig.update_kernel): the same matmuls through the same sgemm, the
elementwise work fused, one call instead of ~530 ATen calls. The Python update below stays the
reference and the GPU path. The gradients, with B the batch size and u~ = scale tanh(raw) +
bias, raw = mu + exp(log_std) eps (eps fixed, drawn as torch.randn in the order s', s):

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

A subclass's actor_extra_loss (P2P-SAC's anchor, Accelerated SAC's pseudo-label loss) gets
mu, u~, log pi and q_pi as tensors of a small autograd graph: mu and z are leaves, and
(u~, log pi, q_pi) come from one autograd.Function whose backward is the manual one above, so
autograd only runs over the loss terms at the head outputs; its d/d(mu, z) then goes through
the actor's manual backward. Plain SAC (no hook) skips autograd altogether. The actor forward
for s' (target) and s (actor step) is one pass over both (the actor does not change between
them). tests/test_sac.py checks one such update against the plain autograd update.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import torch

from . import sac_kernel
from .config import NetworkConfig, RunConfig, SACConfig
from .networks import (ActorGrads, ActorWorkspace, CriticGrads, CriticWorkspace,
                       SquashedGaussianActor, TwinQCritic)
from .replay import ReplayBuffer, TransitionBatch
from .replay import split as split_rows

log = logging.getLogger(__name__)


class FusedAdam:
    """Adam (Kingma & Ba 2015) over a fixed list of parameters, one fused kernel per step.

    Same update as torch.optim.Adam (betas 0.9/0.999, eps 1e-8, no weight decay), without its
    per-call Python bookkeeping: torch.optim.Adam.step + zero_grad cost ~0.5-0.8 ms of Python per
    call on this CPU, several percent of an SAC update that makes three optimizer steps.
    Uses torch._fused_adam_ where available, else the same math with torch._foreach ops.
    """

    def __init__(self, params, lr: float, betas: tuple[float, float] = (0.9, 0.999),
                 eps: float = 1e-8) -> None:
        self.params = [p for p in params]
        if not self.params:
            raise ValueError("FusedAdam needs at least one parameter")
        self.lr, self.betas, self.eps = float(lr), (float(betas[0]), float(betas[1])), float(eps)
        self.exp_avg = [torch.zeros_like(p) for p in self.params]
        self.exp_avg_sq = [torch.zeros_like(p) for p in self.params]
        device = self.params[0].device
        self.step_count = torch.zeros((), dtype=torch.float32, device=device)
        self._steps = [self.step_count] * len(self.params)  # one counter shared by all
        self._fused = hasattr(torch, "_fused_adam_") and device.type in ("cpu", "cuda")

    def zero_grad(self, set_to_none: bool = True) -> None:
        for p in self.params:
            p.grad = None

    @torch.no_grad()
    def step(self, grads: list[torch.Tensor] | None = None) -> None:
        """One Adam step with `grads` (one per parameter, in order), default the p.grad."""
        if grads is None:
            if any(p.grad is None for p in self.params):
                raise ValueError("FusedAdam.step: every parameter needs a gradient")
            grads = [p.grad for p in self.params]
        elif len(grads) != len(self.params):
            raise ValueError("FusedAdam.step: one gradient per parameter")
        beta1, beta2 = self.betas
        self.step_count += 1
        if self._fused:
            torch._fused_adam_(self.params, grads, self.exp_avg, self.exp_avg_sq, [],
                               self._steps, lr=self.lr, beta1=beta1, beta2=beta2,
                               weight_decay=0.0, eps=self.eps, amsgrad=False, maximize=False)
            return
        t = float(self.step_count)
        torch._foreach_lerp_(self.exp_avg, grads, 1.0 - beta1)
        torch._foreach_mul_(self.exp_avg_sq, beta2)
        torch._foreach_addcmul_(self.exp_avg_sq, grads, grads, 1.0 - beta2)
        denom = torch._foreach_sqrt(self.exp_avg_sq)
        torch._foreach_div_(denom, math.sqrt(1.0 - beta2 ** t))
        torch._foreach_add_(denom, self.eps)
        torch._foreach_addcdiv_(self.params, self.exp_avg, denom, -self.lr / (1.0 - beta1 ** t))

    def state_dict(self) -> dict:
        return {"lr": self.lr, "betas": list(self.betas), "eps": self.eps,
                "step": self.step_count.detach().clone(),
                "exp_avg": [t.detach().clone() for t in self.exp_avg],
                "exp_avg_sq": [t.detach().clone() for t in self.exp_avg_sq]}

    def load_state_dict(self, state: dict) -> None:
        n = len(self.params)
        if len(state["exp_avg"]) != n or len(state["exp_avg_sq"]) != n:
            raise ValueError("optimizer state does not match the parameters")
        with torch.no_grad():
            for dst, src in zip(self.exp_avg + self.exp_avg_sq,
                                list(state["exp_avg"]) + list(state["exp_avg_sq"])):
                if dst.shape != src.shape:
                    raise ValueError(f"optimizer state shape {tuple(src.shape)} != "
                                     f"{tuple(dst.shape)}")
                dst.copy_(src)
            self.step_count.copy_(state["step"])
        self.lr, self.eps = float(state["lr"]), float(state["eps"])
        self.betas = (float(state["betas"][0]), float(state["betas"][1]))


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
        self._critic_params = list(self.critic.parameters())
        self._target_params = list(self.critic_target.parameters())
        # Gradient buffers of the manual backward, reused by every update (self.grads: the
        # gradients of the last update, in the optimizers' parameter order).
        self._critic_grads = CriticGrads(self.critic)
        self._actor_grads = ActorGrads(self.actor)
        self.grads = {"critic": self._critic_grads.grads, "actor": self._actor_grads.grads,
                      "log_alpha": []}
        # Plain SAC has no actor_extra_loss: its actor gradient needs no autograd at all.
        self._plain_actor_loss = type(self).actor_extra_loss is SACAgent.actor_extra_loss
        self._workspaces: dict[int, tuple[ActorWorkspace, CriticWorkspace]] = {}
        self._kernel: sac_kernel.CompiledSACUpdate | None = None  # see update_kernel()
        self._kernel_off = self.cfg.update_kernel == "python"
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

    def substitute(self, policy_action: np.ndarray, planner_action: np.ndarray | None,
                   planner_valid: np.ndarray | None) -> np.ndarray:
        """Behaviour substitution; plain SAC always executes its own action."""
        return policy_action

    # ------------------------------------------------------------------ agent interface
    @property
    def alpha(self) -> float:
        return float(self.log_alpha.detach().exp())

    @property
    def learning_started(self) -> bool:
        return self.env_steps >= self.cfg.learning_starts

    def policy_action(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """pi_theta's action (B, p), in the env bounds. Before learning_starts (and not
        deterministic) a uniform random action."""
        obs = np.asarray(obs, np.float32)
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim:
            raise ValueError(f"obs must have shape (B, {self.obs_dim}), got {obs.shape}")
        if not deterministic and not self.learning_started:
            return self.rng.uniform(self.action_low, self.action_high,
                                    size=(obs.shape[0], self.action_dim)).astype(np.float32)
        with torch.no_grad():
            o = torch.from_numpy(obs).to(self.device)
            a = self.actor.act_deterministic(o) if deterministic else self.actor.sample(o)[0]
        return a.cpu().numpy()

    def act(self, obs: np.ndarray, planner_action: np.ndarray | None = None,
            planner_valid: np.ndarray | None = None, deterministic: bool = False) -> np.ndarray:
        """Actions to execute for B envs (eq. BehaviorSubstitution in the planner-guided
        subclasses)."""
        u = self.policy_action(obs, deterministic)
        if deterministic:
            return u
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
    def update_kernel(self) -> sac_kernel.CompiledSACUpdate | None:
        """The compiled update bound to this agent, or None for the Python one
        (SACConfig.update_kernel; "auto" logs once why the compiled one does not apply)."""
        kernel = self._kernel
        if kernel is not None and kernel.bound(self):
            return kernel
        if self._kernel_off:
            return None
        reason = sac_kernel.unsupported_reason(self)
        if reason is not None:
            if self.cfg.update_kernel == "compiled":
                raise RuntimeError(f"sac.update_kernel is 'compiled' but: {reason}")
            log.info("SAC update: the Python one (the compiled update does not apply: %s)",
                     reason)
            self._kernel_off = True
            return None
        if self._kernel is None:  # the first binding (not a rebinding): say which update runs
            log.info("SAC update: the compiled one (%s)", sac_kernel.LIBRARY.path())
        self._kernel = sac_kernel.CompiledSACUpdate(self)
        return self._kernel

    @torch.no_grad()
    def update_step(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor | float]:
        """One update (critic, actor, temperature, Polyak) with hand-written gradients, see the
        module docstring; self.grads holds the gradients it applied. Compiled where
        update_kernel() applies (_compiled_update_step), else the Python update below."""
        kernel = self.update_kernel()
        if kernel is not None:
            return self._compiled_update_step(kernel, batch)
        obs, action, reward = batch["obs"], batch["action"], batch["reward"]
        next_obs, terminated = batch["next_obs"], batch["terminated"]
        n, p = obs.shape[0], self.action_dim
        actor, critic = self.actor, self.critic
        alpha = self.log_alpha.exp()
        if n not in self._workspaces:
            self._workspaces[n] = (ActorWorkspace(actor, 2 * n, n), CriticWorkspace(critic, n))
        actor_ws, critic_ws = self._workspaces[n]  # critic_ws: target, critic step, actor step

        # One actor forward for s' (the target) and s (the actor step): the actor does not
        # change in between. The noise is drawn in the order of the two samples. Small
        # elementwise ops are grouped between the matmuls where the data allows it (right after
        # a large matmul each op measured ~2x slower: cold caches).
        noise = torch.empty(2 * n, p, device=self.device)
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
        alpha_loss = (entropy - self.target_entropy).mul_(alpha)
        soft_next = log_pi_all[:n] * alpha.neg()  # -alpha log pi(u~'|s')
        discount = (1.0 - terminated).mul_(self.cfg.gamma)

        # Critic: soft Bellman residual of both critics (Section II-E), dL_Q/dq_j = 2 (q_j - y) / B.
        q_next = self.critic_target.forward_with_activations(next_obs, u_all[:n], critic_ws)[0]
        y = torch.addcmul(reward, discount, soft_next.add_(q_next.amin(0)))
        q, critic_acts = critic.forward_with_activations(obs, action, critic_ws)  # (2, B)
        q_mean = q.mean()
        residual = q - y
        critic_loss = residual.pow(2).sum() / n
        critic.backward(critic_acts, residual.mul_(2.0 / n), self._critic_grads, ws=critic_ws)
        self.critic_opt.step(self._critic_grads.grads)

        # Actor: eq. (SACactor) / (SACLoss) through the updated, frozen critics, plus the
        # subclass's term (eq. TotalActorLoss).
        head_out = _PolicyHead(self, critic_ws, obs, jacobian, u_all[s], log_pi)
        if self._plain_actor_loss:  # dL/d log pi = alpha / B, dL/dq_pi = -1 / B
            sac_loss = torch.sub(alpha * log_pi, head_out.q_pi).mean()
            actor_loss, metrics = sac_loss, {}
            g_mu, g_z = head_out.backward(None, alpha / n, -1.0 / n)
        else:  # autograd over the loss at the head outputs only, see _PolicyHead
            with torch.enable_grad():
                mu_leaf = mu.detach().requires_grad_(True)
                z_leaf = z_all[s].detach().requires_grad_(True)
                pi_action, log_pi_g, q_pi = _PolicyHeadFunction.apply(mu_leaf, z_leaf, head_out)
                sac_loss = (alpha * log_pi_g - q_pi).mean()
                extra, metrics = self.actor_extra_loss(batch, mu_leaf, pi_action, log_pi_g, q_pi,
                                                       alpha)
                actor_loss = sac_loss if extra is None else sac_loss + extra
                g_mu, g_z = torch.autograd.grad(actor_loss, [mu_leaf, z_leaf])
            sac_loss, actor_loss = sac_loss.detach(), actor_loss.detach()
        actor.params_backward([a[s] for a in actor_acts], g_mu, g_z, self._actor_grads, actor_ws)
        self.actor_opt.step(self._actor_grads.grads)

        # Temperature step.
        if self.cfg.autotune_alpha:
            self.grads["log_alpha"] = [alpha_loss]
            self.alpha_opt.step([alpha_loss])
        else:
            alpha_loss = torch.zeros((), device=self.device)

        # Polyak: phi_targ <- rho phi_targ + (1 - rho) phi.
        torch._foreach_lerp_(self._target_params, self._critic_params, 1.0 - self.cfg.polyak)
        self.num_updates += 1
        metrics.update({"loss/critic": critic_loss, "loss/actor": actor_loss,
                        "loss/sac": sac_loss, "loss/alpha": alpha_loss,
                        "alpha": alpha, "entropy": entropy, "q_mean": q_mean})
        return metrics

    def _compiled_update_step(self, kernel: sac_kernel.CompiledSACUpdate,
                              batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor | float]:
        """update_step through sac_update.c: the same update, the same noise draws. With a
        subclass's actor_extra_loss, autograd runs over the loss at the four head outputs of
        the actor step (mu, u~, log pi, q_pi as leaves) and its gradients go back to C."""
        n = batch["obs"].shape[0]
        noise = torch.empty(2 * n, self.action_dim, dtype=torch.float32)
        noise[:n].normal_()
        noise[n:].normal_()
        if self._plain_actor_loss:
            kernel.update(batch, noise)
            metrics: dict = kernel.metrics()
            metrics["loss/actor"] = metrics["loss/sac"]
        else:
            alpha = self.log_alpha.detach().exp()
            heads = kernel.forward(batch, noise)
            with torch.enable_grad():
                leaves = [heads[k].detach().requires_grad_(True)
                          for k in ("mu", "action", "log_pi", "q_pi")]
                mu, pi_action, log_pi, q_pi = leaves
                sac_loss = (alpha * log_pi - q_pi).mean()
                extra, metrics = self.actor_extra_loss(batch, mu, pi_action, log_pi, q_pi, alpha)
                actor_loss = sac_loss if extra is None else sac_loss + extra
                grads = torch.autograd.grad(actor_loss, leaves, allow_unused=True)
            kernel.backward(*grads)
            metrics.update(kernel.metrics())
            metrics["loss/actor"] = actor_loss.detach()
        if self.cfg.autotune_alpha:
            self.grads["log_alpha"] = [kernel.alpha_grad]
        self.num_updates += 1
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


class _PolicyHead:
    """The actor step from the head outputs (mu, z) on: u~, log pi (already sampled) and
    q_pi = min_j Q_j(s, u~) through the updated critics, with the backward of all three.

    backward(g_action, g_log_pi, g_q_pi) -> dL/d[mu | z] for the upstream gradients of u~,
    log pi and q_pi: dL/dq_j = g_q_pi where critic j is the minimum (the min's subgradient,
    as torch's), back through the critics to the action only (TwinQCritic.backward with
    input_cols), then SquashedGaussianActor.sample_backward over the sample's jacobian.
    """

    def __init__(self, agent: SACAgent, ws: CriticWorkspace, obs: torch.Tensor,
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
