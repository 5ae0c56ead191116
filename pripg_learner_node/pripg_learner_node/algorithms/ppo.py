"""PPO (Schulman et al. 2017) with clipped surrogate (clip 0.2, Section VI-C) and GAE.

The baseline uses the same vector env, the same Agent interface as the SAC family and the same
squashed Gaussian actor (networks.py), so its policy file deploys exactly like P2P-SAC's. The
rollout stores the pre-tanh sample, so log-probabilities are exact (no atanh of a saturated
action). Time-limit truncations bootstrap: r <- r + gamma V(s_final). PPO ignores the planner.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from pripg_learner_node.algorithms.sac import make_adam, resolve_device
from pripg_learner_node.config import PPOConfig, RunConfig
from pripg_learner_node.modules.networks import SquashedGaussianActor, mlp
from pripg_learner_node.storage.replay import TransitionBatch


class PPOAgent:
    algo = "ppo"
    # update() needs this step's transition in the rollout first (Runner.step)
    update_reads_replay_only = False

    def __init__(self, obs_dim: int, action_dim: int, action_low, action_high,
                 config: RunConfig | None = None, device: str | torch.device = "cpu",
                 seed: int = 0, num_envs: int = 1) -> None:
        self.config = config or RunConfig(algo=self.algo)
        self.cfg: PPOConfig = self.config.ppo
        net = self.config.network
        self.device = resolve_device(device) if isinstance(device, str) else device
        self.obs_dim, self.action_dim, self.num_envs = int(obs_dim), int(action_dim), int(num_envs)
        self.action_low = np.asarray(action_low, np.float32).reshape(action_dim)
        self.action_high = np.asarray(action_high, np.float32).reshape(action_dim)
        self.actor = SquashedGaussianActor(obs_dim, action_dim, self.action_low, self.action_high,
                                           tuple(net.hidden_sizes), net.activation,
                                           net.log_std_min, net.log_std_max).to(self.device)
        last = int(net.hidden_sizes[-1]) if len(net.hidden_sizes) else obs_dim
        self.value = nn.Sequential(mlp(obs_dim, tuple(net.hidden_sizes), net.activation),
                                   nn.Linear(last, 1)).to(self.device)
        self.opt = make_adam(list(self.actor.parameters()) + list(self.value.parameters()),
                             self.cfg.lr)
        T, B = self.cfg.rollout_steps, self.num_envs
        z = lambda *s: torch.zeros(*s, device=self.device)  # noqa: E731
        self.rollout = {"obs": z(T, B, obs_dim), "raw": z(T, B, action_dim), "log_prob": z(T, B),
                        "value": z(T, B), "reward": z(T, B), "done": z(T, B)}
        self.step = 0
        self.last_next_obs = z(B, obs_dim)
        self._pending: tuple[torch.Tensor, ...] | None = None
        self.env_steps = 0
        self.num_updates = 0

    def policy_action(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        o = torch.as_tensor(np.asarray(obs, np.float32), device=self.device)
        with torch.no_grad():
            return self.actor.act_deterministic(o).cpu().numpy() if deterministic else \
                self.actor.squash(self.actor.sample_raw(o)[0]).cpu().numpy()

    def act(self, obs: np.ndarray, planner_action=None, planner_valid=None,
            deterministic: bool = False) -> np.ndarray:
        obs = np.asarray(obs, np.float32)
        if obs.shape != (self.num_envs, self.obs_dim):
            raise ValueError(f"obs must have shape ({self.num_envs}, {self.obs_dim}), "
                             f"got {obs.shape}")
        if deterministic:
            return self.policy_action(obs, True)
        o = torch.from_numpy(obs).to(self.device)
        with torch.no_grad():
            raw, log_prob = self.actor.sample_raw(o)
            value = self.value(o).squeeze(-1)
        self._pending = (o, raw, log_prob, value)
        return self.actor.squash(raw).cpu().numpy()

    def observe(self, batch: TransitionBatch) -> None:
        if self._pending is None:
            raise ValueError("PPOAgent.observe() needs a preceding act() of the same step")
        o, raw, log_prob, value = self._pending
        self._pending = None
        reward = torch.as_tensor(batch.reward, dtype=torch.float32, device=self.device)
        next_obs = torch.as_tensor(batch.next_obs, dtype=torch.float32, device=self.device)
        truncated = torch.as_tensor(batch.truncated & ~batch.terminated, device=self.device)
        if bool(truncated.any()):
            with torch.no_grad():
                reward = reward + self.cfg.gamma * truncated * self.value(next_obs).squeeze(-1)
        done = torch.as_tensor(batch.terminated | batch.truncated, dtype=torch.float32,
                               device=self.device)
        i = self.step
        for key, val in (("obs", o), ("raw", raw), ("log_prob", log_prob), ("value", value),
                         ("reward", reward), ("done", done)):
            self.rollout[key][i] = val
        self.last_next_obs = next_obs
        self.step += 1
        self.env_steps += len(batch)

    def update(self) -> dict[str, float]:
        if self.step < self.cfg.rollout_steps:
            return {}
        c, r = self.cfg, self.rollout
        with torch.no_grad():
            next_value = self.value(self.last_next_obs).squeeze(-1)
            adv = torch.zeros_like(r["reward"])
            last = torch.zeros_like(next_value)
            for t in reversed(range(c.rollout_steps)):  # GAE(lambda)
                nv = next_value if t == c.rollout_steps - 1 else r["value"][t + 1]
                nonterminal = 1.0 - r["done"][t]
                delta = r["reward"][t] + c.gamma * nv * nonterminal - r["value"][t]
                last = delta + c.gamma * c.gae_lambda * nonterminal * last
                adv[t] = last
            ret = adv + r["value"]
        flat = {k: v.reshape(-1, *v.shape[2:]) for k, v in r.items()}
        flat_adv, flat_ret = adv.reshape(-1), ret.reshape(-1)
        n = flat_adv.shape[0]
        stats = []
        for _ in range(c.epochs):
            perm = torch.randperm(n, device=self.device)
            for start in range(0, n, c.minibatch_size):
                idx = perm[start:start + c.minibatch_size]
                a = flat_adv[idx]
                a = (a - a.mean()) / (a.std(unbiased=False) + 1e-8)
                new_log_prob = self.actor.log_prob_raw(flat["obs"][idx], flat["raw"][idx])
                ratio = (new_log_prob - flat["log_prob"][idx]).exp()
                policy_loss = -torch.min(ratio * a, ratio.clamp(1 - c.clip_ratio,
                                                                1 + c.clip_ratio) * a).mean()
                value = self.value(flat["obs"][idx]).squeeze(-1)
                value_loss = (value - flat_ret[idx]).pow(2).mean()
                entropy = -new_log_prob.mean()  # sample estimate (no closed form after tanh)
                loss = policy_loss + c.value_coef * value_loss - c.entropy_coef * entropy
                self.opt.zero_grad(set_to_none=True)
                loss.backward()
                nn.utils.clip_grad_norm_(list(self.actor.parameters()) +
                                         list(self.value.parameters()), c.max_grad_norm)
                self.opt.step()
                self.num_updates += 1
                stats.append(torch.stack([policy_loss.detach(), value_loss.detach(),
                                          entropy.detach(),
                                          ((ratio - 1).abs() > c.clip_ratio).float().mean()]))
        self.step = 0
        s = torch.stack(stats).mean(0).tolist()
        return {"loss/policy": s[0], "loss/value": s[1], "entropy": s[2], "clip_fraction": s[3]}

    def train_metrics(self) -> dict[str, float]:
        return {"rollout/step": float(self.step)}

    def state_dict(self) -> dict:
        return {"algo": self.algo, "actor": self.actor.state_dict(),
                "value": self.value.state_dict(), "opt": self.opt.state_dict(),
                "rollout": {k: v.detach().cpu().clone() for k, v in self.rollout.items()},
                "step": self.step, "last_next_obs": self.last_next_obs.cpu().clone(),
                "env_steps": self.env_steps, "num_updates": self.num_updates}

    def load_state_dict(self, state: dict) -> None:
        if state.get("algo") != self.algo:
            raise ValueError(f"checkpoint is for algo {state.get('algo')!r}, not {self.algo!r}")
        self.actor.load_state_dict(state["actor"])
        self.value.load_state_dict(state["value"])
        self.opt.load_state_dict(state["opt"])
        for k, v in state["rollout"].items():
            if v.shape != self.rollout[k].shape:
                raise ValueError(f"PPO rollout {k}: shape {tuple(v.shape)} does not match")
            self.rollout[k].copy_(v)
        self.step = int(state["step"])
        self.last_next_obs = state["last_next_obs"].to(self.device)
        self.env_steps = int(state["env_steps"])
        self.num_updates = int(state["num_updates"])
