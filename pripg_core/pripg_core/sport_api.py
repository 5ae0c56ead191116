"""The Unitree Go2 sport API as used by the deploy node and the Go2 stand-in (unitree_ros2).

Requests are unitree_api/msg/Request on /api/sport/request (rt/api/sport/request on DDS);
Move's parameter is the JSON {"x": vx, "y": vy, "z": wz} in the body frame (m/s, rad/s).
"""

from __future__ import annotations

import json

DAMP = 1001
BALANCE_STAND = 1002
STOP_MOVE = 1003
STAND_UP = 1004
STAND_DOWN = 1005
RECOVERY_STAND = 1006
MOVE = 1008


def move_parameter(vx: float, vy: float, wz: float) -> str:
    """Move's JSON parameter for a body-frame velocity command."""
    return json.dumps({"x": float(vx), "y": float(vy), "z": float(wz)})
