"""rclpy QoS profiles built from the plain-data specs of pripg_core.topics."""

from __future__ import annotations

from pripg_core import topics
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


def profile(spec: topics.QosSpec) -> QoSProfile:
    """The rclpy QoSProfile of a QosSpec (KEEP_LAST history)."""
    return QoSProfile(
        depth=spec.depth, history=HistoryPolicy.KEEP_LAST,
        reliability=(ReliabilityPolicy.RELIABLE if spec.reliability == "reliable"
                     else ReliabilityPolicy.BEST_EFFORT),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if spec.durability == "transient_local"
                    else DurabilityPolicy.VOLATILE),
    )


BATCH_QOS = profile(topics.BATCH)
LATCHED_QOS = profile(topics.LATCHED)
