"""The compiled SAC update on the CPU: csrc/sac_update.c through ctypes.

SACConfig.update_kernel "compiled", and "auto" on a CPU where it applies. The manual update
(manual.py: hand-written backward, no autograd) spends ~40 % of its time outside the matmuls
on the 2-core development CPU: ~530 small ATen calls (bias, activation, masks, sums, copies,
Adam, Polyak) and the Python between them, each a few microseconds
(benchmarks/bench_sac_update.py --profile). sac_update.c runs the same update, the same
matmuls through the same MKL sgemm that torch calls (the `sgemm_` that libtorch_cpu exports),
and everything else as fused loops over the matmul outputs, in one or two calls per update:
one for plain SAC and for P2P-SAC (its anchor and gate in C as well, p2p_sac.py the
reference), two for Accelerated SAC (its pseudo-label gradient in torch between them). With
it bound, acting is one C call too (act: the actor's sample_action, the same noise draw).

It writes into the agent's own tensors (parameters, Adam moments and step counters, target
critics; gradients into buffers of its own), so checkpoints, resume and the optimizers' state
are those of the other kernels and any of them can continue the other's run. The noise of the
two samples is drawn by torch in the same order as sac.py's autograd update, so a seeded run
draws the same noise. Results agree with it to float32 rounding (its sums run in another
order): tests/test_sac.py checks one update of every algorithm against the autograd update.

    python -m pripg_learner_node.algorithms.fast.kernel           # build (scripts/setup.sh does this), ~1 s
    python -m pripg_learner_node.algorithms.fast.kernel --check   # exit 0 if it loads

It applies on the CPU, in float32, with at most 8 hidden layers and 4 critics, where the
library loads and libtorch_cpu's sgemm_ takes its calls (unsupported_reason says why not).
"""

from __future__ import annotations

import ctypes
import functools
from pathlib import Path

import torch

from pripg_core.c_library import CLibrary, arch_flags
from pripg_learner_node.modules.networks import ActorGrads, CriticGrads

SOURCE = Path(__file__).resolve().parent / "csrc" / "sac_update.c"
BUILD_COMMAND = "python -m pripg_learner_node.algorithms.fast.kernel"
MAX_HIDDEN, MAX_CRITICS = 8, 4  # as in sac_update.c
ACTIVATIONS = {"relu": 0, "tanh": 1, "elu": 2}

_vp, _f, _i = ctypes.c_void_p, ctypes.c_float, ctypes.c_int


class ParamStruct(ctypes.Structure):
    _fields_ = [("p", _vp), ("g", _vp), ("m", _vp), ("v", _vp), ("numel", ctypes.c_long)]


class AdamStruct(ctypes.Structure):
    _fields_ = [("lr", ctypes.c_double), ("beta1", ctypes.c_double),
                ("beta2", ctypes.c_double), ("eps", ctypes.c_double), ("step", _vp)]


class ModelStruct(ctypes.Structure):
    _fields_ = [("obs_dim", _i), ("act_dim", _i), ("n_hidden", _i), ("activation", _i),
                ("n_critics", _i), ("hidden", _i * MAX_HIDDEN),
                ("actor_w", ParamStruct * MAX_HIDDEN), ("actor_b", ParamStruct * MAX_HIDDEN),
                ("mean_w", ParamStruct), ("mean_b", ParamStruct),
                ("log_std_w", ParamStruct), ("log_std_b", ParamStruct),
                ("critic_w", ParamStruct * (MAX_HIDDEN + 1)),
                ("critic_b", ParamStruct * (MAX_HIDDEN + 1)),
                ("target_w", _vp * (MAX_HIDDEN + 1)), ("target_b", _vp * (MAX_HIDDEN + 1)),
                ("log_alpha", ParamStruct), ("action_scale", _vp), ("action_bias", _vp),
                ("log_std_min", _f), ("log_std_max", _f), ("sgemm", _vp)]


class AnchorStruct(ctypes.Structure):
    _fields_ = [("beta", _f), ("gate_temperature", _f), ("logit_margin", _f), ("maturity", _i),
                ("soft_value", _i), ("u_low", _vp), ("u_high", _vp),
                ("anchor", _f), ("gate_mean", _f), ("valid_fraction", _f), ("logit_mse", _f)]


class CallStruct(ctypes.Structure):
    _fields_ = [("n", _i), ("stride", _i),
                ("obs", _vp), ("action", _vp), ("reward", _vp), ("next_obs", _vp),
                ("terminated", _vp), ("noise", _vp),
                ("gamma", _f), ("polyak", _f), ("target_entropy", _f), ("autotune_alpha", _i),
                ("actor_adam", AdamStruct), ("critic_adam", AdamStruct),
                ("alpha_adam", AdamStruct),
                ("g_action", _vp), ("g_log_pi", _vp), ("g_q_pi", _vp), ("g_mu", _vp),
                ("g_log_pi_scalar", _f), ("g_q_pi_scalar", _f),
                ("out_mu", _vp), ("out_action", _vp), ("out_log_pi", _vp), ("out_q_pi", _vp),
                ("planner_action", _vp), ("planner_valid", _vp), ("out_q_dagger", _vp),
                ("anchor", ctypes.POINTER(AnchorStruct)),
                ("critic_loss", _f), ("sac_loss", _f), ("alpha_loss", _f), ("alpha", _f),
                ("entropy", _f), ("q_mean", _f)]


def _flags(output: Path) -> list[str]:
    # FMA contraction allowed (the default): float32 sums here round as they like anyway.
    return ["-O3", *arch_flags(), "-fno-math-errno", "-shared", "-fPIC", str(SOURCE), "-o",
            str(output), "-lm"]


def _configure(lib: ctypes.CDLL) -> None:
    sizes = (ctypes.c_long * 3)()
    lib.sac_struct_sizes.argtypes = [_vp]
    lib.sac_struct_sizes.restype = None
    lib.sac_struct_sizes(ctypes.addressof(sizes))
    want = (ctypes.sizeof(ModelStruct), ctypes.sizeof(CallStruct), ctypes.sizeof(AnchorStruct))
    if tuple(sizes) != want:
        raise OSError(f"struct sizes {tuple(sizes)} in the library, {want} here: sac_update.c "
                      "and fast/kernel.py disagree")
    lib.sac_workspace_new.argtypes = [ctypes.POINTER(ModelStruct), _i]
    lib.sac_workspace_new.restype = _vp
    lib.sac_workspace_free.argtypes = [_vp]
    lib.sac_workspace_free.restype = None
    lib.sac_gemm_check.argtypes = [_vp, _i, _i, _i, _vp, _vp, _vp]
    lib.sac_gemm_check.restype = None
    for name in ("sac_forward", "sac_backward", "sac_update"):
        fn = getattr(lib, name)
        fn.argtypes = [ctypes.POINTER(ModelStruct), _vp, ctypes.POINTER(CallStruct)]
        fn.restype = _i
    lib.sac_act_scratch.argtypes = [ctypes.POINTER(ModelStruct), _i]
    lib.sac_act_scratch.restype = ctypes.c_long
    lib.sac_act.argtypes = [ctypes.POINTER(ModelStruct), _i, _vp, _vp, _vp, _vp]
    lib.sac_act.restype = _i


LIBRARY = CLibrary("sac_update", SOURCE, _flags, "", _configure, BUILD_COMMAND)
build, load, load_error = LIBRARY.build, LIBRARY.load, LIBRARY.load_error


@functools.lru_cache(maxsize=1)
def sgemm_address() -> int | None:
    """The address of the BLAS sgemm_ that torch's CPU matmuls use (MKL in the x86 wheels),
    or None where libtorch_cpu does not export one."""
    path = Path(torch.__file__).resolve().parent / "lib" / "libtorch_cpu.so"
    try:
        fn = ctypes.CDLL(str(path)).sgemm_
    except (OSError, AttributeError):
        return None
    return ctypes.cast(fn, _vp).value


@functools.lru_cache(maxsize=1)
def sgemm_agrees() -> bool:
    """One small product through the library's sgemm call equals torch's: the BLAS takes the
    32-bit sizes and the column-major convention the C code assumes."""
    lib, address = load(), sgemm_address()
    if lib is None or address is None:
        return False
    g = torch.Generator().manual_seed(0)
    a, b = torch.randn(5, 7, generator=g), torch.randn(7, 3, generator=g)
    c = torch.full((5, 3), float("nan"))
    lib.sac_gemm_check(address, 5, 3, 7, a.data_ptr(), b.data_ptr(), c.data_ptr())
    return bool(torch.allclose(c, a @ b, rtol=1e-5, atol=1e-5))


def unsupported_reason(agent) -> str | None:
    """Why the compiled update cannot run this agent's update, or None if it can."""
    if agent.device.type != "cpu":
        return f"device is {agent.device.type} (the compiled update is for the CPU)"
    if agent.actor.activation not in ACTIVATIONS:
        return f"activation {agent.actor.activation!r}"
    if any(p.dtype != torch.float32 for p in agent.actor.parameters()):
        return "parameters are not float32"
    if len(agent.actor.trunk_linears()) > MAX_HIDDEN or agent.critic.num_critics > MAX_CRITICS:
        return f"more than {MAX_HIDDEN} hidden layers or {MAX_CRITICS} critics"
    if load() is None:
        return load_error()
    if sgemm_address() is None:
        return "libtorch_cpu exports no sgemm_"
    if not sgemm_agrees():
        return "libtorch_cpu's sgemm_ does not take the calls this code makes (not an LP64 BLAS?)"
    return None


def _ptr(t: torch.Tensor | None) -> int | None:
    return None if t is None else t.data_ptr()


class CompiledSACUpdate:
    """sac_update.c bound to one SACAgent's tensors; step(batch) -> metrics, grads: the
    gradients the last step applied (as manual.ManualSACUpdate's).

    bound() says whether every bound tensor still sits where it did (a parameter replaced,
    e.g. by load_state_dict(assign=True), or a deep copy of the agent: then bind again).
    """

    name = "compiled"

    def __init__(self, agent) -> None:
        lib = load()
        if lib is None:
            raise RuntimeError(f"the compiled SAC update: {load_error()}")
        self.lib, self.agent = lib, agent
        actor, critic = agent.actor, agent.critic
        critic_grads, actor_grads = CriticGrads(critic), ActorGrads(actor)
        self._tensors: list[torch.Tensor] = []
        m = ModelStruct()
        linears = actor.trunk_linears()
        m.obs_dim, m.act_dim = agent.obs_dim, agent.action_dim
        m.n_hidden, m.activation = len(linears), ACTIVATIONS[actor.activation]
        m.n_critics = critic.num_critics
        for i, lin in enumerate(linears):
            m.hidden[i] = lin.out_features
        aopt, copt, lopt = agent.actor_opt, agent.critic_opt, agent.alpha_opt
        actor_state = dict(zip(aopt.params, zip(actor_grads.grads, aopt.exp_avg,
                                                 aopt.exp_avg_sq)))
        critic_state = dict(zip(copt.params, zip(critic_grads.grads, copt.exp_avg,
                                                  copt.exp_avg_sq)))

        def param(dst: ParamStruct, p: torch.Tensor, state) -> None:
            g, mo, v = state[p]
            for t in (p, g, mo, v):
                if not t.is_contiguous():
                    raise ValueError("the compiled SAC update needs contiguous tensors")
            dst.p, dst.g, dst.m, dst.v = (self._keep(t) for t in (p, g, mo, v))
            dst.numel = p.numel()

        for i, lin in enumerate(linears):
            param(m.actor_w[i], lin.weight, actor_state)
            param(m.actor_b[i], lin.bias, actor_state)
        param(m.mean_w, actor.mean.weight, actor_state)
        param(m.mean_b, actor.mean.bias, actor_state)
        param(m.log_std_w, actor.log_std.weight, actor_state)
        param(m.log_std_b, actor.log_std.bias, actor_state)
        weights, biases = critic.layer_params()
        t_weights, t_biases = agent.critic_target.layer_params()
        for i in range(len(weights)):
            param(m.critic_w[i], weights[i], critic_state)
            param(m.critic_b[i], biases[i], critic_state)
            m.target_w[i], m.target_b[i] = self._keep(t_weights[i]), self._keep(t_biases[i])
        # log_alpha's gradient buffer is also the tensor that self.grads reports
        alpha_grad = torch.zeros((), dtype=torch.float32)
        param(m.log_alpha, agent.log_alpha,
              {agent.log_alpha: (alpha_grad, lopt.exp_avg[0], lopt.exp_avg_sq[0])})
        self.grads = {"critic": critic_grads.grads, "actor": actor_grads.grads,
                      "log_alpha": [alpha_grad] if agent.cfg.autotune_alpha else []}
        m.action_scale = self._keep(actor.action_scale)
        m.action_bias = self._keep(actor.action_bias)
        m.log_std_min, m.log_std_max = actor.log_std_min, actor.log_std_max
        m.sgemm = sgemm_address()
        self.model = m
        self.call = CallStruct()
        for opt, adam in ((aopt, self.call.actor_adam), (copt, self.call.critic_adam),
                          (lopt, self.call.alpha_adam)):
            adam.step = self._keep(opt.step_count)
        self._ptrs = [t.data_ptr() for t in self._tensors]
        self._workspaces: dict[int, tuple[int, dict[str, torch.Tensor]]] = {}
        self._act_buffers: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}
        self._anchor_struct = AnchorStruct()  # P2P-SAC's anchor settings and results

    def _keep(self, t: torch.Tensor) -> int:
        self._tensors.append(t)
        return t.data_ptr()

    def bound(self, agent) -> bool:
        return agent is self.agent and all(
            t.data_ptr() == p for t, p in zip(self._tensors, self._ptrs))

    def step(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor | float]:
        """One update through sac_update.c: the same update as sac.py's autograd_update, the
        same noise draws. P2P-SAC's anchor (agent.anchor_settings) is computed in C as well, in
        the same one call. Another subclass's extra actor loss: by its closed-form gradient
        w.r.t. mu (actor_extra_grad; the SAC terms' gradients are the scalars alpha / B and
        -1 / B), else by autograd over actor_extra_loss at the four head outputs of the actor
        step (mu, u~, log pi, q_pi as leaves). Either way the gradients go back to C."""
        agent = self.agent
        n = batch["obs"].shape[0]
        noise = torch.empty(2 * n, agent.action_dim, dtype=torch.float32)
        noise[:n].normal_()
        noise[n:].normal_()
        anchor_settings = getattr(agent, "anchor_settings", None)
        settings = None if anchor_settings is None else anchor_settings()
        if not agent.has_actor_extra_loss or settings is not None:
            anchor = None if settings is None else self._anchor(settings)
            self.update(batch, noise, anchor)
            metrics: dict = self.metrics()
            metrics["loss/actor"] = metrics["loss/sac"]
            if anchor is not None:
                metrics.update({"loss/anchor": anchor.anchor, "gate/mean": anchor.gate_mean,
                                "planner/valid_fraction": anchor.valid_fraction,
                                "imitation/logit_mse": anchor.logit_mse})
                metrics["loss/actor"] += anchor.anchor
            return metrics
        alpha = agent.log_alpha.detach().exp()
        if agent.has_actor_extra_grad:
            heads = self.forward(batch, noise, planner_q=agent.extra_grad_needs_planner_q)
            extra, g_mu, metrics = agent.actor_extra_grad(
                batch, heads["mu"], heads["log_pi"], heads["q_pi"], alpha, heads.get("q_dagger"))
            self.backward(g_mu, None, float(alpha) / n, -1.0 / n)
            metrics.update(self.metrics())
            metrics["loss/actor"] = metrics["loss/sac"] + extra.detach()
            return metrics
        heads = self.forward(batch, noise)
        with torch.enable_grad():
            leaves = [heads[k].detach().requires_grad_(True)
                      for k in ("mu", "action", "log_pi", "q_pi")]
            mu, pi_action, log_pi, q_pi = leaves
            sac_loss = (alpha * log_pi - q_pi).mean()
            extra, metrics = agent.actor_extra_loss(batch, mu, pi_action, log_pi, q_pi, alpha)
            actor_loss = sac_loss if extra is None else sac_loss + extra
            grads = torch.autograd.grad(actor_loss, leaves, allow_unused=True)
        self.backward(*grads)
        metrics.update(self.metrics())
        metrics["loss/actor"] = actor_loss.detach()
        return metrics

    def _workspace(self, n: int) -> tuple[int, dict[str, torch.Tensor]]:
        if n not in self._workspaces:
            ws = self.lib.sac_workspace_new(ctypes.byref(self.model), n)
            if not ws:
                raise MemoryError(f"the compiled SAC update: no workspace for batch {n}")
            p = self.agent.action_dim
            heads = {"mu": torch.empty(n, p), "action": torch.empty(n, p),
                     "log_pi": torch.empty(n), "q_pi": torch.empty(n),
                     "q_dagger": torch.empty(n)}
            self._workspaces[n] = (ws, heads)
        return self._workspaces[n]

    def _prepare(self, batch: dict[str, torch.Tensor], noise: torch.Tensor) -> int:
        agent, c = self.agent, self.call
        obs = batch["obs"]
        n = obs.shape[0]
        c.n, c.stride = n, obs.stride(0)
        c.obs, c.action, c.reward, c.next_obs, c.terminated = (
            self._row_view(batch, k) for k in ("obs", "action", "reward", "next_obs", "terminated"))
        c.noise = noise.data_ptr()
        cfg = agent.cfg
        c.gamma, c.polyak, c.target_entropy = cfg.gamma, cfg.polyak, agent.target_entropy
        c.autotune_alpha = int(cfg.autotune_alpha)
        for opt, adam in ((agent.actor_opt, c.actor_adam), (agent.critic_opt, c.critic_adam),
                          (agent.alpha_opt, c.alpha_adam)):
            adam.lr, adam.eps = opt.lr, opt.eps
            adam.beta1, adam.beta2 = opt.betas
        return n

    def _row_view(self, batch: dict[str, torch.Tensor], key: str) -> int:
        """The data pointer of batch[key], a view of the packed rows (the call's stride)."""
        t = batch[key]
        if t.dtype != torch.float32 or t.device.type != "cpu" or t.stride(0) != self.call.stride or (
                t.dim() == 2 and t.stride(1) != 1):
            raise ValueError(f"the compiled SAC update needs {key} in the packed float32 CPU rows "
                             "of SACAgent.sample_batch")
        return t.data_ptr()

    def _run(self, fn, ws: int) -> None:
        rc = fn(ctypes.byref(self.model), ws, ctypes.byref(self.call))
        if rc == -1:
            raise RuntimeError("the compiled SAC update: batch size does not match its workspace")
        if rc:
            raise RuntimeError("the compiled SAC update: the anchor without planner_action and "
                               "planner_valid")

    def _anchor(self, settings: dict) -> AnchorStruct:
        """The AnchorStruct of agent.anchor_settings() (its bounds kept alive by the agent)."""
        a = self._anchor_struct
        a.beta, a.gate_temperature = settings["beta"], settings["gate_temperature"]
        a.logit_margin, a.maturity = settings["logit_margin"], int(settings["maturity"])
        a.soft_value = int(settings["soft_value"])
        for name in ("u_low", "u_high"):
            t = settings[name]
            if t.dtype != torch.float32 or t.device.type != "cpu" or not t.is_contiguous() or \
                    t.numel() != self.agent.action_dim:
                raise ValueError(f"the compiled SAC update needs {name} as {self.agent.action_dim} "
                                 "contiguous float32 CPU values")
            setattr(a, name, t.data_ptr())
        return a

    def update(self, batch: dict[str, torch.Tensor], noise: torch.Tensor,
               anchor: AnchorStruct | None = None) -> None:
        """The whole plain-SAC update, or with `anchor` P2P-SAC's (sac_update.c sac_update);
        results in self.call (and the anchor's in `anchor`)."""
        n = self._prepare(batch, noise)
        ws, _ = self._workspace(n)
        c = self.call
        c.out_mu = c.out_action = c.out_log_pi = c.out_q_pi = None
        c.planner_action = c.planner_valid = c.out_q_dagger = None
        c.g_action = c.g_log_pi = c.g_q_pi = c.g_mu = None
        c.anchor = None
        if anchor is not None:
            c.planner_action, c.planner_valid = (self._row_view(batch, k)
                                                 for k in ("planner_action", "planner_valid"))
            c.anchor = ctypes.pointer(anchor)
        self._run(self.lib.sac_update, ws)

    def forward(self, batch: dict[str, torch.Tensor], noise: torch.Tensor,
                planner_q: bool = False) -> dict[str, torch.Tensor]:
        """sac_forward: up to and including the actor step's critic forward. Returns the
        actor step's head outputs of the rows of s (mu, action u~, log_pi, q_pi) and, with
        planner_q, q_dagger = min_j Q_j(s, u_dagger) through the updated critics (else that
        entry is left out): tensors that the next call overwrites."""
        n = self._prepare(batch, noise)
        ws, heads = self._workspace(n)
        c = self.call
        c.out_mu, c.out_action = heads["mu"].data_ptr(), heads["action"].data_ptr()
        c.out_log_pi, c.out_q_pi = heads["log_pi"].data_ptr(), heads["q_pi"].data_ptr()
        c.planner_action = c.planner_valid = c.out_q_dagger = None
        c.anchor = None
        if planner_q:
            c.planner_action = self._row_view(batch, "planner_action")
            c.out_q_dagger = heads["q_dagger"].data_ptr()
        self._run(self.lib.sac_forward, ws)
        return heads if planner_q else {k: v for k, v in heads.items() if k != "q_dagger"}

    def backward(self, g_mu: torch.Tensor | None, g_action: torch.Tensor | None,
                 g_log_pi: torch.Tensor | float | None, g_q_pi: torch.Tensor | float | None
                 ) -> None:
        """sac_backward after forward: the actor's backward from the gradients of the actor
        loss w.r.t. the four head outputs (None: zero; for log pi and q_pi also a float, the
        same for every row), the actor, temperature and Polyak steps."""
        c = self.call
        grads = [g if g is None or isinstance(g, float) else
                 g.detach().to(torch.float32).contiguous()
                 for g in (g_mu, g_action, g_log_pi, g_q_pi)]
        for g, scalar in ((2, "g_log_pi_scalar"), (3, "g_q_pi_scalar")):
            if not isinstance(grads[g], torch.Tensor):
                setattr(c, scalar, 0.0 if grads[g] is None else grads[g])
                grads[g] = None
        c.g_mu, c.g_action, c.g_log_pi, c.g_q_pi = (_ptr(g) for g in grads)
        ws, _ = self._workspace(c.n)
        self._run(self.lib.sac_backward, ws)

    def act(self, obs: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        """pi_theta's action for obs (B, obs_dim) float32 on the CPU, as the actor's
        sample_action (the same torch.randn draw) or act_deterministic, in one C call. Returns
        a tensor that the next act() of the same batch size overwrites."""
        rows = obs.shape[0]
        if rows not in self._act_buffers:
            scratch = torch.empty(int(self.lib.sac_act_scratch(ctypes.byref(self.model), rows)))
            self._act_buffers[rows] = (scratch, torch.empty(rows, self.agent.action_dim))
        scratch, out = self._act_buffers[rows]
        obs = obs.contiguous()
        noise = None if deterministic else torch.randn(rows, self.agent.action_dim)
        if self.lib.sac_act(ctypes.byref(self.model), rows, obs.data_ptr(), _ptr(noise),
                            out.data_ptr(), scratch.data_ptr()) != 0:
            raise RuntimeError("the compiled SAC update: sac_act refused the batch")
        return out

    def metrics(self) -> dict[str, float]:
        c = self.call
        return {"loss/critic": c.critic_loss, "loss/sac": c.sac_loss, "loss/alpha": c.alpha_loss,
                "alpha": c.alpha, "entropy": c.entropy, "q_mean": c.q_mean}

    def __deepcopy__(self, memo):  # a copied agent binds its own tensors (see bound)
        return None

    def __del__(self) -> None:
        for ws, _ in getattr(self, "_workspaces", {}).values():
            self.lib.sac_workspace_free(ws)


def main() -> None:
    LIBRARY.main(__doc__.splitlines()[0])


if __name__ == "__main__":
    main()
