"""`ros2 run pripg_deploy_node calibrate`: fit the mocap-to-arena calibration from surveyed points.

Interactive: for each surveyed arena point (`--survey FILE`, or typed at the prompt) the user
places the robot there (facing the point's heading, if it has one) and presses Enter; the node
averages the rigid body's next `--samples` mocap poses (PoseStamped or mocap4r2 RigidBodies,
the same sources and up axis as `go2`). Offline: `--points FILE` gives the arena/mocap pairs.
Then calibration.fit: the planar rotation and translation (least squares, Kabsch/Umeyama in 2-D)
and the heading offset; the residual of every point is printed, and the calibration file is
written only when none is above `--max-residual` (exit 2 and one line otherwise).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable

import numpy as np

from pripg_core import topics
from pripg_ros import entry

from . import pose_sources
from .calibration import DEFAULT_MAX_RESIDUAL, CalibrationError, PointPair, fit, load_points, load_survey, report
from .calibration import save_calibration as write_calibration
from .pose_input import PoseConfig, planar_pose


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="calibrate", description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--out", default="calibration.yaml", help="calibration file written (go2 --calibration FILE)")
    p.add_argument("--points", default=None, metavar="FILE",
                   help="offline: YAML `points: [{arena: [x, y, (yaw_deg)], mocap: [x, y, (yaw_deg)]}, ...]`, "
                   "no ROS")
    p.add_argument("--survey", default=None, metavar="FILE",
                   help="the surveyed arena points to visit: YAML `points: [[x, y, (yaw_deg)], ...]` "
                   "(unset: type each at the prompt)")
    p.add_argument("--max-residual", type=float, default=DEFAULT_MAX_RESIDUAL,
                   help="largest residual accepted (m)")
    p.add_argument("--pose-source", choices=pose_sources.SOURCES, default="pose_stamped",
                   help="PoseStamped, or mocap4r2 RigidBodies (with --rigid-body)")
    p.add_argument("--rigid-body", default="", help="mocap4r2: the robot's rigid_body_name")
    p.add_argument("--pose-topic", default=topics.POSE,
                   help="pose topic (mocap4r2 and this default: rigid_bodies)")
    p.add_argument("--up-axis", choices=["z", "y"], default="z", help="mocap up axis (Motive's default: y)")
    p.add_argument("--samples", type=int, default=60, help="poses averaged at each point")
    p.add_argument("--sample-timeout", type=float, default=5.0, help="seconds to wait for them (s)")
    return p


def mean_pose(poses: list[tuple[float, float, float]]) -> tuple[float, float, float]:
    """Mean position and circular-mean heading of planar poses (x, y, yaw)."""
    a = np.asarray(poses, dtype=np.float64)
    return float(a[:, 0].mean()), float(a[:, 1].mean()), math.atan2(np.sin(a[:, 2]).mean(), np.cos(a[:, 2]).mean())


def finish(points: list[PointPair], flags: argparse.Namespace, info: dict) -> int:
    """Fit, print the residuals, write the file (CalibrationError: nothing written)."""
    if flags.max_residual <= 0:
        raise CalibrationError(f"--max-residual must be > 0, got {flags.max_residual}")
    cal, residuals = fit(points, flags.max_residual)
    print(report(points, cal, residuals))
    write_calibration(flags.out, cal, residuals, {**info, "points": len(points)})
    print(f"wrote {flags.out} (go2 --calibration {flags.out})")
    return 0


class OfflineCalibration:
    """--points: the fit of a point file, no ROS."""

    def __init__(self, flags: argparse.Namespace) -> None:
        self.flags = flags
        self.points = load_points(flags.points)

    def run(self, stop: list[str]) -> int:
        return finish(self.points, self.flags, {"points_file": str(self.flags.points)})


def prompt_point(ask: Callable[[str], str], k: int) -> tuple[tuple[float, float], float | None] | None:
    """One arena point typed at the prompt, x y [yaw_deg], with the robot already there (None:
    an empty line, done)."""
    while True:
        line = ask(f"point {k}: place the robot, type its arena x y [yaw_deg] and Enter (empty: done) > ").split()
        if not line:
            return None
        try:
            values = [float(v) for v in line]
        except ValueError:
            values = []
        if len(values) in (2, 3) and all(math.isfinite(v) for v in values):
            return (values[0], values[1]), math.radians(values[2]) if len(values) == 3 else None
        print("  expected 2 or 3 numbers: x y [yaw_deg]", flush=True)


def make_calibrator(flags: argparse.Namespace):
    if flags.points:
        return OfflineCalibration(flags)
    from rclpy.node import Node
    from rclpy.qos import qos_profile_sensor_data

    class CalibrateNode(Node):
        """Records the rigid body's mocap pose at each surveyed point."""

        def __init__(self) -> None:
            super().__init__("pripg_calibrate")
            if flags.samples < 1:
                raise ValueError(f"--samples must be >= 1, got {flags.samples}")
            self.survey = load_survey(flags.survey) if flags.survey else None
            self.read = pose_sources.reader(flags.pose_source, flags.rigid_body)
            self.pose_cfg = PoseConfig(up_axis=flags.up_axis)
            topic = flags.pose_topic
            if flags.pose_source == "mocap4r2" and topic == topics.POSE:
                topic = pose_sources.MOCAP4R2_TOPIC
            self.topic = topic
            self.recording: list[tuple[float, float, float]] | None = None
            self.create_subscription(pose_sources.message_type(flags.pose_source), topic, self.on_pose,
                                     qos_profile_sensor_data)

        def on_pose(self, msg) -> None:
            mocap = self.read(msg)
            if self.recording is None or mocap is None:
                return
            pose = planar_pose(mocap.position, mocap.orientation, self.pose_cfg)
            if pose.finite():
                self.recording.append((pose.x, pose.y, pose.yaw))

        def record(self, executor, stop: list[str]) -> tuple[float, float, float]:
            self.recording = []
            deadline = time.monotonic() + flags.sample_timeout
            while len(self.recording) < flags.samples and not stop:
                if time.monotonic() > deadline:
                    raise CalibrationError(f"{len(self.recording)} of {flags.samples} poses on {self.topic} within "
                                           f"{flags.sample_timeout:g} s: is the mocap streaming the rigid body?")
                executor.spin_once(timeout_sec=0.05)
            poses, self.recording = self.recording, None
            return mean_pose(poses)

        def run(self, stop: list[str]) -> int:
            from rclpy.executors import SingleThreadedExecutor

            executor = SingleThreadedExecutor()
            executor.add_node(self)
            ask = input
            targets = self.survey
            points: list[PointPair] = []
            print(f"calibrate: poses from {self.topic} ({flags.pose_source}); place the robot at each surveyed "
                  "point (facing its heading, if given) and press Enter", flush=True)
            k = 0
            while not stop:
                if targets is not None:
                    if k >= len(targets):
                        break
                    (xy, yaw) = targets[k]
                    facing = "" if yaw is None else f" facing {math.degrees(yaw):.1f} deg"
                    try:
                        ask(f"point {k}: robot at arena ({xy[0]}, {xy[1]}){facing}, then Enter > ")
                    except EOFError:
                        break
                else:
                    try:
                        typed = prompt_point(ask, k)
                    except EOFError:
                        typed = None
                    if typed is None:
                        break
                    (xy, yaw) = typed
                mx, my, myaw = self.record(executor, stop)
                print(f"  mocap ({mx:+.4f}, {my:+.4f}), heading {math.degrees(myaw):+.2f} deg", flush=True)
                points.append(PointPair(xy, (mx, my), yaw, myaw if yaw is not None else None))
                k += 1
            executor.remove_node(self)
            if stop:
                print("calibrate: interrupted, nothing written", file=sys.stderr)
                return 130
            return finish(points, flags, {"pose_topic": self.topic, "pose_source": flags.pose_source,
                                          "up_axis": flags.up_axis})

    return CalibrateNode()


def main(argv: list[str] | None = None) -> int:
    return entry.run_node("calibrate", make_calibrator, build_parser(), argv, (CalibrationError, ValueError),
                          loop=lambda node, stop: node.run(stop), uses_ros=lambda flags: not flags.points)


if __name__ == "__main__":
    raise SystemExit(main())
