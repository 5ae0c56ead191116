"""pripg_ros.parameters: ROS parameters with descriptors from configuration dataclasses and flags,
overridden by parameter values (as a params file or -p gives them), in a node of this process."""

from __future__ import annotations

import argparse
import contextlib

import pytest
import rclpy
from rcl_interfaces.msg import ParameterType
from rclpy.parameter import Parameter

from pripg_core.arena import Arena
from pripg_core.task import TaskConfig
from pripg_planner_node.config import ReapConfig
from pripg_ros import parameters


@contextlib.contextmanager
def node_with(**overrides):
    context = rclpy.Context()
    rclpy.init(context=context)
    given = [Parameter(k.replace("__", "."), value=v) for k, v in overrides.items()]  # arena__goal: arena.goal
    node = rclpy.create_node("params_test", context=context, parameter_overrides=given)
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)


def test_a_dataclass_becomes_described_parameters():
    with node_with() as node:
        task = parameters.declare_config(node, TaskConfig(), ranges={"t_max": (1, None)})
        assert task == TaskConfig()
        d = node.describe_parameter("arena.goal_radius")
        assert d.type == ParameterType.PARAMETER_DOUBLE and d.read_only and "success" in d.description
        obstacles = node.get_parameter("arena.obstacles").value
        assert list(obstacles)[:4] == [0.0, 0.15, 0.0, 1.45]  # flat x0, y0, x1, y1, ...
        assert node.describe_parameter("t_max").integer_range[0].from_value == 1


def test_parameter_values_override_the_given_config():
    with node_with(t_max=50, arena__goal=[0.5, 2.5], arena__obstacles=[1.0, 1.0, -1.0, 0.5]) as node:
        task = parameters.declare_config(node, TaskConfig(t_max=100))
    assert task.t_max == 50 and task.arena.goal == (0.5, 2.5)
    assert task.arena.obstacles == ((1.0, 1.0), (-1.0, 0.5))


def test_optional_fields_are_not_set_until_given_and_then_checked():
    with node_with() as node:
        reap = parameters.declare_config(node, ReapConfig())
        d = node.describe_parameter("t_cpu")
        assert reap.t_cpu is None and d.type == ParameterType.PARAMETER_NOT_SET and d.dynamic_typing
        assert "type: double" in d.additional_constraints and "not set: None" in d.description
        assert len(node.get_parameters(["t_cpu", "beta"])) == 2  # GetParameters (ros2 param dump) works
    with node_with(t_cpu=0.005, wall_margin=1) as node:
        reap = parameters.declare_config(node, ReapConfig())
    assert reap.t_cpu == 0.005 and reap.wall_margin == 1.0
    with node_with(t_cpu="soon") as node:
        with pytest.raises(ValueError, match=r"^parameter t_cpu: expected a double, got 'soon' \(string\)$"):
            parameters.declare_config(node, ReapConfig())


@pytest.mark.parametrize("config, overrides, message", [
    (ReapConfig, {"horizon": 1.5}, r"^parameter horizon: .*INTEGER"),                           # ROS type
    (TaskConfig, {"t_max": 0}, r"^parameter t_max: .*out of range"),                            # range
    (ReapConfig, {"recovery": "panic"}, r"^parameter recovery: 'panic' is not one of"),         # choices
    (ReapConfig, {"omega": 1.0}, r"^parameters: ReapConfig: need beta > 0 and omega >= beta$"),  # its check
    (TaskConfig, {"arena__obstacles": [1.0, 2.0, 3.0]}, r"^parameter arena\.obstacles: 3 values, need a multiple"),
])
def test_rejected_values_are_one_line_errors(config, overrides, message):
    with node_with(**overrides) as node:
        with pytest.raises(ValueError, match=message) as err:
            parameters.declare_config(node, config(), ranges={"t_max": (1, None)},
                                      choices={"recovery": ("relax_push", "none")})
    assert "\n" not in str(err.value)


def test_flags_become_parameters_described_by_their_help():
    parser = argparse.ArgumentParser()
    parser.add_argument("--rate", type=float, default=None, help="time scale (default 1)")
    parser.add_argument("--fast", action="store_true", help="back to back")
    parser.add_argument("--topics", nargs="+", default=[], help="topics")
    parser.add_argument("--mode", choices=["a", "b"], default="a", help="mode %(default)s")
    flags = parser.parse_args(["--fast"])
    with node_with(rate=2.0, topics=["/x"]) as node:
        parameters.declare_flags(node, flags, parser, ["rate", "fast", "topics", "mode"], dynamic=["rate"])
        assert (flags.rate, flags.fast, flags.topics, flags.mode) == (2.0, True, ["/x"], "a")
        assert node.describe_parameter("rate").description == "time scale (default 1)"
        assert not node.describe_parameter("rate").read_only and node.describe_parameter("fast").read_only
        assert node.describe_parameter("mode").additional_constraints == "one of: a, b"
        assert node.describe_parameter("mode").description == "mode a"
        assert node.describe_parameter("topics").type == ParameterType.PARAMETER_STRING_ARRAY


def test_params_file_text_round_trips_through_rcl(tmp_path):
    task = TaskConfig(t_max=77, arena=Arena(goal=(0.25, 2.0)))
    path = tmp_path / "task.yaml"
    path.write_text(parameters.params_file(parameters.parameter_values(task)))
    context = rclpy.Context()
    rclpy.init(args=["x", "--ros-args", "--params-file", str(path)], context=context)
    node = rclpy.create_node("anything", context=context)
    try:
        assert parameters.declare_config(node, TaskConfig()) == task
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
