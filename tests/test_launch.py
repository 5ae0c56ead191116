"""`ros2 launch` on the pip route (pripg_cli/launch.py) with the project's launch files: the
training graph (kinematic sim, REAP, a short learner run) and the deploy graph (the kinematic
stand-in and the deploy node with the trained fixture policy) run to their end; the other files
are read and their commands checked; mistakes are one-line errors.

The launch processes inherit this test process's isolated ROS environment (conftest.py)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
import yaml
from graph_harness import ros2_command

REPO = Path(__file__).resolve().parents[1]
SHIPPED = REPO / "policies" / "p2p_sac_go2_cpu"


def launch(*args: str, timeout: float = 180, log_dir: Path | None = None) -> subprocess.CompletedProcess:
    env = {**os.environ, "ROS_LOG_DIR": str(log_dir)} if log_dir else None
    return subprocess.run([*ros2_command(), "launch", *args], capture_output=True, text=True, timeout=timeout,
                          env=env)


def _protocol(tmp_path: Path) -> Path:
    """The smoke protocol cut to a few hundred steps, into tmp_path/run, without evaluations."""
    data = yaml.safe_load((REPO / "config" / "smoke.yaml").read_text())
    data.pop("reproduce", None)
    data.update(total_steps=400, num_envs=2, eval_every=0, log_every=200, run_dir=str(tmp_path / "run"),
                tensorboard=False, progress=False)
    data["sac"]["learning_starts"] = 200
    data["p2p"]["schedule"] = {"plateau_steps": 200, "anneal_steps": 100}
    path = tmp_path / "protocol.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.graph
def test_launch_train_runs_the_training_graph_to_its_end(tmp_path):
    result = launch("pripg_learner_node", "train.launch.xml", "backend:=kinematic", "num_envs:=2",
                    f"config:={_protocol(tmp_path)}", log_dir=tmp_path / "log")
    out = result.stdout
    assert result.returncode == 0, out[-4000:] + result.stderr[-2000:]
    for label in ("sim-1", "reap-1", "train-1"):
        assert f"[INFO] [{label}]: process started with pid [" in out, out[-3000:]
    # the learner trained on the launched nodes, started none of its own, and finished
    assert "[train-1] " in out and "started: nothing, all running" in out, out[-3000:]
    summary = json.loads(next(line for line in reversed(out.splitlines())
                              if line.startswith("[train-1] {")).removeprefix("[train-1] "))
    assert summary["env_steps"] >= 400 and not summary["interrupted"]
    assert "[INFO] [train-1]: process has finished cleanly" in out
    assert '[INFO] [launch]: train-1 exited (on_exit="shutdown")' in out
    assert (tmp_path / "run" / "checkpoints" / "policy_last.pt").is_file()
    logs = list((tmp_path / "log").glob("launch-*/sim-1.log"))
    assert logs and "pripg_sim" in logs[0].read_text() + out  # output="log": in the log file only
    assert "[sim-1] " not in out


@pytest.mark.graph
def test_launch_deploy_drives_the_standin_to_the_goal(tmp_path):
    """deploy.launch.xml standin:=true: the kinematic stand-in from its parameter file's start
    (0, -1.2), and go2 with the shipped policy's ONNX export, which stops at the goal and so
    ends the launch; the stand-in is stopped with it."""
    result = launch("pripg_deploy_node", "deploy.launch.xml", f"policy:={SHIPPED / 'policy_best.onnx'}",
                    "standin:=true", "stand_up:=true", "standin_backend:=kinematic", log_dir=tmp_path / "log", timeout=120)
    out = result.stdout
    assert result.returncode == 0, out[-4000:] + result.stderr[-2000:]
    assert "[INFO] [go2_standin-1]: process started" in out and "[INFO] [go2-1]: process started" in out
    assert "goal" in out and "[INFO] [go2-1]: process has finished cleanly" in out, out[-3000:]
    standin_log = next((tmp_path / "log").glob("launch-*/go2_standin-1.log")).read_text()
    assert standin_log.strip(), "the stand-in wrote nothing"


def test_launch_print_shows_the_commands_of_every_file(tmp_path):
    multi = launch("pripg_learner_node", "train_multi.launch.xml", "backend:=kinematic", "--print")
    lines = multi.stdout.splitlines()
    assert multi.returncode == 0, multi.stderr
    assert [line.split(":")[0] for line in lines] == ["sim-1", "reap-1", "sim-2", "reap-2", "train-1"]
    assert "-r __ns:=/sim0" in lines[0] and "-r __ns:=/sim1" in lines[2] and "-r __ns:=/sim1" in lines[3]
    assert "-p backend:=kinematic" in lines[0] and "-p seed:=1" in lines[2]
    params = lines[0].split("--params-file ")[1].split()[0]
    assert Path(params).resolve() == (REPO / "config" / "sim.yaml").resolve()
    assert "--sim-namespaces sim0 sim1" in lines[4] and "--ros-args -r __node:=" not in lines[4]
    record = launch("pripg_bag", "record.launch.xml", f"bag:={tmp_path / 'bag'}", "--print")
    assert record.returncode == 0, record.stderr
    assert record.stdout.startswith(f"record-1: ros2 run pripg_bag record {tmp_path / 'bag'} --topics /pripg/observation")
    deploy = launch("pripg_deploy_node", "deploy.launch.xml", "policy:=p.onnx", "--print")
    assert deploy.returncode == 0 and deploy.stdout.splitlines() == [
        f"go2-1: ros2 run pripg_deploy_node go2 --ros-args -r __node:=pripg_go2_deploy --params-file "
        f"{(Path(params).parent / 'deploy.yaml')} -p policy:=p.onnx -p stand_up:=false"], deploy.stdout
    shown = launch("pripg_deploy_node", "deploy.launch.xml", "--show-args")
    assert shown.returncode == 0 and "    'policy':" in shown.stdout and "(default: 'false')" in shown.stdout


def test_launch_mistakes_are_one_line_errors(tmp_path):
    missing = launch("pripg_deploy_node", "deploy.launch.xml")
    assert missing.returncode == 1 and missing.stderr.strip() == (
        "launch: error: deploy.launch.xml: required launch argument 'policy' was not given (give policy:=VALUE)")
    nofile = launch("pripg_deploy_node", "nope.launch.xml")
    assert nofile.returncode == 1 and "file 'nope.launch.xml' was not found" in nofile.stderr
    assert "deploy.launch.xml" in nofile.stderr  # the files that are there
    bad = tmp_path / "bad.launch.xml"
    bad.write_text('<launch><node pkg="pripg_sim_node" exec="sim" args="$(nope x)"/></launch>')
    unknown = launch(str(bad))
    assert unknown.returncode == 1 and "unknown substitution '$(nope x)'" in unknown.stderr
    bad.write_text('<launch><arg name="a" default="maybe"/><node pkg="pripg_sim_node" exec="sim" if="$(var a)"/></launch>')
    cond = launch(str(bad))
    assert cond.returncode == 1 and 'if="maybe"' in cond.stderr and "Traceback" not in cond.stderr
    bad.write_text('<launch><node pkg="pripg_sim_node" exec="no_such_exe"/></launch>')
    exe = launch(str(bad))
    assert exe.returncode == 1 and "no_such_exe-1: No executable found" in exe.stderr


@pytest.mark.graph
def test_launch_ctrl_c_stops_every_node(tmp_path):
    """SIGINT to `ros2 launch` (a terminal's Ctrl-C) stops every child and the launch exits."""
    file = tmp_path / "two.launch.xml"
    file.write_text('<launch><node pkg="pripg_sim_node" exec="sim" args="--backend kinematic --num-envs 1" '
                    'output="screen"/><node pkg="pripg_planner_node" exec="reap"/></launch>')
    proc = subprocess.Popen([*ros2_command(), "launch", str(file)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True, env={**os.environ, "ROS_LOG_DIR": str(tmp_path)})
    try:
        deadline = time.monotonic() + 60
        logs = tmp_path.glob("launch-*/sim-1.log")
        while time.monotonic() < deadline and not any("pripg_sim" in p.read_text() for p in logs):
            time.sleep(0.3)
            logs = tmp_path.glob("launch-*/sim-1.log")
        os.kill(proc.pid, signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 0, out
    assert "[WARNING] [launch]: user interrupted with ctrl-c (SIGINT)" in out
    pids = [int(line.split("pid [")[1].split("]")[0]) for line in out.splitlines() if "process started with pid" in line]
    assert len(pids) == 2
    for pid in pids:  # every child has exited (and was reaped by the launch)
        assert not Path(f"/proc/{pid}").exists() or "zombie" in Path(f"/proc/{pid}/status").read_text().lower()
