"""pytest fixtures shared by every test.

The ROS isolation settings are applied once, when pytest loads this file, before any test
imports rclpy: the test process and every node process it starts share one reserved domain.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from graph_harness import ProcessManager, RosClient, isolate_ros_environment, reserve_domain_id
from netns_fixture import lan_factory  # noqa: F401  (network-namespace hosts of the multi-host tests)

REPO = Path(__file__).resolve().parents[1]
DATA = Path(__file__).resolve().parent / "data"

isolate_ros_environment(reserve_domain_id())


@pytest.fixture(autouse=True)
def _ieee_subnormals() -> Iterator[None]:
    """Every test starts with IEEE subnormals: a Runner flushes them to zero on this thread
    (RunConfig.flush_denormals), and that must not leak into the next test."""
    yield
    import torch
    torch.set_flush_denormal(False)


@pytest.fixture
def processes(tmp_path: Path) -> Iterator[ProcessManager]:
    """Start node processes with processes.ros2_run(...) / .python(...); all stop at teardown."""
    manager = ProcessManager(tmp_path)
    try:
        yield manager
    finally:
        manager.stop_all()


@pytest.fixture
def ros() -> Iterator[RosClient]:
    """An rclpy node in the test process (own context), for publishing, listening and calls."""
    client = RosClient()
    try:
        yield client
    finally:
        client.close()
