"""`colcon test` of pripg_deploy_node: its part of the repository's suite (tests/suite_parts.py)."""

import sys
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parents[2] / "tests"  # through ros_ws/src/pripg_deploy_node, the link


def test_pripg_deploy_node_part_of_the_suite():
    if not (TESTS / "suite_parts.py").is_file():
        pytest.skip(f"no repository tests/ beside this package ({TESTS})")
    sys.path.insert(0, str(TESTS))
    from suite_parts import run_part

    assert run_part("pripg_deploy_node") == 0
