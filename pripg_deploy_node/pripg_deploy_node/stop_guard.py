"""The stop guard: a StopMove even when the deploy node is killed (SIGKILL, OOM, segfault) or
its control loop stops running (a hang, SIGSTOP).

The deploy node's run (runtime.py) starts this process (`StopGuard`) before its control loop.
It holds the write end of a pipe on the guard's stdin and bumps a heartbeat counter (8 bytes of
a shared mapping, no system call) every control cycle. The guard creates its own publisher on
the command topic (the node's sender class, so the same type and reliable QoS; senders.py),
reports "armed" on stdout, and then watches:

- the node ends cleanly (goal, geofence, Ctrl-C, SIGTERM, an error it caught): it sends its own
  final StopMove, writes "done" and closes the pipe; the guard exits and sends nothing;
- the node dies without a word (the kernel closes the pipe, so the guard sees EOF at once, or the
  guard is re-parented): the guard publishes StopMove (a zero Twist on `--output twist`) a few
  times over 0.1 s, so that it is the last message even if one of the node's last Moves is
  still in flight, waits up to --stop-ack-timeout for every subscriber's acknowledgement, and
  exits 0;
- the heartbeat stops for --hang-timeout while the node lives: the guard sends the same
  StopMoves once and waits. If the loop runs again, the node's commands take over again (its
  pose is stale by then, so it stops until fresh poses arrive) and the guard re-arms.

It ignores SIGINT and SIGTERM while the node lives: a Ctrl-C in the terminal reaches the whole
process group, and the node, which handles it, still needs its guard until its own stop is out.

    python -m pripg_deploy_node.stop_guard --output sport|twist --topic T [--stop-ack-timeout S]
        [--heartbeat PATH --hang-timeout S]
"""

from __future__ import annotations

import argparse
import mmap
import os
import select
import signal
import struct
import subprocess
import sys
import tempfile
import time

READY, STOPPING, DONE = "armed", "stopping", "done"
REPEATS, REPEAT_GAP = 3, 0.05  # StopMoves sent at a time, and the gap between them (s)
GUARD_NODE = "pripg_go2_stop_guard"  # its node name (the deploy node expects its publisher)
POLL = 0.05  # how often the guard looks at the pipe and the heartbeat (s)
_FIELD = struct.Struct("<Q")
_BEAT, _MATCHED = 0, 8  # offsets: the node's cycle counter, the guard's matched subscribers


class Heartbeat:
    """16 shared bytes: the node beat()s once per cycle and the guard reads count(); the guard
    writes how many subscribers its publisher has matched (set_matched) and the node reads
    matched(), so that its first Move waits until the guard reaches the robot too."""

    SIZE = 16

    def __init__(self, path: str) -> None:
        fd = os.open(path, os.O_RDWR)
        try:
            if os.fstat(fd).st_size < self.SIZE:
                os.ftruncate(fd, self.SIZE)
            self._map = mmap.mmap(fd, self.SIZE)
        finally:
            os.close(fd)
        self.path = path
        self._n = 0

    def beat(self) -> None:
        self._n += 1
        _FIELD.pack_into(self._map, _BEAT, self._n)

    def count(self) -> int:
        return _FIELD.unpack_from(self._map, _BEAT)[0]

    def set_matched(self, n: int) -> None:
        _FIELD.pack_into(self._map, _MATCHED, n)

    def matched(self) -> int:
        return _FIELD.unpack_from(self._map, _MATCHED)[0]


class StopGuard:
    """The node's side: the guard process, the pipe whose closing tells it the node died, and
    the shared Heartbeat (beat() once per control cycle; matched() subscribers of the guard)."""

    def __init__(self, output: str, topic: str, stop_ack_timeout: float, hang_timeout: float) -> None:
        package_root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (package_root, env.get("PYTHONPATH")) if p)
        argv = [sys.executable, "-m", "pripg_deploy_node.stop_guard", "--output", output,
                "--topic", topic, "--stop-ack-timeout", str(stop_ack_timeout)]
        path = None
        try:  # the mapping is unlinked once the guard has mapped it too (wait_armed)
            fd, path = tempfile.mkstemp(prefix="pripg-go2-heartbeat-",
                                        dir="/dev/shm" if os.path.isdir("/dev/shm") else None)
            os.close(fd)
            self.heartbeat = Heartbeat(path)
            argv += ["--heartbeat", path, "--hang-timeout", str(hang_timeout)]
            # same process group: a Ctrl-C reaches it (it ignores it) and a harness's killpg too
            self.proc = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env)
        except OSError as exc:
            if path is not None and os.path.exists(path):
                os.unlink(path)
            raise ValueError(f"the stop guard could not start: {exc}") from None
        self.released = False

    def beat(self) -> None:
        self.heartbeat.beat()

    def matched(self) -> int:
        """Subscribers the guard's publisher has matched (updated every POLL s)."""
        return self.heartbeat.matched()

    def wait_armed(self, timeout: float = 30.0) -> None:
        """Until the guard's publisher exists (and it has mapped the heartbeat); ValueError if
        it exits or stays silent."""
        try:
            deadline, out = time.monotonic() + timeout, b""
            while READY.encode() not in out:
                left = deadline - time.monotonic()
                ready, _, _ = select.select([self.proc.stdout], [], [], max(left, 0.0))
                chunk = os.read(self.proc.stdout.fileno(), 256) if ready else b""
                if not chunk:
                    self.proc.kill()
                    raise ValueError("the stop guard did not start (--no-stop-guard runs without one)")
                out += chunk
        finally:
            if os.path.exists(self.heartbeat.path):
                os.unlink(self.heartbeat.path)  # both ends have it mapped; nothing is left behind

    def stopping(self) -> None:
        """The loop has ended and the node's final stop is on its way: no more beats, and none
        expected (a death still counts)."""
        try:
            self.proc.stdin.write(STOPPING.encode())
            self.proc.stdin.flush()
        except Exception:  # a dead guard
            pass

    def state(self) -> str:
        rc = self.proc.poll()
        return "armed" if rc is None else f"exited ({rc})"

    def release(self) -> None:
        """The node has stopped the robot itself (or sent nothing): the guard exits silently."""
        if self.released:
            return
        self.released = True
        try:
            self.proc.stdin.write(DONE.encode())
            self.proc.stdin.close()
            self.proc.wait(timeout=5.0)
        except Exception:  # a dead or stuck guard: nothing to release
            self.proc.kill()


def watch(parent: int, heartbeat: Heartbeat | None, hang_timeout: float, on_hang, on_poll) -> bool:
    """Until the node closes the pipe on stdin or dies; True if it died without "done".
    on_hang(seconds) is called once each time the heartbeat has stood still for hang_timeout
    (> 0; after the first beat, until the node says "stopping"); on_poll() every POLL s."""
    data = b""
    last_count, last_change, hung = 0, time.monotonic(), False
    while True:
        ready, _, _ = select.select([sys.stdin.buffer], [], [], POLL)
        if ready:
            chunk = os.read(sys.stdin.fileno(), 256)
            if not chunk:  # EOF: the node closed the pipe, or the kernel did when it died
                return DONE.encode() not in data
            data = (data + chunk)[-64:]
        elif os.getppid() != parent:  # re-parented: the node died (and the pipe is shared)
            return DONE.encode() not in data
        on_poll()
        if heartbeat is None or not hang_timeout > 0 or STOPPING.encode() in data or DONE.encode() in data:
            continue
        now, count = time.monotonic(), heartbeat.count()
        if count != last_count:
            last_count, last_change, hung = count, now, False
        elif count > 0 and not hung and now - last_change > hang_timeout:
            hung = True
            on_hang(now - last_change)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="stop_guard", description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--output", choices=["sport", "twist"], required=True,
                   help="the node's output (senders.SENDERS): sport Request or Twist")
    p.add_argument("--topic", required=True, help="the node's command topic")
    p.add_argument("--stop-ack-timeout", type=float, default=3.5,
                   help="wait this long for the subscribers to acknowledge the StopMove (s)")
    p.add_argument("--heartbeat", help="the node's heartbeat mapping (a path)")
    p.add_argument("--hang-timeout", type=float, default=0.3, help="0: no hang check")
    a = p.parse_args(argv)
    parent = os.getppid()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    heartbeat = Heartbeat(a.heartbeat) if a.heartbeat else None

    import rclpy
    from rclpy.duration import Duration
    from rclpy.signals import SignalHandlerOptions

    from .senders import SENDERS

    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)  # keep SIG_IGN
    node = rclpy.create_node(GUARD_NODE)
    log = node.get_logger()
    sender = SENDERS[a.output](node, a.topic, responses=False)  # the node's type and reliable QoS
    pub = sender.publisher

    def send_stops(ack_timeout: float) -> bool:
        deadline = time.monotonic() + ack_timeout
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.01)  # no robot matched yet: give discovery until the deadline
        for k in range(REPEATS):
            if k:
                time.sleep(REPEAT_GAP)
            sender.send(None)
        left = max(deadline - time.monotonic(), 0.0)
        return pub.wait_for_all_acked(Duration(nanoseconds=int(1e9 * left)))

    def on_hang(seconds: float) -> None:
        acked = send_stops(min(a.stop_ack_timeout, 0.5))
        log.error(f"the deploy node's control loop has not run for {1e3 * seconds:.0f} ms: StopMove "
                  f"sent on {a.topic} ({'acknowledged' if acked else 'NOT acknowledged'})")

    def on_poll() -> None:
        if heartbeat is not None:
            heartbeat.set_matched(pub.get_subscription_count())

    on_poll()
    print(READY, flush=True)
    try:
        if not watch(parent, heartbeat, a.hang_timeout, on_hang, on_poll):
            return 0
        acked = send_stops(a.stop_ack_timeout)
        log.error(f"the deploy node (pid {parent}) died without stopping: StopMove sent on "
                  f"{a.topic} ({pub.get_subscription_count()} subscriber(s), "
                  f"{'acknowledged' if acked else 'NOT acknowledged'})")
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    raise SystemExit(main())
