"""Where the training graph runs (train --pin-cpus): the learner's training thread on one CPU,
the sim and planner nodes that train starts on the others.

On two cores the graph is three busy processes: the learner, whose update is the critical
path of every step, the sim node and the planner node. Unpinned, a node woken by a message
often runs on the learner's core and preempts the update while the other core idles. Pinned,
the two nodes share the other core (their work per step is less than the learner's), and the
learner's thread runs alone on its own (with the EventsExecutor: docs/results.md, Benchmarks,
training throughput).

- auto (the default): pin where this process may run on exactly two CPUs and trains on one sim
  (one sim node and one planner share the other core; two of each would not fit in it). With
  three or more CPUs every process finds a free core anyway, and several trainings on one
  machine would otherwise all put their learners on the same CPU.
- on: the learner on the first CPU this process may use, the nodes on the others.
- off: the scheduler decides.

The learner's training thread is pinned (os.sched_setaffinity of the calling thread, after the
nodes are up), and the learner's other threads, made before (its DDS listener and event
threads), go to the nodes' CPUs: a message from the sim or the planner then wakes its reader
on the CPU it was sent from, and no listener preempts the update. Side by side through the
graph (two batches of 5 and 6 alternated pairs of runs), the medians were 1.12x and 1.07x the
env steps/s with the training thread pinned alone, and 9 of the 11 pairs were faster. Threads
the training thread starts later inherit its CPU.
Linux only; elsewhere, no pinning.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Iterable
from dataclasses import dataclass

from pripg_learner_node.config import PIN_MODES

MODES = PIN_MODES  # GraphConfig.pin_cpus


@dataclass(frozen=True)
class CpuPlan:
    learner: frozenset[int]  # the training thread's CPU
    nodes: frozenset[int]  # the CPUs of the node processes train starts

    def describe(self) -> str:
        return (f"learner thread on CPU {', '.join(map(str, sorted(self.learner)))}, "
                f"started nodes on CPU {', '.join(map(str, sorted(self.nodes)))}")


def cpu_plan(mode: str, allowed: Iterable[int] | None = None, sims: int = 1) -> CpuPlan | None:
    """The pinning of --pin-cpus `mode` over the CPUs `allowed` (default: those this process
    may run on) for a training on `sims` sim nodes; None: no pinning."""
    if mode not in MODES:
        raise ValueError(f"--pin-cpus {mode!r}: expected one of {', '.join(MODES)}")
    if mode == "off" or not hasattr(os, "sched_setaffinity"):
        return None
    cpus = sorted(os.sched_getaffinity(0) if allowed is None else allowed)
    if len(cpus) < 2 or (mode == "auto" and (len(cpus) != 2 or sims != 1)):
        return None
    return CpuPlan(frozenset(cpus[:1]), frozenset(cpus[1:]))


def pin_this_thread(cpus: Iterable[int]) -> set[int]:
    """Run the calling thread (and the threads it starts from now on) on `cpus`; returns the
    CPUs it had, for restore."""
    before = os.sched_getaffinity(0)
    os.sched_setaffinity(0, set(cpus))
    return before


def pin_other_threads(cpus: Iterable[int]) -> int:
    """Run every thread of this process but the calling one on `cpus` (Linux: the threads of
    /proc/self/task); returns how many were pinned. A thread that ends meanwhile is skipped."""
    me, cpus, pinned = threading.get_native_id(), set(cpus), 0
    for tid in os.listdir("/proc/self/task"):
        if int(tid) == me:
            continue
        try:
            os.sched_setaffinity(int(tid), cpus)
        except (ProcessLookupError, PermissionError):
            continue
        pinned += 1
    return pinned
