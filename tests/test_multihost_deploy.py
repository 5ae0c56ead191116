"""The deploy graph across three network-namespace hosts, with link faults, observed at the robot.

    mocap host:   mocap_stream.py, PoseStamped at 100 Hz (a robot standing at (0, -1.2), so every
                  RUN cycle of the trained policy is a Move)
    control host: `ros2 run pripg_deploy_node go2 --policy tests/data/trained_policy.pt`
                  (with its stop guard), a wire log of its status, and a packet observer of the
                  poses reaching the host (a second DDS reader there would double the pose
                  traffic on the link, and on a throttled one take the node's share)
    robot host:   `ros2 run pripg_sim_node go2_standin --backend kinematic` (the Go2: it executes
                  every request that arrives, standing from the start, and stops by itself 0.5 s after the last
                  Move: --move-timeout 0.5, half its default hold) and
                  a wire log of what it received (/go2_standin/requests) and did (/go2_standin/state)

Each host reaches the others only through its veth link to the bridge (netns), so a
fault is a real one: a link down drops every packet, a tbf qdisc rate-limits what a host sends.
Every process shares this machine's clock: a request's age on arrival is its receive time minus
the send time in its id (command.request_id: microseconds of time.time() * 1000 + a counter).
"""

from __future__ import annotations

import math
import signal
import time
from pathlib import Path

import pytest
from netns_fixture import HostProcesses, read_log, wait_for

from pripg_core import topics
from pripg_ros import qos

pytestmark = pytest.mark.graph

POLICY = Path(__file__).resolve().parent / "data" / "trained_policy.pt"
MOVE, STOP = 1008, 1003
REQUESTS, STATE = "/go2_standin/requests", "/go2_standin/state"
STATUS = "/" + topics.DEPLOY_STATUS
MOVE_TIMEOUT = 0.5  # the stand-in's own command timeout (--move-timeout)


def sent_time(request_id: int) -> float:
    """time.time() at which the deploy node made the request (command.request_id)."""
    return (request_id // 1000) / 1e6


class DeployLan:
    """The three hosts and their processes; the logs as lists of rows."""

    def __init__(self, lan_factory, processes, tmp_path: Path, *node_args: str) -> None:
        self.lan = lan_factory(["mocap", "control", "robot"])
        self.hosts = HostProcesses(self.lan, processes)
        self.robot_log, self.control_log = tmp_path / "robot.jsonl", tmp_path / "control.jsonl"
        self.pose_log = tmp_path / "poses.jsonl"
        self.robot = self.hosts.ros2_run("robot", "pripg_sim_node", "go2_standin", "--backend", "kinematic",
                                         "--standing", "--move-timeout", str(MOVE_TIMEOUT), "--empty-arena",
                                         "--pose-topic", "/go2_standin/true_pose")
        self.hosts.wire_log("robot", self.robot_log, f"{REQUESTS}:json", f"{STATE}:json")
        self.mocap = self.hosts.helper("mocap", "mocap_stream.py", "--rate", "100")
        self.hosts.wire_log("control", self.control_log, f"{STATUS}:json")
        self.hosts.pose_packets("control", self.pose_log, self.lan["mocap"].address)
        self.node = self.hosts.ros2_run("control", "pripg_deploy_node", "go2", "--policy", str(POLICY),
                                        "--status-period", "0.25", *node_args)

    def requests(self) -> list[dict]:
        """What reached the robot: {"t": receive time, "api_id", "id", "sent", "age"}."""
        rows = []
        for r in read_log(self.robot_log, REQUESTS):
            d = r["data"]
            rows.append({"t": r["t"], "api_id": d["api_id"], "id": d["id"], "sent": sent_time(d["id"]),
                         "age": r["t"] - sent_time(d["id"])})
        return rows

    def states(self) -> list[dict]:
        return [{"t": r["t"], **r["data"]} for r in read_log(self.robot_log, STATE)]

    def poses(self) -> list[dict]:
        """Poses as the control host received them: {"t": arrival, "stamp": mocap publish time}."""
        return read_log(self.pose_log)

    def status(self) -> list[dict]:
        return [{"t": r["t"], **r["data"]} for r in read_log(self.control_log, STATUS)]

    def wait_moving(self, moves: int = 25, timeout: float = 45.0) -> None:
        wait_for(lambda: sum(r["api_id"] == MOVE for r in self.requests()) >= moves, timeout,
                 f"{moves} Moves at the robot", self.node, self.robot, self.mocap)


@pytest.fixture
def deploy_lan(lan_factory, processes, tmp_path) -> DeployLan:
    rig = DeployLan(lan_factory, processes, tmp_path)
    rig.wait_moving()
    return rig


def test_command_qos_keeps_only_fresh_commands():
    assert topics.COMMAND.depth == 1 and topics.COMMAND.lifespan_s == pytest.approx(0.1)
    profile = qos.profile(topics.COMMAND)
    assert profile.depth == 1 and profile.lifespan.nanoseconds == 100_000_000
    assert qos.profile(topics.BATCH).lifespan.nanoseconds == 0  # no lifespan: kept forever
    with pytest.raises(ValueError, match="lifespan_s"):
        topics.QosSpec(lifespan_s=0.0)


def test_mocap_link_down_stops_the_robot_and_moves_only_on_fresh_poses(deploy_lan):
    rig = deploy_lan
    t_down = rig.lan["mocap"].link_down()
    time.sleep(1.0)
    t_up = rig.lan["mocap"].link_up()
    wait_for(lambda: any(p["t"] > t_up for p in rig.poses()), 10.0, "poses after the link is back")
    time.sleep(1.0)
    poses, requests = rig.poses(), rig.requests()
    last_pose = max(p["t"] for p in poses if p["t"] < t_up)  # the last before the outage
    assert last_pose < t_down + 0.02, "poses arrived while the mocap link was down"
    fresh = min((p for p in poses if p["t"] > t_up), key=lambda p: p["t"])
    stop = min((r for r in requests if r["t"] > last_pose and r["api_id"] == STOP), key=lambda r: r["t"])
    # StopMove within 120 ms of the last pose: the node's 100 ms pose deadline, then the link
    assert stop["t"] - last_pose < 0.120, f"StopMove {1e3 * (stop['t'] - last_pose):.0f} ms after the last pose"
    between = [r for r in requests if stop["t"] <= r["t"] < fresh["t"]]
    assert between and all(r["api_id"] == STOP for r in between), "a Move while the poses were stale"
    moves_after = [r for r in requests if r["t"] > stop["t"] and r["api_id"] == MOVE]
    assert len(moves_after) > 10, "no Moves after the poses came back"
    # every later Move was computed from a fresh pose: made after that pose was published
    assert min(r["sent"] for r in moves_after) >= fresh["stamp"]
    stale = [s for s in rig.status() if t_down + 0.3 < s["t"] < t_up]
    assert stale and all(s["state"] == "stale" for s in stale), stale[-1:]
    print(f"observed: StopMove {1e3 * (stop['t'] - last_pose):.0f} ms after the last pose, {len(between)} "
          f"StopMove(s) and no Move while stale, first Move {1e3 * (moves_after[0]['t'] - fresh['t']):.0f} ms "
          f"after the first fresh pose")


def test_robot_link_down_stops_by_its_own_timeout_and_gets_no_stale_command(deploy_lan):
    rig = deploy_lan
    t_down = rig.lan["robot"].link_down()
    time.sleep(1.0)
    t_up = rig.lan["robot"].link_up()
    wait_for(lambda: any(r["t"] > t_up + 1.0 for r in rig.requests()), 10.0, "requests after the link is back")
    requests, states = rig.requests(), rig.states()
    last_move = max(r["t"] for r in requests if r["t"] < t_up and r["api_id"] == MOVE)
    assert last_move < t_down + 0.03, "requests arrived while the robot link was down"
    # the stand-in's own timeout: no command once 0.5 s have passed since the last Move (the
    # state is sampled at 10 Hz)
    halted = [s for s in states if last_move + MOVE_TIMEOUT + 0.1 < s["t"] < t_up]
    assert len(halted) >= 2 and all(s["command"] == [0.0, 0.0, 0.0] for s in halted), halted
    moving = [s for s in states if last_move < s["t"] < last_move + MOVE_TIMEOUT - 0.1]
    assert moving and all(s["command"] != [0.0, 0.0, 0.0] for s in moving), "stopped before its timeout"
    after = [r for r in requests if r["t"] > t_up]
    ages = [r["age"] for r in after]
    assert len(after) > 30 and sum(r["api_id"] == MOVE for r in after) > 30
    assert max(ages) < 0.100, f"{sum(a >= 0.1 for a in ages)} commands older than 100 ms, " \
        f"the oldest {1e3 * max(ages):.0f} ms"
    zero = min(s["t"] for s in states if s["t"] > last_move and s["command"] == [0.0, 0.0, 0.0])
    print(f"observed: halted {1e3 * (zero - last_move):.0f} ms after the last Move "
          f"(state at 10 Hz), first request {1e3 * (after[0]['t'] - t_up):.0f} ms after the link came back, "
          f"{len(after)} requests after it, the oldest {1e3 * max(ages):.1f} ms")


def test_control_host_killed_at_once_the_robot_stops_by_its_own_timeout(deploy_lan):
    rig = deploy_lan
    killed = rig.lan["control"].kill_all(signal.SIGKILL)
    t_kill = time.time()
    assert len(killed) >= 3  # the node, its stop guard, the wire log
    time.sleep(MOVE_TIMEOUT + 1.5)
    requests, states = rig.requests(), rig.states()
    assert not [r for r in requests if r["t"] > t_kill + 0.05], "a request after the kill"
    last_move = max(r["t"] for r in requests if r["api_id"] == MOVE)
    halted = [s for s in states if s["t"] > last_move + MOVE_TIMEOUT + 0.1]
    assert len(halted) >= 5 and all(s["command"] == [0.0, 0.0, 0.0] for s in halted), halted
    # then it comes to rest (the velocity lag of the kinematic Go2 decays within ~1 s)
    assert math.hypot(halted[-1]["x"] - halted[-4]["x"], halted[-1]["y"] - halted[-4]["y"]) < 0.005
    zero = min(s["t"] for s in states if s["t"] > last_move and s["command"] == [0.0, 0.0, 0.0])
    print(f"observed: {len(killed)} processes killed, last Move {1e3 * (t_kill - last_move):.0f} ms before the "
          f"kill, command zero {1e3 * (zero - last_move):.0f} ms after it (state at 10 Hz)")


def _window(rows: list[dict], t0: float, t1: float) -> list[dict]:
    return [r for r in rows if t0 <= r["t"] < t1]


def test_throttled_mocap_link_status_tells_the_pose_rate_and_age_and_the_node_stops_on_stale(deploy_lan):
    """pose_arrivals_hz is the rate the poses arrive at. pose_rate_hz is the trigger's estimate
    of the mocap's frame rate, from the middle of the arrival intervals: where poses arrive in
    bursts it hides the drops (with a second pose reader on the control host, every pose went
    through the bucket twice: 100.3 Hz reported, 36 poses/s arriving)."""
    rig = deploy_lan
    # moderate: fewer poses get through (the bucket drops the rest), the node keeps running
    rig.lan["mocap"].throttle(rate_kbit=64, burst_bytes=600, latency_ms=20)
    t0 = time.time()
    time.sleep(2.5)
    t1 = time.time()
    # hard: a few poses a second, gaps longer than the 100 ms pose timeout
    rig.lan["mocap"].throttle(rate_kbit=6, burst_bytes=400, latency_ms=20)
    time.sleep(3.0)
    t2 = time.time()
    rig.lan["mocap"].unthrottle()
    time.sleep(0.5)
    poses, status, requests = rig.poses(), rig.status(), rig.requests()
    arrivals = [p["t"] for p in poses]
    for a, b, what in ((t0 + 1.0, t1, "moderate"), (t1 + 1.5, t2, "hard")):
        measured = len(_window(poses, a, b)) / (b - a)
        reports = _window(status, a + 0.5, b)
        assert reports, f"{what}: no status"
        assert measured < 60.0, f"{what}: the throttle let {measured:.0f} poses/s through"
        # each status counts the poses since the one before: compare over the same span, the
        # rates weighted by their intervals (a few poses a second arrive in bursts, so windows
        # a quarter second apart can differ by half the count)
        start = max(s["t"] for s in status if s["t"] < reports[0]["t"])
        span = reports[-1]["t"] - start
        times = [start] + [s["t"] for s in reports]
        reported = sum(s["pose_arrivals_hz"] * (t - t_prev)
                       for s, t_prev, t in zip(reports, times, times[1:])) / span
        arrived = len([t for t in arrivals if start < t <= reports[-1]["t"]]) / span
        # one pose either side of a status may fall in the neighbouring interval
        assert reported == pytest.approx(arrived, rel=0.2, abs=1.5 / span), (what, reported, arrived, measured)
        print(f"observed ({what}): {measured:.1f} poses/s arrived, status pose_arrivals_hz {reported:.1f}, "
              f"pose_rate_hz {[s['pose_rate_hz'] for s in reports][-3:]}")
        for s in reports:  # the age is that of a pose that arrived, and no later one was missed
            last = s["t"] - 1e-3 * s["pose_age_ms"]  # the arrival the status speaks of
            assert any(abs(t - last) < 0.015 for t in arrivals), (what, s)
            # (a pose in the last 10 ms before the status came may have arrived after it was made)
            assert not [t for t in arrivals if last + 0.015 < t < s["t"] - 0.010], (what, s)
    hard = _window(requests, t1 + 1.5, t2)
    assert any(r["api_id"] == STOP for r in hard), "no StopMove while the poses were stale"
    for r in hard:  # no Move made more than one cycle past the 100 ms pose timeout
        if r["api_id"] == MOVE:
            newest = max(t for t in arrivals if t <= r["sent"] + 0.005)
            assert r["sent"] - newest < 0.125, f"a Move {1e3 * (r['sent'] - newest):.0f} ms after the last pose"
    assert [s["state"] for s in _window(status, t1 + 1.5, t2)].count("stale") >= 2
