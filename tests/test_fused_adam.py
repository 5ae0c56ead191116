"""FusedAdam (algorithms/fast/adam.py), the optimizer of every SAC update, against
torch.optim.Adam: the same parameters after every step, on both of its paths (torch's fused
kernel and the torch._foreach fallback), with and without explicit gradients, and across a
state_dict round trip."""

from __future__ import annotations

import pytest
import torch

from pripg_learner_node.algorithms.fast.adam import FusedAdam

SHAPES = [(256, 4), (256,), (256, 256), (256,), (2, 256), (2,)]  # an actor's layers
STEPS = 50
LR = 3e-4


def _params(seed: int) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return [torch.randn(s, generator=g).requires_grad_() for s in SHAPES]


def _grads(step: int) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(1000 + step)
    # scales from 1e-6 to 1e2: eps and the bias corrections matter at both ends
    return [torch.randn(s, generator=g) * 10.0 ** (i % 5 * 2 - 6) for i, s in enumerate(SHAPES)]


def _reference(steps: int, betas=(0.9, 0.999), eps=1e-8) -> list[torch.Tensor]:
    params = _params(0)
    opt = torch.optim.Adam(params, lr=LR, betas=betas, eps=eps, foreach=False, fused=False)
    for t in range(steps):
        for p, g in zip(params, _grads(t)):
            p.grad = g.clone()
        opt.step()
    return [p.detach() for p in params]


@pytest.mark.parametrize("fused", [True, False], ids=["fused_kernel", "foreach"])
@pytest.mark.parametrize("explicit", [False, True], ids=["p.grad", "grads"])
def test_every_step_matches_torch_optim_adam(fused: bool, explicit: bool):
    params, ref_params = _params(0), _params(0)
    ours = FusedAdam(params, lr=LR)
    if not fused:
        ours._fused = False
    elif not ours._fused:
        pytest.skip("this torch has no torch._fused_adam_")
    ref = torch.optim.Adam(ref_params, lr=LR, foreach=False, fused=False)
    for t in range(STEPS):
        grads = _grads(t)
        for p, q, g in zip(params, ref_params, grads):
            q.grad = g.clone()
            if not explicit:
                p.grad = g.clone()
        ours.step([g.clone() for g in grads] if explicit else None)
        ours.zero_grad()
        ref.step()
        for p, q in zip(params, ref_params):
            torch.testing.assert_close(p.detach(), q.detach(), rtol=1e-6, atol=1e-7)
        assert all(p.grad is None for p in params)
    assert float(ours.step_count) == STEPS
    for m, v, q in zip(ours.exp_avg, ours.exp_avg_sq, ref_params):
        torch.testing.assert_close(m, ref.state[q]["exp_avg"], rtol=1e-6, atol=1e-12)
        torch.testing.assert_close(v, ref.state[q]["exp_avg_sq"], rtol=1e-6, atol=1e-20)


def test_other_betas_and_eps_and_a_state_dict_round_trip_continue_as_torch():
    betas, eps = (0.5, 0.9), 1e-4
    params = _params(0)
    first = FusedAdam(params, lr=LR, betas=betas, eps=eps)
    for t in range(STEPS // 2):
        first.step(_grads(t))
    state = first.state_dict()
    resumed = FusedAdam(params, lr=1.0)  # lr, betas and eps come from the state
    resumed.load_state_dict(state)
    for t in range(STEPS // 2, STEPS):
        resumed.step(_grads(t))
    for p, q in zip(params, _reference(STEPS, betas, eps)):
        torch.testing.assert_close(p.detach(), q, rtol=1e-6, atol=1e-7)


def test_a_step_without_gradients_is_refused():
    opt = FusedAdam(_params(0), lr=LR)
    with pytest.raises(ValueError, match="every parameter needs a gradient"):
        opt.step()
    with pytest.raises(ValueError, match="one gradient per parameter"):
        opt.step(_grads(0)[:2])
