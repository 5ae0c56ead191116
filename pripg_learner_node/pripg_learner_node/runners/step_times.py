"""Where a vector step's time goes: the time of each part of Runner.step, in ms per vector step,
averaged over the steps between two train.csv rows (columns time/<part>_ms).

Parts (the ones of the two-core bound in benchmarks/bench_train_throughput.py):
- update: the agent's update (wall time, on whichever thread runs it);
- act: agent.act;
- planner: the planner's computation of the step's plans. Through the graph, what the planner
  nodes report in their answers (Plan.Response.compute_time_s; the slowest node's), not the
  learner's wait for them; in-process, planner_fn's wall time;
- env: the loop's time in the env's step. In-process that is the env's computation (on the
  loop's thread while the update runs on its own: update_thread.py); through the graph it is
  the learner's wait for the sims' observations and its reading of them (env.step_wait), which
  is near 0 while the update is longer than the sims' step.

A planner_fn that computes elsewhere says so with a `last_compute_s` attribute (seconds of its
last call: ros_vector_env.RosPlanner). With these columns a run's two-core bound is computed
from the parts as they ran in that run, on a machine whose speed drifts between runs.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

PARTS = ("update", "act", "env", "planner")


class StepTimes:
    """Sums of each part's seconds since the last row(); row() gives their means per step."""

    def __init__(self) -> None:
        self._sums = dict.fromkeys(PARTS, 0.0)
        self._steps = 0

    def add(self, part: str, seconds: float) -> None:
        self._sums[part] += seconds

    def timed(self, part: str, fn: Callable[..., Any], computed_by: object = None) -> Callable[..., Any]:
        """fn, adding its wall time to `part`; or, where computed_by has last_compute_s (read
        after the call), that instead."""
        def call(*args: Any, **kwargs: Any) -> Any:
            t0 = time.perf_counter()
            out = fn(*args, **kwargs)
            seconds = getattr(computed_by, "last_compute_s", None)
            self.add(part, time.perf_counter() - t0 if seconds is None else float(seconds))
            return out
        return call

    def step_done(self) -> None:
        self._steps += 1

    def row(self) -> dict[str, float]:
        """{"time/<part>_ms": mean ms per vector step since the last row}; {} without steps."""
        if self._steps == 0:
            return {}
        out = {f"time/{part}_ms": 1e3 * s / self._steps for part, s in self._sums.items()}
        self._sums = dict.fromkeys(PARTS, 0.0)
        self._steps = 0
        return out
