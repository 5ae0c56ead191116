"""The navigation env's saved state as bytes (NavigationVectorEnv.get_state / set_state), and back.

What the learner stores in its checkpoint for a sim, and what the sim node's pripg/sim_state
service sends: a snapshot (vector_env.NavigationVectorEnv.snapshot(): a nested dict of numpy
arrays and plain values: robots, episode counters, the RNG) packed as one numpy .npz archive:
one array per array leaf, named by its "/"-joined key path, plus "__plain__", a JSON text of
everything else with the array leaves replaced by {"__array__": path}. Reading uses
allow_pickle=False and json: bytes from a checkpoint or the network (untrusted) never run code,
and a malformed payload is an EnvStateError with a one-line message.
"""

from __future__ import annotations

import io
import json
import zipfile
from typing import Any

import numpy as np

FORMAT = "pripg-sim-state-v1"
_PLAIN = "__plain__"


class EnvStateError(ValueError):
    """A packed env state that cannot be read or does not fit this env (one line)."""


def pack(snapshot: dict[str, Any]) -> bytes:
    """The snapshot (nested dicts/lists of arrays, numbers, strings, bools, None) as bytes."""
    arrays: dict[str, np.ndarray] = {}

    def plain(value: Any, path: str) -> Any:
        if isinstance(value, np.ndarray):
            arrays[path] = value
            return {"__array__": path}
        if isinstance(value, dict):
            return {str(k): plain(v, f"{path}/{k}" if path else str(k)) for k, v in value.items()}
        if isinstance(value, list | tuple):
            return [plain(v, f"{path}/{i}" if path else str(i)) for i, v in enumerate(value)]
        if isinstance(value, np.generic):
            return value.item()
        return value

    text = json.dumps({"format": FORMAT, "state": plain(snapshot, "")})
    buffer = io.BytesIO()
    np.savez(buffer, **{_PLAIN: np.frombuffer(text.encode(), np.uint8)}, **arrays)
    return buffer.getvalue()


def unpack(data: bytes) -> dict[str, Any]:
    """pack()'s snapshot back (arrays as numpy arrays). EnvStateError on a malformed payload."""
    data = bytes(data)
    if not data.startswith(b"PK"):
        raise EnvStateError("not a packed env state (no .npz archive)")
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as archive:
            arrays = {name: archive[name] for name in archive.files}
        doc = json.loads(arrays.pop(_PLAIN).tobytes().decode())
    except (ValueError, KeyError, OSError, UnicodeDecodeError, EOFError, zipfile.BadZipFile) as exc:
        why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise EnvStateError(f"not a packed env state: {why}") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise EnvStateError(f"not a {FORMAT} env state")

    def restore(value: Any) -> Any:
        if isinstance(value, dict):
            if set(value) == {"__array__"}:
                if value["__array__"] not in arrays:
                    raise EnvStateError(f"env state lacks the array {value['__array__']!r}")
                return arrays[value["__array__"]]
            return {k: restore(v) for k, v in value.items()}
        if isinstance(value, list):
            return [restore(v) for v in value]
        return value

    return restore(doc["state"])
