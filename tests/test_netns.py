"""The throw-away multi-host fixture (netns): hosts built and removed with nothing left
behind, leftovers of a killed run cleaned up by name, DDS discovery across the bridge with
multicast and, where the switch forwards none, by static peers, and the link faults."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import netns
import pytest
from netns_fixture import HostProcesses, read_log, wait_for

pytestmark = pytest.mark.graph


def _namespaces() -> set[str]:
    return {line.split()[0] for line in subprocess.run(["ip", "netns", "list"], capture_output=True,
                                                      text=True).stdout.splitlines() if line.strip()}


def test_unavailable_says_why_in_one_line(monkeypatch):
    monkeypatch.setattr(netns.shutil, "which", lambda tool: None)
    assert netns.unavailable() == "no `ip` command (apt-get install -y iproute2)"


def test_hosts_come_and_go_without_a_trace(lan_factory):
    before = _namespaces()
    lan = lan_factory(["a", "b"])
    names = {h.namespace for h in lan.hosts.values()} | {lan.switch}
    assert names <= _namespaces()
    sleeper = subprocess.Popen(lan["a"].wrap(["sleep", "60"]))
    wait_for(lambda: sleeper.pid in lan["a"].pids(), 5.0, "the process in host a")
    assert lan["a"].address.startswith("10.213.") and lan["a"].address != lan["b"].address
    lan.close()
    assert sleeper.wait(timeout=5) == -signal.SIGKILL  # closing stops what runs inside
    assert _namespaces() == before


def test_leftovers_of_a_dead_run_are_removed(lan_factory):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    name = f"{netns.PREFIX}{dead.pid}-dead-a"  # as a killed run would have left it
    subprocess.run(["ip", "netns", "add", name], check=True)
    orphan = subprocess.Popen(["ip", "netns", "exec", name, "sleep", "60"])
    wait_for(lambda: orphan.pid in netns._pids(name), 5.0, "the orphan")
    mine = f"{netns.PREFIX}{os.getpid()}-mine-a"  # a live run's namespace is left alone
    subprocess.run(["ip", "netns", "add", mine], check=True)
    try:
        lan_factory(["a"])  # creating a Lan cleans up first
        assert name not in _namespaces() and mine in _namespaces()
        assert orphan.wait(timeout=5) == -signal.SIGKILL
    finally:
        subprocess.run(["ip", "netns", "del", mine], check=False)


@pytest.mark.parametrize("multicast", [True, False])
def test_dds_discovery_across_hosts(lan_factory, processes, tmp_path, multicast):
    lan = lan_factory(["a", "b"], multicast=multicast)
    assert lan.multicast_works() is multicast
    assert ("ROS_STATIC_PEERS" in lan.dds_env("a")) is not multicast
    hosts = HostProcesses(lan, processes)
    log = tmp_path / "poses.jsonl"
    hosts.wire_log("b", log, "/pose:pose")
    hosts.helper("a", "mocap_stream.py", "--rate", "50", "--topic", "/pose")
    wait_for(lambda: len(read_log(log)) >= 20, 30.0, "poses from host a on host b")


def test_link_down_up_and_throttle(lan_factory, processes, tmp_path):
    lan = lan_factory(["a", "b"])
    hosts = HostProcesses(lan, processes)
    log = tmp_path / "poses.jsonl"
    hosts.pose_packets("b", log, lan["a"].address)
    hosts.helper("a", "mocap_stream.py", "--rate", "100", "--topic", "/pose")
    hosts.wire_log("b", tmp_path / "dds.jsonl", "/pose:pose")  # a reader: the poses are sent to b
    wait_for(lambda: len(read_log(log)) >= 50, 30.0, "poses on host b")
    t_down = lan["a"].link_down()
    time.sleep(1.0)
    t_up = lan["a"].link_up()
    wait_for(lambda: any(r["t"] > t_up for r in read_log(log)), 10.0, "poses after the link is back")
    assert not [r for r in read_log(log) if t_down + 0.01 < r["t"] < t_up]
    lan["a"].throttle(rate_kbit=16, burst_bytes=600, latency_ms=20)
    time.sleep(0.5)
    t0 = time.time()
    time.sleep(2.0)
    rate = len([r for r in read_log(log) if r["t"] > t0]) / (time.time() - t0)
    lan["a"].unthrottle()
    assert 2.0 < rate < 40.0, rate  # a 100 Hz stream through a 16 kbit/s bucket
