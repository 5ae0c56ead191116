"""LiveMarkers: a node's low-rate visualization_msgs/MarkerArray publisher (pripg_ros.markers).

A timer at `rate` Hz calls the node's `build()` and publishes its markers, stamped now in
frame "world", but only while someone listens (RViz, Foxglove, a bag recorder, `ros2 topic
echo`): a training graph that nobody watches pays nothing. rate 0 turns it off (no publisher).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

from pripg_core import topics

from . import qos
from .markers import marker_array

# Markers are state, not a stream: a late subscriber needs only the newest array.
MARKER_QOS = qos.profile(topics.QosSpec(depth=1))


class LiveMarkers:
    """Publish `build()` on `topic` every 1/rate s (rate in Hz; 0: off)."""

    def __init__(self, node: Any, topic: str, rate: float, build: Callable[[], Iterable[Any]]) -> None:
        if not rate >= 0:
            raise ValueError(f"viz_rate must be >= 0 Hz (0: off), got {rate}")
        self.node, self.build = node, build
        self.publisher = None
        if rate > 0:
            from visualization_msgs.msg import MarkerArray

            self.publisher = node.create_publisher(MarkerArray, topic, MARKER_QOS)
            node.create_timer(1.0 / rate, self.publish)

    def publish(self) -> None:
        if self.publisher is None or self.publisher.get_subscription_count() == 0:
            return
        stamp = self.node.get_clock().now().to_msg()
        self.publisher.publish(marker_array(self.build(), stamp))
