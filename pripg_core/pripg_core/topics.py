"""The node graph's topic contract as plain data: names and QoS choices (no rclpy here).

Every node builds its rclpy QoS profiles from these specs (pripg_ros.qos), so the sim, planner,
learner, deploy and bag nodes agree on names and QoS by construction. Training topic names are
relative: a sim started in namespace /sim1 publishes /sim1/pripg/observation, and its planner
and the learner follow it there.

Public (learner) topics: OBSERVATION, ACTION, PLAN (service), METRICS.
Privileged (planner-only) topics: PRIVILEGED_STATE, PRIVILEGED_ARENA. Their names all start
with PRIVILEGED_PREFIX, which the learner must never subscribe to (a graph test checks).
"""

from __future__ import annotations

from dataclasses import dataclass

# ------------------------------------------------------------------- training graph
OBSERVATION = "pripg/observation"
ACTION = "pripg/action"
PLAN = "pripg/plan"
METRICS = "pripg/metrics"
PRIVILEGED_PREFIX = "pripg/privileged/"
PRIVILEGED_STATE = PRIVILEGED_PREFIX + "state"
PRIVILEGED_ARENA = PRIVILEGED_PREFIX + "arena"

# ------------------------------------------------------------------ deployment graph
POSE = "/vrpn_mocap/go2/pose"  # vrpn_mocap's PoseStamped of the tracker "go2"
SPORT_REQUEST = "/api/sport/request"  # unitree_api/msg/Request (rt/api/sport/request on DDS)
SPORT_RESPONSE = "/api/sport/response"
CMD_VEL = "/cmd_vel"  # geometry_msgs/Twist of the community bridge (--output twist)
DEPLOY_STATUS = "pripg/deploy/status"


@dataclass(frozen=True)
class QosSpec:
    """A QoS choice as plain data; pripg_ros.qos.profile() turns it into an rclpy QoSProfile.

    Attributes:
        reliability: "reliable" or "best_effort".
        durability: "volatile" or "transient_local" (latched).
        depth: KEEP_LAST history depth.
    """

    reliability: str = "reliable"
    durability: str = "volatile"
    depth: int = 10

    def __post_init__(self) -> None:
        if self.reliability not in ("reliable", "best_effort"):
            raise ValueError(f"QosSpec.reliability must be reliable or best_effort, got {self.reliability!r}")
        if self.durability not in ("volatile", "transient_local"):
            raise ValueError(f"QosSpec.durability must be volatile or transient_local, got {self.durability!r}")
        if self.depth < 1:
            raise ValueError(f"QosSpec.depth must be >= 1, got {self.depth}")


# Lock-step batches: reliable, a short queue (one batch is in flight at a time).
BATCH = QosSpec(depth=10)
# Arena geometry: latched, a late planner still gets it.
LATCHED = QosSpec(durability="transient_local", depth=1)
