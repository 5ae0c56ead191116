"""Graph tests of the pip route's `ros2 topic|node|param|service|interface|bag` (pripg_cli)
against one running kinematic sim node (and a REAP planner for the plan service): every verb,
with ros2cli's output shape.

The ros2 processes inherit this test process's isolated ROS environment (conftest.py)."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from graph_harness import ProcessManager, RosClient, ros2_command

from pripg_core import topics
from pripg_ros import codecs, qos

DATA = Path(__file__).resolve().parent / "data"
REPO = Path(__file__).resolve().parents[1]
B = 2


def ros2(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([*ros2_command(), *args], capture_output=True, text=True, timeout=timeout)


def ros2_popen(*args: str) -> subprocess.Popen:
    return subprocess.Popen([*ros2_command(), *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    """One kinematic sim for the whole module (each verb only reads the graph)."""
    manager = ProcessManager(tmp_path_factory.mktemp("sim"))
    proc = manager.ros2_run("pripg_sim_node", "sim", "--backend", "kinematic", "--num-envs", str(B))
    client = RosClient("pripg_cli_test_wait")
    try:
        client.spin_until(lambda: client.node.count_publishers("/" + topics.OBSERVATION) > 0, 30, "the sim")
    finally:
        client.close()
    yield proc
    manager.stop_all()


def _lines(result: subprocess.CompletedProcess) -> list[str]:
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr, result.stderr
    return result.stdout.splitlines()


# -------------------------------------------------------------------------------- topic
def test_topic_list_shows_the_sim_topics(sim):
    plain = _lines(ros2("topic", "list"))
    assert "/pripg/observation" in plain and "/pripg/viz" in plain, plain
    assert plain == sorted(plain)
    typed = _lines(ros2("topic", "list", "-t"))
    assert "/pripg/observation [pripg_msgs/msg/ObservationBatch]" in typed
    assert "/pripg/viz [visualization_msgs/msg/MarkerArray]" in typed
    assert int(_lines(ros2("topic", "list", "-c"))[0]) == len(plain)


def test_topic_info_counts_endpoints(sim):
    lines = _lines(ros2("topic", "info", "/pripg/observation"))
    assert lines[:2] == ["Type: pripg_msgs/msg/ObservationBatch", "Publisher count: 1"]
    assert lines[2].startswith("Subscription count: ")
    verbose = ros2("topic", "info", "-v", "/pripg/action").stdout
    assert "Node name: pripg_sim" in verbose and "Endpoint type: SUBSCRIPTION" in verbose
    missing = ros2("topic", "info", "/no/such/topic", "--spin-time", "0.2")
    assert missing.returncode == 1 and missing.stderr.strip() == "Unknown topic '/no/such/topic'"


def _action(step: int, reset: bool = False):
    from pripg_msgs.msg import ActionBatch

    msg = ActionBatch(step=step, num_envs=B, action_dim=2, reset=reset, seed=5 if reset else -1)
    msg.action = codecs.f32(np.zeros((B, 2)))  # standing still: no episode ends meanwhile
    return msg


def test_topic_echo_once_prints_an_observation(sim, ros):
    """The sim publishes only when stepped: the test steps it, as a learner would, until the
    echo process has printed one message and exited."""
    from pripg_msgs.msg import ActionBatch, ObservationBatch

    obs = ros.collect(ObservationBatch, topics.OBSERVATION, qos.BATCH_QOS)
    pub = ros.node.create_publisher(ActionBatch, topics.ACTION, qos.BATCH_QOS)
    ros.wait_for_subscriber(pub, timeout=30)
    for _ in range(40):  # our subscription may match a little after the sim's
        pub.publish(_action(0, reset=True))
        try:
            ros.spin_until(lambda: bool(obs), 0.5, "reset answer")
            break
        except TimeoutError:
            continue
    assert obs and obs[-1].step == 0
    echo = ros2_popen("topic", "echo", "/pripg/observation", "--once")
    step, deadline = 0, time.monotonic() + 40
    while echo.poll() is None and time.monotonic() < deadline:
        pub.publish(_action(step))
        ros.spin_until(lambda done=step + 1: obs[-1].step == done, 5.0, f"step {step + 1}")
        step += 1
        ros.spin_for(0.05)
    if echo.poll() is None:
        os.killpg(echo.pid, signal.SIGKILL)
    out, err = echo.communicate(timeout=10)
    assert echo.returncode == 0, err
    assert out.endswith("---\n") and out.count("---\n") == 1, out
    msg = yaml.safe_load(out.split("---\n")[0])
    assert list(msg)[:3] == ["header", "step", "num_envs"]  # field order of the .msg
    assert msg["header"]["frame_id"] == "world" and msg["num_envs"] == B and msg["obs_dim"] == 4
    assert 1 <= msg["step"] <= step
    observation = np.array(msg["observation"]).reshape(B, 4)
    np.testing.assert_allclose(observation[:, 2:], [[0.0, 2.8]] * B, atol=1e-6)  # s_t's goal part
    assert msg["terminated"] == [False] * B


def test_topic_echo_field_and_unknown_type(sim):
    lines = _lines(ros2("topic", "echo", "/pripg/viz", "--once", "--field", "markers", "--no-arr"))
    # 4 walls, the goal, 6 cylinders, a robot and a path per env
    assert lines == [f"<sequence type: visualization_msgs/msg/Marker, length: {11 + 2 * B}>", "---"]
    bad = ros2("topic", "echo", "/pripg/viz", "no_pkg/msg/Nope", "--once")
    assert bad.returncode == 1 and "invalid" in bad.stderr and "Traceback" not in bad.stderr


def test_topic_hz_reports_the_marker_rate_until_ctrl_c(sim):
    hz = ros2_popen("topic", "hz", "/pripg/viz")
    lines, deadline = [], time.monotonic() + 30
    while time.monotonic() < deadline and sum(line.startswith("average rate: ") for line in lines) < 2:
        ready, _, _ = select.select([hz.stdout], [], [], 1.0)
        if ready:
            line = hz.stdout.readline()
            if not line:
                break
            lines.append(line.rstrip("\n"))
    os.killpg(hz.pid, signal.SIGINT)
    rest, err = hz.communicate(timeout=10)
    assert hz.returncode == 0 and "Traceback" not in err, err
    rates = [float(line.split(": ")[1]) for line in lines if line.startswith("average rate: ")]
    assert len(rates) >= 2, (lines, err)
    assert 3.5 < rates[-1] < 6.5  # the sim's viz_rate, 5 Hz
    stats = [line for line in lines if line.startswith("\tmin: ")]
    assert stats and " max: " in stats[0] and " std dev: " in stats[0] and " window: " in stats[0]


# --------------------------------------------------------------------------------- node
def test_node_list_and_info(sim):
    names = _lines(ros2("node", "list"))
    assert "/pripg_sim" in names and not any("_ros2cli" in n for n in names), names
    lines = _lines(ros2("node", "info", "/pripg_sim"))
    assert lines[0] == "/pripg_sim"
    sections = [line for line in lines if line.startswith("  ") and not line.startswith("    ")]
    assert sections == ["  Subscribers:", "  Publishers:", "  Service Servers:", "  Service Clients:",
                        "  Action Servers:", "  Action Clients:"]
    subs = lines[lines.index("  Subscribers:") + 1:lines.index("  Publishers:")]
    pubs = lines[lines.index("  Publishers:") + 1:lines.index("  Service Servers:")]
    servers = lines[lines.index("  Service Servers:") + 1:lines.index("  Service Clients:")]
    assert "    /pripg/action: pripg_msgs/msg/ActionBatch" in subs
    assert "    /pripg/observation: pripg_msgs/msg/ObservationBatch" in pubs
    assert "    /pripg/viz: visualization_msgs/msg/MarkerArray" in pubs
    assert "    /pripg_sim/describe_parameters: rcl_interfaces/srv/DescribeParameters" in servers
    missing = ros2("node", "info", "/no_such_node", "--timeout", "0.3")
    assert missing.returncode == 1 and missing.stderr.strip() == "Unable to find node '/no_such_node'"


# -------------------------------------------------------------------------------- param
def test_param_list_get_describe(sim):
    names = _lines(ros2("param", "list", "/pripg_sim"))
    for name in ("backend", "num_envs", "viz_rate", "use_sim_time"):
        assert f"  {name}" in names
    assert names == sorted(names)
    typed = _lines(ros2("param", "list", "/pripg_sim", "--param-type"))
    assert "  num_envs (type: integer)" in typed and "  backend (type: string)" in typed
    assert _lines(ros2("param", "get", "/pripg_sim", "num_envs")) == [f"Integer value is: {B}"]
    assert _lines(ros2("param", "get", "/pripg_sim", "backend")) == ["String value is: kinematic"]
    assert _lines(ros2("param", "get", "/pripg_sim", "viz_rate", "--hide-type")) == ["5.0"]
    unset = ros2("param", "get", "/pripg_sim", "no_such_parameter")
    assert unset.returncode == 1 and unset.stderr.strip() == "Parameter not set."
    text = "\n".join(_lines(ros2("param", "describe", "/pripg_sim", "num_envs", "viz_rate")))
    blocks = text.split("Parameter name: ")[1:]
    assert [b.splitlines()[0] for b in blocks] == ["num_envs", "viz_rate"]
    num_envs = blocks[0].splitlines()
    assert num_envs[1] == "  Type: integer"
    assert num_envs[2].startswith("  Description: ") and len(num_envs[2]) > len("  Description: ")
    assert "  Constraints:" in num_envs
    assert blocks[1].splitlines()[1] == "  Type: double"
    # set: a read-only parameter refuses, a writable one takes the value
    refused = ros2("param", "set", "/pripg_sim", "viz_rate", "2.0")
    assert refused.returncode == 1 and refused.stderr.startswith("Setting parameter failed")
    assert "read-only" in refused.stderr or "read only" in refused.stderr, refused.stderr
    assert _lines(ros2("param", "set", "/pripg_sim", "use_sim_time", "false")) == ["Set parameter successful"]
    gone = ros2("param", "list", "/no_such_node", "--timeout", "0.3")
    assert gone.returncode == 1 and gone.stderr.strip() == "Node not found"


def test_param_dump_is_a_params_file_a_node_starts_from(sim, processes, tmp_path):
    dump = ros2("param", "dump", "/pripg_sim")
    data = yaml.safe_load("\n".join(_lines(dump)))
    params = data["/pripg_sim"]["ros__parameters"]
    assert params["num_envs"] == B and params["backend"] == "kinematic" and params["viz_rate"] == 5.0
    # the same file, for a second sim under another name, with one value changed
    params["num_envs"] = 3
    params.pop("use_sim_time", None)
    path = tmp_path / "sim.yaml"
    path.write_text(yaml.safe_dump({"/other/pripg_sim": {"ros__parameters": params}}))
    other = processes.ros2_run("pripg_sim_node", "sim", "--ros-args", "-r", "__ns:=/other", "--params-file", str(path))
    got = ros2("param", "get", "/other/pripg_sim", "num_envs", "--timeout", "30")
    assert got.returncode == 0, got.stderr + other.output()
    assert got.stdout.strip() == "Integer value is: 3"
    assert ros2("param", "get", "/other/pripg_sim", "backend").stdout.strip() == "String value is: kinematic"


# ---------------------------------------------------------------------------------- bag
def test_bag_info_of_the_rollout_bag():
    lines = _lines(ros2("bag", "info", str(DATA / "rollout_bag")))
    meta = yaml.safe_load((DATA / "rollout_bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    fields = {line[:19].strip(): line[19:] for line in lines if line[:19].strip()}
    assert fields["Files:"] == "rollout_bag.mcap"
    assert fields["Storage id:"] == "mcap"
    assert fields["Messages:"] == str(meta["message_count"])
    assert fields["Duration:"] == f"{meta['duration']['nanoseconds'] / 1e9:.9f}s"
    start = meta["starting_time"]["nanoseconds_since_epoch"]
    assert fields["Start:"].endswith(f"({start // 10**9}.{start % 10**9:09d})")
    rows = [line.strip().removeprefix("Topic information:").strip() for line in lines if "| Type: " in line]
    expected = {t["topic_metadata"]["name"]: (t["topic_metadata"]["type"], t["message_count"])
                for t in meta["topics_with_message_count"]}
    assert len(rows) == len(expected)
    for row in rows:
        name = row.split(" | ")[0].removeprefix("Topic: ")
        assert row == (f"Topic: {name} | Type: {expected[name][0]} | Count: {expected[name][1]} | "
                       "Serialization Format: cdr")
    bad = ros2("bag", "info", "/no/such/bag")
    assert bad.returncode == 1 and len(bad.stderr.strip().splitlines()) == 1 and "no bag at" in bad.stderr


def test_bag_record_then_play(sim, ros, tmp_path):
    """record: the sim's markers for a while, closed by Ctrl-C; play: the rollout bag's
    observations into the graph, at 4x."""
    from pripg_msgs.msg import ObservationBatch

    bag = tmp_path / "markers"
    rec = ros2_popen("bag", "record", "-o", str(bag), "/pripg/viz")
    ros.spin_until(lambda: ros.node.count_subscribers("/pripg/viz") > 0, 30, "the recorder")
    time.sleep(1.5)
    os.killpg(rec.pid, signal.SIGINT)
    _, err = rec.communicate(timeout=20)
    assert rec.returncode == 0, err
    info = _lines(ros2("bag", "info", str(bag)))
    row = next(line for line in info if "Topic: /pripg/viz" in line)
    count = int(row.split("Count: ")[1].split(" |")[0])
    assert "Type: visualization_msgs/msg/MarkerArray" in row and count >= 3

    # the graph's depth of 10 would drop what arrives while this process waits for the CPU (a
    # loaded run got 25): a reader that holds the whole bag
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    received = ros.collect(ObservationBatch, "/pripg/observation",
                           QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    play = ros2_popen("bag", "play", str(DATA / "rollout_bag"), "--rate", "4", "--wait-for-subscribers", "30",
                      "--topics", "/pripg/observation")
    ros.spin_until(lambda: play.poll() is not None, 40, "the end of play")
    _, err = play.communicate(timeout=10)
    assert play.returncode == 0, err
    ros.spin_for(0.3)
    steps = [m.step for m in received]
    assert len(steps) >= 30 and steps == sorted(steps), steps  # 41 in the bag, in order


# ------------------------------------------------------------------------------ service
@pytest.fixture(scope="module")
def reap(sim, tmp_path_factory):
    """A REAP planner beside the module's sim (its plan service)."""
    manager = ProcessManager(tmp_path_factory.mktemp("reap"))
    proc = manager.ros2_run("pripg_planner_node", "reap")
    client = RosClient("pripg_cli_test_wait_reap")
    try:
        client.spin_until(lambda: "/" + topics.PLAN in dict(client.node.get_service_names_and_types()), 30,
                          "the planner's plan service")
    finally:
        client.close()
    yield proc
    manager.stop_all()


def test_service_list_and_type(sim, reap):
    # two nodes: a fresh participant may find the second one only at its next announcement (3 s
    # later, graph.py), so the list waits that long
    plain = _lines(ros2("service", "list", "--spin-time", "4"))
    assert "/pripg/plan" in plain and "/pripg/sim_state" in plain, plain
    assert "/pripg_sim/describe_parameters" in plain and plain == sorted(plain)
    typed = _lines(ros2("service", "list", "-t", "--spin-time", "4"))
    assert "/pripg/plan [pripg_msgs/srv/Plan]" in typed and "/pripg/sim_state [pripg_msgs/srv/SimState]" in typed
    assert int(_lines(ros2("service", "list", "-c", "--spin-time", "4"))[0]) == len(plain)
    assert _lines(ros2("service", "type", "/pripg/plan")) == ["pripg_msgs/srv/Plan"]
    assert _lines(ros2("service", "type", "pripg/sim_state")) == ["pripg_msgs/srv/SimState"]
    missing = ros2("service", "type", "/no/such/service", "--timeout", "0.3")
    assert missing.returncode == 1 and missing.stderr.strip() == "Unknown service name"


def _response(lines: list[str]) -> str:
    """The response line of `service call` (after any 'waiting for service' lines)."""
    lines = [line for line in lines if line != "waiting for service to become available..."]
    assert lines[0].startswith("requester: making request: "), lines
    return lines[lines.index("response:") + 1]


def test_service_call_sim_state_and_plan(sim, reap):
    lines = _lines(ros2("service", "call", "/pripg/sim_state", "pripg_msgs/srv/SimState", "{op: 0, step: -1}"))
    state = _response(lines)
    assert "requester: making request: pripg_msgs.srv.SimState_Request(op=0, step=-1, state=[])" in lines
    assert state.startswith("pripg_msgs.srv.SimState_Response(ok=True, message=''") and f"num_envs={B}" in state
    # the type from the graph, an integer into the float32 budget_s
    plan = _response(_lines(ros2("service", "call", "/pripg/plan", f"{{step: 0, num_envs: {B}, budget_s: 0}}")))
    assert plan.startswith("pripg_msgs.srv.Plan_Response(step=0, ") and f"num_envs={B}, action_dim=2" in plan, plan
    bad = ros2("service", "call", "/pripg/plan", "pripg_msgs/srv/Plan", "{nope: 1}")
    assert bad.returncode == 1 and bad.stderr.strip() == "Failed to populate field: Plan_Request has no field 'nope'"
    typed = ros2("service", "call", "/pripg/plan", "pripg_msgs/srv/Plan", "{num_envs: -2}")
    assert typed.returncode == 1 and "field 'num_envs' (uint32)" in typed.stderr and "Traceback" not in typed.stderr


def test_topic_pub_resets_the_sim(sim, ros):
    from pripg_msgs.msg import ObservationBatch

    obs = ros.collect(ObservationBatch, topics.OBSERVATION, qos.BATCH_QOS)
    pub = ros2("topic", "pub", "/pripg/action", "pripg_msgs/msg/ActionBatch",
               "{step: 0, num_envs: 0, action_dim: 2, reset: true, seed: 11}", "--times", "4", "--rate", "4")
    lines = _lines(pub)
    assert lines[:2] == ["Waiting for at least 1 matching subscription(s)...", "publisher: beginning loop"]
    published = [line for line in lines if line.startswith("publishing #")]
    assert len(published) == 4 and published[0].startswith("publishing #1: pripg_msgs.msg.ActionBatch(")
    assert "reset=True, seed=11" in published[0]
    ros.spin_until(lambda: any(m.step == 0 for m in obs), 10.0, "the reset's observation")
    assert obs[-1].num_envs == B
    bad = ros2("topic", "pub", "--once", "/pripg/action", "pripg_msgs/msg/ActionBatch", "{reset: 3}")
    assert bad.returncode == 1 and "field 'reset' (boolean)" in bad.stderr


# ---------------------------------------------------------------------------- interface
def test_interface_show_prints_the_definitions():
    plan = ros2("interface", "show", "pripg_msgs/srv/Plan")
    assert plan.returncode == 0, plan.stderr
    assert plan.stdout.rstrip("\n").splitlines() == (REPO / "pripg_msgs/srv/Plan.srv").read_text().rstrip("\n").splitlines()
    lines = _lines(ros2("interface", "show", "pripg_msgs/msg/ActionBatch"))
    at = lines.index("std_msgs/Header header  # stamp: when the learner sent it")
    assert lines[at + 1:at + 5] == ["\tbuiltin_interfaces/Time stamp", "\t\tint32 sec", "\t\tuint32 nanosec",
                                    "\tstring frame_id"]
    bare = _lines(ros2("interface", "show", "pripg_msgs/srv/Plan", "--no-comments"))
    assert bare[:3] == ["uint64 step", "uint32 num_envs", "float32 budget_s"] and "---" in bare
    missing = ros2("interface", "show", "no_pkg/msg/Nope")
    assert missing.returncode == 1 and missing.stderr.strip() == "Unknown package 'no_pkg'"


def test_ros2_help_lists_the_graph_commands():
    out = _lines(ros2("--help"))
    text = "\n".join(out)
    for command in ("topic", "node", "param", "service", "interface", "bag", "launch", "run", "pkg"):
        assert f"    {command} " in text
