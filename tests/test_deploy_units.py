"""ROS-free unit tests of the deployment library: policy loading, pose input, safety, command."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from pripg_deploy_node.command import (
    API_ID_MOVE,
    API_ID_STOP_MOVE,
    CommandConfig,
    CommandShaper,
    fill_sport_request,
    fill_twist,
    parse_sport_request,
)
from pripg_deploy_node.demo_policy import goal_seeking_actor, write_demo_policy
from pripg_deploy_node.policy import PolicyLoadError, PolicySpec, load_deploy_policy
from pripg_deploy_node.pose_input import PlanarPose, PoseConfig, observation, planar_pose
from pripg_deploy_node.safety import Decision, SafetyConfig, SafetyMonitor
from pripg_deploy_node.trigger import CycleTrigger, TriggerConfig
from pripg_learner_node.modules.networks import SquashedGaussianActor
from pripg_learner_node.modules.policy_file import save_policy


# ------------------------------------------------------------------------------ policy
@pytest.fixture
def good_policy(tmp_path):
    path = tmp_path / "policy.pt"
    write_demo_policy(path)
    return path


def test_policy_is_deterministic_scaled_tanh_of_the_mean(tmp_path):
    torch.manual_seed(3)
    actor = SquashedGaussianActor(4, 2, [-0.7, -0.5], [0.7, 0.5], (256, 256))
    path = tmp_path / "p.pt"
    save_policy(path, actor, {"algo": "p2p_sac", "env_steps": 1, "config": {}})
    policy = load_deploy_policy(path)
    s = np.array([0.3, -1.0, 0.0, 2.8])
    with torch.no_grad():
        mu, _ = actor(torch.tensor(s, dtype=torch.float32)[None])
    expected = (torch.tanh(mu)[0] * torch.tensor([0.7, 0.5])).numpy()
    np.testing.assert_allclose(policy(s), expected, atol=1e-6)
    np.testing.assert_array_equal(policy(s), policy(s))
    assert policy.backend == "numpy"  # the fast path reproduces torch (checked on load)
    with pytest.raises(ValueError):
        policy(np.array([np.nan, 0, 0, 2.8]))
    with pytest.raises(ValueError):
        policy(np.zeros(3))


@pytest.mark.parametrize("activation", ["tanh", "elu"])
def test_numpy_forward_matches_torch_for_other_activations(tmp_path, activation):
    torch.manual_seed(4)
    actor = SquashedGaussianActor(4, 2, [-0.7, -0.7], [0.7, 0.7], (32, 16, 8), activation)
    path = tmp_path / "p.pt"
    save_policy(path, actor, {"algo": "sac", "env_steps": 0, "config": {},
                              "hidden_sizes": [32, 16, 8], "activation": activation})
    policy = load_deploy_policy(path)
    assert policy.backend == "numpy"
    for s in np.random.default_rng(1).normal(0, 3, (50, 4)):
        np.testing.assert_allclose(policy(s), policy._torch(s), atol=1e-6)


def test_goal_seeking_test_policy_points_at_the_goal(good_policy):
    policy = load_deploy_policy(good_policy)
    goal = np.array([0.0, 2.8])
    for p in ([0.0, 1.0], [1.5, 2.0], [-1.0, 3.2]):
        u = policy(np.array([*p, *goal]))
        # body frame at heading +90 deg: world velocity = R(90 deg) u = (-u_y, u_x)
        world = np.array([-u[1], u[0]])
        d = goal - np.array(p)
        assert world @ d / (np.linalg.norm(world) * np.linalg.norm(d)) > 0.95  # per-axis tanh bends it
        assert np.all(np.abs(u) <= 0.7)


def _save_raw(path, **override):
    actor = goal_seeking_actor(hidden_sizes=(8, 8))
    payload = {"format": "pripg-policy-v1", "actor": actor.state_dict(), "obs_dim": 4,
               "action_dim": 2, "action_low": [-0.7, -0.7], "action_high": [0.7, 0.7],
               "hidden_sizes": [8, 8], "activation": "relu", "algo": "x", "env_steps": 0,
               "config": {}}
    payload.update(override)
    torch.save(payload, path)
    return path


def test_loading_errors_are_one_line(tmp_path):
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"\x80\x02not a torch file")
    truncated = tmp_path / "trunc.pt"
    write_demo_policy(truncated)
    truncated.write_bytes(truncated.read_bytes()[:300])
    bad_actor = SquashedGaussianActor(6, 2, [-0.7, -0.7], [0.7, 0.7], (8, 8))
    cases = {
        "missing": tmp_path / "nope.pt",
        "corrupt": corrupt,
        "truncated": truncated,
        "wrong obs dim": _save_raw(tmp_path / "obs.pt", obs_dim=6, actor=bad_actor.state_dict()),
        "wrong action dim": _save_raw(tmp_path / "act.pt", action_dim=3, action_low=[-0.7] * 3,
                                      action_high=[0.7] * 3),
        "bounds too wide": _save_raw(tmp_path / "wide.pt", action_low=[-5.0, -5.0], action_high=[5.0, 5.0]),
        "bounds disagree with buffers": _save_raw(tmp_path / "buf.pt", action_low=[-0.5, -0.5],
                                                  action_high=[0.5, 0.5]),
        "nan bounds": _save_raw(tmp_path / "nanb.pt", action_low=[float("nan"), -0.7]),
        "wrong format": _save_raw(tmp_path / "fmt.pt", format="something-else"),
    }
    nan_actor = goal_seeking_actor(hidden_sizes=(8, 8))
    with torch.no_grad():
        nan_actor.mean.weight[0, 0] = float("nan")
    cases["nan weights"] = _save_raw(tmp_path / "nanw.pt", actor=nan_actor.state_dict())
    for what, path in cases.items():
        with pytest.raises(PolicyLoadError) as err:
            load_deploy_policy(path)
        msg = str(err.value)
        assert msg and "\n" not in msg, (what, msg)


def test_untrusted_pickle_is_not_executed(tmp_path):
    import pickle

    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    path = tmp_path / "evil.pt"
    torch.save({"format": "pripg-policy-v1", "x": Evil()}, path, pickle_module=pickle)
    with pytest.raises(PolicyLoadError):
        load_deploy_policy(path)
    assert not marker.exists()


def test_a_file_that_is_not_a_checkpoint_gets_no_unsafe_advice(tmp_path):
    """torch's own error for such a file suggests weights_only=False, which would run the
    file's code: the error names the file and the reason only."""
    import pickle

    plain = tmp_path / "plain.pkl"
    plain.write_bytes(pickle.dumps({"format": "pripg-policy-v1"}))
    objects = tmp_path / "objects.pt"
    torch.save({"format": "pripg-policy-v1", "x": _Unsafe()}, objects, pickle_module=pickle)
    text = tmp_path / "notes.txt"
    text.write_text("hello\n")
    for path, reason in ((plain, "not a torch.save archive"), (objects, "objects other than tensors"),
                         (text, "not a torch.save archive")):
        with pytest.raises(PolicyLoadError) as err:
            load_deploy_policy(path)
        msg = str(err.value)
        assert msg.startswith(f"{path} is not a PriPG-RL checkpoint (") and reason in msg, msg
        assert "weights_only" not in msg and "\n" not in msg, msg


class _Unsafe:
    def __reduce__(self):
        return (print, ("unpickled",))


def test_spec_dimensions_are_checked(good_policy):
    with pytest.raises(PolicyLoadError, match="obs_dim"):
        load_deploy_policy(good_policy, PolicySpec(obs_dim=5))
    with pytest.raises(PolicyLoadError, match="exceed"):
        load_deploy_policy(good_policy, PolicySpec(max_abs_action=0.5))


# ------------------------------------------------------------------------------ pose input
def _quat_z(yaw):
    return (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))


def test_z_up_pose_gives_position_and_yaw():
    for yaw in (-3.0, -1.0, 0.0, 0.5, math.pi / 2, 3.0):
        p = planar_pose((1.0, 2.0, 0.3), _quat_z(yaw))
        assert (p.x, p.y) == (1.0, 2.0)
        assert p.yaw == pytest.approx(yaw, abs=1e-9)
    # an unnormalized quaternion is normalized; pitch/roll do not change the heading much
    p = planar_pose((0, 0, 0), tuple(3.0 * v for v in _quat_z(0.7)))
    assert p.yaw == pytest.approx(0.7)
    np.testing.assert_array_equal(observation(p, (0.0, 2.8)), [0.0, 0.0, 0.0, 2.8])


def test_y_up_motive_pose_is_turned_into_the_arena_frame():
    # Motive Y-up: arena (x, y, z) is Motive (x, z, -y); a turn by yaw about arena z is a turn
    # about Motive's +y axis.
    for yaw in (-2.0, 0.0, 0.4, math.pi / 2):
        q_motive = (0.0, math.sin(yaw / 2), 0.0, math.cos(yaw / 2))
        p = planar_pose((1.0, 0.3, -2.0), q_motive, PoseConfig(up_axis="y"))
        assert (p.x, p.y) == pytest.approx((1.0, 2.0))
        assert p.yaw == pytest.approx(yaw, abs=1e-9)
    with pytest.raises(ValueError):
        PoseConfig(up_axis="x")


def test_standin_y_up_output_round_trips_through_pose_input():
    from pripg_sim_node.go2_standin_node import to_y_up

    for yaw in (-2.5, 0.3, math.pi / 2):
        pos = np.array([0.7, -1.1, 0.3])
        quat_wxyz = np.array([math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)])
        p_y, q_y = to_y_up(pos, quat_wxyz)
        p = planar_pose(tuple(p_y), (q_y[1], q_y[2], q_y[3], q_y[0]), PoseConfig(up_axis="y"))
        assert (p.x, p.y, p.yaw) == pytest.approx((0.7, -1.1, yaw))


def test_origin_and_yaw_offset_move_the_mocap_pose_into_the_arena():
    cfg = PoseConfig(origin=(0.5, -1.0), yaw_offset=-0.25)
    p = planar_pose((1.0, 2.0, 0.3), _quat_z(math.pi / 2 + 0.25), cfg)
    assert (p.x, p.y, p.yaw) == pytest.approx((1.5, 1.0, math.pi / 2))
    assert planar_pose((0, 0, 0), _quat_z(3.0), PoseConfig(yaw_offset=0.5)).yaw == \
        pytest.approx(3.5 - 2 * math.pi)  # wrapped
    for bad in ({"origin": (math.nan, 0.0)}, {"origin": (1.0,)}, {"yaw_offset": math.inf}):
        with pytest.raises(ValueError):
            PoseConfig(**bad)


def test_nonfinite_or_zero_quaternion_makes_a_nonfinite_pose():
    assert not planar_pose((math.nan, 0, 0), _quat_z(0)).finite()
    assert not planar_pose((0, math.inf, 0), _quat_z(0)).finite()
    assert not planar_pose((0, 0, 0), (0.0, 0.0, 0.0, 0.0)).finite()
    assert not planar_pose((0, 0, 0), (0.0, math.nan, 0.0, 1.0)).finite()


# ------------------------------------------------------------------------------ safety
def _pose(x, y, yaw=math.pi / 2):
    return PlanarPose(x, y, yaw)


def test_stale_pose_stops_and_fresh_pose_resumes():
    m = SafetyMonitor(SafetyConfig(pose_timeout=0.1))
    assert m.decide(0.0) is Decision.WAIT
    assert m.offer(_pose(0, 0), 1.0) is None
    assert m.decide(1.05) is Decision.RUN
    assert m.decide(1.0999) is Decision.RUN
    assert m.decide(1.101) is Decision.STOP_STALE
    assert m.decide(5.0) is Decision.STOP_STALE
    assert m.offer(_pose(0.01, 0), 5.0) is None
    assert m.decide(5.01) is Decision.RUN


def test_nonfinite_jump_and_repeated_stamp_are_rejected():
    m = SafetyMonitor(SafetyConfig(max_jump=0.25, max_speed=2.0, max_gap=0.5))
    assert m.offer(_pose(0, 0), 0.0, stamp=10.0) is None
    assert m.offer(_pose(math.nan, 0), 0.01, stamp=10.01) == "nonfinite"
    assert m.offer(_pose(0, 0, math.inf), 0.01, stamp=10.01) == "nonfinite"
    assert m.offer(_pose(1.0, 0), 0.01, stamp=10.01) == "jump"
    assert m.offer(_pose(0.01, 0), 0.01, stamp=10.0) == "stamp"
    assert m.pose == _pose(0, 0)  # never replaced by a rejected pose
    assert m.offer(_pose(0.2, 0), 0.01, stamp=10.01) is None  # within 0.25 + 2 * 0.01
    assert m.rejected == {"frame": 0, "nonfinite": 2, "jump": 1, "stamp": 1}
    # after a gap a proportionally larger motion is plausible, up to max_gap
    assert m.offer(_pose(1.0, 0), 0.41, stamp=10.4) is None
    assert m.offer(_pose(1.0, 1.3), 10.0, stamp=11.0) == "jump"  # > 0.25 + 2 * 0.5
    assert m.offer(_pose(1.0, 1.2), 10.0, stamp=11.0) is None
    assert m.decide(10.01) is Decision.RUN


def test_pose_in_another_frame_is_rejected_when_a_frame_is_set():
    m = SafetyMonitor(SafetyConfig(pose_frame="world"))
    assert m.offer(_pose(0, 0), 0.0, frame_id="map") == "frame"
    assert m.pose is None and m.rejected["frame"] == 1
    assert m.offer(_pose(0, 0), 0.01, frame_id="world") is None
    assert m.offer(_pose(0, 0.01), 0.02) is None  # no frame given: not checked
    anyframe = SafetyMonitor(SafetyConfig())
    assert anyframe.offer(_pose(0, 0), 0.0, frame_id="map") is None


def test_geofence_and_goal_latch():
    m = SafetyMonitor(SafetyConfig(geofence=(-1, 1, -1, 1), max_jump=10))
    m.offer(_pose(0.5, 0.5), 0.0)
    assert m.decide(0.01) is Decision.RUN
    m.offer(_pose(1.05, 0.5), 0.02)
    assert m.decide(0.03) is Decision.GEOFENCE
    m.offer(_pose(0.5, 0.5), 0.04)
    assert m.decide(0.05) is Decision.GEOFENCE  # latched
    g = SafetyMonitor(SafetyConfig(goal=(0.0, 2.8), goal_radius=0.3))
    g.offer(_pose(0.0, 2.49), 0.0)
    assert g.decide(0.0) is Decision.RUN
    g.offer(_pose(0.0, 2.51), 0.01)
    assert g.decide(0.01) is Decision.GOAL and g.decide(10.0) is Decision.GOAL
    assert Decision.GOAL.stops and Decision.GOAL.terminal and not Decision.STOP_STALE.terminal
    with pytest.raises(ValueError):
        SafetyConfig(geofence=(1, -1, 0, 1))
    with pytest.raises(ValueError):
        SafetyConfig(pose_timeout=0)


# ------------------------------------------------------------------------------ trigger
def _run_trigger(mode, pose_hz, seconds=3.0, rate=50.0, jitter=0.0, pause=(math.inf, math.inf),
                 seed=0):
    """Simulate the node's two event sources (the 1/rate timer at phase 0.0071 s, poses at
    pose_hz with uniform arrival jitter, none in [pause[0], pause[1])) through a CycleTrigger:
    the cycle times, and on which source each ran."""
    rng = np.random.default_rng(seed)
    trig = CycleTrigger(TriggerConfig(mode=mode, rate=rate))
    events = [(0.0071 + k / rate, "timer") for k in range(int(seconds * rate))]
    events += [(k / pose_hz + rng.uniform(0, jitter), "pose") for k in range(int(seconds * pose_hz))
               if not pause[0] <= k / pose_hz < pause[1]]
    cycles = []
    for t, source in sorted(events):
        if (trig.on_pose(t) if source == "pose" else trig.on_timer(t)):
            trig.cycle(t)
            cycles.append((t, source))
    return trig, cycles


@pytest.mark.parametrize("pose_hz", [50.0, 100.0, 200.0])
def test_auto_trigger_follows_a_stream_that_is_a_multiple_of_the_rate(pose_hz):
    trig, cycles = _run_trigger("auto", pose_hz, jitter=0.002)
    assert trig.current == "pose" and trig.pose_rate() == pytest.approx(pose_hz, rel=0.01)
    late = [(t, s) for t, s in cycles if t > 1.0]
    assert all(s == "pose" for _, s in late)  # every cycle at a pose arrival, no wait
    intervals = np.diff([t for t, _ in late])
    assert np.all(np.abs(intervals - 0.02) <= 0.0021)  # 50 Hz, jitter = the stream's own
    first = [s for t, s in cycles if t < 24 / pose_hz]
    assert first and set(first) == {"timer"}  # until 25 poses tell the rate, the timer runs


@pytest.mark.parametrize("pose_hz", [120.0, 240.0, 30.0])
def test_auto_trigger_stays_on_the_timer_for_other_mocap_rates(pose_hz):
    trig, cycles = _run_trigger("auto", pose_hz)
    assert trig.current == "timer" and all(s == "timer" for _, s in cycles)
    assert np.allclose(np.diff([t for t, _ in cycles]), 0.02)
    # explicit pose trigger on 120 Hz: every second pose or so, i.e. 60 Hz, as documented
    _, pose_cycles = _run_trigger("pose", 120.0)
    assert len(pose_cycles) / 3.0 == pytest.approx(60.0, abs=1.5)


def test_trigger_hysteresis_and_a_stopped_stream_return_to_the_timer():
    trig = CycleTrigger(TriggerConfig(mode="auto", rate=50.0))
    for k in range(60):
        trig.on_pose(k * 0.01)  # 100 Hz
    assert trig.following
    for k in range(60, 120):  # 103 Hz: 3 % off, inside leave_tol, outside follow_tol
        trig.on_pose(0.6 + (k - 60) / 103.0)
    assert trig.following
    # a 90 ms stall of the node, after which the 3 poses its sensor-data queue kept come in a
    # burst (6 were dropped), does not stop the following (a plain mean rate would)
    for k in range(3):
        trig.on_pose(0.6 + 60 / 103.0 + 0.09 + 1e-4 * k)
    assert trig.following and trig.pose_rate() == pytest.approx(103.0, rel=0.02)
    # a stream whose intervals alternate 7 / 13 ms (a publisher sharing its thread) is 100 Hz
    uneven = CycleTrigger(TriggerConfig(mode="auto", rate=50.0))
    t = 0.0
    for k in range(60):
        t += 0.007 if k % 2 else 0.013
        uneven.on_pose(t)
    assert uneven.following and uneven.pose_rate() == pytest.approx(100.0, rel=0.01)
    fresh = CycleTrigger(TriggerConfig(mode="auto", rate=50.0))
    for k in range(60):
        fresh.on_pose(k / 103.0)
    assert not fresh.following
    # the stream stops: the timer takes over within the gap, and still runs every cycle
    trig2, cycles = _run_trigger("auto", 100.0, seconds=3.0, pause=(2.0, math.inf))
    assert trig2.current == "timer"
    after = [t for t, s in cycles if t > 2.0]
    assert after and after[0] < 2.0 + 0.1 + 0.02 + 1e-9
    assert np.allclose(np.diff(after), 0.02)
    # ... and the cycles follow the stream again once it is back, in both modes
    for mode in ("auto", "pose"):
        trig3, cycles = _run_trigger(mode, 100.0, seconds=4.0, pause=(1.0, 2.0))
        assert trig3.current == "pose"
        assert {s for t, s in cycles if 1.2 < t < 2.0} == {"timer"}
        assert {s for t, s in cycles if t > 2.6} == {"pose"}
    # explicit modes never switch
    assert _run_trigger("pose", 120.0, pause=(1.0, math.inf))[0].current == "pose"
    assert _run_trigger("timer", 100.0)[0].current == "timer"
    with pytest.raises(ValueError):
        CycleTrigger(TriggerConfig(mode="fast"))


# ------------------------------------------------------------------------------ command
def test_clamp_and_smoothing_time_constant():
    shaper = CommandShaper(CommandConfig(max_vx=0.5, smoothing_tau=0.2, yaw_hold_gain=0.0))
    t, cmd = 0.0, None
    for _ in range(10):  # 10 cycles of 20 ms = 0.2 s = one time constant
        t += 0.02
        cmd = shaper(np.array([0.7, 0.0]), math.pi / 2, t)
    assert cmd.vx == pytest.approx(0.5 * (1 - math.exp(-1.0)), rel=1e-6)  # clamped to 0.5, 63 %
    for _ in range(200):
        t += 0.02
        cmd = shaper(np.array([0.7, -0.9]), math.pi / 2, t)
    assert (cmd.vx, cmd.vy) == pytest.approx((0.5, -0.7))
    shaper.reset()
    assert shaper(np.array([0.7, 0.0]), math.pi / 2, t + 0.02).vx < 0.1  # ramps up again
    raw = CommandShaper(CommandConfig(smoothing_tau=0.0, yaw_hold_gain=0.0))
    assert raw(np.array([0.3, -0.2]), math.pi / 2, 0.0).as_tuple() == pytest.approx((0.3, -0.2, 0.0))
    with pytest.raises(ValueError):
        raw(np.array([math.nan, 0.0]), 0.0, 0.0)


def test_yaw_hold_gain_and_wrap():
    c = CommandConfig(smoothing_tau=0.0, yaw_hold_gain=1.5, max_wz=0.6, yaw_ref=math.pi / 2)
    shaper = CommandShaper(c)
    assert shaper(np.zeros(2), math.pi / 2 - 0.2, 0.0).wz == pytest.approx(0.3)
    assert shaper(np.zeros(2), math.pi / 2 + 0.1, 0.0).wz == pytest.approx(-0.15)
    assert shaper(np.zeros(2), math.pi / 2 - 1.0, 0.0).wz == pytest.approx(0.6)  # clipped
    # wrap: ref +170 deg, heading -170 deg -> error -20 deg (turn the short way)
    s2 = CommandShaper(CommandConfig(smoothing_tau=0.0, yaw_ref=math.radians(170)))
    assert s2(np.zeros(2), math.radians(-170), 0.0).wz == pytest.approx(1.5 * math.radians(-20))


def test_heading_compensation_keeps_the_world_velocity():
    from pripg_core.frames import body_to_world

    shaper = CommandShaper(CommandConfig(smoothing_tau=0.0, yaw_hold_gain=0.0))
    u = np.array([0.4, 0.1])
    intended = body_to_world(u, math.pi / 2)
    for yaw in (math.pi / 2, 1.2, 2.0):
        cmd = shaper(u, yaw, 0.0)
        np.testing.assert_allclose(body_to_world([cmd.vx, cmd.vy], yaw), intended, atol=1e-12)
    assert shaper(u, math.pi / 2, 0.0).as_tuple()[:2] == pytest.approx(tuple(u))


def test_sport_requests_and_twist():
    from geometry_msgs.msg import Twist

    from pripg_deploy_node.command import VelocityCommand
    from unitree_api.msg import Request

    move = fill_sport_request(Request(), VelocityCommand(0.3, -0.1, 0.25))
    assert move.header.identity.api_id == API_ID_MOVE == 1008
    assert json.loads(move.parameter) == {"x": 0.3, "y": -0.1, "z": 0.25}
    assert move.header.policy.noreply  # as Unitree's SportClient sends Move
    stop = fill_sport_request(Request(), None)
    assert stop.header.identity.api_id == API_ID_STOP_MOVE == 1003
    assert stop.parameter == "{}" and not stop.header.policy.noreply  # SportClient's StopMove, answered
    assert stop.header.identity.id != move.header.identity.id
    assert not fill_sport_request(Request(), VelocityCommand(0.1, 0.0, 0.0), noreply=False).header.policy.noreply
    assert parse_sport_request(1008, move.parameter).as_tuple() == (0.3, -0.1, 0.25)
    assert parse_sport_request(1003, "{}") is None
    for bad in ((1008, "{"), (1008, '{"x": 1}'), (1008, '{"x": NaN, "y": 0, "z": 0}'), (1001, "")):
        with pytest.raises(ValueError):
            parse_sport_request(*bad)
    t = fill_twist(Twist(), VelocityCommand(0.3, -0.1, 0.25))
    assert (t.linear.x, t.linear.y, t.angular.z) == (0.3, -0.1, 0.25)
    z = fill_twist(Twist(), None)
    assert (z.linear.x, z.linear.y, z.angular.z) == (0.0, 0.0, 0.0)


def test_standin_sport_state_and_kinematic_robot():
    from pripg_sim_node.go2_standin_node import KinematicGo2, SportState

    lying = SportState()
    assert lying.mode == 7 and lying.move_timeout == 1.0  # lies damp, holds a Move 1 s, as the Go2
    assert lying.request(1008, '{"x": 0.4, "y": 0.0, "z": 0.1}', 0.0) == 3  # refused: not standing
    np.testing.assert_allclose(lying.command(0.1), 0.0)
    assert lying.request(1002, "{}", 0.1) == 3  # BalanceStand needs StandUp first
    assert lying.request(1004, "{}", 0.2) == 0 and lying.mode == 6  # StandUp: joints locked standing
    assert lying.request(1008, '{"x": 0.4, "y": 0.0, "z": 0.1}', 0.3) == 3
    assert lying.request(1002, "{}", 0.4) == 0 and lying.mode == 1  # BalanceStand: it walks now
    assert lying.request(1008, '{"x": 0.4, "y": 0.0, "z": 0.1}', 0.5) == 0 and lying.mode == 3
    np.testing.assert_allclose(lying.command(1.4), [0.4, 0.0, 0.1])  # held 1 s
    np.testing.assert_allclose(lying.command(1.6), 0.0)
    assert lying.mode == 1  # back to balanceStand once the Move has run out
    lying.damp()
    assert lying.mode == 7 and lying.request(1008, '{"x": 0.4, "y": 0.0, "z": 0.0}', 2.0) == 3
    s = SportState(move_timeout=0.5, standing=True)
    assert s.request(1008, '{"x": 0.4, "y": 0.0, "z": 0.1}', 1.0) == 0
    np.testing.assert_allclose(s.command(1.4), [0.4, 0.0, 0.1])
    np.testing.assert_allclose(s.command(1.51), 0.0)  # Move older than 0.5 s = stop
    s.request(1008, '{"x": 0.4, "y": 0.0, "z": 0.0}', 2.0)
    assert s.request(1003, "", 2.1) == 0
    np.testing.assert_allclose(s.command(2.2), 0.0)
    assert s.request(1008, "{bad", 2.3) == 1 and s.request(1009, "{}", 2.3) == 2
    robot = KinematicGo2(0.0, 0.0, math.pi / 2)
    for _ in range(250):  # 5 s forward at 0.4 m/s at heading +90 deg: moves along +y
        robot.tick(np.array([0.4, 0.0, 0.0]))
    pos, _ = robot.pose()
    assert pos[0] == pytest.approx(0.0, abs=1e-9) and 1.8 < pos[1] < 2.0


def test_senders_publish_moves_and_stops_and_know_their_answers(ros):
    """The deploy node's two outputs (senders.py): sport Move/StopMove with request ids and the
    robot's Response to them, Twist with its number (a Twist is never answered)."""
    from geometry_msgs.msg import Twist
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from pripg_deploy_node.command import VelocityCommand
    from pripg_deploy_node.senders import SENDERS, SportSender, TwistSender
    from unitree_api.msg import Request, Response

    assert SENDERS == {"sport": SportSender, "twist": TwistSender}
    reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    requests = ros.collect(Request, "/test/sport", reliable)
    twists = ros.collect(Twist, "/test/cmd_vel", reliable)
    sport, twist = SportSender(ros.node, "/test/sport"), TwistSender(ros.node, "/test/cmd_vel")
    ros.wait_for_subscriber(sport.publisher)
    ros.wait_for_subscriber(twist.publisher)
    answers = []
    sport.on_answer = lambda *a: answers.append(a)
    move_id, stop_id = sport.send(VelocityCommand(0.3, 0.0, 0.1)), sport.send(None)
    assert (twist.send(VelocityCommand(0.3, -0.1, 0.2)), twist.send(None)) == (1, 2)
    ros.spin_until(lambda: len(requests) == 2 and len(twists) == 2, 5.0, "the commands")
    assert [(r.header.identity.id, r.header.identity.api_id) for r in requests] == \
        [(move_id, API_ID_MOVE), (stop_id, API_ID_STOP_MOVE)]
    assert (twists[0].linear.x, twists[0].angular.z, twists[1].linear.x) == (0.3, 0.2, 0.0)

    answer = ros.node.create_publisher(Response, "/api/sport/response", reliable)
    ros.spin_until(lambda: answer.get_subscription_count() > 0, 5.0, "the sender's response subscription")
    assert not sport.answered(stop_id)
    for rid in (move_id + 1, stop_id):  # an answer to another client's request is not ours
        response = Response()
        response.header.identity.id, response.header.identity.api_id = rid, API_ID_STOP_MOVE
        response.header.status.code = 0 if rid == stop_id else 7
        answer.publish(response)
    ros.spin_until(lambda: sport.answered(stop_id), 5.0, "the Response to the StopMove")
    assert sport.answer(stop_id) == 0 and answers == [(stop_id, API_ID_STOP_MOVE, 0)]
    assert not sport.answered(move_id) and not sport.answered(move_id + 1) and not twist.answered(2)
