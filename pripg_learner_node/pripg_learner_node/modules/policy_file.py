"""The deployable policy file: what `train` writes and `evaluate` and the deploy node load.

A torch file of plain types and tensors only, format "pripg-policy-v1":
    {"format", "actor": state_dict, "obs_dim", "action_dim", "action_low", "action_high",
     "hidden_sizes", "activation", "log_std_bounds", "algo", "env_steps", "config", "arena",
     "goal", ["eval"]}
"arena" is the arena the policy was trained in (pripg_core.arena.Arena's fields) and "goal" the
goal of its observation s_t; a file written before they were recorded loads as the paper's
arena and goal (policy_arena).
It is written atomically (pripg_core.atomic_file) and read with torch.load(weights_only=True):
a policy file is untrusted input, and every problem on loading (missing file, corrupt bytes,
wrong format, shapes that do not match) is a CheckpointError with a one-line message.
"""

from __future__ import annotations

import os
import pickle
import warnings
import zipfile
from pathlib import Path
from typing import Any

import torch

from pripg_core import config_io
from pripg_core.arena import Arena
from pripg_core.atomic_file import replace_atomically
from pripg_learner_node.modules.networks import SquashedGaussianActor

POLICY_FORMAT = "pripg-policy-v1"


class CheckpointError(Exception):
    """A checkpoint file is missing, corrupt or inconsistent (one-line message)."""


def atomic_torch_save(obj: Any, path: str | os.PathLike) -> None:
    """torch.save, replaced atomically (pripg_core.atomic_file)."""
    replace_atomically(path, lambda f: torch.save(obj, f), binary=True)


def safe_torch_load(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> Any:
    """torch.load(weights_only=True) of an untrusted file. A file that is not a checkpoint is
    a one-line CheckpointError that says why, never torch's own text: that suggests retrying
    with weights_only=False, which would run whatever code the file holds."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint not found: {path}")
    if not zipfile.is_zipfile(path):  # torch.save writes a zip archive; its end is its index
        raise CheckpointError(f"{path} is not a PriPG-RL checkpoint (not a torch.save archive, "
                              "or cut short)")
    try:
        with warnings.catch_warnings():  # e.g. an unusual pickle protocol: the error says enough
            warnings.simplefilter("ignore")
            return torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError:  # objects other than tensors and plain data: never unpickled
        raise CheckpointError(f"{path} is not a PriPG-RL checkpoint (it holds objects other than "
                              "tensors and plain data, which are not loaded)") from None
    except Exception as exc:  # a corrupt archive
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(f"{path} is not a PriPG-RL checkpoint ({msg[:200]})") from None


def save_policy(path: str | os.PathLike, actor: SquashedGaussianActor, meta: dict) -> None:
    """Write the deployable policy file. meta: "algo", "env_steps", "config", optionally
    "arena" (an Arena or its fields; default: the paper's), "hidden_sizes", "activation" (taken
    from the actor's config otherwise)."""
    low = (actor.action_bias - actor.action_scale).tolist()
    high = (actor.action_bias + actor.action_scale).tolist()
    cfg = meta.get("config", {}) or {}
    net = cfg.get("network", {}) if isinstance(cfg, dict) else {}
    payload = {
        "format": POLICY_FORMAT,
        "actor": {k: v.detach().cpu().clone() for k, v in actor.state_dict().items()},
        "obs_dim": int(actor.obs_dim),
        "action_dim": int(actor.action_dim),
        "action_low": [float(x) for x in low],
        "action_high": [float(x) for x in high],
        "hidden_sizes": [int(h) for h in meta.get("hidden_sizes", net.get("hidden_sizes",
                                                                          [256, 256]))],
        "activation": str(meta.get("activation", net.get("activation", "relu"))),
        "log_std_bounds": [float(actor.log_std_min), float(actor.log_std_max)],
        "algo": str(meta.get("algo", "p2p_sac")),
        "env_steps": int(meta.get("env_steps", 0)),
        "config": cfg,
    }
    arena = meta.get("arena")
    arena = arena if isinstance(arena, Arena) else arena_from_fields(arena)
    payload["arena"] = config_io.to_dict(arena)
    payload["goal"] = [float(v) for v in arena.goal]
    for key in ("eval",):
        if key in meta:
            payload[key] = meta[key]
    atomic_torch_save(payload, path)


def load_policy(path: str | os.PathLike,
                device: str | torch.device = "cpu") -> tuple[SquashedGaussianActor, dict]:
    """(actor in eval mode, meta dict without the weights). CheckpointError on any problem."""
    data = safe_torch_load(path, device)
    if not isinstance(data, dict) or data.get("format") != POLICY_FORMAT:
        raise CheckpointError(f"{path}: not a {POLICY_FORMAT} policy file")
    try:
        bounds = data.get("log_std_bounds", [-5.0, 2.0])
        actor = SquashedGaussianActor(int(data["obs_dim"]), int(data["action_dim"]),
                                      data["action_low"], data["action_high"],
                                      tuple(int(h) for h in data["hidden_sizes"]),
                                      str(data["activation"]), float(bounds[0]), float(bounds[1]))
        actor.load_state_dict(data["actor"])
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(f"{path}: inconsistent policy file: {msg[:200]}") from None
    actor.to(device).eval()
    meta = {k: v for k, v in data.items() if k != "actor"}
    try:
        arena = arena_from_fields(meta.get("arena"))
    except (config_io.ConfigError, ValueError) as exc:
        raise CheckpointError(f"{path}: its arena is not valid: {str(exc).splitlines()[0][:200]}") from None
    meta["arena_recorded"] = "arena" in data
    meta["arena"] = config_io.to_dict(arena)
    meta["goal"] = [float(v) for v in meta.get("goal", arena.goal)]
    return actor, meta


def arena_from_fields(fields: dict | None) -> Arena:
    """The Arena of a policy file's "arena" entry; None (an older file): the paper's."""
    return Arena() if fields is None else config_io.merge(Arena(), fields)


def policy_arena(meta: dict) -> Arena:
    """The arena a loaded policy (load_policy's meta) was trained in."""
    return arena_from_fields(meta.get("arena"))
