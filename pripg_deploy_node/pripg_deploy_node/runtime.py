"""The deploy node's run (go2_node.py builds the node, pripg_ros.entry.run_node calls run()):

1. the stop guard (stop_guard.py) starts and arms, and the recorder (`--record`) starts and
   listens, before the first cycle; a failure there is one line and exit 2, nothing sent;
2. the control loop spins the node until the goal, the geofence, an error or SIGINT/SIGTERM;
   Ctrl-Z (SIGTSTP) sends StopMove, acknowledged, before the process suspends itself;
3. the final StopMove, acknowledged; only then is the guard released (a death before that
   leaves the stop to the guard) and the recorder stopped (so the final StopMove is in the bag).
"""

from __future__ import annotations

import gc
import os
import signal
import subprocess
import sys
import time
from typing import TYPE_CHECKING

from rclpy.duration import Duration
from rclpy.executors import Executor

from pripg_ros.executors import make_executor

from .stop_guard import StopGuard

if TYPE_CHECKING:
    import argparse

    from .go2_node import Go2DeployNode


def set_realtime_priority(flags: argparse.Namespace) -> None:
    """SCHED_FIFO at --realtime-priority N (> 0), before rclpy.init: the DDS threads inherit it.
    Without the right (CAP_SYS_NICE or an rtprio limit) a warning, and normal scheduling."""
    if flags.realtime_priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(flags.realtime_priority))
        except (OSError, AttributeError) as exc:
            print(f"go2: warning: SCHED_FIFO {flags.realtime_priority} not set ({exc}); normal "
                  "scheduling (grant CAP_SYS_NICE or an rtprio limit)", file=sys.stderr)


def run(node: Go2DeployNode, stop: list[str]) -> int:
    """Steps 1-3 above; the exit code (go2_node.py's docstring lists them)."""
    if stop:  # a signal while the policy loaded: nothing was sent, nothing to stop
        node.get_logger().info(f"{stop[0]}: stopping")
        return 0
    suspend: list[bool] = []
    signal.signal(signal.SIGTSTP, lambda _s, _f: suspend.append(True))  # Ctrl-Z
    executor = make_executor(node.cfg["executor"])
    recorder = start(node)
    executor.add_node(node)
    # The start-up objects (torch, rclpy: ~180k) go to the permanent generation. A full
    # collection over them takes 70-130 ms here, longer than the pose timeout; the loop
    # allocates too little to trigger one in runs of minutes (measured: the first came in
    # the teardown), but after freeze() one would scan only what the loop allocated.
    gc.collect()
    gc.freeze()
    try:
        while node.exit_code is None and not stop:
            executor.spin_once(timeout_sec=0.05)
            if suspend and not stop:
                suspend.clear()
                suspend_after_stop(node)
    except Exception as exc:  # never leave the robot moving: stop, then report
        node.get_logger().error(f"control loop failed: {exc!r}; stopping")
        node.exit_code = 1
    if stop:
        node.get_logger().info(f"{stop[0]}: stopping")
        node.exit_code = 0
    if node.guard is not None:
        node.guard.stopping()
    final_stop(node, executor)
    if node.guard is not None:  # only now: a death before this line leaves it to the guard
        node.guard.release()
    if recorder is not None:
        stop_recording(recorder)
    return node.exit_code


def start(node: Go2DeployNode) -> subprocess.Popen | None:
    """Arm the stop guard (unless --no-stop-guard or a dry run) and start the recorder
    (--record); the recorder's process, or None. ValueError if either cannot start: what
    started is released first (the guard then sends nothing: nothing was sent)."""
    recorder = None
    try:
        if node.sender is not None and node.cfg["stop_guard"]:
            node.guard = StopGuard(node.cfg["output"], node.sender.publisher.topic_name,
                                   node.cfg["stop_ack_timeout"], node.cfg["hang_timeout"])
        if node.record is not None:
            recorder = start_recording(node, node.record)
        if node.guard is not None:
            node.guard.wait_armed()
    except ValueError:
        if node.guard is not None:
            node.guard.release()
        if recorder is not None:
            stop_recording(recorder)
        raise
    return recorder


def suspend_after_stop(node: Go2DeployNode) -> None:
    """Ctrl-Z (SIGTSTP): StopMove, acknowledged (<= 0.5 s), then the process stops itself.
    After SIGCONT (`fg`) the loop goes on; the last pose is stale by then, so the robot
    stays stopped until fresh poses arrive."""
    node.get_logger().warning("SIGTSTP: StopMove, then suspended (fg or SIGCONT resumes)")
    node.shaper.reset()
    if node.sender is not None:
        node.send(None)
        node.last_stop, node.last_cmd = time.monotonic(), "stop"
        node.sender.publisher.wait_for_all_acked(Duration(nanoseconds=500_000_000))
    os.kill(os.getpid(), signal.SIGSTOP)
    node.get_logger().info("resumed: moving again once the poses are fresh")


def final_stop(node: Go2DeployNode, executor: Executor) -> None:
    """StopMove as the last message, delivered: wait (<= stop_ack_timeout) for the robot's
    Response to it or, failing that, for every subscriber's DDS acknowledgement (Fast DDS
    acknowledges on its heartbeat, every ~3 s by default)."""
    if node.sender is None:
        return
    request_id = node.send(None)
    node.last_cmd = "stop"
    timeout = node.cfg["stop_ack_timeout"]
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if node.sender.answered(request_id) or \
                node.sender.publisher.wait_for_all_acked(Duration(nanoseconds=1_000_000)):
            return
        executor.spin_once(timeout_sec=0.01)
    node.get_logger().warning(f"final StopMove not acknowledged within {timeout} s")


# ------------------------------------------------------------------ the recorder (--record)
def start_recording(node: Go2DeployNode, directory: str) -> subprocess.Popen:
    """Start the recorder (own process group: a Ctrl-C reaches this node first, so the final
    StopMove is recorded before the bag closes) and wait, before the control loop runs, until
    it listens to every topic that has a publisher and our command publisher has matched it
    (so the first command, and the poses it came from, are in the bag)."""
    from pripg_bag.bag_io import record_command

    bag = directory or time.strftime("bags/go2-%Y%m%d-%H%M%S")
    if os.path.exists(bag):
        raise ValueError(f"--record {bag}: already exists (a bag is never overwritten)")
    topics = [node.resolve_topic_name(node.cfg["pose_topic"]), node.status_pub.topic_name]
    if node.viz.publisher is not None:  # the live markers (path, goal, command) too
        topics.append(node.viz.publisher.topic_name)
    watched = node.status_pub if node.sender is None else node.sender.publisher
    if node.sender is not None:
        topics.append(watched.topic_name)
    proc = subprocess.Popen(record_command(bag, topics, stop_with_parent=True), stdin=subprocess.DEVNULL,
                            start_new_session=True)

    def recorder_listens(topic: str) -> bool:
        return any(i.node_name == "pripg_recorder" for i in node.get_subscriptions_info_by_topic(topic))

    def matched() -> bool:
        # the recorder subscribes to every topic that has a publisher now (ours, and the pose
        # stream too, so a short run is not over before its poses are recorded), and our
        # command publisher has matched every subscriber
        return (all(recorder_listens(t) for t in topics if node.count_publishers(t) > 0)
                and watched.get_subscription_count() >= node.count_subscribers(watched.topic_name))

    deadline = time.monotonic() + 30.0
    while not matched():  # no spinning meanwhile: no command goes out before the bag listens
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            raise ValueError(f"--record {bag}: the recorder did not start")
        time.sleep(0.05)
    node.get_logger().info(f"recording {', '.join(topics)} to {bag}")
    return proc


def stop_recording(proc: subprocess.Popen) -> None:
    """SIGINT the recorder (it closes the bag after the final StopMove is in)."""
    from pripg_bag.bag_io import stop_recorder

    stop_recorder(proc)
