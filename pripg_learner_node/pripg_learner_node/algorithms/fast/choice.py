"""Which SAC update runs, by SACConfig.update_kernel.

    autograd  sac.py's reference update (plain autograd)
    manual    manual.py's hand-written backward
    compiled  kernel.py's C update; an error where it does not apply
    auto      compiled where it applies (CPU, float32, the library loads), else manual, with a
              log line saying why (the default)
    python    the old name of manual (configs and checkpoints written before the autograd
              update existed)
"""

from __future__ import annotations

import logging

from pripg_learner_node.algorithms.fast import kernel
from pripg_learner_node.algorithms.fast.manual import ManualSACUpdate

log = logging.getLogger(__name__)

UPDATE_KERNELS = ("autograd", "manual", "compiled", "auto")
ALIASES = {"python": "manual"}


def kernel_name(choice: str) -> str:
    """update_kernel with its alias resolved; ValueError for an unknown name."""
    name = ALIASES.get(choice, choice)
    if name not in UPDATE_KERNELS:
        raise ValueError(f"sac.update_kernel must be one of {', '.join(UPDATE_KERNELS)}, "
                         f"got {choice!r}")
    return name


def choose_update(agent, first: bool = True
                  ) -> ManualSACUpdate | kernel.CompiledSACUpdate | None:
    """The faster update bound to `agent` as agent.cfg.update_kernel asks, or None for the
    autograd one. first: a first choice (not a rebinding after a replaced parameter), whose
    choice goes to the log."""
    name = kernel_name(agent.cfg.update_kernel)
    if name == "autograd":
        if first:
            log.info("SAC update: the autograd one (sac.py)")
        return None
    if name == "manual":
        if first:
            log.info("SAC update: the manual one (fast/manual.py)")
        return ManualSACUpdate(agent)
    reason = kernel.unsupported_reason(agent)
    if reason is not None:
        if name == "compiled":
            raise RuntimeError(f"sac.update_kernel is 'compiled' but: {reason}")
        log.info("SAC update: the manual one (the compiled update does not apply: %s)", reason)
        return ManualSACUpdate(agent)
    if first:
        log.info("SAC update: the compiled one (%s)", kernel.LIBRARY.path())
    return kernel.CompiledSACUpdate(agent)
