"""pripg_ros.executors: the --executor of the graph's nodes. Both kinds spin a node's timer, and
a kind that does not exist is a one-line error (the planner's deferred answers on both
executors: test_reap_node.py)."""

from __future__ import annotations

import pytest

from pripg_ros.executors import EXECUTORS, make_executor


@pytest.mark.parametrize("kind", EXECUTORS)
def test_each_executor_spins_a_timer(kind) -> None:
    import rclpy
    from rclpy.node import Node

    context = rclpy.Context()
    rclpy.init(context=context, args=[])
    try:
        node = Node("pripg_executor_probe", context=context, start_parameter_services=False)
        fired = []
        node.create_timer(0.01, lambda: fired.append(1))
        executor = make_executor(kind, context)
        assert ("Events" in type(executor).__name__) == (kind == "events")
        executor.add_node(node)
        for _ in range(100):
            executor.spin_once(timeout_sec=0.05)
            if len(fired) >= 3:
                break
        assert len(fired) >= 3
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_an_unknown_executor_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="executor 'multi': expected one of events, single"):
        make_executor("multi")
