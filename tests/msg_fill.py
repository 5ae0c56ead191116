"""Fill any ROS 2 message with random contents and compare two messages field by field.

Works from the type strings rosidl generates (`get_fields_and_field_types()`), so one helper
covers every message of the project, nested types and arrays included.
"""

from __future__ import annotations

import array
import importlib
import re
from typing import Any

import numpy as np

_INT_RANGES = {
    "int8": (-128, 127), "uint8": (0, 255), "octet": (0, 255), "byte": (0, 255),
    "int16": (-2**15, 2**15 - 1), "uint16": (0, 2**16 - 1),
    "int32": (-2**31, 2**31 - 1), "uint32": (0, 2**32 - 1),
    "int64": (-2**63, 2**63 - 1), "uint64": (0, 2**64 - 1),
}
_SEQ = re.compile(r"^sequence<(.+?)(?:, (\d+))?>$")
_ARR = re.compile(r"^(.+)\[(\d+)\]$")


def message_class(type_name: str) -> type:
    """'pkg/msg/Type' (or 'pkg/Type') -> the Python class."""
    parts = type_name.split("/")
    pkg, kind, name = (parts[0], "msg", parts[1]) if len(parts) == 2 else parts
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def _scalar(t: str, rng: np.random.Generator) -> Any:
    if t in ("float", "float32"):
        return float(np.float32(rng.normal() * 100))
    if t in ("double", "float64"):
        return float(rng.normal() * 1e6)
    if t == "boolean":
        return bool(rng.integers(2))
    if t == "string":
        return "".join(rng.choice(list("abcxyz {}\":,.0123456789")) for _ in range(int(rng.integers(0, 40))))
    if t in _INT_RANGES:
        lo, hi = _INT_RANGES[t]
        return int(rng.integers(lo, hi, endpoint=True, dtype=np.int64 if lo < 0 or hi < 2**63 else np.uint64))
    if t == "char":
        return int(rng.integers(0, 127))
    return fill(message_class(t)(), rng)  # nested message


def _many(t: str, n: int, rng: np.random.Generator) -> Any:
    if t in ("float", "float32"):
        return array.array("f", (rng.normal(size=n) * 100).astype(np.float32).tobytes())
    if t in ("double", "float64"):
        return array.array("d", (rng.normal(size=n) * 1e6).tobytes())
    if t in ("uint8", "octet", "byte"):
        if t != "uint8":
            return bytes(rng.integers(0, 256, size=n, dtype=np.uint8))
        return [int(v) for v in rng.integers(0, 256, size=n)]
    return [_scalar(t, rng) for _ in range(n)]


def fill(msg: Any, rng: np.random.Generator, seq_len: int = 8) -> Any:
    """Random contents in every field; sequences get seq_len elements."""
    for name, t in msg.get_fields_and_field_types().items():
        if m := _SEQ.match(t):
            inner, bound = m.group(1), m.group(2)
            n = min(seq_len, int(bound)) if bound else seq_len
            value = _many(inner, n, rng)
        elif m := _ARR.match(t):
            value = _many(m.group(1), int(m.group(2)), rng)
            if m.group(1) in ("float", "float32", "double", "float64"):
                value = np.frombuffer(value.tobytes(), dtype=np.float32 if m.group(1) in ("float", "float32") else np.float64)
        else:
            value = _scalar(t, rng)
        setattr(msg, name, value)
    return msg


def to_plain(value: Any) -> Any:
    """A message as nested dicts/lists of Python scalars, for exact comparison."""
    if hasattr(value, "get_fields_and_field_types"):
        return {name: to_plain(getattr(value, name)) for name in value.get_fields_and_field_types()}
    if isinstance(value, (array.array, np.ndarray, list, tuple)):
        return [to_plain(v) for v in value]
    if isinstance(value, bytes):
        return list(value)
    if isinstance(value, np.generic):
        return value.item()
    return value
