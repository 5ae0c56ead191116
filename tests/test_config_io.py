"""pripg_core.config_io: dataclass configurations from YAML and `--set key.sub=value`, checked
against the field types, with one-line errors that name the key (ROS-free)."""

from __future__ import annotations

import dataclasses

import pytest

from pripg_core import config_io
from pripg_core.arena import Arena
from pripg_core.config_io import ConfigError, ConfigSet
from pripg_core.task import TaskConfig
from pripg_learner_node.config import RunConfig
from pripg_planner_node.config import ReapConfig


def configs() -> ConfigSet:
    return ConfigSet(RunConfig(), {"reap": ReapConfig(), "task": TaskConfig()})


def test_override_reaches_nested_fields_of_every_section():
    c = configs()
    for text in ("sac.batch_size=128", "p2p.schedule.plateau_steps=1e4", "reap.max_iterations=5",
                 "task.arena.goal_radius=0.25", "task.arena.goal=[0.5, 2.5]", "reap.t_cpu=null",
                 "reap.obstacle_inflation=0.3", "network.hidden_sizes=[64, 64, 64]"):
        key, value = config_io.parse_override(text)
        if key == "p2p.schedule.plateau_steps":
            with pytest.raises(ConfigError, match=r"^p2p\.schedule\.plateau_steps: expected int, got 10000\.0"):
                c.override(key, value)  # 1e4 is a float: an int field says so
            continue
        c = c.override(key, value)
    assert c.root.sac.batch_size == 128 and c.root.network.hidden_sizes == (64, 64, 64)
    assert c.sections["reap"].max_iterations == 5 and c.sections["reap"].obstacle_inflation == 0.3
    assert c.sections["reap"].t_cpu is None
    arena = c.sections["task"].arena
    assert arena.goal_radius == 0.25 and arena.goal == (0.5, 2.5) and isinstance(arena, Arena)
    assert ReapConfig().max_iterations == 10 and RunConfig().sac.batch_size == 256  # copies, not in place


@pytest.mark.parametrize("text, message", [
    ("sac.no_such=1", r"^unknown key 'sac\.no_such'$"),
    ("sac.batch_sise=1", r"^unknown key 'sac\.batch_sise' \(did you mean 'sac\.batch_size'\?\)$"),
    ("nothing=1", r"^unknown key 'nothing'$"),
    ("reap.no_such=1", r"^unknown key 'reap\.no_such'"),
    ("task.arena.no_such=1", r"^unknown key 'task\.arena\.no_such'"),
    ("seed.x=1", r"^unknown key 'seed\.x': 'seed' has no sub-keys"),
    ("sac.batch_size=abc", r"^sac\.batch_size: expected int, got 'abc' \(str\)$"),
    ("sac.batch_size=true", r"^sac\.batch_size: expected int, got True"),
    ("progress=1", r"^progress: expected bool, got 1"),
    ("reap.u_max=fast", r"^reap\.u_max: expected float, got 'fast'"),
    ("task.arena.goal=[1.0]", r"^task\.arena\.goal: expected 2 values"),
    ("task.arena.obstacles=[[0, 1], [2]]", r"^task\.arena\.obstacles\[1\]: expected 2 values"),
    ("sac=1", r"^sac: expected a mapping"),
    ("reap=1", r"^'reap' is a section"),
    ("sac.lr=-1.0", r"sac\.lr and sac\.init_alpha must be > 0"),  # the dataclass's own validation
    ("reap.omega=1.0", r"^reap: ReapConfig: need beta > 0 and omega >= beta$"),
])
def test_mistakes_are_one_line_errors_naming_the_key(text, message):
    with pytest.raises(ConfigError, match=message) as err:
        configs().override(*config_io.parse_override(text))
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("text", ["no_equals", "=1", "a..b=1", "sac.batch_size=[1,"])
def test_malformed_overrides(text):
    with pytest.raises(ConfigError) as err:
        config_io.parse_override(text)
    assert "\n" not in str(err.value)


def test_yaml_reads_floats_without_a_dot_and_flow_lists():
    assert config_io.parse_value("3e-4") == 3e-4 and isinstance(config_io.parse_value("1e6"), float)
    assert config_io.parse_value("2_000_000") == 2_000_000 and config_io.parse_value("off") is False
    assert config_io.parse_value("[0, 2.5]") == [0, 2.5] and config_io.parse_value("") is None


def test_merge_of_a_yaml_file_and_round_trip(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("total_steps: 1000\nsac: {lr: 1e-3}\nreap:\n  horizon: 7\ntask:\n  arena: {goal: [0, 2]}\n")
    c = configs().merge(config_io.load_yaml(path))
    assert (c.root.total_steps, c.root.sac.lr, c.sections["reap"].horizon) == (1000, 1e-3, 7)
    assert c.sections["task"].arena.goal == (0.0, 2.0)
    data = c.to_dict()
    assert data["reap"]["horizon"] == 7 and data["task"]["arena"]["goal"] == [0.0, 2.0]
    back = tmp_path / "back.yaml"
    back.write_text(config_io.dump_yaml(data))  # the resolved dict is itself a valid file
    assert configs().merge(config_io.load_yaml(back)) == c
    assert RunConfig.from_dict({k: v for k, v in data.items() if k not in ("reap", "task")}) == c.root


def test_file_errors_are_one_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("sac: [1, 2\n")
    for path, message in ((tmp_path / "missing.yaml", "No such file"), (bad, "not valid YAML")):
        with pytest.raises(ConfigError, match=message) as err:
            config_io.load_yaml(path)
        assert "\n" not in str(err.value)
    (tmp_path / "list.yaml").write_text("- 1\n")
    with pytest.raises(ConfigError, match="expected a mapping"):
        config_io.load_yaml(tmp_path / "list.yaml")


@pytest.mark.parametrize("cls", [RunConfig, ReapConfig, TaskConfig, Arena,
                                 *(type(getattr(RunConfig(), f.name)) for f in dataclasses.fields(RunConfig)
                                   if dataclasses.is_dataclass(getattr(RunConfig(), f.name)))])
def test_every_field_is_described_by_its_docstring(cls):
    docs = config_io.describe_fields(cls)
    missing = [f.name for f in dataclasses.fields(cls) if not docs.get(f.name)]
    assert not missing, f"{cls.__name__}: no `name: text` docstring line for {missing}"


def test_descriptions_follow_continuation_lines_and_shared_entries():
    docs = config_io.describe_fields(ReapConfig)
    assert docs["lambda_min"] == docs["lambda_max"] == docs["lambda_init"]
    assert "Riccati" in docs["terminal_weight"]  # from the entry's second line
    leaves = {leaf.name: leaf for leaf in config_io.leaves(TaskConfig())}
    assert leaves["arena.goal_radius"].value == 0.3 and "success" in leaves["arena.goal_radius"].description
    assert "arena" not in leaves  # sections are not leaves


def test_descriptions_are_short_and_undated():
    """Field descriptions become ROS parameter descriptions and --print-config's comments: one or
    two sentences of what the field does, nothing dated (measurements live in docs/results.md)."""
    import re

    from pripg_core.task import TaskConfig
    from pripg_learner_node.config import GraphConfig, RunConfig
    from pripg_planner_node.config import ReapConfig

    for config in (TaskConfig(), ReapConfig(), RunConfig(), GraphConfig()):
        for leaf in config_io.leaves(config):
            assert leaf.description, f"{type(config).__name__}.{leaf.name} has no description"
            assert len(leaf.description) <= 300, f"{type(config).__name__}.{leaf.name}: {len(leaf.description)} chars"
            assert not re.search(r"20[0-9]{2}-[01][0-9]-[0-3][0-9]", leaf.description), leaf.name
