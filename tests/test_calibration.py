"""The mocap-to-arena calibration (calibration.py, `calibrate`): a known planar rotation and
translation come back from noisy points, a bad point set is one line and no file, and the
calibration maps poses (positions and heading) as go2 applies it."""

from __future__ import annotations

import math
import subprocess

import numpy as np
import pytest
from graph_harness import ros2_command

from pripg_deploy_node.calibration import Calibration, CalibrationError, PointPair, fit, load_calibration, save_calibration
from pripg_deploy_node.pose_input import PoseConfig, planar_pose

ROTATION, TRANSLATION, HEADING_OFFSET = math.radians(7.0), (0.83, -1.27), math.radians(-3.0)


def surveyed_points(noise: float, rng: np.random.Generator, n: int = 8) -> list[PointPair]:
    """Arena points over a 4 x 5 m room, the mocap readings of a frame rotated by 7 deg and
    shifted, with Gaussian noise (m, and noise/0.5 m rad on the heading)."""
    arena = np.column_stack([rng.uniform(-2.0, 2.0, n), rng.uniform(-2.0, 3.0, n)])
    c, s = math.cos(ROTATION), math.sin(ROTATION)
    # arena = R m + t  =>  m = R^T (arena - t)
    mocap = (arena - TRANSLATION) @ np.array([[c, -s], [s, c]]) + rng.normal(0.0, noise, (n, 2))
    yaw_arena = rng.uniform(-math.pi, math.pi, n)
    yaw_mocap = yaw_arena - ROTATION - HEADING_OFFSET + rng.normal(0.0, noise / 0.5, n)
    return [PointPair(tuple(a), tuple(m), float(ya), float(ym))
            for a, m, ya, ym in zip(arena, mocap, yaw_arena, yaw_mocap)]


def test_a_known_rotation_and_translation_come_back_from_noisy_points():
    points = surveyed_points(0.0005, np.random.default_rng(7), n=10)  # a point: 60 poses averaged
    cal, residuals = fit(points)
    assert abs(math.degrees(cal.rotation) - 7.0) < 0.1
    assert np.allclose(cal.translation, TRANSLATION, atol=1e-3)
    assert abs(math.degrees(cal.heading_offset) - (-3.0)) < 0.5
    assert residuals.shape == (10,) and (residuals < 0.003).all()


def test_two_exact_points_fix_the_transform():
    points = surveyed_points(0.0, np.random.default_rng(1), n=2)
    cal, residuals = fit(points)
    assert math.isclose(cal.rotation, ROTATION, abs_tol=1e-9)
    assert np.allclose(cal.translation, TRANSLATION, atol=1e-9) and np.allclose(residuals, 0.0, atol=1e-9)


@pytest.mark.parametrize(("points", "message"), [
    (lambda p: p[:1], r"^1 point\(s\): a calibration needs at least 2 surveyed points$"),
    (lambda p: p[:3] + [PointPair((p[3].arena[0] + 0.1, p[3].arena[1]), p[3].mocap)],
     r"^point 3 .* cm from the fit \(threshold 2.0 cm\)"),
    (lambda p: [PointPair((0.0, 0.0), (1.0, 1.0)), PointPair((0.05, 0.0), (1.05, 1.0))], r"within 0.050 m"),
])
def test_a_bad_point_set_is_one_line(points, message):
    good = surveyed_points(0.0005, np.random.default_rng(3))
    with pytest.raises(CalibrationError, match=message) as err:
        fit(points(good))
    assert "\n" not in str(err.value)


def test_the_calibration_maps_positions_and_heading_like_the_mocap_frame(tmp_path):
    points = surveyed_points(0.0, np.random.default_rng(5))
    cal, residuals = fit(points)
    save_calibration(tmp_path / "cal.yaml", cal, residuals)
    loaded = load_calibration(tmp_path / "cal.yaml")
    config = PoseConfig(origin=loaded.translation, yaw_offset=loaded.heading_offset, rotation=loaded.rotation)
    for p in points:
        q = (0.0, 0.0, math.sin(p.mocap_yaw / 2), math.cos(p.mocap_yaw / 2))
        pose = planar_pose((p.mocap[0], p.mocap[1], 0.3), q, config)
        assert math.hypot(pose.x - p.arena[0], pose.y - p.arena[1]) < 1e-6
        assert abs(math.remainder(pose.yaw - p.arena_yaw, 2 * math.pi)) < 1e-6
    assert Calibration().apply((1.0, 2.0)) == (1.0, 2.0)


def test_calibrate_fits_a_points_file_and_refuses_a_bad_one(tmp_path):
    import yaml

    points = surveyed_points(0.001, np.random.default_rng(11), n=4)
    rows = [{"arena": [float(v) for v in p.arena], "mocap": [float(v) for v in p.mocap]} for p in points]
    (tmp_path / "good.yaml").write_text(yaml.safe_dump({"points": rows}))
    out = tmp_path / "cal.yaml"
    run = subprocess.run([*ros2_command(), "run", "pripg_deploy_node", "calibrate", "--points",
                          str(tmp_path / "good.yaml"), "--out", str(out)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    assert run.stdout.count("residual") == 4 and "rotation +7.0" in run.stdout
    assert abs(math.degrees(load_calibration(out).rotation) - 7.0) < 0.1
    rows[2]["mocap"][0] += 0.08  # a misplaced robot
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump({"points": rows}))
    bad = subprocess.run([*ros2_command(), "run", "pripg_deploy_node", "calibrate", "--points",
                          str(tmp_path / "bad.yaml"), "--out", str(tmp_path / "bad_cal.yaml")],
                         capture_output=True, text=True, timeout=60)
    lines = bad.stderr.strip().splitlines()
    assert bad.returncode == 2 and len(lines) == 1 and "cm from the fit" in lines[0], bad.stderr
    assert not (tmp_path / "bad_cal.yaml").exists()


def test_calibrate_records_the_mocap_pose_at_each_surveyed_point_on_enter(processes, ros, tmp_path):
    """Interactive: the robot 'placed' at each survey point (a PoseStamped stream in a mocap
    frame rotated by 7 deg), Enter pressed, the fit written."""
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import qos_profile_sensor_data

    survey = [(-1.5, -1.5, 90.0), (1.5, -1.5, 90.0), (1.5, 2.5, 0.0), (-1.5, 2.5, 90.0)]
    (tmp_path / "survey.yaml").write_text("points:\n" + "".join(f"  - [{x}, {y}, {h}]\n" for x, y, h in survey))
    out = tmp_path / "cal.yaml"
    proc = processes.ros2_run("pripg_deploy_node", "calibrate", "--survey", str(tmp_path / "survey.yaml"),
                              "--out", str(out), "--samples", "10", stdin=subprocess.PIPE)
    pub = ros.node.create_publisher(PoseStamped, "/vrpn_mocap/go2/pose", qos_profile_sensor_data)
    c, s = math.cos(ROTATION), math.sin(ROTATION)
    for k, (x, y, heading) in enumerate(survey):
        ros.spin_until(lambda k=k: f"point {k}:" in proc.output(), 30.0, f"the prompt for point {k}")
        # the mocap reading of the robot at arena (x, y): m = R^T (a - t), heading - rotation - offset
        mx, my = c * (x - TRANSLATION[0]) + s * (y - TRANSLATION[1]), -s * (x - TRANSLATION[0]) + c * (y - TRANSLATION[1])
        yaw = math.radians(heading) - ROTATION - HEADING_OFFSET
        msg = PoseStamped()
        msg.header.frame_id = "world"
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = mx, my, 0.3
        msg.pose.orientation.z, msg.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
        proc.popen.stdin.write(b"\n")
        proc.popen.stdin.flush()
        while proc.output().count("  mocap (") <= k:
            assert proc.alive(), proc.output()[-2000:]
            msg.header.stamp = ros.node.get_clock().now().to_msg()
            pub.publish(msg)
            ros.spin_for(0.01)
    ros.spin_until(lambda: not proc.alive(), 30.0, "calibrate to fit and exit")
    assert proc.popen.returncode == 0, proc.output()[-2000:]
    cal = load_calibration(out)
    assert abs(math.degrees(cal.rotation) - 7.0) < 0.01 and np.allclose(cal.translation, TRANSLATION, atol=1e-4)
    assert abs(math.degrees(cal.heading_offset) + 3.0) < 0.01
    assert proc.output().count("residual") == 4
