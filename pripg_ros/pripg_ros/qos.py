"""rclpy QoS profiles built from the plain-data specs of pripg_core.topics."""

from __future__ import annotations

from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from pripg_core import topics


def profile(spec: topics.QosSpec) -> QoSProfile:
    """The rclpy QoSProfile of a QosSpec (KEEP_LAST history; lifespan where the spec has one)."""
    extra = {} if spec.lifespan_s is None else {"lifespan": Duration(nanoseconds=round(1e9 * spec.lifespan_s))}
    return QoSProfile(
        depth=spec.depth, history=HistoryPolicy.KEEP_LAST,
        reliability=(ReliabilityPolicy.RELIABLE if spec.reliability == "reliable"
                     else ReliabilityPolicy.BEST_EFFORT),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if spec.durability == "transient_local"
                    else DurabilityPolicy.VOLATILE),
        **extra,
    )


BATCH_QOS = profile(topics.BATCH)
LATCHED_QOS = profile(topics.LATCHED)
COMMAND_QOS = profile(topics.COMMAND)
