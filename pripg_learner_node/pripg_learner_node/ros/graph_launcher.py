"""Bring up the sim and planner nodes that `train` needs and that are not already running.

For each sim namespace, a sim node is present when something subscribes to its action topic,
and a planner when its plan service answers discovery. Missing ones are started as child
processes with `ros2 run`, in their own process group (so a Ctrl-C in the terminal reaches
the learner first, which saves its checkpoint and then stops them), and with a parent-death
signal (so they never outlive a killed learner), on the CPUs `node_cpus` where given
(cpu_pinning.py). stop() ends them: SIGINT, then SIGKILL. `ros2 launch` on the pip route
(pripg_cli/launch.py) starts the nodes of a launch file through the same launcher.
"""

from __future__ import annotations

import ctypes
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

log = logging.getLogger(__name__)
_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:  # runs in the child between fork and exec (Linux)
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass


def ros2_executable() -> str:
    venv_ros2 = Path(sys.prefix) / "bin" / "ros2"
    return str(venv_ros2) if venv_ros2.exists() else "ros2"


class GraphLauncher:
    def __init__(self, log_dir: Path, node_cpus: frozenset[int] | None = None) -> None:
        self.log_dir = Path(log_dir)
        self.node_cpus = node_cpus
        self.children: list[tuple[str, subprocess.Popen]] = []
        self.readers: list[threading.Thread] = []  # the threads that copy echoed output

    def _in_child(self) -> None:  # between fork and exec: every thread of the node inherits it
        _die_with_parent()
        if self.node_cpus:
            os.sched_setaffinity(0, self.node_cpus)

    def start(self, name: str, package: str, executable: str, args: list[str], namespace: str) -> None:
        ros_args = ["--ros-args", "-r", f"__ns:=/{namespace.strip('/')}"] if namespace.strip("/") else []
        self.start_argv(name, [ros2_executable(), "run", package, executable, *args, *ros_args])

    def start_argv(self, name: str, argv: list[str], echo: Callable[[str], None] | None = None) -> subprocess.Popen:
        """Start any command as a child node process (own process group, dies with us). Its
        output goes to <log_dir>/<name>.log and, with `echo`, also line by line to echo(line)."""
        self.log_dir.mkdir(parents=True, exist_ok=True)
        logfile = open(self.log_dir / f"{name}.log", "w")
        log.info("starting %s: %s (log: %s)", name, " ".join(argv), logfile.name)
        proc = subprocess.Popen(argv, stdout=logfile if echo is None else subprocess.PIPE, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True, preexec_fn=self._in_child)
        if echo is None:
            logfile.close()
        else:
            reader = threading.Thread(target=_copy_lines, args=(proc.stdout, logfile, echo), daemon=True,
                                      name=f"output-{name}")
            reader.start()
            self.readers.append(reader)
        self.children.append((name, proc))
        return proc

    def check_alive(self) -> None:
        for name, proc in self.children:
            if proc.poll() is not None:
                tail = (self.log_dir / f"{name}.log").read_text(errors="replace").strip().splitlines()[-3:]
                raise RuntimeError(f"{name} exited with code {proc.returncode}: {' | '.join(tail)}")

    def stop(self, timeout: float = 10.0) -> None:
        for _name, proc in reversed(self.children):
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGINT)
        deadline = time.monotonic() + timeout
        for name, proc in reversed(self.children):
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                log.warning("%s did not stop on SIGINT: killing it", name)
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=5)
        for reader in self.readers:  # the last lines of the children that echo
            reader.join(timeout=2.0)
        self.children.clear()
        self.readers.clear()


def _copy_lines(stream: IO[bytes], logfile: IO[str], echo: Callable[[str], None]) -> None:
    """A child's output, line by line, into its log file and to echo(line)."""
    with stream, logfile:
        for raw in stream:
            line = raw.decode(errors="replace").rstrip("\n")
            logfile.write(line + "\n")
            logfile.flush()
            echo(line)


def wait_for_recorder(node: Any, executor: Any, topic: str, timeout: float, launcher: GraphLauncher) -> None:
    """Spin until a recorder (node pripg_recorder) subscribes to `topic`."""
    deadline = time.monotonic() + timeout
    while not any(info.node_name == "pripg_recorder" for info in node.get_subscriptions_info_by_topic(topic)):
        launcher.check_alive()
        if time.monotonic() > deadline:
            raise RuntimeError(f"the recorder did not subscribe to {topic} within {timeout:.0f} s")
        executor.spin_once(timeout_sec=0.05)


def ensure_graph(launcher: GraphLauncher, env: Any, namespaces: list[str], sim_args: list[str],
                 planner_args: list[str], discovery_timeout: float, start_timeout: float,
                 need_planner: bool = True) -> list[str]:
    """Start the sim/planner nodes that are missing; returns the names of those started."""
    started = []
    missing_sims = set(env.wait_for_sims(discovery_timeout))
    for k, (ns, sim) in enumerate(zip(namespaces, env.sims)):
        label = ns.strip("/") or "default"
        if ns in missing_sims or sim.namespace in missing_sims:
            launcher.start(f"sim-{label}", "pripg_sim_node", "sim", [*sim_args, "--seed", str(k)], ns)
            started.append(f"sim:{label}")
        if need_planner and not sim.client.wait_for_service(timeout_sec=0.2 if started else discovery_timeout / 2):
            launcher.start(f"reap-{label}", "pripg_planner_node", "reap", planner_args, ns)
            started.append(f"reap:{label}")
    if started:
        deadline = time.monotonic() + start_timeout
        while env.wait_for_sims(0.5):
            launcher.check_alive()
            if time.monotonic() > deadline:
                raise RuntimeError(f"sim node(s) did not come up within {start_timeout:.0f} s")
        if need_planner:
            for sim in env.sims:
                while not sim.client.wait_for_service(timeout_sec=0.5):
                    launcher.check_alive()
                    if time.monotonic() > deadline:
                        raise RuntimeError(f"planner for {sim.namespace} did not come up within {start_timeout:.0f} s")
    return started
