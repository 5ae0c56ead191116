"""When the deploy node runs a control cycle: on its wall timer, or following the pose stream.

A fixed 1/rate timer samples the latest pose, so a pose waits for its command up to one pose
interval plus the timer's phase (at 120 Hz mocap and 50 Hz control the wait cycles through five
values spanning 6.67 ms, whatever the phase). Following the pose stream runs the cycle on the
pose's arrival instead, at once, but holds the control rate only where the mocap rate is a
multiple of it (50, 100, 150, 200, 250 ... Hz for 50 Hz control): a cycle then runs on every
k-th pose. The modes:

- ``timer``: every cycle on the timer;
- ``pose``: a cycle on the first pose that arrives once 1/rate - half a pose interval has
  passed since the last cycle (a 120 Hz stream then gives 60 Hz);
- ``auto`` (the default): ``pose`` while the measured mocap rate is within ``follow_tol`` of a
  multiple of the control rate (and left beyond ``leave_tol``), ``timer`` otherwise and until
  enough poses have arrived to tell.

In every mode the timer keeps running: it runs the cycle itself whenever no pose has run one
for 1.5 periods, so a pose stream that stops is still caught as stale within one cycle (safety.py).
ROS-free; go2_node.py feeds it arrival times (time.monotonic()).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

MODES = ("auto", "timer", "pose")


@dataclass
class TriggerConfig:
    mode: str = "auto"
    rate: float = 50.0  # control rate (Hz)
    window: int = 50  # accepted pose arrivals in the mocap-rate estimate
    min_arrivals: int = 25  # before auto may follow
    follow_tol: float = 0.02  # |f_pose / (k f_control) - 1| to start following
    leave_tol: float = 0.04  # ... and to stop following (hysteresis)
    gap: float = 0.1  # an arrival gap longer than this (s) restarts the estimate


class CycleTrigger:
    def __init__(self, cfg: TriggerConfig) -> None:
        if cfg.mode not in MODES:
            raise ValueError(f"trigger {cfg.mode!r}: need one of {', '.join(MODES)}")
        if not cfg.rate > 0:
            raise ValueError(f"control rate {cfg.rate}: need > 0")
        self.cfg = cfg
        self.period = 1.0 / cfg.rate
        self.arrivals: deque[float] = deque(maxlen=max(cfg.window, 2))
        self.following = cfg.mode == "pose"
        self.last_cycle = self.last_pose_cycle = -math.inf

    def pose_rate(self) -> float | None:
        """Arrival rate of the accepted poses in the window (Hz): 1 / the mean of the middle 60 %
        of the intervals. Trimming keeps a stall of this process (one long interval, then a
        burst of queued poses) and dropped poses out of it; the mean keeps a stream whose
        intervals alternate (a publisher that shares its thread, 7 and 13 ms) at its true rate.
        None with < 5 arrivals."""
        if len(self.arrivals) < 5:
            return None
        t = list(self.arrivals)
        intervals = sorted(b - a for a, b in zip(t, t[1:]))
        k = len(intervals) // 5
        middle = intervals[k:len(intervals) - k]
        mean = sum(middle) / len(middle)
        return 1.0 / mean if mean > 0 else None

    def multiple(self, rate: float | None) -> int | None:
        """k where the mocap rate `rate` (pose_rate()) is within follow_tol (leave_tol while
        following) of k x the control rate, else None."""
        if rate is None:
            return None
        k = round(rate / self.cfg.rate)
        tol = self.cfg.leave_tol if self.following else self.cfg.follow_tol
        return k if k >= 1 and abs(rate / (k * self.cfg.rate) - 1.0) <= tol else None

    def on_pose(self, now: float) -> bool:
        """An accepted pose arrived at `now`: True if a cycle is to run on it (the caller runs
        it, and calls cycle)."""
        restart = not self.arrivals or now - self.arrivals[-1] > self.cfg.gap
        if restart:
            self.arrivals.clear()
        self.arrivals.append(now)
        was_following = self.following
        rate = self.pose_rate()  # once per pose: it is on the way to the command
        if self.cfg.mode == "auto":
            self.following = (len(self.arrivals) >= self.cfg.min_arrivals
                              and self.multiple(rate) is not None)
        if not self.following:
            return False
        if restart or not was_following:
            # the stream (re)starts driving: the timer holds off for 1.5 periods, in which a
            # pose arrives 1/rate - half a pose interval after the timer's last cycle
            self.last_pose_cycle = now
        interval = self.period if rate is None else min(1.0 / rate, self.period)
        if now - self.last_cycle < self.period - 0.5 * interval:
            return False
        self.last_pose_cycle = now
        return True

    def on_timer(self, now: float) -> bool:
        """The 1/rate timer fired at `now`: True if a cycle should run on it."""
        if self.following and self.cfg.mode == "auto" and self.arrivals and \
                now - self.arrivals[-1] > self.cfg.gap:
            self.following = False  # the stream stopped: back on the timer
        return not self.following or now - self.last_pose_cycle > 1.5 * self.period

    def cycle(self, now: float) -> None:
        """A cycle ran at `now`."""
        self.last_cycle = now

    @property
    def current(self) -> str:
        """What drives the cycles now: "pose" or "timer"."""
        return "pose" if self.following else "timer"
