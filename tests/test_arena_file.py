"""Arena files (pripg_core.arena.load_arena): the paper's file is the default Arena exactly, a
custom room round-trips, and every geometric mistake is one line naming it."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from pripg_core.arena import Arena, ArenaError, arena_differences, arena_from_dict, arena_to_dict, load_arena
from pripg_core.task import TaskConfig

REPO = Path(__file__).resolve().parents[1]
PAPER_FILE = REPO / "config" / "arena_paper.yaml"
ROOM_FILE = REPO / "tests" / "data" / "arena_small_room.yaml"


def test_the_paper_file_is_the_default_arena_field_for_field():
    assert load_arena(PAPER_FILE) == Arena()  # same floats: same spawns, same training


def test_the_paper_file_draws_the_same_spawns_as_the_default():
    a, b = load_arena(PAPER_FILE), Arena()
    np.testing.assert_array_equal(a.sample_spawns(np.random.default_rng(3), 50),
                                  b.sample_spawns(np.random.default_rng(3), 50))


def test_a_custom_room_with_radii_per_cylinder():
    room = load_arena(ROOM_FILE)
    assert (room.x_min, room.x_max, room.y_min, room.y_max) == (-1.0, 3.0, -1.5, 2.5)
    np.testing.assert_array_equal(room.obstacle_radii(), [0.25, 0.2, 0.3, 0.2])
    assert room.goal == (1.0, 1.9) and room.spawn_y_max == -0.3
    # the collision test uses each cylinder's own radius
    assert room.in_collision(np.array([2.3 + 0.3 + 0.31, 1.7]))
    assert not room.in_collision(np.array([2.2 - 0.25 - 0.33, 0.3]))
    assert room.in_collision(np.array([2.2 - 0.25 - 0.31, 0.3]))
    spawns = room.sample_spawns(np.random.default_rng(0), 200)
    assert (spawns[:, 1] <= -0.3).all() and room.spawn_valid(spawns).all()
    assert arena_from_dict(arena_to_dict(room)) == room
    assert arena_differences(room, Arena()) and not arena_differences(room, room)


def test_a_spawn_rectangle_limits_the_spawns():
    data = arena_to_dict(Arena()) | {"spawn": {"x_min": 0.5, "x_max": 1.8, "y_max": 0.0}}
    arena = arena_from_dict(data)
    spawns = arena.sample_spawns(np.random.default_rng(0), 100)
    assert (spawns[:, 0] >= 0.5).all() and (spawns[:, 0] <= 1.8).all()


def test_a_task_config_takes_the_arena_through_config_io():
    from pripg_core import config_io

    room = load_arena(ROOM_FILE)
    task = config_io.merge(TaskConfig(), {"arena": config_io.to_dict(room)})
    assert task.arena == room
    assert dataclasses.replace(TaskConfig(), arena=room).arena.obstacle_radii().tolist() == [0.25, 0.2, 0.3, 0.2]


def _write(tmp_path: Path, change) -> Path:
    data = arena_to_dict(Arena())
    change(data)
    path = tmp_path / "arena.yaml"
    from pripg_core.config_io import dump_yaml
    path.write_text(dump_yaml(data))
    return path


@pytest.mark.parametrize(("change", "message"), [
    (lambda d: d["goal"].update(x=5.0), r"goal \(5.0, 2.8\) is outside the walls"),
    (lambda d: d["spawn"].update(x_min=-3.0), r"spawn region .* is outside the walls"),
    (lambda d: d["cylinders"][1].update(y=0.4), r"cylinders 0 .* and 1 .* overlap by 0.210 m"),
    (lambda d: d["spawn"].update(y_max=-1.9), r"spawn region .* is empty"),
    (lambda d: d["spawn"].update(clearance=3.0), r"spawn region .* is empty"),
    (lambda d: d["goal"].update(x=1.3, y=0.75), r"goal \(1.3, 0.75\) is inside cylinder 2"),
    (lambda d: d["cylinders"][0].pop("radius"), r"cylinders\[0\]: expected \{x, y, radius\}"),
    (lambda d: d["walls"].update(x_min="left"), r"walls.x_min: expected a finite number"),
    (lambda d: d.update(door=1), r"unknown key 'door'"),
    (lambda d: d.pop("goal"), r"missing section 'goal'"),
])
def test_a_bad_arena_file_is_one_line(tmp_path, change, message):
    path = _write(tmp_path, change)
    with pytest.raises(ArenaError, match=message) as err:
        load_arena(path)
    assert str(err.value).startswith(str(path)) and "\n" not in str(err.value)


def test_a_missing_or_broken_file_is_one_line(tmp_path):
    with pytest.raises(ArenaError, match="missing.yaml"):
        load_arena(tmp_path / "missing.yaml")
    (tmp_path / "bad.yaml").write_text("walls: [1, 2\n")
    with pytest.raises(ArenaError, match="not valid YAML"):
        load_arena(tmp_path / "bad.yaml")


def test_train_arena_sets_the_task_and_the_papers_file_changes_nothing():
    from pripg_learner_node import train_node

    def resolve(*argv: str):
        return train_node.resolve_configs(train_node.build_parser().parse_args(["--config", "smoke", *argv]))

    assert resolve("--arena", str(PAPER_FILE)).sections["task"] == resolve().sections["task"]
    room = resolve("--arena", str(ROOM_FILE), "--set", "task.arena.goal_radius=0.25").sections["task"].arena
    assert room == dataclasses.replace(load_arena(ROOM_FILE), goal_radius=0.25)  # --set after --arena
    with pytest.raises(ValueError, match="no --config, --paper or --arena"):
        resolve_flags = train_node.build_parser().parse_args(["--resume", "x", "--arena", str(ROOM_FILE)])
        train_node.resolve_configs(resolve_flags)


def test_the_planner_node_receives_each_cylinders_radius_as_the_in_process_planner_has_it():
    from rclpy.serialization import deserialize_message, serialize_message

    from pripg_msgs.msg import ArenaGeometry
    from pripg_planner_node.planner_agent import PlannerAgent, wire_arena
    from pripg_ros import codecs

    room = load_arena(ROOM_FILE)
    wire = deserialize_message(serialize_message(codecs.arena_to_msg([room], version=0)), ArenaGeometry)
    [received] = codecs.arenas_from_msg(wire)
    np.testing.assert_array_equal(received.obstacle_radii(), np.float32([0.25, 0.2, 0.3, 0.2]))
    planned = PlannerAgent([room]).planners[0].arena
    assert planned == wire_arena(room)
    assert arena_differences(planned, received, tol=0.0) == [] and planned.robot_radius == received.robot_radius
