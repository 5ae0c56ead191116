"""The deploy node's run (go2_node.py builds the node, pripg_ros.entry.run_node calls run()):

1. configure (the node's on_configure): the policy is loaded, the stop guard (stop_guard.py)
   starts and arms, and the recorder (`--record`) starts and listens; a failure there is one
   line and exit 2, nothing sent;
2. --autostart: once the robot's state has come and the graph has settled, activate (a refusal
   is one line and its exit code); --no-autostart: the lifecycle services drive the node;
3. the control loop spins the node until the goal, the geofence, a refusal, another controller,
   an error, the shutdown transition or SIGINT/SIGTERM; Ctrl-Z (SIGTSTP) sends StopMove,
   acknowledged, before the process suspends itself;
4. the final StopMove, answered or acknowledged; only then is the guard released (a death
   before that leaves the stop to the guard) and the recorder stopped (so the final StopMove is
   in the bag).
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
from rclpy.lifecycle import TransitionCallbackReturn

from pripg_ros.executors import make_executor

from .other_publishers import DISCOVERY_S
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
    """Steps 1-4 above; the exit code (go2_node.py's docstring lists them)."""
    if stop:  # a signal while the node was built: nothing was sent, nothing to stop
        node.get_logger().info(f"{stop[0]}: stopping")
        return 0
    suspend: list[bool] = []
    signal.signal(signal.SIGTSTP, lambda _s, _f: suspend.append(True))  # Ctrl-Z
    executor = make_executor(node.cfg.executor)
    executor.add_node(node)
    # The start-up objects (torch, rclpy: ~180k) go to the permanent generation. A full
    # collection over them takes 70-130 ms here, longer than the pose timeout; after freeze()
    # one would scan only what the loop allocated.
    gc.collect()
    gc.freeze()
    if node.cfg.autostart:
        code = autostart(node, executor, stop)  # a ValueError (configure) is `go2: error: ...`, exit 2
        if code is not None:
            release(node)
            return code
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
    release(node)
    return node.exit_code


def autostart(node: Go2DeployNode, executor: Executor, stop: list[str]) -> int | None:
    """--autostart: configure, wait for the robot's state and a settled graph, activate. The
    exit code of a refused transition (nothing was sent but the StopMove of final_stop), or None
    once active."""
    if node.trigger_configure() != TransitionCallbackReturn.SUCCESS:
        # a bad policy file or a guard that cannot start: one line `go2: error: ...`, exit 2
        raise ValueError(node.failure[1] if node.failure else "configure failed")
    t0 = warned = time.monotonic()
    while not stop and node.exit_code is None:
        now = time.monotonic()
        waiting = []
        if node.use_state and (node.robot.mode is None or not node.robot.fresh(now)):
            waiting.append(f"the robot's state on {node.cfg.state_topic}")
        watching = node.sender is not None and not node.cfg.allow_other_publishers
        if watching and (now - max(t0, node.started + DISCOVERY_S) < 2 * node.others.grace or node.others.pending(now)):
            waiting.append("the graph")
        if not waiting:
            break
        if now - warned > 5.0:
            warned = now
            node.get_logger().warning(f"waiting for {' and '.join(waiting)} (is the robot on, its sport service "
                                      "running, the network and ROS_DOMAIN_ID right?)")
        executor.spin_once(timeout_sec=0.02)
    if stop or node.exit_code is not None:
        return None
    if node.trigger_activate() != TransitionCallbackReturn.SUCCESS:
        code, line = node.failure or (1, "activation failed")
        final_stop(node, executor)
        return code
    return None


def start(node: Go2DeployNode) -> tuple[StopGuard | None, subprocess.Popen | None]:
    """Arm the stop guard (unless --no-stop-guard or a dry run) and start the recorder
    (--record); (the guard, the recorder's process). ValueError if either cannot start: what
    started is released first (the guard then sends nothing: nothing was sent)."""
    guard = recorder = None
    try:
        if node.sender is not None and node.cfg.stop_guard:
            guard = StopGuard(node.cfg.output, node.sender.publisher.topic_name,
                              node.cfg.stop_ack_timeout, node.cfg.hang_timeout)
        if node.record is not None:
            recorder = start_recording(node, node.record)
        if guard is not None:
            guard.wait_armed()
    except ValueError:
        if guard is not None:
            guard.release()
        if recorder is not None:
            stop_recording(recorder)
        raise
    return guard, recorder


def release(node: Go2DeployNode) -> None:
    """After the final StopMove: the guard exits silently (a death before this line leaves the
    stop to the guard), the recorder closes its bag (with the final StopMove in it)."""
    if node.guard is not None:
        node.guard.release()
        node.guard = None
    if node.recorder is not None:
        stop_recording(node.recorder)
        node.recorder = None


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
    answer to it or, failing that, for every subscriber's DDS acknowledgement (Fast DDS
    acknowledges on its heartbeat, every ~3 s by default)."""
    if node.sender is None:
        return
    request_id = node.send(None)
    node.last_cmd = "stop"
    timeout = node.cfg.stop_ack_timeout
    deadline = time.monotonic() + timeout
    acked = False
    while time.monotonic() < deadline:
        if node.sender.answered(request_id):
            code = node.sender.answer(request_id)
            node.get_logger().info(f"final StopMove answered by the robot (code {code})")
            return
        if not acked and node.sender.publisher.wait_for_all_acked(Duration(nanoseconds=1_000_000)):
            acked = True  # delivered; a sport robot's answer may still come
            if node.cfg.output != "sport" or not node.sender.responses:
                break
            deadline = min(deadline, time.monotonic() + 0.5)
        executor.spin_once(timeout_sec=0.01)
    if acked:
        node.get_logger().info("final StopMove acknowledged by every subscriber (no answer from a robot)")
    else:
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
    topics = [node.resolve_topic_name(node.cfg.pose_topic), node.status_pub.topic_name]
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
