"""Graph tests of `ros2 run pripg_learner_node train`: against separately started nodes in two
namespaces (and never on a privileged topic), with the planner killed mid-run, bringing up
its own nodes and stopping them, and Ctrl-C + resume (on the other SAC update)."""

from __future__ import annotations

import json
import os
import signal
import time

import torch

from pripg_core import topics
from pripg_ros import qos

TRAIN = ["--backend", "kinematic", "--num-envs", "3", "--eval-every", "0", "--no-progress",
         "--discovery-timeout", "5"]


def _summary(proc) -> dict:
    lines = [line for line in proc.output().splitlines() if line.startswith("{")]
    assert lines, proc.output()[-3000:]
    return json.loads(lines[-1])


def _wait_exit(proc, timeout: float) -> int:
    proc.popen.wait(timeout=timeout)
    return proc.popen.returncode


def test_trains_on_two_sim_namespaces_and_never_subscribes_privileged(processes, ros, tmp_path):
    for ns in ("/a", "/b"):
        processes.ros2_run("pripg_sim_node", "sim", "--backend", "kinematic", "--num-envs", "3",
                           "--ros-args", "-r", f"__ns:={ns}")
        processes.ros2_run("pripg_planner_node", "reap", "--ros-args", "-r", f"__ns:={ns}")
    from pripg_msgs.msg import TrainingMetrics

    metrics = ros.collect(TrainingMetrics, "/" + topics.METRICS, qos.BATCH_QOS)
    # a long run stopped with Ctrl-C once the graph has been seen: a 600-step run could end
    # (it did, on a loaded CI machine) before this node discovered the learner's subscriptions
    train = processes.ros2_run("pripg_learner_node", "train", *TRAIN, "--steps", "100000",
                               "--sim-namespaces", "/a", "/b", "--out", str(tmp_path / "run"))
    subscriptions: set[str] = set()
    wanted = {"/a/pripg/observation", "/b/pripg/observation"}
    deadline = time.monotonic() + 120
    # until both observations are subscribed and the first log row (1000 steps) is published
    while not (wanted <= subscriptions and metrics and metrics[-1].env_step >= 1000):
        assert train.alive(), train.output()[-3000:]
        assert time.monotonic() < deadline, (subscriptions, train.output()[-3000:])
        for name, ns in ros.node.get_node_names_and_namespaces():
            if name == "pripg_learner":
                for topic, _ in ros.node.get_subscriber_names_and_types_by_node(name, ns):
                    subscriptions.add(topic)
        ros.spin_for(0.2)
    train.stop(signal.SIGINT, timeout=60)
    assert train.popen.returncode == 0, train.output()[-3000:]
    assert not [t for t in subscriptions if "privileged" in t], subscriptions
    assert "started: nothing, all running" in train.output()
    assert metrics[-1].run_id == "run"
    assert "train/rate/env_steps_per_s" in list(metrics[-1].names)
    summary = _summary(train)
    assert summary["interrupted"] and summary["env_steps"] >= 1000
    assert summary["planner_unanswered_steps"] == 0
    policy = torch.load(tmp_path / "run/checkpoints/policy_last.pt", weights_only=True)
    assert policy["obs_dim"] == 4 and policy["action_dim"] == 2


def test_training_goes_on_when_the_planner_dies(processes, ros, tmp_path):
    processes.ros2_run("pripg_sim_node", "sim", "--backend", "kinematic", "--num-envs", "3")
    reap = processes.ros2_run("pripg_planner_node", "reap")
    # 3000 steps: with the compiled planner 1500 could end before the kill at the first log row
    train = processes.ros2_run("pripg_learner_node", "train", *TRAIN, "--steps", "3000",
                               "--plan-timeout", "0.05", "--out", str(tmp_path / "run"))
    run = tmp_path / "run"
    deadline = time.monotonic() + 60
    while not (run / "train.csv").exists() and time.monotonic() < deadline:  # first log row: 1000 steps
        assert train.alive(), train.output()[-3000:]
        time.sleep(0.2)
    reap.stop(signal.SIGKILL)
    assert _wait_exit(train, 120) == 0, train.output()[-3000:]
    summary = _summary(train)
    assert summary["env_steps"] >= 3000
    assert summary["planner_unanswered_steps"] > 0
    assert "planner unavailable" in train.output()


def test_brings_up_missing_nodes_and_stops_them(processes, ros, tmp_path):
    train = processes.ros2_run("pripg_learner_node", "train", *TRAIN, "--steps", "300",
                               "--discovery-timeout", "1", "--pin-cpus", "on", "--executor", "single",
                               "--out", str(tmp_path / "run"))
    assert _wait_exit(train, 120) == 0, train.output()[-3000:]
    assert "started: sim:default, reap:default" in train.output()
    if hasattr(os, "sched_getaffinity") and len(os.sched_getaffinity(0)) >= 2:
        assert "--pin-cpus on: learner thread on CPU" in train.output()
    # the nodes it starts spin on the learner's --executor
    assert "pripg_planner_node reap --executor single" in train.output()
    assert "--num-envs 3 --executor single" in train.output()
    assert (tmp_path / "run/nodes/sim-default.log").exists()
    # the children are gone: nobody publishes observations any more
    ros.spin_until(lambda: ros.node.count_publishers("/" + topics.OBSERVATION) == 0, 15, "sim to stop")
    ros.spin_until(lambda: ros.node.count_subscribers("/" + topics.PRIVILEGED_STATE) == 0, 15, "planner to stop")


def test_ctrl_c_saves_a_checkpoint_that_resumes(processes, tmp_path):
    processes.ros2_run("pripg_sim_node", "sim", "--backend", "kinematic", "--num-envs", "3")
    processes.ros2_run("pripg_planner_node", "reap")
    run = tmp_path / "run"
    train = processes.ros2_run("pripg_learner_node", "train", *TRAIN, "--steps", "100000", "--out", str(run))
    deadline = time.monotonic() + 60
    csv = run / "train.csv"
    # three rows (3k steps): past learning_starts (2k), so gradient updates have run
    while not (csv.exists() and len(csv.read_text().splitlines()) >= 4) and time.monotonic() < deadline:
        assert train.alive(), train.output()[-3000:]
        time.sleep(0.2)
    train.stop(signal.SIGINT, timeout=60)
    assert train.popen.returncode == 0, train.output()[-3000:]
    summary = _summary(train)
    assert summary["interrupted"] and (run / "checkpoints/last.pt").exists()
    assert "SAC update: the compiled one" in train.output()
    steps = summary["env_steps"]
    # the Python update continues the compiled one's run (same tensors, same state)
    resumed = processes.ros2_run("pripg_learner_node", "train", "--resume", str(run), "--steps", str(steps + 300),
                                 "--no-progress", "--discovery-timeout", "5", "--update-kernel", "python")
    assert _wait_exit(resumed, 120) == 0, resumed.output()[-3000:]
    again = _summary(resumed)
    assert not again["interrupted"] and again["env_steps"] >= steps + 300
    assert "SAC update: the compiled one" not in resumed.output()
