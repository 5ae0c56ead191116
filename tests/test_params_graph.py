"""Graph tests of configuration the ROS way: every node lists its parameters with descriptions
through rclpy's parameter services (ListParameters, DescribeParameters: what `ros2 param list`
and `ros2 param describe` call) and starts from its YAML file of config/ alone; `train` takes a
protocol file and --set, writes the resolved configuration, and hands the task and planner
sections to the nodes it starts."""

from __future__ import annotations

import json
import re
import signal
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml
from graph_harness import ros2_command
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters, SetParameters
from rclpy.parameter import Parameter, parameter_value_to_python

from pripg_core import topics
from pripg_ros import qos

REPO = Path(__file__).resolve().parents[1]
RCLPY_OWN = {"use_sim_time", "start_type_description_service"}  # declared by rclpy, not by us


def _node_yaml(name: str, **changes) -> tuple[str, dict]:
    """config/<name> as (node key, its ros__parameters) with `changes` applied (dotted keys)."""
    data = yaml.safe_load((REPO / "config" / name).read_text())
    (key, body), = data.items()
    params = body["ros__parameters"]
    for dotted, value in changes.items():
        *heads, last = dotted.split(".")
        branch = params
        for head in heads:
            branch = branch[head]
        branch[last] = value
    return key, params


def _write(tmp_path: Path, key: str, params: dict) -> Path:
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump({key: {"ros__parameters": params}}))
    return path


def _flat(params: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in params.items():
        out.update(_flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {prefix + k: v})
    return out


def _parameters(ros, node: str) -> dict:
    """name -> (descriptor, value) of every parameter of /node, through its parameter services."""
    names = list(ros.call(ListParameters, f"/{node}/list_parameters", ListParameters.Request(),
                          timeout=60).result.names)
    described = ros.call(DescribeParameters, f"/{node}/describe_parameters",
                         DescribeParameters.Request(names=names)).descriptors
    values = ros.call(GetParameters, f"/{node}/get_parameters", GetParameters.Request(names=names)).values
    return {n: (d, parameter_value_to_python(v)) for n, d, v in zip(names, described, values)}


# What a user reads in `ros2 param describe`: one or two sentences, nothing dated.
MAX_DESCRIPTION = 300
DATED = re.compile(r"20[0-9]{2}-[01][0-9]-[0-3][0-9]")


def _check_described_and_loaded(listed: dict, params: dict) -> None:
    undescribed = [n for n, (d, _) in listed.items() if n not in RCLPY_OWN and not d.description.strip()]
    assert not undescribed, f"parameters without a description: {undescribed}"
    long = {n: len(d.description) for n, (d, _) in listed.items() if len(d.description) > MAX_DESCRIPTION}
    assert not long, f"descriptions over {MAX_DESCRIPTION} characters: {long}"
    dated = [n for n, (d, _) in listed.items() if DATED.search(d.description)]
    assert not dated, f"descriptions with dated notes: {dated}"
    flat = _flat(params)
    assert set(flat) <= set(listed), f"YAML keys the node does not declare: {set(flat) - set(listed)}"
    for name, value in flat.items():
        got = listed[name][1]
        got = list(got) if isinstance(got, (list, tuple)) or hasattr(got, "tolist") else got
        assert got == value, f"{name}: YAML {value!r}, node {got!r}"


def test_sim_parameters_are_described_and_its_yaml_alone_configures_it(processes, ros, tmp_path):
    from pripg_msgs.msg import ArenaGeometry

    key, params = _node_yaml("sim.yaml", backend="kinematic", num_envs=3, viz_rate=0.0,
                             **{"arena.goal": [0.5, 2.5], "arena.goal_radius": 0.25, "t_max": 500})
    sim = processes.ros2_run("pripg_sim_node", "sim", "--ros-args", "--params-file",
                             str(_write(tmp_path, key, params)))
    arena = ros.wait_for_message(ArenaGeometry, topics.PRIVILEGED_ARENA, timeout=60, qos=qos.LATCHED_QOS)
    np.testing.assert_allclose(arena.goal, [0.5, 2.5])
    assert arena.goal_radius == pytest.approx(0.25) and arena.num_obstacles == 6
    listed = _parameters(ros, "pripg_sim")
    _check_described_and_loaded(listed, params)
    assert "3 envs on the KinematicBackend" in sim.output()
    assert {"arena.obstacles", "t_max", "yaw_hold_gain", "num_envs"} <= set(listed)
    assert all(d.read_only for n, (d, _) in listed.items() if n not in RCLPY_OWN)


def test_reap_exposes_every_reap_config_field_and_its_yaml_alone_configures_it(processes, ros, tmp_path):
    import dataclasses

    from pripg_planner_node.config import ReapConfig

    key, params = _node_yaml("reap.yaml", horizon=7, max_iterations=3, stats_period=0.0, viz_rate=0.0)
    reap = processes.ros2_run("pripg_planner_node", "reap", "--ros-args", "--params-file",
                              str(_write(tmp_path, key, params)))
    listed = _parameters(ros, "pripg_reap")
    _check_described_and_loaded(listed, params)
    assert {f.name for f in dataclasses.fields(ReapConfig)} <= set(listed)
    ros.spin_until(lambda: "serving" in reap.output(), 30, "the planner's start-up line")
    assert "N=7" in reap.output() and "budget 3 iterations" in reap.output()
    d = listed["fraction_to_boundary"][0]
    assert d.read_only and (d.floating_point_range[0].from_value, d.floating_point_range[0].to_value) == (0.0, 1.0)
    assert listed["recovery"][0].additional_constraints.startswith("one of: relax_push")
    # the budget changes at run time, the rest is read-only
    set_ = lambda name, value: ros.call(SetParameters, "/pripg_reap/set_parameters", SetParameters.Request(  # noqa: E731
        parameters=[ParameterMsg(name=name, value=Parameter(name, value=value).get_parameter_value())])).results[0]
    assert set_("max_iterations", 5).successful and not set_("beta", 50.0).successful
    assert not set_("max_iterations", -1).successful  # its range


def test_deploy_parameters_are_described_and_its_yaml_alone_configures_it(processes, ros, tmp_path):
    from pripg_deploy_node.demo_policy import write_demo_policy

    write_demo_policy(tmp_path / "policy.pt")
    key, params = _node_yaml("deploy.yaml", policy=str(tmp_path / "policy.pt"), dry_run=True, stop_guard=False,
                             goal=[0.0, 2.0], status_period=0.25)
    go2 = processes.ros2_run("pripg_deploy_node", "go2", "--ros-args", "--params-file",
                             str(_write(tmp_path, key, params)))
    listed = _parameters(ros, "pripg_go2_deploy")
    _check_described_and_loaded(listed, params)
    ros.spin_until(lambda: "goal (0.0, 2.0)" in go2.output(), 30, "the deploy node's start-up line")


def test_go2_standin_parameters_are_described_and_its_yaml_alone_configures_it(processes, ros, tmp_path):
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import qos_profile_sensor_data

    key, params = _node_yaml("go2_standin.yaml", backend="kinematic", x=0.5, pose_topic="/test/pose",
                             frame_id="arena", pose_rate=50.0)
    processes.ros2_run("pripg_sim_node", "go2_standin", "--ros-args", "--params-file",
                       str(_write(tmp_path, key, params)))
    pose = ros.wait_for_message(PoseStamped, "/test/pose", timeout=30, qos=qos_profile_sensor_data)
    assert pose.header.frame_id == "arena" and pose.pose.position.x == pytest.approx(0.5, abs=1e-3)
    _check_described_and_loaded(_parameters(ros, "go2_standin"), params)


@pytest.mark.parametrize("params", ["missing.yaml", "broken.yaml", "wrong_type.yaml"])
def test_a_params_file_mistake_is_one_line(tmp_path, params):
    (tmp_path / "broken.yaml").write_text("/**:\n  ros__parameters:\n    horizon: [1, 2\n")
    (tmp_path / "wrong_type.yaml").write_text("/**:\n  ros__parameters:\n    horizon: 7.5\n")
    proc = subprocess.run([*ros2_command(), "run", "pripg_planner_node", "reap", "--ros-args", "--params-file",
                           str(tmp_path / params)], capture_output=True, text=True, timeout=60)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and "error:" in lines[0], proc.stderr
    assert (params in lines[0]) if params != "wrong_type.yaml" else ("horizon" in lines[0])


def _train(*args: str, cwd: Path, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([*ros2_command(), "run", "pripg_learner_node", "train", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout)


def test_train_protocol_file_and_set_reach_config_json(tmp_path):
    run = tmp_path / "run"
    proc = _train("--config", "config/smoke.yaml", "--set", "sac.batch_size=128", "--set", "reap.max_iterations=5",
                  "--set", "task.arena.goal_radius=0.25", "--in-process", "--backend", "kinematic",
                  "--steps", "2200", "--set", "eval_every=0", "--no-progress", "--out", str(run), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    config = json.loads((run / "config.json").read_text())
    assert config["sac"]["batch_size"] == 128 and config["total_steps"] == 2200
    assert config["p2p"]["schedule"]["plateau_steps"] == 3000  # from smoke.yaml
    assert config["reap"]["max_iterations"] == 5 and config["task"]["arena"]["goal_radius"] == 0.25
    assert json.loads(proc.stdout.splitlines()[-1])["env_steps"] >= 2200


@pytest.mark.parametrize("args, key", [(["--set", "sac.no_such=1"], "sac.no_such"),
                                       (["--set", "task.arena.goal_radius=far"], "task.arena.goal_radius")])
def test_train_wrong_key_or_type_is_one_line(tmp_path, args, key):
    proc = _train("--config", "smoke", *args, "--in-process", "--backend", "kinematic", cwd=tmp_path, timeout=60)
    assert proc.returncode == 2 and proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("train: error:") and key in lines[0], proc.stderr


def test_train_hands_task_and_planner_sections_to_the_nodes_it_starts(processes, ros, tmp_path):
    from pripg_msgs.msg import ArenaGeometry

    arenas = ros.collect(ArenaGeometry, topics.PRIVILEGED_ARENA, qos.LATCHED_QOS)
    run = tmp_path / "run"
    # a long run, stopped with Ctrl-C once the arena is seen: a 40-step run ended (on CI) before
    # this node had the started sim's latched arena, and the sim went with it
    train = processes.ros2_run("pripg_learner_node", "train", "--backend", "kinematic", "--num-envs", "2",
                               "--steps", "100000", "--eval-every", "0", "--no-progress", "--discovery-timeout", "2",
                               "--set", "task.arena.goal=[0.5, 2.5]", "--set", "reap.horizon=7",
                               "--out", str(run))
    ros.spin_until(lambda: bool(arenas) or not train.alive(), 120, "the started sim's arena")
    assert arenas, train.output()[-3000:]
    np.testing.assert_allclose(arenas[-1].goal, [0.5, 2.5])
    ros.spin_until(lambda: (run / "config.json").exists() or not train.alive(), 120, "training to start")
    train.stop(signal.SIGINT, timeout=60)
    assert train.popen.returncode == 0, train.output()[-3000:]
    assert "N=7" in (run / "nodes" / "reap-default.log").read_text()
    assert json.loads((run / "config.json").read_text())["task"]["arena"]["goal"] == [0.5, 2.5]
