"""A policy to download and run: `export --onnx` writes the deterministic actor as ONNX (checked
against PyTorch), `go2 --policy P.onnx` drives the stand-in to the goal through onnxruntime,
and a finished `train` run writes MODEL_CARD.md whose `evaluate` command reproduces its numbers."""

from __future__ import annotations

import json
import math
import re
import shlex
import subprocess
from pathlib import Path

import numpy as np
import onnxruntime
import torch
from graph_harness import ros2_command
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from pripg_deploy_node.demo_policy import write_demo_policy
from pripg_deploy_node.policy import PolicyLoadError, load_deploy_policy
from pripg_learner_node.modules.onnx_export import max_abs_difference, probe_observations
from pripg_learner_node.modules.policy_file import load_policy

DATA = Path(__file__).resolve().parent / "data"
FIXTURE = DATA / "trained_policy.pt"
RELIABLE = QoSProfile(depth=500, reliability=ReliabilityPolicy.RELIABLE)


def ros2_run(*args: str, cwd: Path | None = None, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([*ros2_command(), "run", *args], capture_output=True, text=True, timeout=timeout, cwd=cwd)


def test_export_writes_the_deterministic_actor_and_checks_it_against_torch(tmp_path):
    out = tmp_path / "policy.onnx"
    result = ros2_run("pripg_learner_node", "export", "--policy", str(FIXTURE), "--onnx", str(out))
    assert result.returncode == 0, result.stderr
    line = next(x for x in result.stdout.splitlines() if x.startswith("max |onnxruntime - torch| over 1000 observations: "))
    assert float(line.split(": ")[1].split()[0]) < 1e-5
    actor, meta = load_policy(FIXTURE)
    session = onnxruntime.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    props = session.get_modelmeta().custom_metadata_map
    assert props["format"] == "pripg-policy-onnx-v1" and json.loads(props["action_low"]) == meta["action_low"]
    assert int(props["env_steps"]) == meta["env_steps"]
    # a batch of any size, the action of act_deterministic, inside the action box
    obs = probe_observations(4, 7, seed=3)
    u = session.run(["action"], {"observation": obs})[0]
    with torch.inference_mode():
        np.testing.assert_allclose(u, actor.act_deterministic(torch.from_numpy(obs)).numpy(), atol=1e-5)
    assert np.all(np.abs(u) <= 0.7 + 1e-6)
    assert max_abs_difference(actor, out, 50, seed=1) < 1e-5
    # the deploy side runs the file through onnxruntime and agrees with the .pt
    onnx_policy, torch_policy = load_deploy_policy(out), load_deploy_policy(FIXTURE)
    assert onnx_policy.backend == "onnxruntime"
    for s in probe_observations(4, 20, seed=5):
        np.testing.assert_allclose(onnx_policy(s), torch_policy(s), atol=1e-5)


def test_export_and_onnx_deploy_mistakes_are_one_line(tmp_path):
    bad = ros2_run("pripg_learner_node", "export", "--policy", str(tmp_path / "none.pt"), "--onnx", str(tmp_path / "p.onnx"))
    assert bad.returncode == 2 and bad.stderr.strip() == f"export: error: checkpoint not found: {tmp_path / 'none.pt'}"
    suffix = ros2_run("pripg_learner_node", "export", "--policy", str(FIXTURE), "--onnx", str(tmp_path / "p.bin"))
    assert suffix.returncode == 2 and "must end in .onnx" in suffix.stderr
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"not a model")
    for path, text in ((junk, "not an ONNX model onnxruntime can run"), (tmp_path / "none.onnx", "policy not found")):
        try:
            load_deploy_policy(path)
            raise AssertionError("loaded")
        except PolicyLoadError as err:
            assert text in str(err) and "\n" not in str(err)


def test_onnx_policy_drives_the_standin_to_the_goal(processes, ros, tmp_path):
    """The deploy node with the ONNX export of the goal-seeking TEST policy, on the kinematic
    stand-in's course of test_deploy_sim_loop.py (noisy poses, dropouts, a heading error)."""
    pt, onnx = tmp_path / "demo.pt", tmp_path / "demo.onnx"
    write_demo_policy(pt)
    export = ros2_run("pripg_learner_node", "export", "--policy", str(pt), "--onnx", str(onnx))
    assert export.returncode == 0, export.stderr
    states = ros.collect(String, "/go2_standin/state", RELIABLE)
    logged = ros.collect(String, "/go2_standin/requests", RELIABLE)
    standin = processes.ros2_run("pripg_sim_node", "go2_standin", "--backend", "kinematic", "--x", "0.6", "--y", "1.7",
                                 "--yaw", str(math.pi / 2 + 0.25), "--noise", "0.002", "--dropout", "0.05", "--seed", "1",
                                 "--standing")
    ros.spin_until(lambda: bool(states), 25.0, "the stand-in")
    deploy = processes.ros2_run("pripg_deploy_node", "go2", "--policy", str(onnx), "--goal", "0.0", "2.8")
    ros.spin_until(lambda: not deploy.alive(), 30.0, "the deploy node to reach the goal")
    ros.spin_for(1.0)
    assert deploy.popen.returncode == 0, deploy.output()[-2000:]
    assert standin.alive() and "goal" in deploy.output()
    final = json.loads(states[-1].data)
    assert math.hypot(final["x"], final["y"] - 2.8) < 0.3 + 0.05, final
    assert not any(json.loads(m.data)["collided"] for m in states)
    reqs = [json.loads(m.data) for m in logged]
    assert sum(r["api_id"] == 1008 for r in reqs) > 20 and reqs[-1]["api_id"] == 1003


def test_a_finished_run_writes_a_model_card_whose_command_reproduces_it(tmp_path):
    run = tmp_path / "run"
    train = subprocess.run(
        [*ros2_command(), "run", "pripg_learner_node", "train", "--in-process", "--backend", "kinematic",
         "--config", "smoke", "--steps", "600", "--num-envs", "2", "--eval-every", "300", "--eval-episodes", "3",
         "--no-progress", "--out", str(run), "--set", "task.t_max=150", "--set", "sac.learning_starts=200",
         "--set", "tensorboard=false"],
        capture_output=True, text=True, timeout=300)
    assert train.returncode == 0, train.stderr[-3000:]
    assert json.loads(train.stdout.strip().splitlines()[-1])["env_steps"] == 600  # the summary stays last
    card = (run / "checkpoints" / "MODEL_CARD.md").read_text()
    assert card.startswith("# Model card: p2p_sac on the kinematic Go2 arena (policy_best.pt)")
    for fact in ("| algorithm | p2p_sac |", "| seed | 0 |", "| envs | 2 |", "| protocol | smoke |",
                 "600 in the run |", "| commit | ",
                 "| arena | walls x [-2.2, 2], y [-2, 3.5] m; 6 cylinders (r 0.23 m); goal (0, 2.8) within 0.3 m"):
        assert fact in card, fact
    commit = card.split("| commit | ")[1].split(" |")[0]
    assert re.fullmatch(r"[0-9a-f]{40}( \(\+ uncommitted changes\))?|unknown \(.*\)", commit), commit
    command = next(line for line in card.splitlines() if line.startswith("ros2 run pripg_learner_node evaluate "))
    assert "--t-max 150" in command and "--episodes 3" in command
    row = next(line for line in card.splitlines() if line.startswith("| `evaluate`, 3 episodes |"))
    stated = [cell.strip() for cell in row.strip("|").split("|")[1:]]
    # the card's command, run from the card's folder, gives the card's numbers
    again = ros2_run(*shlex.split(command)[2:], "--no-progress", "--out", str(tmp_path / "again"),
                     cwd=run / "checkpoints")
    assert again.returncode == 0, again.stderr[-2000:]
    summary = json.loads((tmp_path / "again" / "metrics.json").read_text())["methods"][0]["summary"]
    header = next(line for line in card.splitlines() if line.startswith("| evaluation |"))
    titles = [cell.strip() for cell in header.strip("|").split("|")[1:]]
    keys = {"success %": "success_rate", "crash %": "crash_rate", "timeout %": "timeout_rate",
            "path optimality": "path_optimality", "runtime s": "runtime_s", "velocity m/s": "average_velocity",
            "return": "mean_return"}
    assert "success %" in titles and "return" in titles
    for title, cell in zip(titles, stated):
        value = summary[keys[title]]
        if cell == "-":
            assert value is None or math.isnan(value), (title, value)
        else:
            digits = len(cell.split(".")[1]) if "." in cell else 0
            assert f"{value:.{digits}f}" == cell, (title, cell, value)


def test_the_shipped_policy_its_card_and_its_onnx_export_agree():
    """policies/p2p_sac_go2_cpu: the policy of `make train`, its MODEL_CARD.md and its ONNX export
    (`export --policy policy_best.pt --onnx policy_best.onnx`) describe the same policy."""
    folder = Path(__file__).resolve().parents[1] / "policies" / "p2p_sac_go2_cpu"
    actor, meta = load_policy(folder / "policy_best.pt")
    card = (folder / "MODEL_CARD.md").read_text()
    assert f"| env steps | {meta['env_steps']} of this policy file, 300000 in the run |" in card
    assert "| algorithm | p2p_sac |" in card and "| protocol | cpu |" in card and "| seed | 0 |" in card
    row = next(line for line in card.splitlines() if line.startswith("| `evaluate`, 16 episodes |"))
    assert row.split("|")[2].strip() == "100.0"  # success %
    props = onnxruntime.InferenceSession(str(folder / "policy_best.onnx"),
                                         providers=["CPUExecutionProvider"]).get_modelmeta().custom_metadata_map
    assert int(props["env_steps"]) == meta["env_steps"] and json.loads(props["eval"]) == meta["eval"]
    assert max_abs_difference(actor, folder / "policy_best.onnx", 1000) < 1e-5
