"""Hand-built TEST policies in the deployable checkpoint format (not trained, not the paper's).

`goal_seeking_actor` constructs a SquashedGaussianActor whose mean is the proportional law
mu(s) = k R(psi_0)^T (goal - p) (no obstacle avoidance: it heads straight for the goal), exactly
representable by a ReLU MLP: the first layer holds relu(+-e_x), relu(+-e_y) of the goal error
e = goal - p, the next layers pass them through, the mean layer combines them. It exists to
test the deployment chain (sim-in-the-loop, the benchmark) without a trained checkpoint.

    python -m pripg_deploy_node.demo_policy OUT.pt [--gain 1.5] [--random] [--arena FILE]

The file records an arena like a trained policy (--arena: that file's; default: the paper's), so
that `go2` takes its goal, geofence and markers from it.
"""

from __future__ import annotations

import argparse
import math
import os

import numpy as np
import torch

from pripg_core.arena import Arena, load_arena
from pripg_core.frames import HEADING_REF
from pripg_core.task import ACTION_LIMIT
from pripg_learner_node.modules.networks import SquashedGaussianActor
from pripg_learner_node.modules.policy_file import save_policy


def goal_seeking_actor(gain: float = 1.5, yaw0: float = HEADING_REF,
                       hidden_sizes: tuple[int, ...] = (256, 256), bound: float = ACTION_LIMIT) -> SquashedGaussianActor:
    """Actor with mean k R(yaw0)^T (s[2:4] - s[0:2]) (body frame of a robot at heading yaw0)."""
    if len(hidden_sizes) < 1 or min(hidden_sizes) < 4:
        raise ValueError("goal_seeking_actor needs at least one hidden layer of >= 4 units")
    actor = SquashedGaussianActor(4, 2, [-bound] * 2, [bound] * 2, hidden_sizes, "relu")
    with torch.no_grad():
        for p in actor.parameters():
            p.zero_()
        layers = [m for m in actor.trunk if isinstance(m, torch.nn.Linear)]
        # relu(e_x), relu(-e_x), relu(e_y), relu(-e_y), e = goal - p
        layers[0].weight[:4] = torch.tensor([[-1.0, 0, 1, 0], [1, 0, -1, 0],
                                             [0, -1.0, 0, 1], [0, 1, 0, -1]])
        for lin in layers[1:]:
            lin.weight[:4, :4] = torch.eye(4)
        c, s = math.cos(yaw0), math.sin(yaw0)
        rt = np.array([[c, s], [-s, c]]) * gain  # R(yaw0)^T
        e_from_units = np.array([[1.0, -1, 0, 0], [0, 0, 1, -1]])  # e = E h
        actor.mean.weight[:, :4] = torch.tensor(rt @ e_from_units, dtype=torch.float32)
    return actor.eval()


def write_demo_policy(path: str | os.PathLike, gain: float = 1.5, random: bool = False,
                      seed: int = 0, arena: Arena | None = None) -> None:
    """Save the goal-seeking test policy (or a randomly initialized 2x256 actor), recording
    `arena` (default: the paper's) as the arena it is meant for."""
    if random:
        torch.manual_seed(seed)
        actor = SquashedGaussianActor(4, 2, [-ACTION_LIMIT] * 2, [ACTION_LIMIT] * 2, (256, 256), "relu")
        algo = "random_init_test_policy"
    else:
        yaw0 = HEADING_REF if arena is None else arena.spawn_yaw
        actor, algo = goal_seeking_actor(gain, yaw0), "goal_seeking_test_policy"
    save_policy(path, actor, {"algo": algo, "env_steps": 0, "arena": arena or Arena(),
                              "config": {"note": "hand-built test policy, not trained", "gain": gain}})


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out")
    p.add_argument("--gain", type=float, default=1.5)
    p.add_argument("--random", action="store_true", help="random 2x256 actor instead")
    p.add_argument("--arena", default=None, help="arena file the policy records (default: the paper's)")
    a = p.parse_args(argv)
    write_demo_policy(a.out, a.gain, a.random, arena=load_arena(a.arena) if a.arena else None)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
