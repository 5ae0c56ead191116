"""Live markers (pripg_ros.markers, live_viz): the sim's MarkerArray on /pripg/viz checked
against the arena it simulates, the planner's horizons on /pripg/viz/plan against its model,
the deploy node's path, goal and command, and the builders themselves."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pripg_core import topics
from pripg_core.arena import Arena
from pripg_ros import codecs, markers, qos
from pripg_ros.live_viz import MARKER_QOS

B = 2


def by_namespace(array) -> dict[str, list]:
    """The ADD markers of a MarkerArray by namespace, each list sorted by id."""
    from visualization_msgs.msg import Marker

    groups: dict[str, list] = {}
    for m in array.markers:
        if m.action == Marker.ADD:
            groups.setdefault(m.ns, []).append(m)
    return {ns: sorted(ms, key=lambda m: m.id) for ns, ms in groups.items()}


def _xy(point) -> tuple[float, float]:
    return (point.x, point.y)


# ------------------------------------------------------------------------- unit: builders
def test_marker_sizes_are_the_mujoco_models():
    from pripg_sim_node import go2_mujoco

    assert markers.OBSTACLE_HEIGHT == go2_mujoco.OBSTACLE_HEIGHT
    assert markers.WALL_THICKNESS == go2_mujoco.WALL_THICKNESS


def test_predicted_positions_integrate_the_single_integrator():
    z0 = np.array([[0.0, -1.0], [1.0, 0.0]])
    u = np.zeros((2, 2 * 15))
    u[0, 0::2] = 0.5  # env 0: +x at 0.5 m/s for N = 15 steps of 0.02 s
    u[1, 1::2] = -0.25
    z = markers.predicted_positions(z0, u, 0.02)
    assert z.shape == (2, 16, 2)
    np.testing.assert_allclose(z[:, 0], z0)
    np.testing.assert_allclose(z[0, -1], [0.5 * 0.02 * 15, -1.0])
    np.testing.assert_allclose(z[1, -1], [1.0, -0.25 * 0.02 * 15])
    np.testing.assert_allclose(np.diff(z[0, :, 0]), 0.01)


def test_recent_paths_keep_every_stride_th_step_and_restart_at_episode_starts():
    paths = markers.RecentPaths(2, length=4, stride=2)
    for k in range(9):
        paths.append([[k, 0.0], [k, 1.0]], [k == 0, k in (0, 5)])
    a, b = paths.paths()
    np.testing.assert_array_equal(a[:, 0], [2, 4, 6, 8])  # last 4 of 0, 2, 4, 6, 8
    np.testing.assert_array_equal(b[:, 0], [5, 6, 8])  # restarted at 5 (its spawn), then 6, 8
    with pytest.raises(ValueError, match="length >= 2"):
        markers.RecentPaths(1, length=1)
    still = markers.RecentPaths(1, length=10, stride=1, min_step=0.05)
    for y in (0.0, 0.01, 0.02, 0.06, 0.07, 0.2):  # standing (almost) still adds nothing
        still.append([[0.0, y]], [False])
    np.testing.assert_allclose(still.paths()[0][:, 1], [0.0, 0.06, 0.2])


def test_builders_delete_what_has_nothing_to_show():
    from visualization_msgs.msg import Marker

    short, long_ = markers.path_markers([np.zeros((1, 2)), np.zeros((3, 2))])
    assert short.action == Marker.DELETE and long_.action == Marker.ADD and len(long_.points) == 3
    invalid, valid = markers.horizon_markers(np.zeros((2, 16, 2)), [False, True])
    assert invalid.action == Marker.DELETE and valid.type == Marker.LINE_STRIP
    assert markers.velocity_marker((0, 0), None).action == Marker.DELETE
    assert markers.velocity_marker((0, 0), (0.0, 0.0)).action == Marker.DELETE
    arrow = markers.velocity_marker((1.0, 2.0), (0.3, -0.1))
    assert arrow.type == Marker.ARROW and [_xy(p) for p in arrow.points] == [(1.0, 2.0), pytest.approx((1.3, 1.9))]


def test_randomized_arenas_draw_each_envs_cylinders():
    rng = np.random.default_rng(0)
    arenas = [Arena().randomized(rng, 0.15) for _ in range(3)]
    groups = by_namespace(markers.marker_array(markers.arena_markers(arenas)))
    for i, arena in enumerate(arenas):
        centres = [_xy(m.pose.position) for m in groups[f"cylinders/env{i}"]]
        np.testing.assert_allclose(centres, arena.obstacle_centers())
    assert "cylinders" not in groups and len(groups["walls"]) == 4


# ----------------------------------------------------------------------- the sim's markers
def _step_sim(ros, steps: int, forward: float = 0.3):
    """Reset the sim (seed 3) and step it with a constant forward action; the state batches."""
    from pripg_msgs.msg import ActionBatch, PrivilegedStateBatch

    states = ros.collect(PrivilegedStateBatch, topics.PRIVILEGED_STATE, qos.BATCH_QOS)
    pub = ros.node.create_publisher(ActionBatch, topics.ACTION, qos.BATCH_QOS)
    ros.wait_for_subscriber(pub, timeout=30)

    def batch(step: int, reset: bool = False):
        msg = ActionBatch(step=step, num_envs=B, action_dim=2, reset=reset, seed=3 if reset else -1)
        msg.action = codecs.f32(np.tile([forward, 0.0], (B, 1)))
        return msg

    for _ in range(40):  # our subscription may match a little after the sim's
        pub.publish(batch(0, reset=True))
        try:
            ros.spin_until(lambda: bool(states) and states[-1].step == 0, 0.5, "reset answer")
            break
        except TimeoutError:
            continue
    states.clear()
    pub.publish(batch(0, reset=True))
    ros.spin_until(lambda: bool(states), 10, "reset answer")
    for k in range(steps):
        pub.publish(batch(k))
        ros.spin_until(lambda done=k + 1: states[-1].step == done, 10, f"step {k + 1}")
    return states


def _next_array(ros, arrays: list, timeout: float = 10.0):
    """A MarkerArray built after what arrived so far: the second one from now (the first may
    have been built before the last step and still be on its way)."""
    n = len(arrays)
    ros.spin_until(lambda: len(arrays) > n + 1, timeout, "a newer MarkerArray")
    return arrays[-1]


def test_sim_markers_show_the_arena_the_robots_and_their_paths(processes, ros):
    from visualization_msgs.msg import Marker, MarkerArray

    from pripg_msgs.msg import ArenaGeometry

    processes.ros2_run("pripg_sim_node", "sim", "--backend", "kinematic", "--num-envs", str(B), "--seed", "3")
    arrays = ros.collect(MarkerArray, topics.VIZ, MARKER_QOS)
    arena_msg = ros.wait_for_message(ArenaGeometry, topics.PRIVILEGED_ARENA, qos=qos.LATCHED_QOS, timeout=30)
    (arena,) = codecs.arenas_from_msg(arena_msg)
    states = _step_sim(ros, 12)
    array = _next_array(ros, arrays)
    assert all(m.header.frame_id == "world" for m in array.markers)
    groups = by_namespace(array)

    # cylinders: where the simulated arena has them, at their true radius and height
    cylinders = groups["cylinders"]
    assert [m.type for m in cylinders] == [Marker.CYLINDER] * len(arena.obstacles)
    np.testing.assert_allclose([_xy(m.pose.position) for m in cylinders], arena.obstacle_centers(), atol=1e-6)
    for m, r in zip(cylinders, arena.obstacle_radii()):
        assert m.scale.x == m.scale.y == pytest.approx(2 * r)
        assert m.scale.z == markers.OBSTACLE_HEIGHT and m.pose.position.z == pytest.approx(m.scale.z / 2)
    # walls: boxes whose inner faces are the arena's bounds
    walls = groups["walls"]
    assert [m.type for m in walls] == [Marker.CUBE] * 4
    inner = [walls[0].pose.position.x + walls[0].scale.x / 2, walls[1].pose.position.x - walls[1].scale.x / 2,
             walls[2].pose.position.y + walls[2].scale.y / 2, walls[3].pose.position.y - walls[3].scale.y / 2]
    np.testing.assert_allclose(inner, [arena.x_min, arena.x_max, arena.y_min, arena.y_max], atol=1e-9)
    for wall in walls[:2]:  # the x walls span the whole y range (and the y walls the x range)
        assert wall.scale.y >= arena.y_max - arena.y_min
    for wall in walls[2:]:
        assert wall.scale.x >= arena.x_max - arena.x_min
    # goal: the success disc
    (goal,) = groups["goal"]
    assert _xy(goal.pose.position) == pytest.approx(arena.goal) and goal.scale.x == pytest.approx(2 * arena.goal_radius)

    # robots: an arrow per env at its privileged position and heading
    last = states[-1]
    position = codecs.read_f32(last.position, (B, 2))
    yaw = codecs.read_f32(last.yaw, (B,))
    robots = groups["robots"]
    assert [m.type for m in robots] == [Marker.ARROW] * B
    np.testing.assert_allclose([_xy(m.pose.position) for m in robots], position, atol=1e-5)
    np.testing.assert_allclose([2 * math.atan2(m.pose.orientation.z, m.pose.orientation.w) for m in robots],
                               yaw, atol=1e-5)
    # paths: from the spawn (the reset's state) forward along +y (body x at yaw +90 deg)
    spawn = codecs.read_f32(states[0].position, (B, 2))
    paths = groups["paths"]
    assert [m.type for m in paths] == [Marker.LINE_STRIP] * B
    for i, m in enumerate(paths):
        xy = np.array([_xy(p) for p in m.points])
        assert len(xy) >= 2
        np.testing.assert_allclose(xy[0], spawn[i], atol=1e-5)
        assert (np.diff(xy[:, 1]) > 0).all() and xy[-1, 1] <= position[i, 1] + 1e-6
        np.testing.assert_allclose(xy[:, 0], spawn[i, 0], atol=0.01)  # (the yaw hold wobbles a little)


def test_planner_markers_show_each_envs_predicted_horizon(processes, ros):
    from visualization_msgs.msg import Marker, MarkerArray

    from pripg_planner_node.config import ReapConfig

    processes.ros2_run("pripg_sim_node", "sim", "--backend", "kinematic", "--num-envs", str(B), "--seed", "3")
    processes.ros2_run("pripg_planner_node", "reap", "--stats-period", "0")
    arrays = ros.collect(MarkerArray, topics.VIZ_PLAN, MARKER_QOS)
    ros.spin_until(lambda: ros.node.count_subscribers("/" + topics.PRIVILEGED_STATE) > 0, 30, "the planner")
    for _attempt in range(6):  # states that reach the planner before its latched arena are not planned
        states = _step_sim(ros, 3)
        try:
            ros.spin_until(lambda: any("plan" in by_namespace(a) for a in arrays), 5, "a plan marker")
            break
        except TimeoutError:
            continue
    assert any("plan" in by_namespace(a) for a in arrays), "no plan marker after 6 tries"
    array = _next_array(ros, arrays)  # planned on the last state: nothing steps meanwhile
    groups = by_namespace(array)
    config, arena = ReapConfig(), Arena()
    plans = groups["plan"]
    assert [m.type for m in plans] == [Marker.LINE_STRIP] * B
    position = codecs.read_f32(states[-1].position, (B, 2))
    for i, m in enumerate(plans):
        xy = np.array([_xy(p) for p in m.points])
        assert xy.shape == (config.horizon + 1, 2)
        np.testing.assert_allclose(xy[0], position[i], atol=1e-5)  # zhat_0 = z_t
        steps = np.abs(np.diff(xy, axis=0))  # |zhat_{k+1} - zhat_k| = dt |u_k| <= dt u_max per axis
        assert (steps <= config.dt * config.u_max + 1e-6).all() and steps.sum() > 0
    margins = groups["planner_margins"]
    np.testing.assert_allclose([_xy(m.pose.position) for m in margins], arena.obstacle_centers(), atol=1e-6)
    inflation = arena.obstacle_radius + arena.robot_radius + config.obstacle_margin
    assert all(m.scale.x == pytest.approx(2 * inflation) for m in margins)


def test_viz_rate_zero_turns_the_markers_off(processes, ros):
    processes.ros2_run("pripg_sim_node", "sim", "--backend", "kinematic", "--num-envs", str(B),
                       "--ros-args", "-p", "viz_rate:=0.0")
    ros.spin_until(lambda: ros.node.count_publishers("/" + topics.OBSERVATION) > 0, 30, "the sim")
    ros.spin_for(0.5)
    assert ros.node.count_publishers("/" + topics.VIZ) == 0


# ------------------------------------------------------------------ the deploy node's markers
def test_deploy_markers_show_path_goal_geofence_and_command_and_are_recorded(processes, ros, tmp_path):
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import qos_profile_sensor_data
    from visualization_msgs.msg import Marker, MarkerArray

    from pripg_deploy_node.demo_policy import write_demo_policy

    policy = tmp_path / "policy.pt"
    write_demo_policy(policy)
    bag = tmp_path / "go2bag"
    deploy = processes.ros2_run("pripg_deploy_node", "go2", "--policy", str(policy), "--dry-run", "--viz-rate", "10",
                                "--record", str(bag))
    arrays = ros.collect(MarkerArray, "/" + topics.VIZ, MARKER_QOS)
    pose_pub = ros.node.create_publisher(PoseStamped, topics.POSE, qos_profile_sensor_data)
    ros.spin_until(lambda: bool(arrays), 40, "the deploy node's markers")  # (it spins once recording)

    def pose(y: float) -> PoseStamped:
        msg = PoseStamped()
        msg.header.stamp = ros.node.get_clock().now().to_msg()
        msg.header.frame_id = "world"
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = 0.5, y, 0.3
        msg.pose.orientation.z, msg.pose.orientation.w = math.sin(math.pi / 4), math.cos(math.pi / 4)
        return msg

    y, before = -1.5, len(arrays)
    for _ in range(100):  # 2 s at 50 Hz, walking +y at 0.25 m/s
        pose_pub.publish(pose(y))
        ros.spin_for(0.02)
        y += 0.005
    assert len(arrays) >= before + 10
    groups = by_namespace(arrays[-1])  # the last one built while the poses were fresh
    (goal,) = groups["goal"]
    assert _xy(goal.pose.position) == pytest.approx((0.0, 2.8)) and goal.scale.x == pytest.approx(0.6)
    (fence,) = groups["geofence"]
    corners = {(round(p.x, 6), round(p.y, 6)) for p in fence.points}
    assert corners == {(-2.2, -2.0), (2.0, -2.0), (2.0, 3.5), (-2.2, 3.5)}
    (path,) = groups["paths"]
    xy = np.array([_xy(p) for p in path.points])
    assert len(xy) >= 5 and (np.diff(xy[:, 1]) >= 0).all() and xy[0, 1] < -1.3
    np.testing.assert_allclose(xy[:, 0], 0.5)
    (robot,) = groups["robots"]
    robot_xy = np.array(_xy(robot.pose.position))
    assert robot_xy[1] >= xy[-1, 1] and np.linalg.norm(robot_xy - xy[-1]) < 0.02 + 0.03  # min_step + a sample
    # the policy drives towards the goal (0, 2.8) from x = 0.5: the command points up and left
    (command,) = groups["command"]
    assert command.type == Marker.ARROW
    start, end = (np.array(_xy(p)) for p in command.points)
    np.testing.assert_allclose(start, robot_xy)
    assert end[1] > start[1] and end[0] < start[0] + 1e-9
    # poses stop: the node stops the robot, and the arrow goes
    stopped = _next_array(ros, arrays)
    assert "command" not in by_namespace(stopped)
    assert any(m.ns == "command" and m.action == Marker.DELETE for m in stopped.markers)
    # `go2 --record` has them in its bag
    assert deploy.stop() == 0, deploy.output()[-2000:]
    from pripg_bag.bag_io import BagReader

    with BagReader(bag) as reader:
        recorded = reader.topics["/" + topics.VIZ]
    assert recorded.msgtype == "visualization_msgs/msg/MarkerArray" and recorded.count >= 10


# ----------------------------------------------------------------- viewer configurations
CONFIG = Path(__file__).resolve().parents[1] / "config"


def test_rviz_config_shows_both_marker_topics_in_the_world_frame():
    import yaml

    manager = yaml.safe_load((CONFIG / "pripg.rviz").read_text())["Visualization Manager"]
    assert manager["Global Options"]["Fixed Frame"] == "world"
    arrays = [d for d in manager["Displays"] if d["Class"] == "rviz_default_plugins/MarkerArray"]
    assert {d["Topic"]["Value"] for d in arrays} == {"/" + topics.VIZ, "/" + topics.VIZ_PLAN}
    assert all(d["Topic"]["Reliability Policy"] == "Reliable" and d["Enabled"] for d in arrays)


def test_foxglove_layout_shows_markers_metrics_and_status():
    import json

    layout = json.loads((CONFIG / "foxglove_layout.json").read_text())
    panels = layout["configById"]

    def leaves(node) -> list[str]:
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(panels)  # every panel placed, none missing
    (scene,) = [c for k, c in panels.items() if k.startswith("3D!")]
    assert scene["followTf"] == "world"
    assert {t for t, v in scene["topics"].items() if v["visible"]} == {"/" + topics.VIZ, "/" + topics.VIZ_PLAN}
    raw = {c["topicPath"].split(".")[0] for k, c in panels.items() if k.startswith("RawMessages!")}
    assert raw == {"/" + topics.METRICS, "/" + topics.DEPLOY_STATUS}
    (plot,) = [c for k, c in panels.items() if k.startswith("Plot!")]
    from pripg_msgs.msg import TrainingMetrics

    fields = TrainingMetrics.get_fields_and_field_types()
    for path in plot["paths"]:
        topic, field = path["value"].split(".", 1)
        assert topic == "/" + topics.METRICS and field in fields
