"""One source for the deploy node's defaults: its flags (`go2 --help`), its ROS parameters and
config/deploy.yaml all come from the config classes (pripg_deploy_node.config.SECTIONS); the
Go2's sport ranges are checked at start-up; the robot's answers and modes (robot_state) and the
one-controller check (other_publishers) decide as documented."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
import yaml

from pripg_deploy_node import config
from pripg_deploy_node.other_publishers import OtherPublishers, unexpected
from pripg_deploy_node.robot_state import RobotWatch, StandUp

REPO = Path(__file__).resolve().parents[1]


def _defaults() -> dict:
    """Field name -> (default as a ROS value, description) over every section."""
    out = {}
    for section in config.SECTIONS:
        for leaf in config.parameter_leaves(section):
            assert leaf.name not in out, f"{leaf.name} is a field of two sections"
            out[leaf.name] = (list(leaf.value) if isinstance(leaf.value, tuple) else leaf.value, leaf.description)
    return out


def test_flags_and_help_show_the_config_defaults():
    defaults = _defaults()
    parser = config.build_parser()
    for name, (value, description) in defaults.items():
        assert parser.get_default(name) == value, name
        assert description and len(description) <= 300, f"{name}: {len(description)} chars"
    out = subprocess.run([sys.executable, "-m", "pripg_deploy_node.go2_node", "--help"], capture_output=True,
                         text=True, timeout=60, cwd=REPO).stdout
    flat = " ".join(out.split())
    for name in defaults:
        assert "--" + name.replace("_", "-") in flat, name
    assert "(default: /sportmodestate)" in flat and "(default: 0.7)" in flat and "(default: 0.1)" in flat


def test_node_parameters_are_the_config_fields_with_their_defaults_and_descriptions(ros):
    from pripg_deploy_node.go2_node import Go2DeployNode, build_parser

    flags = build_parser().parse_args(["--policy", "unused.pt", "--dry-run"])
    node = Go2DeployNode(flags, context=ros.context)
    try:
        defaults = _defaults()
        for name, (value, description) in defaults.items():
            got = node.get_parameter(name).value
            got = list(got) if isinstance(got, (list, tuple)) or hasattr(got, "tolist") else got
            want = {"policy": "unused.pt", "dry_run": True}.get(name, value)
            if want == []:  # an empty tuple (the arena's goal, geofence) is declared "not set"
                assert got is None, name
                continue
            assert got == pytest.approx(want) if isinstance(want, list) else got == want, name
            d = node.describe_parameter(name)
            assert d.description.startswith(description) and d.read_only, name
        assert node.config.safety.pose_timeout == 0.1 and node.config.command.max_wz == 0.6
    finally:
        node.destroy_node()


def test_deploy_yaml_lists_every_parameter_with_its_default():
    (body,) = yaml.safe_load((REPO / "config/deploy.yaml").read_text()).values()
    params = body["ros__parameters"]
    defaults = {n: v for n, (v, _) in _defaults().items()}
    unset = {n for n, v in defaults.items() if v == []}  # not set by default (the arena's): a comment
    assert set(params) == set(defaults) - unset
    text = (REPO / "config/deploy.yaml").read_text()
    assert all(f"# {name}: " in text for name in unset), unset
    for name, value in params.items():
        assert value == pytest.approx(defaults[name]) if isinstance(value, (float, list)) else value == defaults[name]


@pytest.mark.parametrize("flag, value", [("--max-vy", "1.5"), ("--max-vx", "3.0"), ("--max-wz", "4.5")])
def test_limits_outside_the_go2_sport_ranges_are_one_line_naming_the_flag(tmp_path, flag, value):
    out = subprocess.run([sys.executable, "-m", "pripg_deploy_node.go2_node", "--policy", "x.pt", flag, value],
                         capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and flag in lines[0] and "sport range" in lines[0], out.stderr


def test_robot_watch_notices_a_refusal_and_stops_after_refusal_timeout():
    w = RobotWatch(state_timeout=0.2, refusal_timeout=0.2)
    assert w.why_not_walking(0.0, True) == "no robot state yet"
    w.on_state(1, 0.0)
    assert w.refusal(0.01, True) is None and not w.refused()
    w.on_state(7, 0.02)  # damped mid-run
    assert w.refusal(0.03, True) is None and w.refused()  # noticed at once, not yet stopping
    assert "7 damping" in w.refusal(0.23, True)
    w.on_state(3, 0.24)
    assert w.refusal(0.25, True) is None and not w.refused()
    # without a state: Move wants an answer, and its code shows the refusal
    a = RobotWatch(refusal_timeout=0.0)
    a.on_answer(11, 1008, 0, 0.0)
    assert a.refusal(0.0, False) is None
    a.on_answer(12, 1008, 3104, 0.02)
    assert a.refusal(0.02, False) == "Move answered with code 3104" and a.codes == {0: 1, 3104: 1}


def test_stand_up_sends_both_requests_then_waits_for_a_walking_mode():
    s = StandUp(timeout=1.0)
    assert s.next_request() == 1004
    s.sent(1, 0.0)
    assert s.next_request() is None and s.step(0.1, None, False) is None
    assert s.step(0.2, 0, False) is None and s.next_request() == 1002
    s.sent(2, 0.2)
    assert s.step(0.3, 0, False) is None and not s.done
    assert s.step(0.4, None, True) is None and s.done
    refused = StandUp(timeout=1.0)
    refused.sent(3, 0.0)
    assert "refused StandUp (code 5)" in refused.step(0.1, 5, False)
    silent = StandUp(timeout=1.0)
    silent.sent(4, 0.0)
    assert "no answer to StandUp" in silent.step(1.1, None, False)


def test_other_publishers_are_everyone_but_this_node_and_its_guard():
    def info(ns, name):
        return SimpleNamespace(node_namespace=ns, node_name=name, endpoint_gid=[1] * 16)

    own, guard = ("/", "pripg_go2_deploy"), ("/", "pripg_go2_stop_guard")
    assert unexpected([info(*own), info(*guard)], [own, guard]) == []
    # a second go2 of the same name, a teleop node and a participant outside ROS
    found = unexpected([info(*own), info(*own), info("/", "teleop"), info("", "_NODE_NAME_UNKNOWN_")], [own, guard])
    assert found[:2] == ["/pripg_go2_deploy", "/teleop"] and found[2].startswith("a DDS participant outside ROS")
    o = OtherPublishers(own, grace=0.3)
    o.update([info(*own), info("/", "teleop")], guard, 1.0)
    assert o.pending(1.1) and not o.persistent(1.1)
    o.update([info(*own), info("/", "teleop")], guard, 1.2)
    assert o.persistent(1.3) and "/teleop" in o.line("/api/sport/request")
    o.update([info(*own)], guard, 1.4)
    assert not o.persistent(2.0)
