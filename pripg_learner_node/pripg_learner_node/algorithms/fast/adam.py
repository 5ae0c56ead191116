"""Adam (Kingma & Ba 2015) as one fused kernel per step: the optimizer of every SAC update.

The same update as torch.optim.Adam (betas 0.9/0.999, eps 1e-8, no weight decay), without its
per-call Python bookkeeping: torch.optim.Adam.step + zero_grad cost ~0.5-0.8 ms of Python per
call on the 2-core development CPU, several percent of an SAC update that makes three
optimizer steps. All three update kernels (sac.py's autograd one, manual.py, kernel.py) step
the same FusedAdam objects, so a checkpoint's optimizer state is the same whichever ran and
any of them can continue another's run; the compiled kernel writes into its moments and step
counter directly.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import torch


class FusedAdam:
    """Adam over a fixed list of parameters, one fused kernel per step.

    Uses torch._fused_adam_ where available, else the same math with torch._foreach ops.
    step() takes the parameters' .grad (after loss.backward(), as torch.optim) or an explicit
    list of gradients (the hand-written backward's buffers).
    """

    def __init__(self, params: Iterable[torch.Tensor], lr: float,
                 betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8) -> None:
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
