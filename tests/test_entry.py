"""The one entry-point pattern (pripg_ros.entry.run_node), in this process: --help without ROS,
user errors as one line and exit 2, SIGINT and SIGTERM as a stop the loop sees, SIGTERM taken by
a SIGINT handler the node installed, the node destroyed and rclpy shut down on every way out."""

from __future__ import annotations

import argparse
import os
import signal
import time

import pytest
import rclpy
from rclpy.node import Node

from pripg_ros import entry


@pytest.fixture(autouse=True)
def _restore_signal_handlers():
    saved = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    yield
    for sig, handler in saved.items():
        signal.signal(sig, handler)
    assert not rclpy.ok(), "run_node left rclpy initialised"


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="demo", formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--n", type=int, default=3, help="a number")
    return p


class DemoNode(Node):
    destroyed: list[str] = []

    def __init__(self, flags: argparse.Namespace) -> None:
        super().__init__("pripg_entry_demo")
        self.n = self.declare_parameter("n", flags.n).value

    def destroy_node(self) -> None:
        DemoNode.destroyed.append(self.get_name())
        super().destroy_node()


def test_help_needs_no_ros_context(capsys):
    with pytest.raises(SystemExit) as done:
        entry.run_node("demo", DemoNode, _parser(), ["demo", "--help"])
    assert done.value.code == 0 and "(default: 3)" in capsys.readouterr().out


def test_a_user_error_while_building_is_one_line_and_exit_2(capsys):
    def make(flags):
        raise ValueError("--n must be even\nsecond line")

    assert entry.run_node("demo", make, _parser(), ["demo"]) == 2
    assert capsys.readouterr().err == "demo: error: --n must be even\n"


def test_a_parameter_of_the_wrong_type_is_a_user_error(capsys):
    code = entry.run_node("demo", DemoNode, _parser(), ["demo", "--ros-args", "-p", "n:=abc"])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("demo: error: ") and err.count("\n") == 1, err


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_is_a_stop_the_loop_sees_then_the_node_is_destroyed(sig):
    seen = []

    def loop(node, stop):
        assert node.n == 5 and rclpy.ok()
        os.kill(os.getpid(), sig)
        deadline = time.monotonic() + 5.0
        while not stop and time.monotonic() < deadline:
            time.sleep(0.01)
        seen.extend(stop)
        return 7

    DemoNode.destroyed.clear()
    assert entry.run_node("demo", DemoNode, _parser(), ["demo", "--n", "5"], loop=loop) == 7
    assert seen == [sig.name] and DemoNode.destroyed == ["pripg_entry_demo"]


def test_a_spun_node_stops_on_sigterm_with_exit_0():
    class Stopping(DemoNode):
        def __init__(self, flags):
            super().__init__(flags)
            self.create_timer(0.05, lambda: os.kill(os.getpid(), signal.SIGTERM))

    assert entry.run_node("demo", Stopping, _parser(), ["demo"]) == 0


def test_sigterm_goes_to_the_sigint_handler_a_node_installed():
    stop = entry.stop_on_signals()
    got = []
    signal.signal(signal.SIGINT, lambda signum, frame: got.append(signum))  # e.g. train's Runner
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(0.01)
    assert got == [signal.SIGINT] and stop == []


def test_interrupt_stops_a_loop_that_cannot_poll(capsys):
    def loop(node, stop):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(5.0)  # a blocking start-up
        raise AssertionError("not interrupted")

    assert entry.run_node("demo", DemoNode, _parser(), ["demo"], loop=loop, interrupt=True) == 0
    assert capsys.readouterr().err == "demo: SIGINT: stopped\n"


def test_a_mode_without_ros_inits_nothing():
    class Offline:
        def __init__(self, flags):
            self.n = flags.n

    def loop(obj, stop):
        assert not rclpy.ok()
        return obj.n

    assert entry.run_node("demo", Offline, _parser(), ["demo", "--n", "4"], loop=loop,
                          uses_ros=lambda flags: False) == 4
