"""scripts/reproduce_results.py on an embedded Ray: the smoke protocol (shrunk to two short runs
on the kinematic arena), with the Ray worker of one training run killed (SIGKILL) once the
run's first checkpoint exists. The run's train process must die with its worker, Ray must start
the task again, and the new attempt must resume the run from its checkpoint, not from step 0;
the table must list every run, and no Ray process may outlive the script."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
TOTAL, CHECKPOINT_EVERY = 8000, 1000
# a session folder's socket paths (<dir>/session_<date>_<pid>/sockets/plasma_store) must stay
# under the 107 bytes of an AF_UNIX path
MAX_RAY_DIR = 45


def _processes() -> dict[int, tuple[int, str]]:
    """pid -> (parent pid, command line) of every process now."""
    out = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
            ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue  # ended meanwhile
        out[int(entry.name)] = (ppid, cmdline)
    return out


def _alive(pid: int, cmdline: str) -> bool:
    return _processes().get(pid, (0, None))[1] == cmdline


def _wait_for(predicate, timeout: float, what: str, proc: subprocess.Popen):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        if proc.poll() is not None:
            pytest.fail(f"the script exited ({proc.returncode}) before {what}")
        time.sleep(0.05)
    pytest.fail(f"timed out waiting for {what}")


@pytest.fixture
def ray_dir(tmp_path_factory: pytest.TempPathFactory):
    path = tmp_path_factory.mktemp("ray")
    if len(str(path)) > MAX_RAY_DIR:  # a long --basetemp: a short folder of our own instead
        path = Path(tempfile.mkdtemp(prefix="ray", dir="/tmp"))
        yield path
        shutil.rmtree(path, ignore_errors=True)
    else:
        yield path


@pytest.mark.slow
def test_smoke_protocol_on_embedded_ray_resumes_a_run_whose_worker_was_killed(tmp_path: Path, ray_dir: Path):
    out = tmp_path / "out"
    run = out / "runs" / "p2p_sac-s0"
    cmd = [sys.executable, str(REPO / "scripts" / "reproduce_results.py"), "--protocol", "smoke",
           "--algos", "p2p_sac", "ppo", "--backend", "kinematic", "--jobs", "2", "--no-planner-benchmark",
           "--set", f"total_steps={TOTAL}", "--set", f"checkpoint_every={CHECKPOINT_EVERY}",
           "--out", str(out), "--ray-temp-dir", str(ray_dir)]
    with open(tmp_path / "stdout", "w") as stdout, open(tmp_path / "stderr", "w") as stderr:
        script = subprocess.Popen(cmd, stdout=stdout, stderr=stderr, cwd=tmp_path, start_new_session=True)
    seen: dict[int, str] = {}  # every Ray and train process of the run, to check none outlives it
    try:
        _wait_for((run / "checkpoints" / "last.pt").exists, 150, "the run's first checkpoint", script)
        procs = _processes()
        trains = [pid for pid, (_, line) in procs.items() if "pripg_learner_node/train" in line and str(run) in line]
        assert len(trains) == 1, f"the run's train process is not running: {trains}"
        train = trains[0]
        worker = procs[train][0]
        assert procs[worker][1].startswith("ray::"), f"train's parent is not a Ray worker: {procs[worker][1]!r}"
        seen |= {pid: line for pid, (_, line) in procs.items() if str(ray_dir) in line}
        seen |= {train: procs[train][1], worker: procs[worker][1]}
        os.kill(worker, signal.SIGKILL)
        _wait_for(lambda: not _alive(train, seen[train]), 10, "the train process to die with its worker", script)
        script.wait(timeout=240)
    finally:
        if script.poll() is None:
            os.killpg(script.pid, signal.SIGKILL)
            script.wait()
    log = (tmp_path / "stderr").read_text()
    assert script.returncode == 0, log[-3000:]

    # the killed run resumed from its checkpoint and reached its total steps
    summary = json.loads((run / "summary.json").read_text())
    assert summary["env_steps"] == TOTAL
    [resumed_at] = summary["resumed_at_steps"]
    assert 0 < resumed_at < TOTAL and resumed_at % CHECKPOINT_EVERY == 0, summary["resumed_at_steps"]
    assert (run / "train.log").read_text().count("=== ") == 2  # two attempts
    with open(run / "train.csv") as f:
        steps = [int(row["env_steps"]) for row in csv.DictReader(f)]
    assert steps[-1] == TOTAL
    assert steps.count(steps[0]) == 1, f"the run started again from step 0: {steps}"
    assert f"trained P2P-SAC seed 0: {TOTAL} steps" in log and f"(resumed at step {resumed_at})" in log

    # the table and protocol.json list every run
    with open(out / "table1.csv") as f:
        methods = sorted((row["method"], row["seed"]) for row in csv.DictReader(f))
    assert methods == [("p2p_sac", "0"), ("ppo", "0"), ("reap", "0"), ("reap_u025", "0")]
    for name in ("p2p_sac-s0", "ppo-s0"):  # each run's curves, outside the run folders
        assert (out / "eval_curves" / f"{name}.csv").read_text() == (out / "runs" / name / "eval.csv").read_text()
        with open(out / "train_curves" / f"{name}.csv") as f:
            assert int(list(csv.DictReader(f))[-1]["env_steps"]) > TOTAL // 2
    protocol = json.loads((out / "protocol.json").read_text())
    record = protocol["invocations"][-1]
    assert set(record["run_wall_s"]) == {"p2p_sac-s0", "ppo-s0"}
    assert record["resumed_at_steps"] == {"p2p_sac-s0": [resumed_at]}
    assert record["scheduler"]["address"] == "embedded" and record["scheduler"]["cpus"] == 2
    # the code that trained: this checkout's commit, for the invocation and for each run
    head = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short=12", "HEAD"], capture_output=True,
                          text=True).stdout.strip() or None
    assert (record["commit"] or "").split("+")[0] == (head or ""), (record["commit"], head)
    assert record["run_commit"] == {"p2p_sac-s0": record["commit"], "ppo-s0": record["commit"]}

    # Ray shut down: none of its processes (gcs_server, raylet, workers) nor a train is left
    assert any("raylet" in line for line in seen.values()), seen
    left = {pid: line for pid, line in seen.items() if _alive(pid, line)}
    left |= {pid: line for pid, (_, line) in _processes().items() if str(ray_dir) in line or str(out) in line}
    assert not left, f"left running: {left}"


def test_the_documented_cluster_line_is_the_command_the_cluster_benchmark_ran():
    """benchmarks/bench_ray_cluster.py (a head, a worker and a spare node in network namespaces,
    the worker killed mid-run; minutes, so a benchmark) runs reproduce_results.CLUSTER_COMMAND,
    the line docs/results.md and --help give; its committed result says the lost runs resumed on
    the spare node and the table came out whole."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("reproduce_results", REPO / "scripts" / "reproduce_results.py")
    reproduce = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(reproduce)
    line = reproduce.CLUSTER_COMMAND.format(protocol="paper", head="HEAD", out="/shared/results/paper")
    assert line in (REPO / "docs" / "results.md").read_text()
    assert line in reproduce.CLUSTER_HELP
    result = json.loads((REPO / "results" / "bench" / "ray_cluster.json").read_text())
    hosts = result["hosts"]
    ran = reproduce.CLUSTER_COMMAND.format(protocol="smoke", head=hosts["head"], out="OUT")
    assert result["command"].split()[:6] == ran.split()[:6] and result["ray"] == reproduce.RAY_VERSION
    assert result["ok"] and result["driver_exit"] == 0 and result["runs_lost_with_a_checkpoint"]
    for name in result["runs_lost_with_the_worker"]:
        assert result["runs"][name]["node_ip"] == hosts["spare"] and result["runs"][name]["attempts"] == 2
    for name in result["runs_lost_with_a_checkpoint"]:
        assert result["runs"][name]["resumed_at_steps"] and not result["runs"][name]["restarted_from_step_0"]
    assert hosts["worker"] not in result["scheduler"]["node_addresses"]
