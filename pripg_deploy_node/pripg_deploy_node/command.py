"""Policy action -> Go2 velocity command (Section VI-F and the authors' real-robot code).

Per control cycle (50 Hz):
  1. heading compensation (world -> body rotation): the policy was trained with the heading
     held at the spawn yaw psi_0 = +90 deg (Arena.spawn_yaw), so its body-frame action u means
     the world velocity R(psi_0) u. On the robot at heading psi the same world velocity is the
     body command R(psi)^T R(psi_0) u (frames.py); at psi = psi_0 this is u itself;
  2. clamp to the robot limits (per axis);
  3. first-order smoothing with time constant 0.2 s: v += (1 - exp(-dt / tau)) (u - v);
  4. yaw hold: wz = gain * wrap(psi_ref - psi), gain 1.5 (authors), clipped to the wz limit;
  5. the Unitree sport request: Move (api_id 1008, parameter JSON {"x": vx, "y": vy, "z": wz},
     header.policy.noreply = true as SportClient sends it) on /api/sport/request, StopMove
     (api_id 1003, parameter "{}", answered) to stop; or geometry_msgs/Twist
     (linear.x, linear.y, angular.z) for bridges such as go2_ros2_sdk, where the stop is a zero
     Twist. Note: go2_ros2_sdk ignores an all-zero Twist, so with that bridge zero does NOT
     stop the robot; prefer the sport API output (the default) on a real Go2.
"""

from __future__ import annotations

import itertools
import json
import math
import time
from dataclasses import dataclass

from pripg_core import sport_api
from pripg_core.frames import HEADING_REF
from pripg_core.task import ACTION_LIMIT

from .pose_input import wrap_angle

API_ID_STOP_MOVE = sport_api.STOP_MOVE
API_ID_MOVE = sport_api.MOVE


# The Go2 sport service's Move ranges (Unitree): vx in [-2.5, 3.8] m/s, vy in [-1, 1] m/s,
# vyaw in [-4, 4] rad/s. The shaper's limits are symmetric, so each must fit both sides.
SPORT_RANGES = {"max_vx": (-2.5, 3.8), "max_vy": (-1.0, 1.0), "max_wz": (-4.0, 4.0)}


@dataclass(frozen=True)
class CommandConfig:
    """How a policy action becomes the robot's velocity command (steps 1-4 above).

    max_vx: forward speed limit |vx| (m/s, > 0; the Go2's sport range allows up to 2.5).
    max_vy: sideways speed limit |vy| (m/s, > 0; the Go2's sport range allows up to 1.0).
    max_wz: yaw rate limit |wz| (rad/s, >= 0; the Go2's sport range allows up to 4.0).
    smoothing_tau: time constant of the first-order command smoothing (s), 0 = off.
    yaw_hold_gain: yaw hold gain wz = gain * (yaw_ref - yaw) (1/s), 0 = off.
    yaw_ref: the heading held, and the one the policy was trained at (rad).
    heading_compensation: rotate the policy's action by yaw_ref - yaw (step 1), so that it
        means the world velocity it was trained for at any heading.
    """

    max_vx: float = ACTION_LIMIT
    max_vy: float = ACTION_LIMIT
    max_wz: float = 0.6
    smoothing_tau: float = 0.2
    yaw_hold_gain: float = 1.5
    yaw_ref: float = HEADING_REF
    heading_compensation: bool = True

    def __post_init__(self) -> None:
        if not (self.max_vx > 0 and self.max_vy > 0 and self.max_wz >= 0):
            raise ValueError("robot limits must be > 0 (max_wz >= 0)")
        for name, (lo, hi) in SPORT_RANGES.items():
            value = getattr(self, name)
            if value > min(-lo, hi):
                raise ValueError(f"--{name.replace('_', '-')} {value:g} is outside the Go2's sport range "
                                 f"[{lo:g}, {hi:g}] (the limit applies both ways: at most {min(-lo, hi):g})")
        if self.smoothing_tau < 0 or self.yaw_hold_gain < 0:
            raise ValueError("smoothing_tau and yaw_hold_gain must be >= 0")
        if not math.isfinite(self.yaw_ref):
            raise ValueError("yaw_ref must be finite")


@dataclass(frozen=True)
class VelocityCommand:
    """Body-frame command: vx forward, vy left (m/s), wz yaw rate (rad/s)."""

    vx: float
    vy: float
    wz: float

    def as_tuple(self) -> tuple[float, float, float]:
        return (self.vx, self.vy, self.wz)


STOP = VelocityCommand(0.0, 0.0, 0.0)


class CommandShaper:
    """Steps 1-4 above, with the smoothing state. reset() after every stop.

    Plain float arithmetic (no numpy): it runs once per 20 ms cycle on the latency path."""

    def __init__(self, config: CommandConfig = CommandConfig()) -> None:
        self.config = config
        self._v = [0.0, 0.0]
        self._t: float | None = None

    def reset(self) -> None:
        self._v = [0.0, 0.0]
        self._t = None

    def __call__(self, action, yaw: float, now: float) -> VelocityCommand:
        c = self.config
        ux, uy = float(action[0]), float(action[1])
        if not (math.isfinite(ux) and math.isfinite(uy) and math.isfinite(yaw)):
            raise ValueError("action and yaw must be finite")
        if c.heading_compensation:  # R(yaw)^T R(yaw_ref) u = R(yaw_ref - yaw) u (frames.py)
            d = c.yaw_ref - yaw
            cd, sd = math.cos(d), math.sin(d)
            ux, uy = cd * ux - sd * uy, sd * ux + cd * uy
        ux = min(max(ux, -c.max_vx), c.max_vx)
        uy = min(max(uy, -c.max_vy), c.max_vy)
        if c.smoothing_tau > 0:
            dt = 0.02 if self._t is None else min(max(now - self._t, 0.0), 0.1)
            a = 1.0 - math.exp(-dt / c.smoothing_tau)
            self._v = [self._v[0] + a * (ux - self._v[0]), self._v[1] + a * (uy - self._v[1])]
        else:
            self._v = [ux, uy]
        self._t = now
        wz = 0.0
        if c.yaw_hold_gain > 0:
            wz = min(max(c.yaw_hold_gain * wrap_angle(c.yaw_ref - yaw), -c.max_wz), c.max_wz)
        return VelocityCommand(self._v[0], self._v[1], wz)


# ------------------------------------------------------------------ Unitree sport requests
_ids = itertools.count(1)


def request_id() -> int:
    """A unique request id (time in ns plus a counter), as the sport client makes them."""
    return (time.time_ns() // 1000) * 1000 + next(_ids) % 1000


def move_parameter(cmd: VelocityCommand) -> str:
    """Move's parameter JSON {"x": vx, "y": vy, "z": wz}."""
    return f'{{"x": {cmd.vx:.5f}, "y": {cmd.vy:.5f}, "z": {cmd.wz:.5f}}}'  # json.dumps is 5x slower


def fill_request(msg, api_id: int, parameter: str = "{}", noreply: bool = False, identity: int | None = None):
    """Fill a unitree_api/msg/Request as Unitree's SportClient does: a time-based id, the api id,
    the JSON parameter ("{}" for a request without one), and header.policy.noreply (True: the
    robot sends no Response). Returns msg."""
    msg.header.identity.id = request_id() if identity is None else int(identity)
    msg.header.identity.api_id = int(api_id)
    msg.header.policy.noreply = bool(noreply)
    msg.parameter = parameter
    return msg


def fill_sport_request(msg, cmd: VelocityCommand | None, identity: int | None = None, noreply: bool = True):
    """Move for a command (noreply, as SportClient sends it at 50 Hz), StopMove ("{}", an
    answer wanted) for None. Returns msg."""
    if cmd is None:
        return fill_request(msg, API_ID_STOP_MOVE, "{}", False, identity)
    return fill_request(msg, API_ID_MOVE, move_parameter(cmd), noreply, identity)


def fill_twist(msg, cmd: VelocityCommand | None):
    """Fill a geometry_msgs/Twist; stop = zero Twist (ignored by go2_ros2_sdk, see above)."""
    cmd = STOP if cmd is None else cmd
    msg.linear.x, msg.linear.y, msg.linear.z = cmd.vx, cmd.vy, 0.0
    msg.angular.x, msg.angular.y, msg.angular.z = 0.0, 0.0, cmd.wz
    return msg


def parse_sport_request(api_id: int, parameter: str) -> VelocityCommand | None:
    """Inverse of fill_sport_request for a receiver (the Go2 stand-in): the commanded
    velocity of a Move, None for StopMove; ValueError for anything else or bad JSON."""
    if api_id == API_ID_STOP_MOVE:
        return None
    if api_id != API_ID_MOVE:
        raise ValueError(f"unsupported sport api_id {api_id}")
    try:
        p = json.loads(parameter)
        cmd = VelocityCommand(float(p["x"]), float(p["y"]), float(p["z"]))
    except (ValueError, TypeError, KeyError) as exc:
        raise ValueError(f"bad Move parameter {parameter!r}: {exc}") from None
    if not all(math.isfinite(v) for v in cmd.as_tuple()):
        raise ValueError(f"non-finite Move parameter {parameter!r}")
    return cmd
