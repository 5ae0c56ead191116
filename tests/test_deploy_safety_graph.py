"""Graph tests of the deploy node's safety stops (`ros2 run pripg_deploy_node go2`) against poses
published by the test and a listener on /api/sport/request: stale pose, NaN/inf and jump
rejection, geofence, goal reached. Helpers in test_deploy_graph.py."""

from __future__ import annotations

import json
import math
import time

import pytest
from test_deploy_graph import Rig, deploy, is_move, is_stop
from test_deploy_graph import policy as policy  # noqa: F401 (the fixture)


@pytest.mark.parametrize("trigger", ["auto", "timer", "pose"])
def test_stale_pose_stops_within_one_cycle_and_stays_stopped_until_fresh_poses(processes, ros, policy,
                                                                               trigger):
    rig = Rig(ros)
    proc = deploy(processes, policy, "--pose-timeout", "0.1", "--trigger", trigger,
                  "--status-period", "0.2")
    rig.wait_ready(proc)
    rig.moves_until_running()
    t_last = rig.stream(1.0, 0.0)
    # auto follows the 50 Hz stream (a multiple of the 50 Hz control rate) once it has measured it
    assert rig.status[-1]["trigger"] == ("timer" if trigger == "timer" else "pose"), rig.status[-1]
    assert rig.status[-1]["pose_rate_hz"] == pytest.approx(50.0, rel=0.1)
    ros.spin_for(1.2)  # no poses: stale
    after = [(t, m) for t, m in rig.commands if t > t_last]
    stops = [t for t, m in after if is_stop(m)]
    assert stops, f"no StopMove after the poses stopped: {proc.output()[-1500:]}"
    # timeout 0.1 s + one 20 ms cycle, plus scheduling slack on a shared machine
    assert stops[0] - t_last < 0.1 + 0.02 + 0.06, stops[0] - t_last
    assert not any(is_move(m) for t, m in after if t >= stops[0]), "moved while the pose was stale"
    # 50 Hz in both triggers (the test publishes poses at 50 Hz): the median interval between
    # Moves, not their count. On a loaded machine a stall of this process's pose stream makes
    # the node stop for stale poses (correctly), and a stall of the node drops timer ticks;
    # either leaves a gap (a CI run counted 34.7 Moves/s), neither changes the cycle's period
    moves = [t for t, m in rig.commands if is_move(m) and t < t_last]
    assert len(moves) > 25, len(moves)
    gaps = sorted(b - a for a, b in zip(moves, moves[1:]))
    median = gaps[len(gaps) // 2]
    assert 1 / 60 < median < 1 / 40, (median, gaps)
    n = len(rig.commands)
    rig.stream(0.5, 0.0)
    assert any(is_move(m) for _, m in rig.commands[n:]), "did not resume with fresh poses"
    assert proc.alive()


@pytest.mark.parametrize("bad", ["nan", "inf", "jump", "frame"])
def test_rejected_poses_do_not_drive_the_robot(processes, ros, policy, bad):
    rig = Rig(ros)
    proc = deploy(processes, policy, "--status-period", "0.25", "--pose-frame", "world")
    rig.wait_ready(proc)
    rig.moves_until_running()
    value = {"nan": math.nan, "inf": math.inf, "jump": 1.0, "frame": 0.0}[bad]
    if bad == "frame":
        rig.frame_id = "mocap_y_up"  # good numbers in a frame the node was not told to expect
    t_bad = time.monotonic()
    rig.stream(1.0, value)  # bad poses keep coming at 50 Hz
    after = [(t, m) for t, m in rig.commands if t > t_bad]
    stops = [t for t, m in after if is_stop(m)]
    assert stops, "no StopMove while only bad poses arrive"
    assert not any(is_move(m) for t, m in after if t >= stops[0])
    ros.spin_until(lambda: rig.status and rig.status[-1]["state"] == "stale", 3.0, "stale status")
    reason = {"jump": "jump", "frame": "frame"}.get(bad, "nonfinite")
    assert rig.status[-1]["poses_rejected"][reason] > 10
    assert rig.status[-1]["pose"][0] == pytest.approx(0.0)  # the last good pose
    assert proc.alive()


def test_geofence_breach_stops_and_exits(processes, ros, policy):
    rig = Rig(ros)
    proc = deploy(processes, policy, "--geofence", "-2.2", "2.0", "-2.0", "3.5")
    rig.wait_ready(proc)
    rig.moves_until_running(x=1.8)
    k0 = rig.k
    rc = rig.wait_exit(proc, x=lambda k: 1.8 + 0.01 * (k - k0))  # walks out through x = 2.0
    assert rc == 3, proc.output()[-1500:]
    assert is_stop(rig.commands[-1][1])
    assert "geofence" in proc.output()


def test_goal_reached_stops_and_exits_zero(processes, ros, policy):
    rig = Rig(ros)
    proc = deploy(processes, policy, "--goal", "0.0", "2.8")
    rig.wait_ready(proc)
    rig.moves_until_running(y=2.2)
    k0 = rig.k
    rc = rig.wait_exit(proc, x=0.0, y=lambda k: 2.2 + 0.01 * (k - k0))  # into the goal disc
    assert rc == 0, proc.output()[-1500:]
    moves = [m for _, m in rig.commands if is_move(m)]
    assert moves and json.loads(moves[-1].parameter)["x"] > 0.05  # it was driving forward
    assert is_stop(rig.commands[-1][1])


