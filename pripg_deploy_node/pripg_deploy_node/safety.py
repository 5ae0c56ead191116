"""Safety monitor of the deployment loop: which poses to trust and when the Go2 must stop.

Pose gate (every incoming pose):
  - a header frame_id other than the configured one (if one is set) -> rejected ("frame");
  - non-finite position or orientation -> rejected ("nonfinite");
  - a header stamp that does not advance (a repeated or reordered sample) -> rejected ("stamp");
    a zero stamp skips this check;
  - a jump from the last accepted pose beyond max_jump + max_speed * min(dt, max_gap) (dt
    between their arrivals; the robot is stopped when the pose is stale, so a longer gap
    allows no more motion) -> rejected ("jump"). A rejected pose never replaces the last good one, so
    after a real jump (tracking swapped, robot carried away) the poses stay rejected, the
    last good pose goes stale and the robot stays stopped: restart the node.

Decision (every control cycle, at time `now`, same clock as the arrivals):
  - WAIT: no pose accepted yet (nothing is sent);
  - STOP_STALE: the last accepted pose is older than pose_timeout (default 100 ms): StopMove
    within one cycle; it moves again as soon as a fresh pose is accepted;
  - GEOFENCE: the accepted position is outside the geofence (default: the arena walls):
    StopMove, latched, the node exits (code 3);
  - GOAL: the accepted position is within goal_radius of the goal (Arena: 0.3 m): StopMove,
    the node exits 0;
  - RUN: otherwise.
Staleness is measured on the receiver's clock (arrival time), not the header stamp, so that a
clock offset between the mocap PC and this computer cannot hide or fake an old pose.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

from pripg_core.arena import PAPER_GOAL

from .pose_input import PlanarPose


class Decision(enum.Enum):
    WAIT = "wait"
    RUN = "run"
    STOP_STALE = "stale"
    GEOFENCE = "geofence"
    GOAL = "goal"

    @property
    def stops(self) -> bool:
        return self in (Decision.STOP_STALE, Decision.GEOFENCE, Decision.GOAL)

    @property
    def terminal(self) -> bool:
        return self in (Decision.GEOFENCE, Decision.GOAL)


@dataclass(frozen=True)
class SafetyConfig:
    """Which poses the node trusts and where the robot must stop.

    pose_timeout: stop when the last accepted pose is older than this (s, > 0).
    max_jump: reject a pose farther than max_jump + max_speed * min(dt, max_gap) from the last
        accepted one (m, > 0).
    max_speed: the speed term of the jump test (m/s).
    max_gap: the longest arrival gap the jump test allows for (s).
    geofence: X_MIN X_MAX Y_MIN Y_MAX of the area the robot may be in (m); outside it the node
        stops and exits (code 3).
    goal: goal X Y in the arena frame (m).
    goal_radius: the goal is reached within this distance (m, > 0).
    pose_frame: accept only poses whose header.frame_id is this, e.g. world (empty: any).
    """

    pose_timeout: float = 0.1
    max_jump: float = 0.25
    max_speed: float = 1.0
    max_gap: float = 0.5
    geofence: tuple[float, float, float, float] = (-2.2, 2.0, -2.0, 3.5)
    goal: tuple[float, float] = PAPER_GOAL
    goal_radius: float = 0.3
    pose_frame: str = ""

    def __post_init__(self) -> None:
        if not self.pose_timeout > 0:
            raise ValueError(f"pose_timeout must be > 0, got {self.pose_timeout}")
        if not (self.max_jump > 0 and self.max_speed >= 0 and self.max_gap >= 0):
            raise ValueError("max_jump must be > 0, max_speed and max_gap >= 0")
        x0, x1, y0, y1 = self.geofence
        if not (x0 < x1 and y0 < y1):
            raise ValueError(f"geofence needs x_min < x_max and y_min < y_max, got {self.geofence}")
        if not self.goal_radius > 0:
            raise ValueError(f"goal_radius must be > 0, got {self.goal_radius}")
        if not all(math.isfinite(v) for v in (*self.geofence, *self.goal)):
            raise ValueError("geofence and goal must be finite")


@dataclass
class SafetyMonitor:
    config: SafetyConfig = field(default_factory=SafetyConfig)
    pose: PlanarPose | None = None  # last accepted pose
    arrival: float = -math.inf  # its arrival time
    stamp: float = 0.0  # its header stamp (s)
    rejected: dict[str, int] = field(default_factory=lambda: {"frame": 0, "nonfinite": 0, "stamp": 0,
                                                              "jump": 0})
    accepted: int = 0
    latched: Decision | None = None

    def offer(self, pose: PlanarPose, arrival: float, stamp: float = 0.0,
              frame_id: str | None = None) -> str | None:
        """Gate one pose (frame_id: its header's, None = not checked); returns None if
        accepted, else the rejection reason."""
        reason = None
        if self.config.pose_frame and frame_id is not None and frame_id != self.config.pose_frame:
            reason = "frame"
        elif not pose.finite():
            reason = "nonfinite"
        elif stamp > 0.0 and self.stamp > 0.0 and stamp <= self.stamp:
            reason = "stamp"
        elif self.pose is not None:
            dt = min(max(0.0, arrival - self.arrival), self.config.max_gap)
            dist = math.hypot(pose.x - self.pose.x, pose.y - self.pose.y)
            if dist > self.config.max_jump + self.config.max_speed * dt:
                reason = "jump"
        if reason is not None:
            self.rejected[reason] += 1
            return reason
        self.pose, self.arrival, self.stamp = pose, arrival, stamp
        self.accepted += 1
        return None

    def age(self, now: float) -> float:
        """Age of the last accepted pose (s); inf before the first."""
        return now - self.arrival if self.pose is not None else math.inf

    def decide(self, now: float) -> Decision:
        if self.latched is not None:
            return self.latched
        if self.pose is None:
            return Decision.WAIT
        if self.age(now) > self.config.pose_timeout:
            return Decision.STOP_STALE
        c = self.config
        x0, x1, y0, y1 = c.geofence
        if not (x0 <= self.pose.x <= x1 and y0 <= self.pose.y <= y1):
            self.latched = Decision.GEOFENCE
            return self.latched
        if math.hypot(self.pose.x - c.goal[0], self.pose.y - c.goal[1]) < c.goal_radius:
            self.latched = Decision.GOAL
            return self.latched
        return Decision.RUN
