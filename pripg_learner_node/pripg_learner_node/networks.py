"""Networks: the squashed Gaussian actor (Section V-C) and the twin soft Q critics (Section II-E).

The actor outputs u~ = scale * tanh(mu_theta(s) + eps) + bias with eps ~ N(0, sigma_theta(s)^2 I),
scale = (u_high - u_low) / 2 and bias = (u_high + u_low) / 2, so the pre-activation mean
mu_theta(s) is exactly the "logit" of Section V-C that eq. (PlannerLogit) targets.

The twin critics Q_phi1, Q_phi2 are one module whose weights carry a leading dimension of 2:
each layer is a single batched matmul (torch.baddbmm) for both critics, which halves the number
of kernel launches and Python calls of an SAC update compared with two nn.Sequential critics
(on the 2-core CPU at one thread, forward + backward measured the same as two nn.Linear
stacks: the matmuls dominate there; the launch savings matter on a GPU).
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

_ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU}
# In-place activations on fresh matmul outputs: autograd allows it (their backward reads the
# output) and it saves one allocation per layer and pass.
_FUNCTIONAL_INPLACE = {"relu": torch.relu_, "tanh": torch.tanh_,
                       "elu": lambda x: F.elu(x, inplace=True)}
LOG_2 = math.log(2.0)


def activation_class(name: str) -> type[nn.Module]:
    if name not in _ACTIVATIONS:
        raise ValueError(f"activation must be one of {sorted(_ACTIVATIONS)}, got {name!r}")
    return _ACTIVATIONS[name]


def mlp(in_dim: int, hidden_sizes: tuple[int, ...] | list[int], activation: str) -> nn.Sequential:
    """in_dim -> hidden_sizes with an activation after every layer."""
    act = activation_class(activation)
    layers: list[nn.Module] = []
    for h in hidden_sizes:
        layers += [nn.Linear(in_dim, int(h)), act(inplace=True) if act is not nn.Tanh else act()]
        in_dim = int(h)
    return nn.Sequential(*layers)


def tanh_log_det_jacobian(x: torch.Tensor) -> torch.Tensor:
    """log(1 - tanh(x)^2), numerically stable: 2 (log 2 - x - softplus(-2x))."""
    return 2.0 * (LOG_2 - x - F.softplus(-2.0 * x))


class SquashedGaussianActor(nn.Module):
    """pi_theta(. | s): a tanh-squashed Gaussian scaled to the action bounds [low, high].

    forward(obs) -> (mu, log_std): mu is the pre-activation mean (logit) mu_theta(s).
    """

    def __init__(self, obs_dim: int, action_dim: int, action_low, action_high,
                 hidden_sizes: tuple[int, ...] = (256, 256), activation: str = "relu",
                 log_std_min: float = -5.0, log_std_max: float = 2.0) -> None:
        super().__init__()
        low = torch.as_tensor(action_low, dtype=torch.float32).reshape(-1)
        high = torch.as_tensor(action_high, dtype=torch.float32).reshape(-1)
        if low.shape != (action_dim,) or high.shape != (action_dim,):
            raise ValueError(f"action bounds must have shape ({action_dim},)")
        if not torch.all(torch.isfinite(low) & torch.isfinite(high) & (high > low)):
            raise ValueError("action bounds must be finite with high > low")
        self.obs_dim, self.action_dim = int(obs_dim), int(action_dim)
        self.trunk = mlp(obs_dim, hidden_sizes, activation)
        last = int(hidden_sizes[-1]) if len(hidden_sizes) else obs_dim
        self.mean = nn.Linear(last, action_dim)
        self.log_std = nn.Linear(last, action_dim)
        self.log_std_min, self.log_std_max = float(log_std_min), float(log_std_max)
        self.register_buffer("action_scale", (high - low) / 2.0)
        self.register_buffer("action_bias", (high + low) / 2.0)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = self.trunk(obs)
        mu = self.mean(x)
        log_std = torch.tanh(self.log_std(x))  # smooth clamp into [log_std_min, log_std_max]
        log_std = self.log_std_min + 0.5 * (self.log_std_max - self.log_std_min) * (log_std + 1)
        return mu, log_std

    def squash(self, raw: torch.Tensor) -> torch.Tensor:
        """Pre-activation -> action in the env bounds."""
        return torch.tanh(raw) * self.action_scale + self.action_bias

    def sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Reparameterized sample: (u~ in env bounds, log pi(u~|s) of shape (B,), mu)."""
        mu, log_std = self(obs)
        noise = torch.randn_like(mu)
        raw = mu + log_std.exp() * noise
        # (raw - mu) / std is the noise itself: the Gaussian term needs no division.
        gauss = -0.5 * noise.pow(2) - log_std - 0.5 * math.log(2 * math.pi)
        log_prob = (gauss - tanh_log_det_jacobian(raw)).sum(-1) - torch.log(self.action_scale).sum()
        return self.squash(raw), log_prob, mu

    def sample_raw(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(pre-tanh sample, its log-probability); used by PPO, which stores the raw sample."""
        mu, log_std = self(obs)
        raw = mu + log_std.exp() * torch.randn_like(mu)
        return raw, self._log_prob(raw, mu, log_std)

    def log_prob_raw(self, obs: torch.Tensor, raw: torch.Tensor) -> torch.Tensor:
        mu, log_std = self(obs)
        return self._log_prob(raw, mu, log_std)

    def _log_prob(self, raw: torch.Tensor, mu: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
        # Gaussian log-density of raw, minus log|d u~ / d raw| = log(scale (1 - tanh^2(raw))).
        gauss = -0.5 * ((raw - mu) / log_std.exp()).pow(2) - log_std - 0.5 * math.log(2 * math.pi)
        correction = tanh_log_det_jacobian(raw) + torch.log(self.action_scale)
        return (gauss - correction).sum(-1)

    @torch.no_grad()
    def act_deterministic(self, obs: torch.Tensor) -> torch.Tensor:
        """Deployment action: scale * tanh(mu_theta(s)) + bias, inside the action bounds."""
        mu, _ = self(obs)
        return self.squash(mu)


class TwinQCritic(nn.Module):
    """Q_phi1(s, u), Q_phi2(s, u) as one module: weights of shape (2, in, out).

    forward(obs, action) -> (2, B) tensor, row j is Q_phij.
    """

    def __init__(self, obs_dim: int, action_dim: int,
                 hidden_sizes: tuple[int, ...] = (256, 256), activation: str = "relu",
                 num_critics: int = 2) -> None:
        super().__init__()
        if activation not in _FUNCTIONAL_INPLACE:
            raise ValueError(f"activation must be one of {sorted(_FUNCTIONAL_INPLACE)}, "
                             f"got {activation!r}")
        self.activation = activation
        self.num_critics = int(num_critics)
        sizes = [obs_dim + action_dim, *[int(h) for h in hidden_sizes], 1]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
            # nn.Linear's default init, per critic: U(-1/sqrt(fan_in), 1/sqrt(fan_in)).
            bound = 1.0 / math.sqrt(fan_in)
            self.weights.append(nn.Parameter(
                torch.empty(num_critics, fan_in, fan_out).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(
                torch.empty(num_critics, 1, fan_out).uniform_(-bound, bound)))

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        act = _FUNCTIONAL_INPLACE[self.activation]
        # Both critics read the same input: a stride-0 expand, no copy. Every layer is then one
        # contiguous (2, B, in) x (2, in, out) batched matmul (a first layer computed as one
        # (B, in) x (in, 2h) matmul needs a transposed, copied layout and measured slower).
        h = torch.cat([obs, action], dim=-1).expand(self.num_critics, -1, -1)
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = torch.baddbmm(b, h, w)
            if i < last:
                h = act(h)
        return h.squeeze(-1)
