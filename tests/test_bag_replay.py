"""Graph tests that replay bags into live nodes.

- The recorded training rollout (tests/data/rollout_bag: privileged state + arena of the
  kinematic sim, and the Plan responses the planner gave while it was recorded) fed into a
  fresh planner (`reap`) reproduces every recorded plan within solver tolerance.
- The recorded deployment (tests/data/deploy_bag: the Go2 stand-in's PoseStamped and the
  deploy node's commands) replayed by the `replay` command into a fresh deploy node (`go2`,
  same policy and flags) reproduces the recorded command stream exactly.
- A bag written by another tool (rosbags' own Writer, PoseStamped from a script) is accepted
  by the `replay` command, with the recorded timing scaled by --rate; --fast ignores it; an
  unreadable bag is refused with one line and exit code 2.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
from bag_harness import BagFeeder, command_stream
from geometry_msgs.msg import PoseStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy

from pripg_bag.bag_io import BagReader, project_typestore, replay_command

pytestmark = pytest.mark.graph
REPO = Path(__file__).resolve().parents[1]
DATA = Path(__file__).resolve().parent / "data"
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


# ------------------------------------------------------------------- rollout -> planner
def test_recorded_rollout_replayed_into_reap_reproduces_the_recorded_plans(processes, ros):
    from pripg_msgs.srv import Plan

    reader = BagReader(DATA / "rollout_bag")
    store = project_typestore()
    recorded = {}
    for m in reader.messages(["/pripg/recorded/plan"]):
        plan = store.deserialize_cdr(m.data, m.msgtype)
        recorded[int(plan.step)] = plan
    assert len(recorded) >= 30
    valid = np.concatenate([p.valid for p in recorded.values()])
    moving = np.concatenate([np.abs(p.u_dagger) for p in recorded.values()])
    assert valid.mean() > 0.5 and moving.max() > 0.1  # plans that say something

    processes.ros2_run("pripg_planner_node", "reap", *json.loads(reader.custom_data["reap_args"]))
    feeder = BagFeeder(ros, reader, ["/pripg/privileged/arena", "/pripg/privileged/state"])
    feeder.wait_for_subscribers(timeout=20.0)
    ros.spin_for(0.3)
    messages = feeder.messages()
    state_steps = [int(store.deserialize_cdr(m.data, m.msgtype).step) if m.topic.endswith("state") else None
                   for m in messages]
    replanned = {}

    def after(i, msg):
        step = state_steps[i]
        if step is None or step not in recorded:
            ros.spin_for(0.05)  # the latched arena: let the planner take it first
            return
        if step in state_steps[i + 1:]:
            return  # a later state of the same step (a reset): plan from that one
        replanned[step] = ros.call(Plan, "pripg/plan", Plan.Request(step=step, num_envs=4), timeout=15.0)

    feeder.feed(after)
    assert sorted(replanned) == sorted(recorded)
    for step, plan in recorded.items():
        got = replanned[step]
        assert got.message == plan.message, step
        assert list(got.valid) == list(plan.valid), step
        np.testing.assert_allclose(np.asarray(got.u_dagger), plan.u_dagger, atol=1e-4, err_msg=f"step {step}")


def test_rollout_replayed_by_the_replay_command_gives_reap_the_same_plans(processes, ros):
    """The same through the `replay` command, with the recorded timing, into a live graph."""
    from pripg_core import topics
    from pripg_msgs.msg import ArenaGeometry, PrivilegedStateBatch
    from pripg_msgs.srv import Plan
    from pripg_ros import qos

    bag = DATA / "rollout_bag"
    reader = BagReader(bag)
    store = project_typestore()
    recorded = {int(p.step): p for p in (store.deserialize_cdr(m.data, m.msgtype)
                                         for m in reader.messages(["/pripg/recorded/plan"]))}
    processes.ros2_run("pripg_planner_node", "reap", *json.loads(reader.custom_data["reap_args"]))
    from pripg_planner_node.reap_node import STATE_QOS  # deep: the bag has bursts of states

    states = ros.collect(PrivilegedStateBatch, topics.PRIVILEGED_STATE, STATE_QOS)
    ros.collect(ArenaGeometry, topics.PRIVILEGED_ARENA, qos.LATCHED_QOS)
    ros.spin_until(lambda: ros.node.count_subscribers("/" + topics.PRIVILEGED_STATE) >= 2, 20.0,
                   "the planner's state subscription")
    # The replay starts once it has matched both subscribers (planner and this test) on both
    # topics, so no recorded step is published before the test can see it (even under load).
    replay = processes.start(replay_command(bag, rate=0.5, topics=["/pripg/privileged/arena",
                                                                   "/pripg/privileged/state"],
                                            wait_for_subscribers=30.0, min_subscribers=2)
                             + ["--delay", "0.5"], name="replay")
    replanned, seen = {}, 0
    deadline = time.monotonic() + 60.0
    while len(replanned) < len(recorded):
        assert time.monotonic() < deadline, f"replanned {sorted(replanned)}: {replay.output()[-1500:]}"
        ros.spin_for(0.01)
        while seen < len(states):
            step = int(states[seen].step)
            seen += 1
            if step in recorded:  # asked as the learner would: when the step's state is out
                replanned[step] = ros.call(Plan, topics.PLAN, Plan.Request(step=step, num_envs=4))
    for step, plan in recorded.items():
        assert list(replanned[step].valid) == list(plan.valid), step
        np.testing.assert_allclose(np.asarray(replanned[step].u_dagger), plan.u_dagger, atol=1e-4,
                                   err_msg=f"step {step}")


# ---------------------------------------------------------------- deployment -> go2
@pytest.mark.skipif(not (REPO / "pripg_deploy_node/scripts/go2").exists(),
                    reason="pripg_deploy_node/scripts/go2 does not exist yet (deploy node not written)")
def test_recorded_deployment_replayed_into_go2_reproduces_the_command_stream(processes, ros, tmp_path):
    from std_msgs.msg import Float64MultiArray

    from pripg_deploy_node.demo_policy import write_demo_policy
    from unitree_api.msg import Request

    bag = DATA / "deploy_bag"
    reader = BagReader(bag)
    store = project_typestore()
    decoded = {t: [store.deserialize_cdr(m.data, m.msgtype) for m in reader.messages([t])]
               for t in ("/api/sport/request", "/pripg/deploy/trace")}
    expected = command_stream(decoded["/api/sport/request"], decoded["/pripg/deploy/trace"])
    assert len(expected) >= 20 and expected[-1][1] == 1003  # ends with StopMove at the goal
    assert len({p for _, _, p in expected}) >= 10  # the command changes with the pose

    policy = tmp_path / "policy.pt"
    write_demo_policy(policy)
    requests = ros.collect(Request, "/api/sport/request", RELIABLE)
    traces = ros.collect(Float64MultiArray, "/pripg/deploy/trace", RELIABLE)
    go2 = processes.ros2_run("pripg_deploy_node", "go2", "--policy", str(policy), "--state-topic", "",
                             *json.loads(reader.custom_data["deploy_args"]))  # poses only: no robot state
    processes.start(replay_command(bag, topics=["/vrpn_mocap/go2/pose"], wait_for_subscribers=30.0)
                    + ["--delay", "0.3"], name="replay")
    deadline = time.monotonic() + 40.0
    while go2.alive():
        assert time.monotonic() < deadline, go2.output()[-2000:]
        ros.spin_for(0.1)
    assert go2.popen.returncode == 0, go2.output()[-2000:]  # goal reached
    ros.spin_for(0.5)
    replayed = command_stream(requests, traces)
    # The recorder may have joined after the deploy node's first commands: compare from the
    # first recorded command on (the replay starts earlier, with the bag's first pose).
    first = expected[0][0]
    assert [c for c in replayed if c[0] >= first] == expected


# ------------------------------------------------------------------------ foreign bags
def _foreign_bag(path: Path, storage: str = "mcap", n: int = 21, span_s: float = 1.0) -> list[tuple[float, int]]:
    """A bag written by rosbags' own Writer (not bag_io), PoseStamped from a script, no QoS."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    Pose = store.types["geometry_msgs/msg/PoseStamped"]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    Point = store.types["geometry_msgs/msg/Point"]
    Quat = store.types["geometry_msgs/msg/Quaternion"]
    PoseT = store.types["geometry_msgs/msg/Pose"]
    xs = []
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        conn = writer.add_connection("/scripted/pose", "geometry_msgs/msg/PoseStamped", typestore=store)
        t0 = 1_700_000_000_000_000_000
        for i in range(n):
            t = t0 + int(i * span_s / (n - 1) * 1e9)
            x = 0.1 * i
            msg = Pose(Header(Time(t // 10**9, t % 10**9), "world"),
                       PoseT(Point(x, 2.0, 0.3), Quat(0.0, 0.0, 0.0, 1.0)))
            writer.write(conn, t, store.serialize_cdr(msg, "geometry_msgs/msg/PoseStamped"))
            xs.append((x, t))
    return xs


@pytest.mark.parametrize("storage, speed", [("mcap", "rate"), ("mcap", "fast"), ("sqlite3", "rate")])
def test_replay_accepts_a_bag_written_by_another_tool(processes, ros, tmp_path, storage, speed):
    bag = tmp_path / "foreign"
    xs = _foreign_bag(bag, storage)
    got = []
    ros.node.create_subscription(PoseStamped, "/scripted/pose",
                                 lambda m: got.append((time.monotonic(), m)), RELIABLE)
    argv = replay_command(bag, rate=2.0, wait_for_subscribers=20.0) if speed == "rate" else \
        replay_command(bag, fast=True, wait_for_subscribers=20.0)
    proc = processes.start(argv + ["--delay", "0.2"], name="replay")
    ros.spin_until(lambda: len(got) == len(xs) or not proc.alive() and len(got) >= len(xs), 20.0, "the poses")
    ros.spin_for(0.2)
    proc.popen.wait(timeout=10)
    assert proc.popen.returncode == 0, proc.output()
    assert [m.pose.position.x for _, m in got] == pytest.approx([x for x, _ in xs])
    assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in got] == [t for _, t in xs]
    assert all(m.header.frame_id == "world" for _, m in got)
    elapsed = got[-1][0] - got[0][0]
    if speed == "rate":  # 1.0 s recorded, twice as fast
        assert 0.4 <= elapsed <= 0.8, elapsed
    else:
        assert elapsed < 0.25, elapsed


def test_replay_refuses_an_unreadable_bag_with_one_line(processes, tmp_path):
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "bad.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 7)
    proc = processes.start(replay_command(tmp_path / "bad"), name="replay")
    proc.popen.wait(timeout=20)
    lines = [ln for ln in proc.output().splitlines() if ln.strip()]
    assert proc.popen.returncode == 2 and len(lines) == 1 and lines[0].startswith("replay: error:"), lines
