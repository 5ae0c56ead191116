"""A node's saved state as bytes, and back: the payload of the sim_state and planner_state services.

What a learner stores in its checkpoint for a node, and what that node's state service sends (the
sim's envs: pripg_sim_node.env_state; the planner's warm starts: pripg_planner_node.planner_agent):
a snapshot, a nested dict of numpy arrays and plain values, packed as one numpy .npz archive: one
array per array leaf, named by its "/"-joined key path, plus "__plain__", a JSON text of
everything else with the array leaves replaced by {"__array__": path} and the payload's format
name. Reading uses allow_pickle=False and json: bytes from a checkpoint or the network
(untrusted) never run code, and a malformed payload is one ValueError (the caller's subclass)
with a one-line message.
"""

from __future__ import annotations

import io
import json
import zipfile
from typing import Any

import numpy as np

_PLAIN = "__plain__"


def pack(snapshot: dict[str, Any], fmt: str) -> bytes:
    """The snapshot (nested dicts/lists of arrays, numbers, strings, bools, None) as bytes of
    format `fmt`."""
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

    text = json.dumps({"format": fmt, "state": plain(snapshot, "")})
    buffer = io.BytesIO()
    np.savez(buffer, **{_PLAIN: np.frombuffer(text.encode(), np.uint8)}, **arrays)
    return buffer.getvalue()


def unpack(data: bytes, fmt: str, what: str, error: type[ValueError] = ValueError) -> dict[str, Any]:
    """pack()'s snapshot back (arrays as numpy arrays); `error` naming `what` ("env state") on a
    malformed payload or one of another format than `fmt`."""
    data = bytes(data)
    if not data.startswith(b"PK"):
        raise error(f"not a packed {what} (no .npz archive)")
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as archive:
            arrays = {name: archive[name] for name in archive.files}
        doc = json.loads(arrays.pop(_PLAIN).tobytes().decode())
    except (ValueError, KeyError, OSError, UnicodeDecodeError, EOFError, zipfile.BadZipFile) as exc:
        why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise error(f"not a packed {what}: {why}") from None
    if not isinstance(doc, dict) or doc.get("format") != fmt:
        raise error(f"not a {fmt} {what}")

    def restore(value: Any) -> Any:
        if isinstance(value, dict):
            if set(value) == {"__array__"}:
                if value["__array__"] not in arrays:
                    raise error(f"{what} lacks the array {value['__array__']!r}")
                return arrays[value["__array__"]]
            return {k: restore(v) for k, v in value.items()}
        if isinstance(value, list):
            return [restore(v) for v in value]
        return value

    return restore(doc["state"])
