"""The mocap-to-arena calibration: a planar rigid transform and a heading offset, fitted to
surveyed points.

The robot is placed at n >= 2 surveyed arena points a_i (metres, the arena file's frame) and the
rigid body's mocap pose m_i (the floor plane of the Z-up mocap frame, pose_input.planar_pose
without a calibration) is recorded at each. The map a = R(theta) m + t (a rotation and a
translation, no scaling) is the least-squares fit of Kabsch/Umeyama in two dimensions:

    m_bar, a_bar = centroids;  m_i' = m_i - m_bar,  a_i' = a_i - a_bar
    theta = atan2(sum_i (m_i'_x a_i'_y - m_i'_y a_i'_x), sum_i m_i' . a_i')
    t = a_bar - R(theta) m_bar

which minimizes sum_i ||R(theta) m_i + t - a_i||^2 over theta and t. A point surveyed with the
robot's heading psi_i in the arena gives the heading offset too: the circular mean of
wrap(psi_i - (yaw_i + theta)) over those points (0 where none has one). The residual of each
point, ||R m_i + t - a_i||, is printed; one above the threshold (default 2 cm) means a point
was misplaced or misread, and no calibration is written.

A calibration file (YAML, format "pripg-calibration-v1") holds rotation_deg, translation [x, y]
(m) and heading_offset_deg; `go2 --calibration FILE` maps every pose with it (PoseConfig).
Plain Python and numpy: the node is calibrate_node.py.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pripg_core.atomic_file import write_text_atomically
from pripg_core.config_io import ConfigError, dump_yaml, load_yaml

CALIBRATION_FORMAT = "pripg-calibration-v1"
DEFAULT_MAX_RESIDUAL = 0.02  # m
# Points closer together than this (m) cannot fix a rotation.
MIN_SPREAD = 0.2


class CalibrationError(ValueError):
    """A point set or calibration file that gives no usable calibration (one-line message)."""


@dataclass(frozen=True)
class PointPair:
    """One surveyed point: arena (x, y) and mocap (x, y) in metres, and optionally the robot's
    heading at it in both frames (rad; None: not surveyed)."""

    arena: tuple[float, float]
    mocap: tuple[float, float]
    arena_yaw: float | None = None
    mocap_yaw: float | None = None


@dataclass(frozen=True)
class Calibration:
    """a = R(rotation) m + translation; heading_arena = heading_mocap + rotation + heading_offset
    (angles in rad)."""

    rotation: float = 0.0
    translation: tuple[float, float] = (0.0, 0.0)
    heading_offset: float = 0.0

    def apply(self, xy: Sequence[float]) -> tuple[float, float]:
        """The arena position of a mocap position."""
        c, s = math.cos(self.rotation), math.sin(self.rotation)
        x, y = float(xy[0]), float(xy[1])
        return c * x - s * y + self.translation[0], s * x + c * y + self.translation[1]

    def yaw_correction(self) -> float:
        """What is added to a mocap heading: rotation + heading_offset (rad)."""
        return self.rotation + self.heading_offset


def wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def fit(points: Sequence[PointPair], max_residual: float = DEFAULT_MAX_RESIDUAL) -> tuple[Calibration, np.ndarray]:
    """(the least-squares calibration, the residual of each point in m); CalibrationError with
    one line for fewer than two points, points too close together, or a residual above
    max_residual."""
    if len(points) < 2:
        raise CalibrationError(f"{len(points)} point(s): a calibration needs at least 2 surveyed points")
    m = np.array([p.mocap for p in points], dtype=np.float64)
    a = np.array([p.arena for p in points], dtype=np.float64)
    if not (np.isfinite(m).all() and np.isfinite(a).all()):
        raise CalibrationError("a point is NaN or infinite")
    m_bar, a_bar = m.mean(axis=0), a.mean(axis=0)
    mc, ac = m - m_bar, a - a_bar
    spread = float(np.max(np.linalg.norm(ac, axis=1)))
    if spread < MIN_SPREAD / 2:
        raise CalibrationError(f"the arena points lie within {2 * spread:.3f} m of each other: survey points "
                               f"at least {MIN_SPREAD} m apart (the farther apart, the better the rotation)")
    theta = math.atan2(float(np.sum(mc[:, 0] * ac[:, 1] - mc[:, 1] * ac[:, 0])), float(np.sum(mc * ac)))
    c, s = math.cos(theta), math.sin(theta)
    rot = np.array([[c, -s], [s, c]])
    t = a_bar - rot @ m_bar
    residuals = np.linalg.norm(m @ rot.T + t - a, axis=1)
    offsets = [wrap(p.arena_yaw - (p.mocap_yaw + theta)) for p in points
               if p.arena_yaw is not None and p.mocap_yaw is not None]
    offset = math.atan2(sum(map(math.sin, offsets)), sum(map(math.cos, offsets))) if offsets else 0.0
    worst = int(np.argmax(residuals))
    if residuals[worst] > max_residual:
        raise CalibrationError(f"point {worst} {tuple(points[worst].arena)} is {100 * residuals[worst]:.1f} cm "
                               f"from the fit (threshold {100 * max_residual:.1f} cm): re-survey it or re-place "
                               "the robot; no calibration written")
    return Calibration(theta, (float(t[0]), float(t[1])), offset), residuals


# --------------------------------------------------------------------------- files
def _pair(values: Any, where: str) -> tuple[tuple[float, float], float | None]:
    if not isinstance(values, (list, tuple)) or len(values) not in (2, 3) or \
            not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        raise CalibrationError(f"{where}: expected [x, y] or [x, y, yaw_deg], got {values!r}")
    return (float(values[0]), float(values[1])), (math.radians(values[2]) if len(values) == 3 else None)


def load_points(path: str | Path) -> list[PointPair]:
    """Point pairs of a YAML file: `points: [{arena: [x, y, (yaw_deg)], mocap: [x, y, (yaw_deg)]}, ...]`."""
    try:
        data = load_yaml(path)
    except ConfigError as err:
        raise CalibrationError(str(err)) from None
    rows = data.get("points")
    if not isinstance(rows, list):
        raise CalibrationError(f"{path}: expected `points:` with a list of {{arena: [x, y], mocap: [x, y]}}")
    out = []
    for k, row in enumerate(rows):
        if not isinstance(row, dict) or set(row) != {"arena", "mocap"}:
            raise CalibrationError(f"{path}: points[{k}]: expected {{arena: [x, y], mocap: [x, y]}}, got {row!r}")
        (axy, ayaw), (mxy, myaw) = _pair(row["arena"], f"{path}: points[{k}].arena"), \
            _pair(row["mocap"], f"{path}: points[{k}].mocap")
        out.append(PointPair(axy, mxy, ayaw, myaw))
    return out


def load_survey(path: str | Path) -> list[tuple[tuple[float, float], float | None]]:
    """Surveyed arena points of a YAML file: `points: [[x, y, (yaw_deg)], ...]` (or {arena: ...})."""
    try:
        data = load_yaml(path)
    except ConfigError as err:
        raise CalibrationError(str(err)) from None
    rows = data.get("points")
    if not isinstance(rows, list) or not rows:
        raise CalibrationError(f"{path}: expected `points:` with a list of [x, y] or [x, y, yaw_deg]")
    return [_pair(r["arena"] if isinstance(r, dict) and "arena" in r else r, f"{path}: points[{k}]")
            for k, r in enumerate(rows)]


def save_calibration(path: str | Path, cal: Calibration, residuals: Sequence[float], info: dict | None = None) -> None:
    """Write a calibration file (atomically)."""
    doc = {"format": CALIBRATION_FORMAT, "rotation_deg": math.degrees(cal.rotation),
           "translation": [float(v) for v in cal.translation],
           "heading_offset_deg": math.degrees(cal.heading_offset),
           "residuals_m": [round(float(r), 5) for r in residuals], **(info or {})}
    header = ("# mocap-to-arena calibration (ros2 run pripg_deploy_node calibrate): arena = R(rotation) mocap "
              "+ translation,\n# heading_arena = heading_mocap + rotation + heading_offset; "
              "`go2 --calibration FILE` applies it\n")
    write_text_atomically(path, header + dump_yaml(doc))


def load_calibration(path: str | Path) -> Calibration:
    """The Calibration of a calibration file; CalibrationError with one line."""
    try:
        data = load_yaml(path)
    except ConfigError as err:
        raise CalibrationError(f"--calibration {err}") from None
    if data.get("format") != CALIBRATION_FORMAT:
        raise CalibrationError(f"--calibration {path}: not a {CALIBRATION_FORMAT} file (written by calibrate)")
    try:
        rotation = math.radians(float(data["rotation_deg"]))
        tx, ty = (float(v) for v in data["translation"])
        offset = math.radians(float(data.get("heading_offset_deg", 0.0)))
    except (KeyError, TypeError, ValueError) as exc:
        raise CalibrationError(f"--calibration {path}: needs rotation_deg, translation [x, y] and "
                               f"heading_offset_deg ({type(exc).__name__}: {exc})") from None
    if not all(math.isfinite(v) for v in (rotation, tx, ty, offset)):
        raise CalibrationError(f"--calibration {path}: values must be finite")
    return Calibration(rotation, (tx, ty), offset)


def report(points: Sequence[PointPair], cal: Calibration, residuals: Sequence[float]) -> str:
    """The fit and each point's residual, for the terminal."""
    lines = [f"rotation {math.degrees(cal.rotation):+.3f} deg, translation ({cal.translation[0]:+.4f}, "
             f"{cal.translation[1]:+.4f}) m, heading offset {math.degrees(cal.heading_offset):+.2f} deg"]
    for k, (p, r) in enumerate(zip(points, residuals)):
        lines.append(f"  point {k}: arena ({p.arena[0]:+.3f}, {p.arena[1]:+.3f}) mocap ({p.mocap[0]:+.4f}, "
                     f"{p.mocap[1]:+.4f}) residual {1000 * r:.1f} mm")
    return "\n".join(lines)
