"""Multi-host graph tests: throw-away network-namespace hosts (netns) as a pytest fixture,
node processes started inside them, and the JSON-lines logs of the wire_log observers.

    def test_x(lan_factory, processes):
        lan = lan_factory(["mocap", "control", "robot"])
        hosts = HostProcesses(lan, processes)
        hosts.ros2_run("robot", "pripg_sim_node", "go2_standin", ...)

Where namespaces cannot be made (not root, no iproute2, a container without CAP_NET_ADMIN) the
test is skipped with one line saying why. The test process itself stays in its own namespace;
it only runs `ip` and reads files.
"""

from __future__ import annotations

import functools
import json
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import netns
import pytest
from graph_harness import NodeProcess, ProcessManager, ros2_command

HELPERS = Path(__file__).resolve().parent / "graph_helpers"


@functools.cache
def _why_not() -> str | None:
    return netns.unavailable()


@pytest.fixture
def lan_factory() -> Iterator[Callable[..., netns.Lan]]:
    """lan_factory(hosts, **kw) -> a Lan (netns.Lan.create); all removed at teardown."""
    if _why_not() is not None:
        pytest.skip(f"network namespaces unavailable: {_why_not()}")
    lans: list[netns.Lan] = []

    def make(hosts: list[str], **kw: Any) -> netns.Lan:
        lans.append(netns.Lan.create(hosts, **kw))
        return lans[-1]

    try:
        yield make
    finally:
        for lan in lans:
            lan.close()


class HostProcesses:
    """Start processes inside the Lan's hosts (with the hosts' DDS settings) through a
    ProcessManager, which stops them at teardown."""

    def __init__(self, lan: netns.Lan, processes: ProcessManager) -> None:
        self.lan, self.processes = lan, processes

    def start(self, host: str, argv: list[str], name: str | None = None) -> NodeProcess:
        return self.processes.start(self.lan[host].wrap(argv), name=f"{host}-{name or Path(argv[0]).name}",
                                    env=self.lan.dds_env(host))

    def ros2_run(self, host: str, package: str, executable: str, *args: str) -> NodeProcess:
        return self.start(host, [*ros2_command(), "run", package, executable, *args], name=executable)

    def helper(self, host: str, script: str, *args: str) -> NodeProcess:
        return self.start(host, [sys.executable, str(HELPERS / script), *args], name=Path(script).stem)

    def observer(self, host: str, script: str, *args: str, timeout: float = 20.0) -> NodeProcess:
        """A helper that prints "ready" once it listens (wire_log.py, pose_packets.py), started
        on `host`; returns when it is ready."""
        proc = self.helper(host, script, *args)
        wait_for(lambda: "ready" in proc.output(), timeout, f"{script} on {host}", proc)
        return proc

    def wire_log(self, host: str, path: Path, *specs: str) -> NodeProcess:
        """A wire_log.py observer on `host` writing to `path` (SPECs: TOPIC:pose|request|json)."""
        return self.observer(host, "wire_log.py", str(path), *specs)

    def pose_packets(self, host: str, path: Path, source: str) -> NodeProcess:
        """A pose_packets.py observer of the poses from `source` (an address) reaching `host`."""
        return self.observer(host, "pose_packets.py", str(path), source)


def wait_for(predicate: Callable[[], bool], timeout: float, what: str, *alive: NodeProcess,
             poll: float = 0.02) -> None:
    """Until predicate(); AssertionError naming `what` on timeout, or when one of `alive` exits."""
    deadline = time.monotonic() + timeout
    while not predicate():
        for proc in alive:
            if not proc.alive():
                raise AssertionError(f"{proc.name} exited ({proc.popen.returncode}) while waiting for "
                                     f"{what}: {proc.output()[-1500:]}")
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")
        time.sleep(poll)


def read_log(path: Path, topic: str | None = None) -> list[dict]:
    """The complete lines of a wire_log file (of one topic, or all)."""
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            row = json.loads(line)
        except ValueError:  # the line being written
            continue
        if topic is None or row["topic"] == topic:
            rows.append(row)
    return rows
