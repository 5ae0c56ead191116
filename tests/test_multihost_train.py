"""The training graph across network-namespace hosts, with link faults: the learner on host "a",
a sim node and its REAP planner in namespace /b on host "b" (and /c on host "c"), kinematic
backend, short runs (`train --sim-namespaces /b /c`).

What a run stored is read back from its checkpoint (last.pt): the replay buffers hold every
transition in the order of the vector steps, so for each env the s' of one transition is the s
of the next unless the episode ended: a transition that did not happen (a stale or repeated
observation, an env reset behind the learner's back) breaks that chain.
"""

from __future__ import annotations

import json
import re
import signal
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from netns_fixture import HostProcesses, read_log, wait_for

pytestmark = pytest.mark.graph

ENVS = 3  # per sim node
TRAIN = ["--backend", "kinematic", "--num-envs", str(ENVS), "--eval-every", "0", "--no-progress",
         "--discovery-timeout", "20", "--plan-timeout", "0.3", "--set", "sac.learning_starts=600",
         "--set", "log_every=300"]


class TrainLan:
    def __init__(self, lan_factory, processes, tmp_path: Path, sims: tuple[str, ...],
                 planner_args: tuple[str, ...] = ()) -> None:
        self.lan = lan_factory(["a", *sims])
        self.hosts = HostProcesses(self.lan, processes)
        self.run = tmp_path / "run"
        self.steps_log = tmp_path / "steps.jsonl"
        self.nodes = {}
        for host in sims:
            ns = ["--ros-args", "-r", f"__ns:=/{host}"]
            self.nodes[host] = [self.hosts.ros2_run(host, "pripg_sim_node", "sim", "--backend", "kinematic",
                                                    "--num-envs", str(ENVS), *ns)]
            self.nodes[host].append(self.hosts.ros2_run(host, "pripg_planner_node", "reap", *planner_args, *ns))
            # the sim's own steps, seen on its host (a local reader: no traffic on the link)
            self.hosts.wire_log(host, self.steps_log, f"/{host}/pripg/observation:obs")

    def train(self, *args: str):
        return self.hosts.ros2_run("a", "pripg_learner_node", "train", *TRAIN, *args)

    def wait_rows(self, proc, rows: int, timeout: float = 60.0) -> None:
        """Until train.csv has `rows` rows (one per log_every env steps)."""
        csv = self.run / "train.csv"
        wait_for(lambda: csv.exists() and len(csv.read_text().splitlines()) > rows, timeout,
                 f"{rows} rows of train.csv", proc)

    def sim_steps(self, host: str) -> list[dict]:
        return read_log(self.steps_log, f"/{host}/pripg/observation")


def summary(proc) -> dict:
    lines = [line for line in proc.output().splitlines() if line.startswith("{")]
    assert lines, proc.output()[-3000:]
    return json.loads(lines[-1])


def finish(proc, timeout: float = 120.0) -> int:
    proc.popen.wait(timeout=timeout)
    return proc.popen.returncode


def stored(run: Path) -> tuple[dict, dict]:
    """(every stored transition as arrays in storage order, the runner state) of last.pt; P2P-SAC's
    two buffers concatenated (a short run never fills the write-once planner buffer)."""
    data = torch.load(run / "checkpoints/last.pt", weights_only=True)
    buffer = data["agent"]["buffer"]
    parts = [buffer["planner"], buffer["online"]] if "planner" in buffer else [buffer]
    rows = {k: np.concatenate([p["data"][k].numpy() for p in parts]) for k in parts[0]["data"]}
    return rows, data["runner"]


def assert_transitions_chain(rows: dict, widths: list[tuple[int, int]]) -> None:
    """widths: (vector steps, envs) segments in storage order (the env count changes when a sim
    is dropped: its envs are the last ones). In each segment, per env, s' == next s unless ended."""
    obs, nxt = rows["obs"], rows["next_obs"]
    ended = (rows["terminated"] + rows["truncated"]).reshape(-1) > 0
    start, chained = 0, 0
    for steps, b in widths:
        for t in range(steps - 1):
            here, there = start + t * b, start + (t + 1) * b
            for i in range(b):
                if not ended[here + i]:
                    np.testing.assert_array_equal(nxt[here + i], obs[there + i], err_msg=f"row {here + i}")
                    chained += 1
        start += steps * b
    assert start == len(obs) and chained > 0.5 * len(obs)


def test_link_down_2s_mid_run_the_learner_waits_and_stores_only_what_happened(lan_factory, processes, tmp_path):
    rig = TrainLan(lan_factory, processes, tmp_path, ("b", "c"))
    train = rig.train("--steps", "2400", "--sim-namespaces", "/b", "/c", "--step-timeout", "20",
                      "--out", str(rig.run))
    rig.wait_rows(train, 1)  # past 300 env steps
    t_down = rig.lan["b"].link_down()
    time.sleep(2.0)
    t_up = rig.lan["b"].link_up()
    assert finish(train) == 0, train.output()[-3000:]
    result = summary(train)
    assert result["env_steps"] >= 2400 and result["dropped_transitions"] == 0 and not result["stopped"]
    rows, runner = stored(rig.run)
    assert len(rows["obs"]) == result["env_steps"]  # every env step is a stored transition, once
    assert_transitions_chain(rows, [(result["env_steps"] // (2 * ENVS), 2 * ENVS)])
    # the outage was real: /b did not step while its link was down, /c went on until its step
    b = [r for r in rig.sim_steps("b") if t_down + 0.1 < r["t"] < t_up]
    assert len({r["step"] for r in b}) <= 1, b
    print(f"observed: {result['env_steps']} env steps stored in a chain, 0 dropped; /b published "
          f"{len(b)} observations while down; planner-less steps {result.get('planner_unanswered_steps')}")


def test_partition_longer_than_step_timeout_stops_cleanly_and_resume_continues(lan_factory, processes, tmp_path):
    rig = TrainLan(lan_factory, processes, tmp_path, ("b",))
    train = rig.train("--steps", "100000", "--sim-namespaces", "/b", "--step-timeout", "3",
                      "--out", str(rig.run))
    rig.wait_rows(train, 2)  # past 600 env steps: gradient updates run
    rig.lan["b"].link_down()
    t_down = time.time()
    rc = finish(train, 60.0)
    t_stop = time.time()
    assert rc == 3, train.output()[-3000:]
    assert "stopped answering" in train.output() and "train --resume" in train.output()
    stopped = summary(train)
    assert stopped["stopped"] and stopped["interrupted"]
    _, runner = stored(rig.run)
    [sim] = runner["env_state"]["sims"]
    assert sim["namespace"] == "/b" and sim["state"] is None  # left to the sim node
    rig.lan["b"].link_up()
    total = stopped["env_steps"] + 300
    resumed = rig.hosts.ros2_run("a", "pripg_learner_node", "train", "--resume", str(rig.run), "--steps",
                                 str(total), "--sim-namespaces", "/b", "--discovery-timeout", "20",
                                 "--no-progress", "--backend", "kinematic")
    assert finish(resumed) == 0, resumed.output()[-3000:]
    assert "restored at step" in resumed.output() and "resetting it on resume" not in resumed.output()
    result = summary(resumed)
    assert result["env_steps"] >= total and result["dropped_transitions"] == 0
    rows, _ = stored(rig.run)
    assert len(rows["obs"]) == result["env_steps"]
    # one chain across the stop: the sim was back at the learner's step, nothing reset or lost
    assert_transitions_chain(rows, [(result["env_steps"] // ENVS, ENVS)])
    print(f"observed: stopped {t_stop - t_down:.1f} s after the cut (step timeout 3 s) at "
          f"{stopped['env_steps']} env steps, resumed to {result['env_steps']} in one chain")


def test_resumed_graph_run_continues_exactly(lan_factory, processes, tmp_path):
    """A Ctrl-C and resume across hosts, with the REAP planner on the sim's host, ends with the same
    replay buffer, networks and counters as the same run without a break: the checkpoint holds the
    sim's state and the planner's warm starts (over pripg/sim_state and pripg/planner_state)."""
    # a planner that waits for its states as long as the learner waits for it: no h = 0 from load
    rig = TrainLan(lan_factory, processes, tmp_path, ("b",), planner_args=("--state-timeout", "10"))
    # (the CPU protocol's plateau, 80k env steps: u = u_dagger where h = 1, the planner drives)
    args = ["--steps", "1500", "--sim-namespaces", "/b", "--step-timeout", "20", "--plan-timeout", "10"]
    straight = rig.train(*args, "--out", str(tmp_path / "straight"))
    assert finish(straight) == 0, straight.output()[-3000:]
    broken = rig.train(*args, "--out", str(rig.run))
    rig.wait_rows(broken, 2)
    broken.popen.send_signal(signal.SIGINT)  # the learner itself (ros2 run execs)
    assert finish(broken) == 0 and summary(broken)["interrupted"], broken.output()[-3000:]
    at = summary(broken)["env_steps"]
    assert at < 1500
    resumed = rig.hosts.ros2_run("a", "pripg_learner_node", "train", "--resume", str(rig.run), "--steps", "1500",
                                 "--sim-namespaces", "/b", "--plan-timeout", "10", "--discovery-timeout", "20",
                                 "--no-progress", "--backend", "kinematic")
    assert finish(resumed) == 0, resumed.output()[-3000:]
    assert "restored at step" in resumed.output() and "restored its warm starts" in resumed.output()
    assert summary(resumed)["planner_unanswered_steps"] == 0
    a, ra = stored(tmp_path / "straight")
    b, rb = stored(rig.run)
    assert a["planner_valid"].mean() > 0.5
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    np.testing.assert_array_equal(ra["obs"].numpy(), rb["obs"].numpy())
    assert ra["episodes"] == rb["episodes"] and ra["recent"] == rb["recent"]
    sa = torch.load(tmp_path / "straight/checkpoints/last.pt", weights_only=True)["agent"]["actor"]
    sb = torch.load(rig.run / "checkpoints/last.pt", weights_only=True)["agent"]["actor"]
    for k in sa:
        torch.testing.assert_close(sa[k], sb[k], rtol=0, atol=0, msg=k)
    print(f"observed: interrupted at {at} env steps, resumed to 1500 with the planner: buffers, actor and "
          "counters identical")


def test_a_killed_sim_host_is_dropped_and_training_goes_on(lan_factory, processes, tmp_path):
    rig = TrainLan(lan_factory, processes, tmp_path, ("b", "c"))
    train = rig.train("--steps", "2400", "--sim-namespaces", "/b", "/c", "--step-timeout", "3",
                      "--out", str(rig.run))
    rig.wait_rows(train, 1)
    killed = rig.lan["c"].kill_all(signal.SIGKILL)
    assert len(killed) >= 3
    assert finish(train) == 0, train.output()[-3000:]
    out = train.output()
    assert "['/c'] stopped answering" in out and "training goes on without them, on ['/b']" in out
    result = summary(train)
    assert result["dropped_transitions"] == ENVS  # /c's envs of the step it never answered
    rows, runner = stored(rig.run)
    assert len(rows["obs"]) == result["env_steps"] >= 2400
    assert [s["namespace"] for s in runner["env_state"]["sims"]] == ["/b"]
    # the chain holds before the drop (6 envs a step) and after it (3)
    at = int(re.search(r"lost 3 of its envs at (\d+) env steps", out).group(1))
    assert_transitions_chain(rows, [(at // (2 * ENVS), 2 * ENVS), ((len(rows["obs"]) - at) // ENVS, ENVS)])
    print(f"observed: /c dropped after the 3 s step timeout at {at} env steps, {result['dropped_transitions']} "
          f"transitions dropped, {result['env_steps']} stored, training finished on /b")
