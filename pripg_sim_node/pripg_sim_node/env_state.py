"""The navigation env's saved state as bytes (NavigationVectorEnv.get_state / set_state), and back.

What the learner stores in its checkpoint for a sim, and what the sim node's pripg/sim_state
service sends: a snapshot (vector_env.NavigationVectorEnv.snapshot(): a nested dict of numpy
arrays and plain values: robots, episode counters, the RNG) packed by pripg_core.packed_state
(one .npz archive, read without pickle: bytes from a checkpoint or the network, untrusted, never
run code); a malformed payload is an EnvStateError with a one-line message.
"""

from __future__ import annotations

from typing import Any

from pripg_core import packed_state

FORMAT = "pripg-sim-state-v1"


class EnvStateError(ValueError):
    """A packed env state that cannot be read or does not fit this env (one line)."""


def pack(snapshot: dict[str, Any]) -> bytes:
    """The snapshot (nested dicts/lists of arrays, numbers, strings, bools, None) as bytes."""
    return packed_state.pack(snapshot, FORMAT)


def unpack(data: bytes) -> dict[str, Any]:
    """pack()'s snapshot back (arrays as numpy arrays). EnvStateError on a malformed payload."""
    return packed_state.unpack(data, FORMAT, "env state", EnvStateError)
