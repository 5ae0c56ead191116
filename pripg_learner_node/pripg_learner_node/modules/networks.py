"""Networks: the squashed Gaussian actor (Section V-C) and the twin soft Q critics (Section II-E).

The actor outputs u~ = scale * tanh(mu_theta(s) + eps) + bias with eps ~ N(0, sigma_theta(s)^2 I),
scale = (u_high - u_low) / 2 and bias = (u_high + u_low) / 2, so the pre-activation mean
mu_theta(s) is exactly the "logit" of Section V-C that eq. (PlannerLogit) targets.

The twin critics Q_phi1, Q_phi2 are one module whose weights carry a leading dimension of 2:
each layer is a single batched matmul (torch.baddbmm) for both critics, which halves the number
of kernel launches and Python calls of an SAC update compared with two nn.Sequential critics.

Manual backward (used by the manual SAC update, fast/manual.py, under torch.no_grad()): both modules offer a
forward that keeps the layer activations (forward_with_activations, the same math as forward,
optionally into preallocated workspaces) and a hand-written backward over them, so an update
needs no autograd graph. For a layer h_out = act(h_in W + b) (actor: h_in W^T + b, nn.Linear
layout) and an upstream gradient G = dL/dh_out:

    D = G * act'(.)      act' from the output: relu: [h_out > 0], tanh: 1 - h_out^2,
                         elu: 1 if h_out > 0 else h_out + 1
    dL/dW = h_in^T D     (critic: one bmm for both critics; actor: D^T h_in)
    dL/db = sum_batch D
    dL/dh_in = D W^T     (actor: D W)

TwinQCritic.backward stops at the first layer either with its parameter gradients (critic step)
or with dL/du, the gradient w.r.t. the action columns of the input only (actor step: the
critics are frozen, their weight gradients are never formed). SquashedGaussianActor.
sample_jacobian / sample_backward are the derivative of the reparameterized sample and
params_backward that of the two heads and the trunk (the heads' forward is one transposed
product of both; the parameters stay the separate `mean` / `log_std` nn.Linear of the
checkpoint format).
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
# act'(x) * g from the activation's output h = act(x), written into g (a fresh gradient).
_ACTIVATION_BACKWARD_ = {
    "relu": lambda g, h: torch.ops.aten.threshold_backward.grad_input(g, h, 0.0, grad_input=g),
    "tanh": lambda g, h: torch.ops.aten.tanh_backward.grad_input(g, h, grad_input=g),
    "elu": lambda g, h: torch.ops.aten.elu_backward.grad_input(g, 1.0, 1.0, 1.0, True, h,
                                                               grad_input=g),
}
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
        self.activation = activation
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
        log_std, _ = self.squash_log_std(self.log_std(x))
        return mu, log_std

    @property
    def log_std_half_range(self) -> float:
        return 0.5 * (self.log_std_max - self.log_std_min)

    def squash_log_std(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """log_std head pre-activation z -> (log_std, tanh(z)): a smooth clamp into
        [log_std_min, log_std_max], log_std = lo + c (tanh z + 1) with c the half range."""
        t = torch.tanh(z)
        c = self.log_std_half_range
        return (t * c).add_(self.log_std_min + c), t

    def squash(self, raw: torch.Tensor) -> torch.Tensor:
        """Pre-activation -> action in the env bounds."""
        return torch.tanh(raw) * self.action_scale + self.action_bias

    def sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Reparameterized sample: (u~ in env bounds, log pi(u~|s) of shape (B,), mu)."""
        mu, log_std = self(obs)
        action, log_prob, _, _ = self.sample_given_noise(mu, log_std, torch.randn_like(mu))
        return action, log_prob, mu

    def sample_action(self, obs: torch.Tensor) -> torch.Tensor:
        """The action of sample(obs) (the same noise draw) without log pi: what acting needs."""
        mu, log_std = self(obs)
        raw = torch.addcmul(mu, log_std.exp(), torch.randn_like(mu))
        return torch.addcmul(self.action_bias, torch.tanh(raw), self.action_scale)

    def sample_given_noise(self, mu: torch.Tensor, log_std: torch.Tensor, noise: torch.Tensor
                           ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """u~ = scale tanh(raw) + bias with raw = mu + exp(log_std) noise. Returns (u~,
        log pi(u~|s) of shape (B,), std, tanh(raw)); the last two are what sample_jacobian
        needs.

        log pi = sum_i [-noise_i^2 / 2 - log_std_i - log(2 pi) / 2 - log(1 - tanh^2 raw_i)]
                 - sum_i log scale_i      ((raw - mu) / std is the noise itself), with
        -log(1 - tanh^2 x) = 2 (x + softplus(-2x) - log 2), the stable form of
        tanh_log_det_jacobian, regrouped to fewer elementwise ops.
        """
        std = log_std.exp()
        raw = torch.addcmul(mu, std, noise)
        tanh_raw = torch.tanh(raw)
        per_dim = torch.add(raw, F.softplus(-2.0 * raw)).mul_(2.0)
        per_dim.sub_(torch.addcmul(log_std, noise, noise, value=0.5))
        const = -self.action_dim * (0.5 * math.log(2 * math.pi) + 2.0 * LOG_2)
        log_prob = per_dim.sum(-1).add_(const).sub_(torch.log(self.action_scale).sum())
        return torch.addcmul(self.action_bias, tanh_raw, self.action_scale), log_prob, std, \
            tanh_raw

    # ------------------------------------------------------------------ manual forward/backward
    def trunk_linears(self) -> list[nn.Linear]:
        return [m for m in self.trunk if isinstance(m, nn.Linear)]

    def forward_with_activations(self, obs: torch.Tensor, ws: ActorWorkspace | None = None
                                 ) -> tuple[torch.Tensor, torch.Tensor, list[torch.Tensor]]:
        """Same math as forward, keeping what params_backward needs: (mu, z, [obs, h_1, ...,
        h_L]) with z the log_std head's pre-activation (squash_log_std(z) = log_std). With ws,
        everything is written into its buffers."""
        act = _FUNCTIONAL_INPLACE[self.activation]
        acts = [obs]
        for i, lin in enumerate(self.trunk_linears()):
            out = None if ws is None else ws.hidden[i]
            acts.append(act(torch.addmm(lin.bias, acts[-1], lin.weight.t(), out=out)))
        # Both heads as one transposed product [W_mu; W_z] h^T, (2 dim(U), B): a (B, h) x (h, 2)
        # matmul measured 3x slower than this (2, h) x (h, B) one. mu and z are then copied out
        # contiguous (elementwise ops on strided views, e.g. tanh, measured up to 10x slower).
        p = self.action_dim
        w = torch.cat([self.mean.weight, self.log_std.weight])
        b = torch.cat([self.mean.bias, self.log_std.bias]).unsqueeze(1)
        out_t = torch.addmm(b, w, acts[-1].t(), out=None if ws is None else ws.head_t)
        if ws is None:
            return out_t[:p].t().contiguous(), out_t[p:].t().contiguous(), acts
        return ws.mu.copy_(out_t[:p].t()), ws.z.copy_(out_t[p:].t()), acts

    def sample_jacobian(self, noise: torch.Tensor, std: torch.Tensor, tanh_raw: torch.Tensor,
                        tanh_z: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """The local derivatives of the reparameterized sample (noise held fixed), for
        sample_backward. With raw = mu + std noise, log_std = lo + c (tanh z + 1):

            d u~ / d raw         = scale (1 - tanh^2 raw)
            d log pi / d raw     = 2 tanh raw       (of -log(1 - tanh^2 raw); the Gaussian term
                                                     -noise^2/2 depends on neither mu nor std)
            d raw / d log_std    = std noise,   d log pi / d log_std = -1 (direct)
            d log_std / d z      = c (1 - tanh^2 z),   d raw / d mu = 1
        """
        du_draw = (1.0 - tanh_raw * tanh_raw).mul_(self.action_scale)
        dlogstd_dz = (1.0 - tanh_z * tanh_z).mul_(self.log_std_half_range)
        return du_draw, 2.0 * tanh_raw, std * noise, dlogstd_dz

    def sample_backward(self, jacobian: tuple[torch.Tensor, ...], g_action: torch.Tensor | None,
                        g_log_pi: torch.Tensor | float) -> tuple[torch.Tensor, torch.Tensor]:
        """(dL/dmu, dL/dz) of a loss with gradient g_action (B, dim(U)) or None (zero) w.r.t. u~
        and g_log_pi ((B, 1) or a scalar) w.r.t. log pi(u~|s), by the chain rule over
        sample_jacobian: dL/draw = g_action du~/draw + g_log_pi dlog pi/draw = dL/dmu,
        dL/dz = (dL/draw draw/dlog_std - g_log_pi) dlog_std/dz."""
        du_draw, dlogpi_draw, draw_dlogstd, dlogstd_dz = jacobian
        g_raw = dlogpi_draw * g_log_pi
        if g_action is not None:
            g_raw.addcmul_(g_action, du_draw)
        g_z = (g_raw * draw_dlogstd).sub_(g_log_pi).mul_(dlogstd_dz)
        return g_raw, g_z

    def params_backward(self, acts: list[torch.Tensor], g_mu: torch.Tensor, g_z: torch.Tensor,
                        grads: ActorGrads, ws: ActorWorkspace | None = None) -> None:
        """Backprop (dL/dmu, dL/dz) (B, dim(U)) each through the heads and the trunk into the
        buffers of `grads` (acts from forward_with_activations on the same batch rows); with
        ws, the hidden-layer gradients are written into its buffers."""
        act_backward = _ACTIVATION_BACKWARD_[self.activation]
        x = acts[-1]
        torch.mm(g_mu.t(), x, out=grads.mean_weight)
        torch.sum(g_mu, 0, out=grads.mean_bias)
        torch.mm(g_z.t(), x, out=grads.log_std_weight)
        torch.sum(g_z, 0, out=grads.log_std_bias)
        linears = self.trunk_linears()
        if not linears:
            return
        scratch = [None] * len(linears) if ws is None else ws.grad_hidden
        d = torch.mm(g_mu, self.mean.weight, out=scratch[-1]).addmm_(g_z, self.log_std.weight)
        for i in range(len(linears) - 1, -1, -1):
            d = act_backward(d, acts[i + 1])
            torch.mm(d.t(), acts[i], out=grads.weights[i])
            torch.sum(d, 0, out=grads.biases[i])
            if i > 0:
                d = torch.mm(d, linears[i].weight, out=scratch[i - 1])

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
        return self.forward_with_activations(obs, action)[0]

    def forward_with_activations(self, obs: torch.Tensor, action: torch.Tensor,
                                 ws: CriticWorkspace | None = None
                                 ) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """(q of shape (n, B), [input, h_1, ..., h_L]): the layer inputs backward needs. With
        ws, everything is written into its buffers (valid until ws is used again)."""
        act = _FUNCTIONAL_INPLACE[self.activation]
        # Both critics read the same input: a stride-0 expand (with ws: copied per critic into
        # its buffer, the batched matmul of a contiguous input measured 20% faster). Every layer
        # is then one (2, B, in) x (2, in, out) batched matmul (a first layer computed as one
        # (B, in) x (in, 2h) matmul needs a transposed, copied layout and measured slower).
        if ws is None:
            h = torch.cat([obs, action], dim=-1).expand(self.num_critics, -1, -1)
        else:
            h = ws.input
            torch.cat([obs, action], dim=-1, out=h[0])
            h[1:].copy_(h[:1])
        acts = [h]
        weights, biases = self.layer_params()
        last = len(weights) - 1
        for i, (w, b) in enumerate(zip(weights, biases)):
            h = torch.baddbmm(b, h, w, out=None if ws is None else ws.layers[i])
            if i < last:
                h = act(h)
                acts.append(h)
        return h.squeeze(-1), acts

    def layer_params(self) -> tuple[tuple[nn.Parameter, ...], tuple[nn.Parameter, ...]]:
        """(weights, biases) as tuples (ParameterList indexing costs ~1 us a call)."""
        return tuple(self.weights._parameters.values()), tuple(self.biases._parameters.values())

    def backward(self, acts: list[torch.Tensor], dq: torch.Tensor,
                 grads: CriticGrads | None = None, input_cols: slice | None = None,
                 ws: CriticWorkspace | None = None) -> torch.Tensor | None:
        """Backprop dq = dL/dq (n, B) through both critics (acts from forward_with_activations).

        grads given: the parameter gradients are written into its buffers (critic step).
        input_cols given: returns dL/d input[:, input_cols], summed over the critics (the
        actor step's dL/du with input_cols = the action columns); the first layer's weight
        rows outside input_cols then take part in no matmul at all. With ws, the hidden-layer
        gradients are written into its buffers.
        """
        act_backward = _ACTIVATION_BACKWARD_[self.activation]
        weights, _ = self.layer_params()
        last = len(weights) - 1
        scratch = [None] * last if ws is None else ws.grad_hidden
        d = dq.unsqueeze(-1)
        for i in range(last, -1, -1):
            if grads is not None:
                if i == last:  # one output: (d^T h) into the (k, 1, h) view, 3x faster than h^T d
                    torch.bmm(d.transpose(1, 2), acts[i],
                              out=grads.weights[i].view(d.shape[0], 1, -1))
                else:
                    torch.bmm(acts[i].transpose(1, 2), d, out=grads.weights[i])
                torch.sum(d, 1, keepdim=True, out=grads.biases[i])
            if i > 0:
                if i == last:  # one output: d w^T is an outer product, a broadcast multiply
                    d = torch.mul(d, weights[i].transpose(1, 2), out=scratch[i - 1])
                else:
                    d = torch.bmm(d, weights[i].transpose(1, 2), out=scratch[i - 1])
                d = act_backward(d, acts[i])
        if input_cols is None:
            return None
        # (W_u d^T) summed over the critics, transposed: a (cols, h) x (h, B) product measured
        # 3x faster than the (B, h) x (h, cols) one.
        return torch.bmm(weights[0][:, input_cols], d.transpose(1, 2)).sum(0).t()


class CriticWorkspace:
    """Preallocated forward and backward buffers of a TwinQCritic (and of its target, same
    shapes) for batch size n. Fresh tensors of these sizes come from the OS again on every
    update (measured ~670 page faults per update, ~1 ms on the 2-core CPU); these stay put."""

    def __init__(self, critic: TwinQCritic, n: int) -> None:
        k = critic.num_critics
        kw = {"dtype": critic.weights[0].dtype, "device": critic.weights[0].device}
        self.input = torch.empty(k, n, critic.weights[0].shape[1], **kw)
        self.layers = [torch.empty(k, n, w.shape[2], **kw) for w in critic.weights]
        self.grad_hidden = [torch.empty(k, n, w.shape[2], **kw) for w in critic.weights[:-1]]


class ActorWorkspace:
    """Preallocated buffers of a SquashedGaussianActor: the forward over `rows` rows, the
    backward over `n` rows (see CriticWorkspace)."""

    def __init__(self, actor: SquashedGaussianActor, rows: int, n: int) -> None:
        linears = actor.trunk_linears()
        kw = {"dtype": actor.mean.weight.dtype, "device": actor.mean.weight.device}
        self.hidden = [torch.empty(rows, lin.out_features, **kw) for lin in linears]
        self.head_t = torch.empty(2 * actor.action_dim, rows, **kw)
        self.mu = torch.empty(rows, actor.action_dim, **kw)
        self.z = torch.empty(rows, actor.action_dim, **kw)
        self.grad_hidden = [torch.empty(n, lin.out_features, **kw) for lin in linears]


class CriticGrads:
    """Gradient buffers of a TwinQCritic, reused by every update; `.grads` is in the order of
    critic.parameters() (what FusedAdam takes)."""

    def __init__(self, critic: TwinQCritic) -> None:
        self.weights = [torch.zeros_like(w) for w in critic.weights]
        self.biases = [torch.zeros_like(b) for b in critic.biases]
        by_name = {f"weights.{i}": g for i, g in enumerate(self.weights)}
        by_name.update({f"biases.{i}": g for i, g in enumerate(self.biases)})
        self.grads = [by_name[name] for name, _ in critic.named_parameters()]


class ActorGrads:
    """Gradient buffers of a SquashedGaussianActor, reused by every update; `.grads` is in the
    order of actor.parameters()."""

    def __init__(self, actor: SquashedGaussianActor) -> None:
        self.mean_weight = torch.zeros_like(actor.mean.weight)
        self.mean_bias = torch.zeros_like(actor.mean.bias)
        self.log_std_weight = torch.zeros_like(actor.log_std.weight)
        self.log_std_bias = torch.zeros_like(actor.log_std.bias)
        linears = actor.trunk_linears()
        self.weights = [torch.zeros_like(lin.weight) for lin in linears]
        self.biases = [torch.zeros_like(lin.bias) for lin in linears]
        by_name = {"mean.weight": self.mean_weight, "mean.bias": self.mean_bias,
                   "log_std.weight": self.log_std_weight, "log_std.bias": self.log_std_bias}
        k = 0
        for name, module in actor.trunk.named_children():
            if isinstance(module, nn.Linear):
                by_name[f"trunk.{name}.weight"] = self.weights[k]
                by_name[f"trunk.{name}.bias"] = self.biases[k]
                k += 1
        self.grads = [by_name[name] for name, _ in actor.named_parameters()]
