"""The deployed policy pi_theta: checkpoint loading and the deterministic action (Section VI-F).

The checkpoint is untrusted input. It is read by the learner's `load_policy`
(pripg_learner_node.runners.checkpoint: torch.load(weights_only=True), format "pripg-policy-v1") and
then checked against what the deployment expects: observation dimension 4 (s_t of eq. sObs),
action dimension 2 (body-frame v_x, v_y), finite action bounds with low < high inside the
task's action box [-0.7, 0.7]^2, bounds that agree with the actor's own scale/bias buffers, and
finite weights. Any problem is a `PolicyLoadError` (a CheckpointError) with a one-line message.

The deployment action is the deterministic one: u_t = scale * tanh(mu_theta(s_t)) + bias
(SquashedGaussianActor.act_deterministic). At batch 1 torch's per-call overhead dominates
(~0.2-0.4 ms here), so the loaded weights are also run as a float32 numpy MLP (~30 us); the
numpy forward is used only if it matches act_deterministic on random probe observations
(atol 1e-5), otherwise the torch actor is called.

A file ending in .onnx (`export --onnx`, pripg_learner_node/modules/onnx_export.py) runs in
onnxruntime instead (OnnxDeployPolicy): its metadata (format "pripg-policy-onnx-v1") gives the
dimensions and action bounds, which get the same checks, and its input and output must be
(batch, obs_dim) and (batch, action_dim).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from pripg_core.task import ACTION_LIMIT
from pripg_learner_node.modules.policy_file import CheckpointError, load_policy


class PolicyLoadError(CheckpointError):
    """The policy file cannot be deployed (one-line message)."""


@dataclass(frozen=True)
class PolicySpec:
    """What the deployment expects of a policy file. Defaults: the paper's task (Section VI-A).

    obs_dim: s_t = [x, y, x_goal, y_goal] (eq. sObs).
    action_dim: u_t = [v_x, v_y] in the body frame.
    max_abs_action: every action bound must lie in [-max_abs_action, max_abs_action]
        (the agent's action bounds [-0.7, 0.7]^2 of Section VI-C).
    """

    obs_dim: int = 4
    action_dim: int = 2
    max_abs_action: float = ACTION_LIMIT


_NP_ACTIVATIONS = {
    torch.nn.ReLU: lambda x: np.maximum(x, 0.0, out=x),
    torch.nn.Tanh: lambda x: np.tanh(x, out=x),
    torch.nn.ELU: lambda x: np.where(x > 0, x, np.expm1(np.minimum(x, 0.0))).astype(np.float32),
}


def _numpy_layers(actor: torch.nn.Module) -> list | None:
    """[(W^T, b, activation or None), ...] of trunk + mean, or None if not a plain MLP."""
    layers, pending = [], None
    for m in actor.trunk:
        if isinstance(m, torch.nn.Linear):
            if pending is not None:
                layers.append((*pending, None))
            pending = (m.weight.detach().numpy().T.copy(), m.bias.detach().numpy().copy())
        elif type(m) in _NP_ACTIVATIONS and pending is not None:
            layers.append((*pending, _NP_ACTIVATIONS[type(m)]))
            pending = None
        else:
            return None
    if pending is not None:
        layers.append((*pending, None))
    layers.append((actor.mean.weight.detach().numpy().T.copy(), actor.mean.bias.detach().numpy().copy(), None))
    return layers


class DeployPolicy:
    """A loaded actor: `policy(s) -> u` for one observation s of shape (obs_dim,)."""

    def __init__(self, actor: torch.nn.Module, meta: dict) -> None:
        self.actor = actor.eval()
        self.meta = meta
        self.obs_dim = int(meta["obs_dim"])
        self.action_dim = int(meta["action_dim"])
        self.action_low = np.asarray(meta["action_low"], dtype=np.float64)
        self.action_high = np.asarray(meta["action_high"], dtype=np.float64)
        self._scale = actor.action_scale.detach().numpy().astype(np.float64)
        self._bias = actor.action_bias.detach().numpy().astype(np.float64)
        self._obs = torch.zeros(1, self.obs_dim, dtype=torch.float32)
        self._layers = _numpy_layers(actor)
        if self._layers is not None:  # use numpy only where it reproduces torch
            probe = np.random.default_rng(0).normal(0.0, 2.0, (16, self.obs_dim))
            if not all(np.allclose(self._numpy(s), self._torch(s), atol=1e-5) for s in probe):
                self._layers = None
        self.backend = "numpy" if self._layers is not None else "torch"

    def _torch(self, obs: np.ndarray) -> np.ndarray:
        self._obs[0] = torch.from_numpy(obs.astype(np.float32))
        with torch.inference_mode():
            return self.actor.act_deterministic(self._obs)[0].numpy().astype(np.float64)

    def _numpy(self, obs: np.ndarray) -> np.ndarray:
        x = obs.astype(np.float32)
        for w, b, act in self._layers:
            x = x @ w + b
            if act is not None:
                x = act(x)
        return np.tanh(x.astype(np.float64)) * self._scale + self._bias

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic action scale * tanh(mu(s)) + bias, float64 (action_dim,)."""
        obs = np.asarray(obs, dtype=np.float64).reshape(-1)
        if obs.shape != (self.obs_dim,):
            raise ValueError(f"observation must have shape ({self.obs_dim},), got {obs.shape}")
        if not np.all(np.isfinite(obs)):
            raise ValueError("observation is not finite")
        u = self._numpy(obs) if self._layers is not None else self._torch(obs)
        if not np.all(np.isfinite(u)):  # cannot happen for finite weights; never pass NaN on
            raise ValueError("policy produced a non-finite action")
        return np.clip(u, self.action_low, self.action_high)


def _check(cond: bool, path: str, what: str) -> None:
    if not cond:
        raise PolicyLoadError(f"{path}: {what}")


class OnnxDeployPolicy:
    """An exported actor run by onnxruntime: `policy(s) -> u`, as DeployPolicy."""

    backend = "onnxruntime"

    def __init__(self, session, meta: dict) -> None:
        self.session = session
        self.meta = meta
        self.obs_dim = int(meta["obs_dim"])
        self.action_dim = int(meta["action_dim"])
        self.action_low = np.asarray(meta["action_low"], dtype=np.float64)
        self.action_high = np.asarray(meta["action_high"], dtype=np.float64)
        self._input = session.get_inputs()[0].name
        self._obs = np.zeros((1, self.obs_dim), dtype=np.float32)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """The model's action for one observation, float64 (action_dim,), clipped to the bounds."""
        obs = np.asarray(obs, dtype=np.float64).reshape(-1)
        if obs.shape != (self.obs_dim,):
            raise ValueError(f"observation must have shape ({self.obs_dim},), got {obs.shape}")
        if not np.all(np.isfinite(obs)):
            raise ValueError("observation is not finite")
        self._obs[0] = obs
        u = np.asarray(self.session.run(None, {self._input: self._obs})[0], dtype=np.float64).reshape(-1)
        if u.shape != (self.action_dim,) or not np.all(np.isfinite(u)):
            raise ValueError("policy produced a non-finite action")
        return np.clip(u, self.action_low, self.action_high)


def _load_onnx(path: str) -> tuple[object, dict]:
    """(onnxruntime session, meta of the model's metadata); PolicyLoadError on any problem."""
    import onnxruntime

    if not Path(path).is_file():
        raise PolicyLoadError(f"policy not found: {path}")
    options = onnxruntime.SessionOptions()
    options.intra_op_num_threads = options.inter_op_num_threads = 1
    try:
        session = onnxruntime.InferenceSession(path, options, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime's own errors: not a model, or one it cannot run
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise PolicyLoadError(f"{path}: not an ONNX model onnxruntime can run ({msg[:200]})") from None
    props = session.get_modelmeta().custom_metadata_map
    _check(props.get("format") == "pripg-policy-onnx-v1", path,
           "not a PriPG-RL ONNX policy (no format pripg-policy-onnx-v1 in its metadata: write it with "
           "`ros2 run pripg_learner_node export`)")
    try:
        meta = {"obs_dim": int(props["obs_dim"]), "action_dim": int(props["action_dim"]),
                "action_low": json.loads(props["action_low"]), "action_high": json.loads(props["action_high"]),
                "algo": props.get("algo", ""), "env_steps": int(props.get("env_steps", 0))}
        meta.update({key: json.loads(props[key]) for key in ("arena", "goal") if key in props})
    except (KeyError, TypeError, ValueError):
        raise PolicyLoadError(f"{path}: its metadata lacks the dimensions or action bounds") from None
    inputs, outputs = session.get_inputs(), session.get_outputs()
    _check(len(inputs) == 1 and len(outputs) >= 1 and list(inputs[0].shape)[1:] == [meta["obs_dim"]]
           and list(outputs[0].shape)[1:] == [meta["action_dim"]], path,
           "the model's input and output are not (batch, obs_dim) and (batch, action_dim)")
    return session, meta


def load_deploy_policy(path: str | os.PathLike, spec: PolicySpec = PolicySpec()) -> DeployPolicy | OnnxDeployPolicy:
    """Load and check a policy file (.pt, or .onnx run by onnxruntime); PolicyLoadError (one
    line) on any problem."""
    torch.set_num_threads(1)
    path = str(path)
    onnx = path.lower().endswith(".onnx")
    try:
        if onnx:
            session, meta = _load_onnx(path)
        else:
            actor, meta = load_policy(path, device="cpu")
    except PolicyLoadError:
        raise
    except CheckpointError as exc:
        raise PolicyLoadError(str(exc).splitlines()[0] if str(exc) else "bad checkpoint") from None
    _check(int(meta.get("obs_dim", -1)) == spec.obs_dim, path,
           f"obs_dim is {meta.get('obs_dim')}, the deployment observation s_t has {spec.obs_dim}")
    _check(int(meta.get("action_dim", -1)) == spec.action_dim, path,
           f"action_dim is {meta.get('action_dim')}, the deployment action has {spec.action_dim}")
    try:
        low = [float(v) for v in meta["action_low"]]
        high = [float(v) for v in meta["action_high"]]
    except (KeyError, TypeError, ValueError):
        raise PolicyLoadError(f"{path}: action bounds are missing or not numbers") from None
    _check(len(low) == spec.action_dim and len(high) == spec.action_dim, path,
           f"action bounds must have {spec.action_dim} entries")
    _check(all(math.isfinite(v) for v in low + high), path, "action bounds are not finite")
    _check(all(lo < hi for lo, hi in zip(low, high)), path, "action bounds need low < high")
    m = spec.max_abs_action
    _check(all(-m - 1e-6 <= v <= m + 1e-6 for v in low + high), path,
           f"action bounds {low}..{high} exceed the task's +-{m} m/s")
    if onnx:
        return OnnxDeployPolicy(session, meta)
    # The actor's scale/bias buffers come from the state_dict: they must match the bounds.
    scale = actor.action_scale.detach().double().numpy()
    bias = actor.action_bias.detach().double().numpy()
    _check(np.allclose(bias - scale, low, atol=1e-5) and np.allclose(bias + scale, high, atol=1e-5),
           path, "the actor's action scale/bias disagree with action_low/action_high")
    _check(all(bool(torch.isfinite(p).all()) for p in actor.state_dict().values()), path,
           "actor weights are not finite")
    return DeployPolicy(actor, meta)
