"""The deployable policy as ONNX: the deterministic actor, for runtimes without PyTorch.

The graph computes the deployment action of SquashedGaussianActor.act_deterministic,
    u = scale * tanh(mu_theta(s)) + bias,   scale = (high - low) / 2,  bias = (high + low) / 2,
for a batch of observations: input "observation" (batch, obs_dim) float32, output "action"
(batch, action_dim) float32. The model's metadata (metadata_props) carries what the policy file
says of itself: format "pripg-policy-onnx-v1", obs_dim, action_dim, action_low, action_high
(JSON lists), algo, env_steps, and the policy file's evaluation (JSON) when it has one. The
file is written by torch.onnx.export (the TorchScript exporter, which needs the `onnx` package)
and replaced atomically; `max_abs_difference` runs it in onnxruntime against PyTorch.
"""

from __future__ import annotations

import io
import json
import os

import numpy as np
import torch

from pripg_core.atomic_file import replace_atomically
from pripg_learner_node.modules.networks import SquashedGaussianActor

ONNX_FORMAT = "pripg-policy-onnx-v1"
OPSET = 17
INPUT, OUTPUT = "observation", "action"


class DeterministicActor(torch.nn.Module):
    """forward(obs) = actor.act_deterministic(obs): the graph that is exported."""

    def __init__(self, actor: SquashedGaussianActor) -> None:
        super().__init__()
        self.actor = actor

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.actor.act_deterministic(obs)


def onnx_metadata(meta: dict) -> dict[str, str]:
    """The metadata_props of the exported model, from a policy file's meta (load_policy)."""
    out = {"format": ONNX_FORMAT, "obs_dim": str(int(meta["obs_dim"])), "action_dim": str(int(meta["action_dim"])),
           "action_low": json.dumps([float(v) for v in meta["action_low"]]),
           "action_high": json.dumps([float(v) for v in meta["action_high"]]),
           "algo": str(meta.get("algo", "")), "env_steps": str(int(meta.get("env_steps", 0)))}
    if "eval" in meta:
        out["eval"] = json.dumps(meta["eval"])
    for key in ("arena", "goal"):  # the arena it was trained in (policy_file), for go2's goal and geofence
        if key in meta:
            out[key] = json.dumps(meta[key])
    return out


def export_onnx(actor: SquashedGaussianActor, meta: dict, path: str | os.PathLike) -> None:
    """Write the deterministic actor of a policy file as ONNX to `path` (atomically)."""
    import onnx

    module = DeterministicActor(actor.cpu().eval()).eval()
    example = torch.zeros(1, int(actor.obs_dim), dtype=torch.float32)
    buffer = io.BytesIO()
    with torch.no_grad():
        torch.onnx.export(module, (example,), buffer, input_names=[INPUT], output_names=[OUTPUT],
                          dynamic_axes={INPUT: {0: "batch"}, OUTPUT: {0: "batch"}}, opset_version=OPSET,
                          dynamo=False)
    model = onnx.load_from_string(buffer.getvalue())
    for key, value in onnx_metadata(meta).items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.checker.check_model(model)
    replace_atomically(path, lambda f: f.write(model.SerializeToString()), binary=True)


def probe_observations(obs_dim: int, count: int, seed: int = 0) -> np.ndarray:
    """`count` observations to compare runtimes on: N(0, 2^2) per entry (the arena spans a few
    metres, and the tails reach the tanh's saturation)."""
    return np.random.default_rng(seed).normal(0.0, 2.0, (count, obs_dim)).astype(np.float32)


def max_abs_difference(actor: SquashedGaussianActor, path: str | os.PathLike, count: int = 1000,
                       seed: int = 0) -> float:
    """max |u_onnx - u_torch| over `count` probe observations (onnxruntime on the CPU)."""
    import onnxruntime

    obs = probe_observations(int(actor.obs_dim), count, seed)
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    ours = session.run([OUTPUT], {INPUT: obs})[0]
    with torch.inference_mode():
        reference = actor.cpu().eval().act_deterministic(torch.from_numpy(obs)).numpy()
    return float(np.max(np.abs(ours.astype(np.float64) - reference.astype(np.float64))))
