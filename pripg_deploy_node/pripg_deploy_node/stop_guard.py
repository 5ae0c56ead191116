"""The stop guard: a StopMove even when the deploy node is killed (SIGKILL, OOM, segfault).

The node (go2_node.py) starts this process before its control loop and holds the write end of a
pipe on the guard's stdin. The guard creates its own publisher on the command topic (same type
and reliable QoS as the node's), reports "armed" on stdout, and then blocks on the pipe:

- the node ends cleanly (goal, geofence, Ctrl-C, SIGTERM, an error it caught): it sends its own
  final StopMove, writes "done" and closes the pipe; the guard exits and sends nothing;
- the node dies without a word (the kernel closes the pipe, so the guard sees EOF at once, or the
  guard is re-parented): the guard publishes StopMove (a zero Twist on `--output twist`) a few
  times over 0.1 s, so that it is the last message even if one of the node's last Moves is
  still in flight, waits up to --stop-ack-timeout for every subscriber's acknowledgement, and
  exits 0.

It ignores SIGINT and SIGTERM while the node lives: a Ctrl-C in the terminal reaches the whole
process group, and the node, which handles it, still needs its guard until its own stop is out.

    python -m pripg_deploy_node.stop_guard --output sport|twist --topic T [--stop-ack-timeout S]
"""

from __future__ import annotations

import argparse
import os
import select
import signal
import sys
import time

READY, DONE = "armed", "done"
REPEATS, REPEAT_GAP = 3, 0.05  # StopMoves sent on the node's death, and the gap (s)


def wait_for_parent(parent: int) -> bool:
    """Block until the node closes the pipe on stdin or dies. True if it died without "done"."""
    data = b""
    while True:
        ready, _, _ = select.select([sys.stdin.buffer], [], [], 0.1)
        if ready:
            chunk = os.read(sys.stdin.fileno(), 256)
            if not chunk:  # EOF: the node closed the pipe, or the kernel did when it died
                return DONE.encode() not in data
            data = (data + chunk)[-64:]
        elif os.getppid() != parent:  # re-parented: the node died (and the pipe is shared)
            return DONE.encode() not in data


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="stop_guard", description=__doc__.splitlines()[0])
    p.add_argument("--output", choices=["sport", "twist"], required=True)
    p.add_argument("--topic", required=True)
    p.add_argument("--stop-ack-timeout", type=float, default=3.5)
    a = p.parse_args(argv)
    parent = os.getppid()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)

    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions

    from .command import fill_sport_request, fill_twist

    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)  # keep SIG_IGN
    node = rclpy.create_node("pripg_go2_stop_guard")
    if a.output == "sport":
        from unitree_api.msg import Request as Msg
        fill = fill_sport_request
    else:
        from geometry_msgs.msg import Twist as Msg
        fill = fill_twist
    pub = node.create_publisher(Msg, a.topic, QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    print(READY, flush=True)
    try:
        if not wait_for_parent(parent):
            return 0
        log = node.get_logger()
        deadline = time.monotonic() + a.stop_ack_timeout
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.01)  # no robot matched yet: give discovery until the deadline
        for k in range(REPEATS):
            if k:
                time.sleep(REPEAT_GAP)
            pub.publish(fill(Msg(), None))
        left = max(deadline - time.monotonic(), 0.0)
        acked = pub.wait_for_all_acked(Duration(nanoseconds=int(1e9 * left)))
        log.error(f"the deploy node (pid {parent}) died without stopping: StopMove sent on "
                  f"{a.topic} ({pub.get_subscription_count()} subscriber(s), "
                  f"{'acknowledged' if acked else 'NOT acknowledged'})")
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    raise SystemExit(main())
