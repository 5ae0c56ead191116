"""The node graph's topic contract as plain data: names and QoS choices (no rclpy here).

Every node builds its rclpy QoS profiles from these specs (pripg_ros.qos), so the sim, planner,
learner, deploy and bag nodes agree on names and QoS by construction. Training topic names are
relative: a sim started in namespace /sim1 publishes /sim1/pripg/observation, and its planner
and the learner follow it there.

Public (learner) topics: OBSERVATION, ACTION, PLAN (service), SIM_STATE and PLANNER_STATE
(services), METRICS.
Privileged (planner-only) topics: PRIVILEGED_STATE, PRIVILEGED_ARENA. Their names all start
with PRIVILEGED_PREFIX, which the learner must never subscribe to (a graph test checks).
"""

from __future__ import annotations

from dataclasses import dataclass

# ------------------------------------------------------------------- training graph
OBSERVATION = "pripg/observation"
ACTION = "pripg/action"
PLAN = "pripg/plan"
SIM_STATE = "pripg/sim_state"  # service pripg_msgs/SimState: save / restore the sim's envs
PLANNER_STATE = "pripg/planner_state"  # service pripg_msgs/PlannerState: REAP's warm starts
METRICS = "pripg/metrics"
PRIVILEGED_PREFIX = "pripg/privileged/"
PRIVILEGED_STATE = PRIVILEGED_PREFIX + "state"
PRIVILEGED_ARENA = PRIVILEGED_PREFIX + "arena"
# Live markers (visualization_msgs/MarkerArray, frame "world") for RViz and Foxglove: the sim's
# arena, robots and paths (and the deploy node's path, goal and command), the planner's horizons.
# They show privileged geometry: for people and bags, never an input of the learner.
VIZ = "pripg/viz"
VIZ_PLAN = "pripg/viz/plan"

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
        lifespan_s: a sample older than this (s, from its source timestamp) is removed from the
            writer's history, so it is never resent, and readers drop it; None = forever.
    """

    reliability: str = "reliable"
    durability: str = "volatile"
    depth: int = 10
    lifespan_s: float | None = None

    def __post_init__(self) -> None:
        if self.reliability not in ("reliable", "best_effort"):
            raise ValueError(f"QosSpec.reliability must be reliable or best_effort, got {self.reliability!r}")
        if self.durability not in ("volatile", "transient_local"):
            raise ValueError(f"QosSpec.durability must be volatile or transient_local, got {self.durability!r}")
        if self.depth < 1:
            raise ValueError(f"QosSpec.depth must be >= 1, got {self.depth}")
        if self.lifespan_s is not None and not self.lifespan_s > 0:
            raise ValueError(f"QosSpec.lifespan_s must be > 0 or None, got {self.lifespan_s}")


# Lock-step batches: reliable, a short queue (one batch is in flight at a time).
BATCH = QosSpec(depth=10)
# Arena geometry: latched, a late planner still gets it.
LATCHED = QosSpec(durability="transient_local", depth=1)
# Velocity commands to the robot (sport Request or Twist). A reliable writer resends what is
# still in its history once a dropped link returns, and the Go2 executes whatever arrives: depth 1
# keeps only the newest command, and a lifespan of the pose timeout (100 ms) drops even that one
# when the node has stopped sending. Measured over a veth link down for 1 s, 50 Hz reliable
# stream: depth 10 delivered the queued samples at once, up to 0.2 s old; lifespan 0.1 s alone,
# up to 95 ms; depth 1, 5 ms. The lifespan counts from the sample's source timestamp: readers
# that check it need the two computers' clocks in step (NTP/chrony).
COMMAND = QosSpec(depth=1, lifespan_s=0.1)
