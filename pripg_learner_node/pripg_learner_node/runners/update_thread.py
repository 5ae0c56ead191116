"""The off-policy update on a second thread while the env steps (RunConfig.update_thread).

Runner.step of the SAC family runs agent.update() while the env computes the step it was just
given. Through ROS the sim nodes compute it in their own processes; in-process (`train
--in-process`) the env's C code computes it in this one, so without a second thread one core
would do both, one after the other. The compiled update (fast/kernel.py, through ctypes),
torch's ops and the env's compiled tick release the GIL, so the update on this thread and the
env step on the caller's run on two cores at once.

The order of operations is the sequential one: the update reads only the replay buffer as it
stood before this step's transition, the agent's state (actor, schedule, buffer) is touched by
nothing else until the update has ended (`run` waits for it, also when the env work raised),
and the next act() reads the updated actor. Only the update draws from torch's random number
generator meanwhile, so a seeded run draws the same noise as with update_thread off.
"""

from __future__ import annotations

import concurrent.futures
from collections.abc import Callable
from typing import Any, TypeVar

import torch

T = TypeVar("T")


def _like_caller(flush_denormals: bool, torch_threads: int) -> None:
    """The worker's per-thread settings, as the training thread's: FTZ/DAZ
    (RunConfig.flush_denormals) and the BLAS / intra-op thread count (torch_threads). MKL keeps
    the count per thread, and a new thread starts at one per core: without this, each sgemm
    of the compiled update woke a second MKL thread that spun on the other core, the one the
    env step (in-process) needs. Measured: in-process train 1.09-1.13x faster with it."""
    if flush_denormals:
        torch.set_flush_denormal(True)
    torch.set_num_threads(torch_threads)


class UpdateThread:
    """One worker thread for update(); run(update, env_work) -> (update(), env_work())."""

    def __init__(self, flush_denormals: bool) -> None:
        self._pool = concurrent.futures.ThreadPoolExecutor(
            max_workers=1, thread_name_prefix="pripg-update", initializer=_like_caller,
            initargs=(flush_denormals, torch.get_num_threads()))

    def run(self, update: Callable[[], dict], env_work: Callable[[], T]) -> tuple[dict, T]:
        """update() on the worker while env_work() runs here; both results once both ended.
        An exception of either is raised only after the update has ended (env_work's if both
        raised)."""
        future = self._pool.submit(update)
        try:
            result = env_work()
        finally:
            concurrent.futures.wait([future])
        return future.result(), result

    def close(self) -> None:
        self._pool.shutdown(wait=True)

    def __enter__(self) -> UpdateThread:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
