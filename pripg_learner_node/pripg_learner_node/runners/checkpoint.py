"""The resume checkpoint: everything `train --resume` needs to continue a run exactly.

Format "pripg-resume-v1", a torch file of plain types and tensors only (modules/policy_file.py
reads it the same untrusted way):
    {"format", "algo", "agent": agent.state_dict() (networks, optimizers, alpha, buffers,
     schedule, agent RNG), "rng": {"torch", "torch_cuda", "numpy", "python"}, "runner": {...},
     "config": plain dict}
"""

from __future__ import annotations

import os
import random

import numpy as np
import torch

from pripg_learner_node.modules.policy_file import CheckpointError, atomic_torch_save, safe_torch_load

RESUME_FORMAT = "pripg-resume-v1"


# ---------------------------------------------------------------------- RNG states
def rng_states() -> dict:
    """torch (+ CUDA), numpy legacy global and python `random` states, plain types only."""
    py = random.getstate()
    np_state = np.random.get_state()
    return {
        "torch": torch.get_rng_state(),
        "torch_cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
        "numpy": {"name": str(np_state[0]), "keys": torch.from_numpy(np_state[1].astype(np.int64)),
                  "pos": int(np_state[2]), "has_gauss": int(np_state[3]),
                  "cached_gaussian": float(np_state[4])},
        "python": {"version": int(py[0]), "state": [int(x) for x in py[1]],
                   "gauss": None if py[2] is None else float(py[2])},
    }


def set_rng_states(state: dict) -> None:
    torch.set_rng_state(state["torch"].cpu())
    if state.get("torch_cuda") and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["torch_cuda"])
    n = state["numpy"]
    np.random.set_state((n["name"], n["keys"].numpy().astype(np.uint32), n["pos"],
                         n["has_gauss"], n["cached_gaussian"]))
    p = state["python"]
    random.setstate((p["version"], tuple(p["state"]), p["gauss"]))


# ---------------------------------------------------------------------- resume checkpoint
def save_checkpoint(path: str | os.PathLike, agent, runner_state: dict, config: dict) -> None:
    """Full resume checkpoint of an agent (sac.SACAgent & co.) plus the runner's own state."""
    atomic_torch_save({"format": RESUME_FORMAT, "algo": agent.algo,
                       "agent": agent.state_dict(), "rng": rng_states(),
                       "runner": runner_state, "config": config}, path)


def load_checkpoint(path: str | os.PathLike, device: str | torch.device = "cpu") -> dict:
    """Read and check a resume checkpoint; the caller restores agent / RNG / runner from it."""
    data = safe_torch_load(path, device)
    if not isinstance(data, dict) or data.get("format") != RESUME_FORMAT:
        raise CheckpointError(f"{path}: not a {RESUME_FORMAT} checkpoint")
    for key in ("algo", "agent", "rng", "runner", "config"):
        if key not in data:
            raise CheckpointError(f"{path}: resume checkpoint lacks {key!r}")
    return data


def restore_agent(agent, data: dict, path: str | os.PathLike = "checkpoint") -> None:
    """agent.load_state_dict with errors turned into CheckpointError."""
    if data["algo"] != agent.algo:
        raise CheckpointError(f"{path}: checkpoint is for {data['algo']!r}, not {agent.algo!r}")
    try:
        agent.load_state_dict(data["agent"])
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(f"{path}: inconsistent checkpoint: {msg[:200]}") from None
