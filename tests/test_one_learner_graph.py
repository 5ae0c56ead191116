"""One learner on both paths: `train` through the node graph (sim and REAP planner nodes, the plan
service) and `train --in-process` (the env and the same PlannerAgent as Python objects) store the
same transitions, bit for bit, and end with the same actor, for the same seed (kinematic backend).

The transitions are read back from each run's checkpoint (last.pt): the replay buffers hold
every (s, u, r, s', terminated, truncated, u_dagger, h) in the order of the vector steps. The
plateau of the smoke protocol (3000 env steps) has u = u_dagger wherever h = 1, so the planner
drives most of these steps, and its updates (past learning_starts = 2000) see the same batches.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

pytestmark = pytest.mark.graph

ENVS, STEPS = 4, 3000
TRAIN = ["--config", "smoke", "--backend", "kinematic", "--num-envs", str(ENVS), "--steps", str(STEPS),
         "--eval-every", "0", "--no-progress", "--seed", "3"]


def _stored(run) -> tuple[dict, dict]:
    data = torch.load(run / "checkpoints/last.pt", weights_only=True)
    buffer = data["agent"]["buffer"]
    rows = {k: np.concatenate([buffer[part]["data"][k].numpy() for part in ("planner", "online")])
            for k in buffer["planner"]["data"]}
    return rows, data["agent"]["actor"]


def _summary(proc) -> dict:
    lines = [line for line in proc.output().splitlines() if line.startswith("{")]
    assert lines, proc.output()[-3000:]
    return json.loads(lines[-1])


def test_graph_and_in_process_training_store_the_same_transitions(processes, tmp_path):
    processes.ros2_run("pripg_sim_node", "sim", "--backend", "kinematic", "--num-envs", str(ENVS))
    # a planner that waits for its states as long as the learner waits for it: no h = 0 from load
    processes.ros2_run("pripg_planner_node", "reap", "--state-timeout", "10")
    graph = processes.ros2_run("pripg_learner_node", "train", *TRAIN, "--discovery-timeout", "20",
                               "--plan-timeout", "10", "--out", str(tmp_path / "graph"))
    local = processes.ros2_run("pripg_learner_node", "train", *TRAIN, "--in-process", "--out", str(tmp_path / "local"))
    for proc in (graph, local):
        proc.popen.wait(timeout=180)
        assert proc.popen.returncode == 0, proc.output()[-3000:]
    assert "started: nothing, all running" in graph.output()
    assert _summary(graph)["planner_unanswered_steps"] == 0
    a, actor_a = _stored(tmp_path / "graph")
    b, actor_b = _stored(tmp_path / "local")
    assert len(a["obs"]) == len(b["obs"]) == STEPS
    assert a["planner_valid"].mean() > 0.5  # REAP answered for most env steps
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    for key in actor_a:
        torch.testing.assert_close(actor_a[key], actor_b[key], rtol=0, atol=0, msg=key)
