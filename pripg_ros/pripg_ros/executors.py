"""The executor that spins a training-graph node: rclpy's EventsExecutor or the SingleThreadedExecutor.

`--executor events` (the default of sim, reap and train) is rclpy.experimental.EventsExecutor:
callbacks dispatched from C++, without the wait set that the SingleThreadedExecutor rebuilds in
Python on every spin. In the training graph it cut the three nodes' CPU time per vector step
by 12-15% (side by side here; with train's CPU pinning, docs/results.md, Benchmarks, has the
rates). `--executor single` is the
SingleThreadedExecutor, where an rclpy has no EventsExecutor. Never the MultiThreadedExecutor:
it busy-loops in this rclpy (FACTS.md).

The EventsExecutor of rclpy 7.1 hangs in spin() and in spin_once() without a timeout, and it
sends a service callback's return value at once (no coroutine callbacks): every loop of ours
spins with a finite timeout, and the planner answers a request that waits for its state from
its own callbacks (reap_node).
"""

from __future__ import annotations

import argparse
import logging
from typing import Any

EXECUTORS = ("events", "single")
DEFAULT = "events"

log = logging.getLogger(__name__)


def make_executor(kind: str = DEFAULT, context: Any = None) -> Any:
    """A new executor of `kind` (EXECUTORS) on `context` (default: rclpy's); the
    SingleThreadedExecutor, logged, where this rclpy has no EventsExecutor."""
    from rclpy.executors import SingleThreadedExecutor

    if kind not in EXECUTORS:
        raise ValueError(f"executor {kind!r}: expected one of {', '.join(EXECUTORS)}")
    if kind == "events":
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:
            log.warning("this rclpy has no EventsExecutor: spinning on the SingleThreadedExecutor")
        else:
            return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


def add_executor_flag(parser: argparse.ArgumentParser, whose: str = "") -> None:
    """The --executor flag of a node that spins in the training graph; `whose` names, in its
    help, which nodes it sets when that is more than the node itself."""
    parser.add_argument("--executor", choices=EXECUTORS, default=DEFAULT,
                        help=f"rclpy executor{' ' + whose if whose else ''}: events "
                        "(rclpy.experimental.EventsExecutor, faster) or single (SingleThreadedExecutor)")
