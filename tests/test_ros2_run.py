"""`ros2 run` resolves the project's executables through the ament index (pip route shim or a
real ros2cli), and every executable answers --help."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from graph_harness import ros2_command

REPO = Path(__file__).resolve().parents[1]
EXECUTABLES = sorted((p.parent.parent.name, p.name) for p in REPO.glob("pripg_*/scripts/*"))


def ros2(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([*ros2_command(), *args], capture_output=True, text=True, timeout=timeout)


def test_project_has_executables():
    assert ("pripg_sim_node", "sim") in EXECUTABLES


@pytest.mark.parametrize("package,executable", EXECUTABLES)
def test_every_executable_answers_help(package, executable):
    result = ros2("run", package, executable, "--help")
    assert result.returncode == 0, result.stderr
    assert "usage:" in result.stdout


def test_package_prefix_comes_from_the_ament_index():
    result = ros2("pkg", "prefix", "pripg_sim_node")
    assert result.returncode == 0, result.stderr
    prefix = Path(result.stdout.strip())
    assert (prefix / "share/ament_index/resource_index/packages/pripg_sim_node").is_file()
    assert (prefix / "lib/pripg_sim_node/sim").is_file()
    if (Path(sys.prefix) / "bin/ros2").exists():  # pip route: the venv is the prefix
        assert prefix == Path(sys.prefix)


def test_unknown_package_and_executable_are_clear_errors():
    result = ros2("run", "no_such_package_xyz", "sim")
    assert result.returncode != 0 and "not found" in result.stderr.lower()
    result = ros2("run", "pripg_sim_node", "no_such_exe")
    assert result.returncode != 0 and "no executable found" in result.stderr.lower()
