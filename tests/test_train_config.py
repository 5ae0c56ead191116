"""How `train` resolves its configuration: a protocol file of config/ (default cpu.yaml), then
its flags, then --set; --resume takes the run's own config.json (no training here)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pripg_core import config_io
from pripg_learner_node import train_node
from pripg_learner_node.config import RunConfig

REPO = Path(__file__).resolve().parents[1]


def resolve(*argv: str) -> config_io.ConfigSet:
    return train_node.resolve_configs(train_node.build_parser().parse_args([*argv]))


def make_train_config(**changes) -> RunConfig:
    """What `make train` trained with before the protocols were files (train_node's CPU_PROTOCOL)."""
    cfg = RunConfig(total_steps=300_000, num_envs=8, eval_every=25_000, eval_episodes=16, torch_threads=1,
                    run_dir="X", **changes)
    cfg.sac.learning_starts = 2_000
    cfg.p2p.schedule.plateau_steps, cfg.p2p.schedule.anneal_steps = 80_000, 20_000
    cfg.accel.schedule.plateau_steps, cfg.accel.schedule.anneal_steps = 80_000, 40_000
    return cfg


def test_default_is_the_cpu_protocol_of_make_train():
    c = resolve("--out", "X")
    assert c.root == make_train_config()
    assert resolve("--config", "cpu", "--out", "X") == c
    assert resolve("--config", str(REPO / "config/cpu.yaml"), "--out", "X") == c
    assert c.sections["reap"] == type(c.sections["reap"])() and c.sections["task"] == type(c.sections["task"])()


def test_paper_protocol():
    c = resolve("--paper", "--out", "X").root
    assert (c.total_steps, c.eval_every, c.eval_episodes, c.sac.learning_starts) == (5_000_000, 50_000, 10, 5_000)
    assert (c.p2p.schedule.plateau_steps, c.p2p.schedule.anneal_steps) == (100_000, 0)
    assert (c.accel.schedule.plateau_steps, c.accel.schedule.anneal_steps) == (100_000, 50_000)
    assert resolve("--config", "config/paper.yaml", "--out", "X").root == c


def test_flags_override_the_file_and_set_overrides_both():
    c = resolve("--steps", "1000", "--algo", "sac", "--seed", "3", "--torch-threads", "2", "--no-progress",
                "--set", "sac.batch_size=128", "--set", "seed=4", "--set", "task.arena.goal_radius=0.25",
                "--set", "reap.max_iterations=5", "--out", "X")
    assert (c.root.total_steps, c.root.algo, c.root.seed, c.root.torch_threads) == (1000, "sac", 4, 2)
    assert c.root.progress is False and c.root.sac.batch_size == 128 and c.root.num_envs == 8
    assert c.sections["task"].arena.goal_radius == 0.25 and c.sections["reap"].max_iterations == 5


def test_plateau_flag_moves_accel_sac_with_its_ratio():
    c = resolve("--plateau-steps", "40000", "--anneal-steps", "10000", "--out", "X").root
    assert (c.p2p.schedule.plateau_steps, c.p2p.schedule.anneal_steps) == (40_000, 10_000)
    assert (c.accel.schedule.plateau_steps, c.accel.schedule.anneal_steps) == (40_000, 20_000)


def test_run_dir_names_the_resolved_run_unless_given():
    c = resolve("--set", "algo=ppo", "--set", "seed=7", "--backend", "kinematic")
    assert Path(c.root.run_dir).name.startswith("ppo-kinematic-s7-")
    assert resolve("--set", "run_dir=runs/mine").root.run_dir == "runs/mine"


def test_protocol_names_work_from_any_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for name in ("smoke", "smoke.yaml", "config/smoke.yaml"):
        assert resolve("--config", name, "--out", "X").root.total_steps == 6_000


@pytest.mark.parametrize("argv, message", [
    (["--set", "sac.no_such=1"], r"^--set sac\.no_such=1: unknown key 'sac\.no_such'$"),
    (["--set", "sac.batch_size=x"], r"^--set sac\.batch_size=x: sac\.batch_size: expected int"),
    (["--config", "no_such_protocol"], r"^--config no_such_protocol: no such file"),
    (["--config", "cpu", "--paper"], r"^--paper is --config paper"),
])
def test_mistakes_are_one_line(argv, message):
    with pytest.raises(ValueError, match=message) as err:
        resolve(*argv)
    assert "\n" not in str(err.value)


def test_a_wrong_key_in_a_protocol_file_names_the_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("sac:\n  batch: 3\n")
    with pytest.raises(ValueError, match=r"bad\.yaml: unknown key 'sac\.batch'"):
        resolve("--config", str(bad))


def test_resume_reads_every_section_of_config_json(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    written = resolve("--set", "task.arena.goal_radius=0.2", "--set", "reap.horizon=9", "--out", str(run))
    (run / "config.json").write_text(json.dumps(written.to_dict()))
    back = resolve("--resume", str(run), "--steps", "5000", "--set", "sac.batch_size=64")
    assert back.sections == written.sections and back.root.total_steps == 5000
    assert back.root.sac.batch_size == 64 and back.root.run_dir == str(run)
    (run / "config.json").write_text(json.dumps(written.root.to_dict()))  # a run from before the sections
    assert resolve("--resume", str(run)).sections["reap"].horizon == 15
    with pytest.raises(ValueError, match="--resume continues with the run's own config.json"):
        resolve("--resume", str(run), "--config", "cpu")


@pytest.mark.parametrize("name", ["smoke", "cpu150k", "cpu", "paper"])
def test_every_protocol_has_a_valid_reproduce_section(name):
    data = config_io.load_yaml(REPO / "config" / f"{name}.yaml")
    section = data[train_node.REPRODUCE_SECTION]
    assert section["seeds"] and section["table_episodes"] > 0
    assert not section.get("set"), "a reproduce section says which runs make Table I, not how they train"
    resolve("--config", name, "--out", "X")


def test_every_flag_is_an_alias_whose_help_names_its_key_and_default():
    """One source for every default: the help of each alias flag prints the config key and the
    default protocol's value of that key (what --print-config prints)."""
    parser = train_node.build_parser()
    defaults = train_node._flatten(resolve("--out", "X").to_dict())
    aliased = {a.dest: a for a in parser._actions if a.dest in train_node.FLAG_KEYS}
    assert set(aliased) == set(train_node.FLAG_KEYS)
    own = {"help", "config", "arena", "overrides", "paper", "resume", "print_config"}  # arena: a file, like config
    assert {a.dest for a in parser._actions} == own | set(train_node.FLAG_KEYS), "a flag that is no alias"
    for dest, action in aliased.items():
        key = train_node.FLAG_KEYS[dest]
        assert key in defaults, f"--{dest}: {key} is not a configuration key"
        expected = f"[{key}]" if dest == "out" else f"[{key}; default: {defaults[key]!r}]"
        assert action.help.endswith(expected), (dest, action.help)


def test_print_config_prints_what_config_reads_back(tmp_path, capsys):
    assert train_node.main(["train", "--print-config", "--backend", "kinematic", "--set", "sac.batch_size=64",
                            "--out", str(tmp_path / "run")]) == 0
    text = capsys.readouterr().out
    printed = tmp_path / "printed.yaml"
    printed.write_text(text)
    assert train_node.main(["train", "--print-config", "--config", str(printed)]) == 0
    assert capsys.readouterr().out == text
    back = resolve("--config", str(printed))
    assert back.sections["graph"].backend == "kinematic" and back.root.sac.batch_size == 64


def test_resume_keeps_what_the_run_learns_and_takes_how_it_runs(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    written = resolve("--backend", "kinematic", "--no-planner", "--out", str(run))
    (run / "config.json").write_text(json.dumps(written.to_dict()))
    back = resolve("--resume", str(run), "--plan-timeout", "2.0", "--no-progress")
    assert back.sections["graph"].backend == "kinematic" and back.sections["graph"].planner is False
    assert back.sections["graph"].plan_timeout == 2.0 and back.root.progress is False
    with pytest.raises(ValueError, match=r"--seed, --algo cannot change|--algo, --seed cannot change"):
        resolve("--resume", str(run), "--seed", "3", "--algo", "sac")


def test_graph_choices_are_the_nodes_own():
    from pripg_learner_node.config import EXECUTOR_KINDS
    from pripg_ros import executors

    assert tuple(executors.EXECUTORS) == EXECUTOR_KINDS
