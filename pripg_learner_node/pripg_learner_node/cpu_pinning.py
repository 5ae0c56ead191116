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

Only the learner's training thread is pinned (os.sched_setaffinity of the calling thread, after
the nodes are up): its DDS threads, made before, run anywhere. Linux only; elsewhere, no pinning.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass

MODES = ("auto", "on", "off")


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
