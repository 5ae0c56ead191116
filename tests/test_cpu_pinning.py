"""train --pin-cpus (cpu_pinning.py): which CPUs the learner's thread and the started nodes get,
and that a node process the GraphLauncher starts runs, with every thread, on its CPUs."""

from __future__ import annotations

import os
import sys
import threading
import time

import pytest

from pripg_learner_node.ros.cpu_pinning import cpu_plan, pin_other_threads, pin_this_thread
from pripg_learner_node.ros.graph_launcher import GraphLauncher

linux_affinity = pytest.mark.skipif(not hasattr(os, "sched_setaffinity") or len(os.sched_getaffinity(0)) < 2,
                                    reason="needs sched_setaffinity and two CPUs")


def test_auto_pins_on_exactly_two_cpus_only() -> None:
    plan = cpu_plan("auto", {3, 7})
    assert plan is not None and plan.learner == {3} and plan.nodes == {7}
    assert cpu_plan("auto", {0, 1, 2, 3}) is None  # every process finds a core of its own
    assert cpu_plan("auto", {0}) is None
    assert cpu_plan("off", {0, 1}) is None
    assert cpu_plan("auto", {0, 1}, sims=2) is None  # two sims and two planners: not on one core
    assert cpu_plan("on", {0, 1}, sims=2).nodes == {1}


def test_on_gives_the_learner_the_first_cpu_and_the_nodes_the_rest() -> None:
    plan = cpu_plan("on", {2, 0, 1, 3})
    assert plan.learner == {0} and plan.nodes == {1, 2, 3}
    assert cpu_plan("on", {4}) is None  # nothing to split
    with pytest.raises(ValueError, match="--pin-cpus 'always'"):
        cpu_plan("always", {0, 1})


@linux_affinity
def test_pin_this_thread_pins_only_the_calling_thread_and_restores() -> None:
    cpus = sorted(os.sched_getaffinity(0))
    seen: dict[str, set[int]] = {}

    def pinned() -> None:
        before = pin_this_thread({cpus[-1]})
        seen["pinned"] = os.sched_getaffinity(0)
        pin_this_thread(before)
        seen["restored"] = os.sched_getaffinity(0)

    worker = threading.Thread(target=pinned)
    worker.start()
    worker.join()
    assert seen == {"pinned": {cpus[-1]}, "restored": set(cpus)}
    assert os.sched_getaffinity(0) == set(cpus)  # this thread was never touched


@linux_affinity
def test_pin_other_threads_moves_every_thread_but_the_caller() -> None:
    """The learner's DDS threads go to the nodes' CPUs: every other thread of the process, the
    caller untouched; pinning them back restores them."""
    cpus = sorted(os.sched_getaffinity(0))
    ready, stop = threading.Event(), threading.Event()
    tids: list[int] = []

    def idle() -> None:
        tids.append(threading.get_native_id())
        ready.set()
        stop.wait(10.0)

    worker = threading.Thread(target=idle)
    worker.start()
    try:
        ready.wait(5.0)
        assert pin_other_threads({cpus[-1]}) >= 1
        assert os.sched_getaffinity(tids[0]) == {cpus[-1]}
        assert os.sched_getaffinity(0) == set(cpus)  # the calling thread keeps its CPUs
        pin_other_threads(cpus)
        assert os.sched_getaffinity(tids[0]) == set(cpus)
    finally:
        stop.set()
        worker.join()


@linux_affinity
def test_started_node_runs_every_thread_on_the_node_cpus(tmp_path) -> None:
    cpu = sorted(os.sched_getaffinity(0))[-1]
    probe = ("import os, threading\n"
             "got = []\n"
             "t = threading.Thread(target=lambda: got.append(sorted(os.sched_getaffinity(0))))\n"
             "t.start(); t.join()\n"
             "print('main', sorted(os.sched_getaffinity(0)), 'thread', got[0], flush=True)\n")
    launcher = GraphLauncher(tmp_path, node_cpus=frozenset({cpu}))
    launcher.start_argv("probe", [sys.executable, "-c", probe])
    _name, proc = launcher.children[0]
    proc.wait(timeout=30)
    deadline = time.monotonic() + 5
    while "main" not in (tmp_path / "probe.log").read_text() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert (tmp_path / "probe.log").read_text().strip() == f"main [{cpu}] thread [{cpu}]"
    launcher.stop()
