"""scripts/reproduce_results.py without Ray: the labelled variant row trains Accelerated SAC with
behaviour substitution (and the paper's row without), resolved by train's own configuration
code; and Table I covers every finished run in the results folder, so a protocol run in parts
(seeds or rows added by later invocations) ends in one table."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from pripg_learner_node.train_node import build_parser, resolve_configs

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def reproduce():
    spec = importlib.util.spec_from_file_location("reproduce_results", REPO / "scripts" / "reproduce_results.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(("row", "substitutes"), [("accel_sac", False), ("accel_sac_sub", True)])
def test_each_accelerated_sac_row_trains_what_its_label_says(reproduce, tmp_path: Path, row: str, substitutes: bool):
    proto = reproduce.load_protocol("cpu")
    argv = reproduce.train_argv(row, 2, proto, tmp_path / f"{row}-s2", None)
    root = resolve_configs(build_parser().parse_args(argv)).root
    assert root.algo == "accel_sac" and root.seed == 2
    assert root.accel.substitute_during_plateau is substitutes
    # the protocol's own overrides still apply to the variant
    assert root.total_steps == proto["set"]["total_steps"]
    assert root.accel.schedule.plateau_steps == proto["set"]["accel.schedule.plateau_steps"]


def test_the_table_covers_every_finished_run_and_nothing_else(reproduce, tmp_path: Path):
    runs = tmp_path / "runs"
    for name in ["p2p_sac-s0", "p2p_sac-s2", "accel_sac_sub-s0", "sac-s1"]:
        (runs / name).mkdir(parents=True)
        (runs / name / "summary.json").write_text(json.dumps({"env_steps": 1}))
    (runs / "accel_sac-s3").mkdir()  # unfinished: a checkpoint, no summary
    (runs / "accel_sac-s3" / "train.log").write_text("")
    (runs / "notes-s1").mkdir()  # not a row of the table
    (runs / "notes-s1" / "summary.json").write_text("{}")
    (runs / "reap_eval_s0.json").write_text("{}")
    assert reproduce.finished_runs(tmp_path) == {"p2p_sac": [0, 2], "accel_sac_sub": [0], "sac": [1]}
