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
    proto = reproduce.load_protocol("cpu150k")
    argv = reproduce.train_argv(row, 2, proto, tmp_path / f"{row}-s2", None)
    root = resolve_configs(build_parser().parse_args(argv)).root
    assert root.algo == "accel_sac" and root.seed == 2
    assert root.accel.substitute_during_plateau is substitutes
    # the variant trains the protocol's runs, as `train --config cpu150k` does
    protocol = resolve_configs(build_parser().parse_args(["--config", "cpu150k", "--out", "X"])).root
    assert root.total_steps == protocol.total_steps == 150_000
    assert root.accel.schedule.plateau_steps == protocol.accel.schedule.plateau_steps == 40_000


@pytest.mark.parametrize("name", ["smoke", "cpu150k", "cpu", "paper"])
def test_a_protocol_name_means_the_same_runs_to_train_and_to_reproduce(reproduce, tmp_path: Path, name: str):
    """reproduce_results.py trains each row with the protocol file alone, so its runs are
    `train --config NAME`'s; a reproduce section that would change them is refused."""
    proto = reproduce.load_protocol(name)
    argv = reproduce.train_argv("p2p_sac", 0, proto, tmp_path / "run", None)
    assert resolve_configs(build_parser().parse_args(argv)).root == \
        resolve_configs(build_parser().parse_args(["--config", name, "--out", str(tmp_path / "run")])).root
    bad = tmp_path / "config"
    bad.mkdir()
    (bad / "bad.yaml").write_text("reproduce:\n  seeds: [0]\n  table_episodes: 4\n  set:\n    total_steps: 10\n")
    monkey = reproduce.CONFIG
    reproduce.CONFIG = bad
    try:
        with pytest.raises(SystemExit, match="reproduce.set would train other runs"):
            reproduce.load_protocol("bad")
    finally:
        reproduce.CONFIG = monkey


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


# ------------------------------------------------ the best checkpoint, the curves, the committed tables
CURVE_FIELDS = ["env_steps", "episodes", "mean_return", "mean_length", "success_rate", "crash_rate",
                "collision_rate", "fall_rate", "timeout_rate", "path_optimality", "runtime_s", "average_velocity"]


def _curve(path: Path, rows: list[tuple]) -> None:
    """An eval curve: rows of (env_steps, success %, crash %, return, runtime s, path)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as f:
        f.write(",".join(CURVE_FIELDS) + "\n")
        for step, succ, crash, ret, runtime, opt in rows:
            velocity = 0.5 if succ > 0 else float("nan")
            f.write(f"{step},16.0,{ret},100.0,{succ},{crash},{crash},0.0,{100 - succ - crash},{opt},{runtime},"
                    f"{velocity}\n")


def test_rows_are_the_rules_best_step_marked_where_it_is_the_first_evaluation(reproduce, tmp_path: Path):
    nan = float("nan")
    curves = tmp_path / "eval_curves"
    # never reaches the goal: the first evaluation crashes, the later ones time out
    _curve(curves / "sac-s0.csv", [(25000, 0, 100, -1047, nan, nan), (50000, 0, 0, -8000.4, nan, nan),
                                   (75000, 0, 0, -8000.2, nan, nan)])
    # best at its first evaluation
    _curve(curves / "sac-s1.csv", [(25000, 0, 0, -8000.0, nan, nan), (50000, 0, 50, -500, nan, nan)])
    _curve(curves / "p2p_sac-s0.csv", [(25000, 50, 50, -10, 9.0, 1.1), (50000, 100, 0, -5, 8.0, 1.07),
                                       (75000, 100, 0, -5, 8.5, 1.05), (100000, 93.75, 6.25, -6, 8.1, 1.06)])
    fresh = {"seed": 0, "success_rate": 100.0, "crash_rate": 0.0, "path_optimality": 1.08, "runtime_s": 8.2,
             "average_velocity": 0.52, "episodes": 32}
    evaluated = {("p2p_sac", 0): fresh | {"best_step": 50000},  # the rule's best: its fresh evaluation stands
                 ("sac", 0): fresh | {"success_rate": 0.0, "crash_rate": 100.0, "best_step": 25000},  # another rule's
                 ("reap", 0): fresh}
    table = {"p2p_sac": [0], "sac": [0, 1], "reap": [0]}
    rows = reproduce.table_rows(evaluated, table, curves, [50000])
    [p2p] = rows["p2p_sac"]
    assert (p2p["source"], p2p["best_step"], p2p["best_is_first"]) == ("fresh", 50000, False)
    assert (p2p["episodes"], p2p["runtime_s"], p2p["trained_steps"]) == (32, 8.2, 100000)
    assert (p2p["final_eval_success"], p2p["success_at_50000"]) == (93.75, 100.0)
    sac0, sac1 = rows["sac"]
    # the periodic evaluation at the rule's best step replaces the other rule's first checkpoint
    assert (sac0["source"], sac0["best_step"], sac0["crash_rate"], sac0["episodes"]) == ("periodic", 75000, 0.0, 16)
    assert (sac1["best_step"], sac1["best_is_first"]) == (25000, True)
    reproduce.write_table(rows, tmp_path, "cpu", [50000])
    md = (tmp_path / "table1.md").read_text()
    assert md.startswith("Table I, cpu protocol: 50k, 75k, 100k env steps per run")
    assert "success %, then shorter runtime" in md and "lower crash %, then higher return" in md
    [sac_line] = [line for line in md.splitlines() if line.startswith("| SAC")]
    assert sac_line.startswith("| SAC * | 50k, 75k | 16 † |") and "| 75k, 25k* |" in sac_line
    [p2p_line] = [line for line in md.splitlines() if line.startswith("| P2P-SAC")]
    assert p2p_line.startswith("| P2P-SAC | 100k | 32 | 100.0 | 0.0 | 1.080 | 8.20 | 0.520 | 50k | 100.0 | 93.8 |")
    assert "† the best checkpoint's policy file was not evaluated" in md and "first periodic evaluation" in md
    with open(tmp_path / "table1.csv") as f:
        back = reproduce.read_table_csv(tmp_path / "table1.csv")
        assert "success_at_50000" in f.readline()
    assert back[("sac", 0)]["source"] == "periodic" and back[("sac", 0)]["best_step"] == 75000
    # the table written again from its own csv and the curves is the same table
    reproduce.write_table(reproduce.table_rows(back, table, curves, [50000]), tmp_path, "cpu", [50000])
    assert (tmp_path / "table1.md").read_text() == md


def test_a_finished_run_shorter_than_the_protocol_is_continued_to_its_steps(reproduce, tmp_path, monkeypatch):
    run = tmp_path / "runs" / "p2p_sac-s0"
    (run / "checkpoints").mkdir(parents=True)
    (run / "checkpoints" / "last.pt").write_bytes(b"")
    (run / "summary.json").write_text(json.dumps({"env_steps": 1_000_000}))
    (run / "train.log").write_text("")
    calls = []

    def fake_train(cmd, log):
        calls.append(cmd)
        return 0, json.dumps({"env_steps": 5_000_000}) + "\n"
    monkeypatch.setattr(reproduce, "_train_process", fake_train)
    proto = reproduce.load_protocol("paper") | {"total_steps": 5_000_000}
    summary = reproduce.train_run("p2p_sac", 0, proto, tmp_path, "mujoco", None, 1)
    [cmd] = calls
    assert cmd[cmd.index("--resume") + 1] == str(run) and cmd[cmd.index("--steps") + 1] == "5000000"
    assert summary["env_steps"] == 5_000_000
    # a finished run at the protocol's steps is not trained again
    assert reproduce.train_run("p2p_sac", 0, proto, tmp_path, "mujoco", None, 1)["env_steps"] == 5_000_000
    assert len(calls) == 1


def _table_lines(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.startswith("|")]


@pytest.mark.parametrize("protocol", ["cpu150k", "paper"])
def test_the_committed_table_is_what_its_committed_files_give(reproduce, tmp_path: Path, protocol: str):
    """results/<protocol>/table1.md written again (--table-only) from the committed table1.csv and
    curves is the committed table, docs/results.md shows it line for line, and the invocation is
    recorded with paths relative to the repository."""
    import shutil
    import subprocess
    import sys

    src = REPO / "results" / protocol
    out = tmp_path / protocol
    out.mkdir()
    for name in ("table1.csv", "protocol.json"):
        shutil.copyfile(src / name, out / name)
    for name in ("eval_curves", "train_curves"):
        if (src / name).is_dir():
            shutil.copytree(src / name, out / name)
    done = subprocess.run([sys.executable, str(REPO / "scripts" / "reproduce_results.py"), "--protocol", protocol,
                           "--table-only", "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    committed = (src / "table1.md").read_text()
    assert (out / "table1.md").read_text() == committed
    assert (out / "training_curves.png").stat().st_size > 10_000
    docs = (REPO / "docs" / "results.md").read_text()
    lines = _table_lines(committed)
    start = docs.find(lines[0] + "\n" + lines[1] + "\n" + lines[2])
    while start >= 0 and docs[start:].split("\n\n")[0].strip().splitlines() != lines:
        start = docs.find(lines[0] + "\n" + lines[1] + "\n" + lines[2], start + 1)
    assert start >= 0, f"docs/results.md does not show results/{protocol}/table1.md's table as it is"
    assert committed.splitlines()[0] in docs  # and its title (protocol, steps, rule)
    record = json.loads((out / "protocol.json").read_text())["invocations"][-1]
    assert record["table_only"] and record["command"].startswith("python scripts/reproduce_results.py")
    assert record["resolved"]["file"] == f"config/{protocol}.yaml"
    assert record["resolved"]["run"]["total_steps"] > 0 and "sac" in record["resolved"]["run"]
    assert str(REPO) not in json.dumps(record | {"out": ""})
