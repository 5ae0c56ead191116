"""Harness for ROS 2 graph tests and benchmarks: isolated domains, node processes, waiting helpers.

Isolation (measured with rclpy 7.1 and Fast DDS here): every test session reserves its own ROS_DOMAIN_ID (a lock file per id,
so that concurrent test runs on one machine never share a domain), discovery is limited to
localhost, and Fast DDS uses UDPv4 only (no shared-memory files left behind by killed
processes). Every process a test starts runs in its own process group and is stopped (SIGINT,
then SIGKILL) when the test ends, whatever the outcome.
"""

from __future__ import annotations

import fcntl
import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

# Domain ids that work with Fast DDS' default ports (0-101 and 215-232, 233 fails; 0 is the
# default everybody uses, so it is left out).
DOMAIN_IDS = list(range(1, 102)) + list(range(215, 233))
_LOCK_DIR = Path("/tmp/pripg-ros-domains")
_held_lock = None


def reserve_domain_id() -> int:
    """Reserve a ROS_DOMAIN_ID for this process's lifetime (an flock on a per-id file)."""
    global _held_lock
    _LOCK_DIR.mkdir(parents=True, exist_ok=True)
    ids = DOMAIN_IDS[:]
    random.Random(os.getpid() ^ time.time_ns()).shuffle(ids)
    for domain in ids:
        f = open(_LOCK_DIR / f"{domain}.lock", "w")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        _held_lock = f  # kept open: the lock lives as long as the test process
        return domain
    raise RuntimeError("no free ROS_DOMAIN_ID: too many concurrent test runs")


def isolate_ros_environment(domain: int) -> None:
    """Apply the isolation settings to this process (children inherit them)."""
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    os.environ["FASTDDS_BUILTIN_TRANSPORTS"] = "UDPv4"
    os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if sys.prefix not in prefixes:
        os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join([sys.prefix, *prefixes])
    os.environ["PYTHONUNBUFFERED"] = "1"


def ros2_command() -> list[str]:
    """The `ros2` of this environment: the venv's (pip route) or the one on PATH."""
    venv_ros2 = Path(sys.prefix) / "bin" / "ros2"
    return [str(venv_ros2)] if venv_ros2.exists() else ["ros2"]


@dataclass
class NodeProcess:
    """A node process started by a test; output goes to a log file beside the test."""

    name: str
    popen: subprocess.Popen
    log_path: Path

    def output(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""

    def alive(self) -> bool:
        return self.popen.poll() is None

    def stop(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
        """Signal the whole process group; escalate to SIGKILL after `timeout` seconds."""
        if self.popen.poll() is None:
            try:
                os.killpg(self.popen.pid, sig)
            except ProcessLookupError:
                pass
            try:
                self.popen.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.popen.pid, signal.SIGKILL)
                self.popen.wait(timeout=5)
        else:
            try:  # children of a dead leader may still run
                os.killpg(self.popen.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        return self.popen.returncode


@dataclass
class ProcessManager:
    """Starts node processes for one test and stops every one of them at the end."""

    log_dir: Path
    processes: list[NodeProcess] = field(default_factory=list)

    def start(self, argv: list[str], name: str | None = None, env: dict[str, str] | None = None,
              stdin: int = subprocess.DEVNULL) -> NodeProcess:
        """stdin: subprocess.PIPE for a test that types into the process (popen.stdin)."""
        name = name or Path(argv[0]).name
        log_path = self.log_dir / f"{name}-{len(self.processes)}.log"
        log = open(log_path, "w")
        popen = subprocess.Popen(
            argv,
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=stdin,
            env={**os.environ, **(env or {})},
            start_new_session=True,  # own process group: stop() reaches its children too
        )
        log.close()
        proc = NodeProcess(name, popen, log_path)
        self.processes.append(proc)
        return proc

    def ros2_run(self, package: str, executable: str, *args: str, **kw: Any) -> NodeProcess:
        return self.start([*ros2_command(), "run", package, executable, *args], name=executable, **kw)

    def python(self, script: str | Path, *args: str, **kw: Any) -> NodeProcess:
        return self.start([sys.executable, str(script), *args], name=Path(script).stem, **kw)

    def stop_all(self) -> None:
        for proc in reversed(self.processes):
            proc.stop()


class RosClient:
    """An rclpy node inside the test process, on its own context, spun on demand."""

    def __init__(self, name: str = "pripg_test_client") -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._clients: dict = {}  # (srv_type, name) -> client, see call()

    def spin_until(self, predicate: Callable[[], bool], timeout: float, what: str = "condition") -> None:
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                raise TimeoutError(f"timed out after {timeout:.1f} s waiting for {what}")
            self.executor.spin_once(timeout_sec=0.02)

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            self.executor.spin_once(timeout_sec=min(0.02, left))

    def collect(self, msg_type: Any, topic: str, qos: Any = 10) -> list:
        """Subscribe and return the (growing) list of received messages."""
        received: list = []
        self.node.create_subscription(msg_type, topic, received.append, qos)
        return received

    def wait_for_message(self, msg_type: Any, topic: str, timeout: float = 15.0, qos: Any = 10) -> Any:
        received = self.collect(msg_type, topic, qos)
        self.spin_until(lambda: bool(received), timeout, f"a message on {topic}")
        return received[0]

    def wait_for_subscriber(self, publisher: Any, timeout: float = 15.0) -> None:
        self.spin_until(lambda: publisher.get_subscription_count() > 0, timeout,
                        f"a subscriber on {publisher.topic_name}")

    def call(self, srv_type: Any, name: str, request: Any, timeout: float = 15.0,
             attempt: float = 3.0) -> Any:
        """The service's answer, resending the request every `attempt` s until `timeout`: with
        Fast DDS a server can see a request before it has matched the new client's response
        reader, and then drops the answer ("failed to send response (timeout)" in its log).
        The client is reused across calls, so that race is paid once per service."""
        key = (srv_type, name)
        client = self._clients.get(key)
        if client is None:
            client = self._clients[key] = self.node.create_client(srv_type, name)
        deadline = time.monotonic() + timeout
        self.spin_until(client.service_is_ready, timeout, f"service {name}")
        while True:
            future = client.call_async(request)
            left = deadline - time.monotonic()
            try:
                self.spin_until(future.done, max(0.0, min(attempt, left)), f"the answer of {name}")
                return future.result()
            except TimeoutError:
                client.remove_pending_request(future)
                if time.monotonic() >= deadline:
                    raise TimeoutError(f"timed out after {timeout:.1f} s waiting for the answer "
                                       f"of {name}") from None

    def close(self) -> None:
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


