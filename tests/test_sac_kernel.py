"""The fast SAC updates (fast/: manual.py, kernel.py with csrc/sac_update.c): the choice of
SACConfig.update_kernel, the compiled kernel's binding, equivalence with sac.py's autograd
update over many updates. One update of every algorithm against autograd: test_sac.py."""

import copy
import logging

import numpy as np
import pytest
import torch
from test_sac import random_batch, small_config

from pripg_learner_node.algorithms.fast import kernel
from pripg_learner_node.algorithms.p2p_sac import P2PSACAgent
from pripg_learner_node.algorithms.sac import SACAgent
from pripg_learner_node.config import RunConfig, validate

torch.set_num_threads(1)


def _agent(kernel, cls=SACAgent, algo="sac", seed=0):
    cfg = small_config() if algo == "sac" else RunConfig(algo=algo)
    cfg.sac.update_kernel = kernel
    if algo != "sac":
        cfg.network.hidden_sizes, cfg.sac.batch_size = (32, 32), 64
        cfg.sac.learning_starts, cfg.sac.buffer_capacity = 0, 2000
        cfg.p2p.planner_capacity = 1000
        cfg.p2p.schedule.plateau_steps = 300  # immature for the first 2 batches, then mature
    torch.manual_seed(seed)
    agent = cls(4, 2, [-1.0, 0.0], [3.0, 0.5], cfg, "cpu", seed=seed)
    return agent


def _feed(agent, rng, steps=4):
    for _ in range(steps):
        b = random_batch(rng, 128)
        b.action = rng.uniform([-1.0, 0.0], [3.0, 0.5], (128, 2)).astype(np.float32)
        b.planner_action = rng.uniform([-1.0, 0.0], [3.0, 0.5], (128, 2)).astype(np.float32)
        b.planner_valid = rng.random(128) < 0.7
        agent.observe(b)


@pytest.mark.parametrize("algo", ["sac", "p2p_sac"])
def test_the_three_kernels_train_alike(algo):
    """60 updates from the same seed: all three kernels draw the same noise and batches, so
    the manual and the compiled one agree with the autograd one to float32 rounding, P2P-SAC
    across its maturity switch."""
    cls = P2PSACAgent if algo == "p2p_sac" else SACAgent
    kernels = ("autograd", "manual", "compiled")
    agents = {k: _agent(k, cls, algo) for k in kernels}
    assert [agents[k].update_kernel_in_use for k in kernels] == list(kernels)
    metrics = {}
    for k, agent in agents.items():
        rng = np.random.default_rng(1)
        torch.manual_seed(1)
        metrics[k] = []
        for _ in range(6):
            _feed(agent, rng, 1)
            for _ in range(10):
                metrics[k].append(agent.update())
        if algo == "p2p_sac":
            assert agent.maturity == 1
    for fast in ("manual", "compiled"):
        for key in ("loss/critic", "loss/actor", "alpha", "entropy"):
            got = np.array([m[key] for m in metrics[fast]])
            want = np.array([m[key] for m in metrics["autograd"]])
            np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-6, err_msg=f"{fast} {key}")
        for (name, p), q in zip(agents[fast].actor.named_parameters(),
                                agents["autograd"].actor.parameters()):
            torch.testing.assert_close(p, q, rtol=1e-4, atol=1e-6, msg=f"{fast} actor.{name}")
    assert all(agents[k].actor_opt.step_count == 60 for k in kernels)


def test_each_kernel_continues_another_kernels_checkpoint():
    """The optimizers' state is one format (FusedAdam) for all kernels: a state_dict written
    under one kernel resumes under any other, which then trains like the first would have."""
    kernels = ("autograd", "manual", "compiled")
    for first in kernels:
        start = _agent(first, P2PSACAgent, "p2p_sac")
        _feed(start, np.random.default_rng(0))
        for _ in range(5):
            start.update()
        state = copy.deepcopy(start.state_dict())
        actors = {}
        for then in kernels:
            agent = _agent(then, P2PSACAgent, "p2p_sac", seed=7)  # other init: all comes from state
            agent.load_state_dict(copy.deepcopy(state))
            torch.manual_seed(3)
            for _ in range(5):
                agent.update()
            assert agent.update_kernel_in_use == then and agent.num_updates == 10
            assert agent.critic_opt.step_count == 10
            actors[then] = agent.actor.state_dict()
        for then in ("manual", "compiled"):
            for k, v in actors[then].items():
                torch.testing.assert_close(v, actors["autograd"][k], rtol=1e-4, atol=1e-6,
                                           msg=f"{first} -> {then}: actor.{k}")


def test_a_deep_copy_trains_its_own_tensors():
    """The binding holds raw pointers: a copied agent must bind its own, never write into the
    original's parameters."""
    agent = _agent("compiled")
    _feed(agent, np.random.default_rng(0))
    agent.update()
    before = {k: v.clone() for k, v in agent.actor.state_dict().items()}
    twin = copy.deepcopy(agent)
    twin.update()
    twin.update()
    for k, v in agent.actor.state_dict().items():
        torch.testing.assert_close(v, before[k], rtol=0, atol=0)
    assert any(not torch.equal(v, before[k]) for k, v in twin.actor.state_dict().items())
    assert twin.fast_update() is not agent.fast_update()


def test_a_replaced_parameter_rebinds():
    agent = _agent("compiled")
    _feed(agent, np.random.default_rng(0))
    first = agent.fast_update()
    agent.update()
    agent.actor.mean.weight.data = agent.actor.mean.weight.data.clone()  # new storage
    assert not first.bound(agent)
    agent.update()
    assert agent.fast_update() is not first and agent.update_kernel_in_use == "compiled"


def test_batch_sizes_get_their_own_workspace():
    agent = _agent("compiled")
    _feed(agent, np.random.default_rng(0))
    for n in (64, 17, 64):
        agent.cfg.batch_size = n
        m = agent.update()
        assert np.isfinite(m["loss/critic"])
    assert sorted(agent.fast_update()._workspaces) == [17, 64]


def test_choice_of_the_update(monkeypatch, caplog):
    cfg = RunConfig(algo="sac")
    cfg.sac.update_kernel = "fast"
    with pytest.raises(ValueError, match="update_kernel"):
        validate(cfg)
    with pytest.raises(ValueError, match="update_kernel"):
        _agent("fast").fast_update()
    for name in ("autograd", "manual", "compiled", "auto", "python"):
        cfg.sac.update_kernel = name
        validate(cfg)
    # "python", the old name of "manual" (configs and checkpoints from before), runs manual
    assert _agent("python").update_kernel_in_use == "manual"
    assert _agent("autograd").fast_update() is None
    assert _agent("auto").update_kernel_in_use == "compiled"  # on this CPU
    # the library missing: "auto" falls back to manual once, with a log line; "compiled" fails
    monkeypatch.setattr(kernel, "load", lambda: None)
    monkeypatch.setattr(kernel, "load_error", lambda: "not built (test)")
    auto = _agent("auto")
    _feed(auto, np.random.default_rng(0))
    with caplog.at_level(logging.INFO, logger="pripg_learner_node.algorithms.fast.choice"):
        m1, m2 = auto.update(), auto.update()
    assert auto.update_kernel_in_use == "manual"
    assert np.isfinite(m1["loss/critic"]) and np.isfinite(m2["loss/critic"])
    assert sum("not built (test)" in r.getMessage() for r in caplog.records) == 1
    strict = _agent("compiled")
    _feed(strict, np.random.default_rng(0))
    with pytest.raises(RuntimeError, match="not built"):
        strict.update()


def test_a_cpu_without_the_build_target_gets_a_load_error(monkeypatch):
    """An x86 CPU without AVX2/FMA would die of SIGILL in the x86-64-v3 build: load() refuses
    it with a reason instead (and "auto" then runs the manual update)."""
    from pripg_core import c_library
    monkeypatch.setattr(c_library, "missing_cpu_features", lambda: ["avx2", "fma"])
    lib = c_library.CLibrary("sac_update", kernel.SOURCE, kernel._flags, "",
                             kernel._configure, kernel.BUILD_COMMAND)
    assert lib.load() is None and "lacks avx2, fma" in lib.load_error()


def test_a_missing_source_is_a_load_error(tmp_path):
    from pripg_core import c_library
    lib = c_library.CLibrary("sac_update", tmp_path / "gone.c", kernel._flags, "",
                             kernel._configure, "hint")
    assert lib.load() is None and "gone.c" in lib.load_error()


def test_a_blas_that_does_not_take_our_calls_is_refused(monkeypatch):
    """The C code trusts libtorch_cpu's sgemm_ only after one product agrees with torch's (an
    ILP64 BLAS, say, would read the 32-bit sizes wrong and corrupt the update silently)."""
    import ctypes
    assert kernel.sgemm_agrees.__wrapped__()  # the real one (uncached call)
    fake = ctypes.CFUNCTYPE(None, *[ctypes.c_void_p] * 13)(lambda *args: None)  # writes nothing
    monkeypatch.setattr(kernel, "sgemm_address",
                        lambda: ctypes.cast(fake, ctypes.c_void_p).value)
    assert not kernel.sgemm_agrees.__wrapped__()
    monkeypatch.setattr(kernel, "sgemm_agrees", kernel.sgemm_agrees.__wrapped__)
    auto = _agent("auto")
    assert "sgemm_" in kernel.unsupported_reason(auto) and auto.update_kernel_in_use == "manual"


@pytest.mark.parametrize("hidden,activation", [((32, 32), "relu"), ((24, 16, 8), "tanh"),
                                               ((16,), "elu"), ((), "relu")])
def test_compiled_acting_is_the_actors_sample(hidden, activation):
    """With the compiled update bound, policy_action runs sac_act: the actor's sample_action
    (the same torch.randn draw, so the same action to float32 rounding) and act_deterministic,
    asymmetric bounds included."""
    cfg = small_config()
    cfg.sac.update_kernel = "compiled"
    cfg.network.hidden_sizes, cfg.network.activation = hidden, activation
    agent = SACAgent(4, 2, [-1.0, 0.0], [3.0, 0.5], cfg, "cpu", seed=0)
    _feed(agent, np.random.default_rng(0))
    agent.update()
    assert agent.update_kernel_in_use == "compiled" and agent.learning_started
    obs = np.random.default_rng(1).normal(size=(7, 4)).astype(np.float32) * 3
    for deterministic in (False, True):
        torch.manual_seed(5)
        got = agent.policy_action(obs, deterministic)
        torch.manual_seed(5)
        with torch.no_grad():
            o = torch.from_numpy(obs)
            want = (agent.actor.act_deterministic(o) if deterministic
                    else agent.actor.sample_action(o)).numpy()
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)
        assert np.all(got >= [-1.0, 0.0]) and np.all(got <= [3.0, 0.5])
    # the random draw moves on: two calls differ, deterministic ones do not
    assert not np.array_equal(agent.policy_action(obs), agent.policy_action(obs))
    np.testing.assert_array_equal(agent.policy_action(obs, True), agent.policy_action(obs, True))
