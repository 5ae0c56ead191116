"""Messages as ros2cli prints and reads them: a type by name, a message as YAML, YAML into a message.

rosidl_runtime_py (where ros2cli gets message_to_yaml, set_message_fields and get_message) is
not on PyPI, so this is the same conversion written for the pip route. fill_message: the
values of a YAML mapping into a message's fields, recursively, each converted to its field's
type (an integer into a float field, a list into an array). to_plain, then to_yaml: fields in declaration order; nested
messages as mappings; arrays as lists, cut after `truncate_length` items with a last item
'...'; strings cut after `truncate_length` characters with '...'; bytes as characters;
`no_arr` / `no_str` print a placeholder instead of the array or string.
"""

from __future__ import annotations

import array
import importlib
import math
import sys
from typing import Any

import numpy as np
import yaml

DEFAULT_TRUNCATE_LENGTH = 128
_INT_RANGES = {f"{sign}int{bits}": ((0, 2**bits - 1) if sign else (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1))
               for sign in ("", "u") for bits in (8, 16, 32, 64)} | {"octet": (0, 255), "char": (0, 255)}


def _interface_class(type_name: str, kind: str, what: str, attribute: str) -> Any:
    """The Python class of 'pkg/<kind>/Type' (also 'pkg/Type'), which must have `attribute`;
    ValueError with a one-line reason."""
    parts = type_name.strip("/").split("/")
    if len(parts) == 2:
        parts = [parts[0], kind, parts[1]]
    if len(parts) != 3 or not all(parts):
        raise ValueError(f"the {what} type '{type_name}' is invalid (expected pkg/{kind}/Type)")
    pkg, kind, name = parts
    try:
        cls = getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ImportError, AttributeError):
        raise ValueError(f"the {what} type '{type_name}' is invalid (no {pkg}.{kind}.{name} installed)") from None
    if not hasattr(cls, attribute):
        raise ValueError(f"the {what} type '{type_name}' is invalid (not a {what})")
    return cls


def message_class(type_name: str) -> Any:
    """The Python class of 'pkg/msg/Type' (also 'pkg/Type'); ValueError with a one-line reason."""
    return _interface_class(type_name, "msg", "message", "get_fields_and_field_types")


def service_class(type_name: str) -> Any:
    """The Python class of 'pkg/srv/Type' (also 'pkg/Type'); ValueError with a one-line reason."""
    return _interface_class(type_name, "srv", "service", "Request")


def fill_message(msg: Any, values: Any) -> Any:
    """Set the fields of `msg` from a mapping (YAML data), nested messages and arrays included;
    returns msg. ValueError naming the field on an unknown field or a value of the wrong type."""
    if not isinstance(values, dict):
        raise ValueError(f"expected a mapping of field names for {type(msg).__name__}, got {values!r}")
    fields = msg.get_fields_and_field_types()
    for name, value in values.items():
        if name not in fields:
            raise ValueError(f"{type(msg).__name__} has no field '{name}'")
        current = getattr(msg, name)
        try:
            if hasattr(current, "get_fields_and_field_types"):  # a nested message
                fill_message(current, value)
                continue
            setattr(msg, name, _converted(value, current, fields[name]))
        except (AssertionError, TypeError, ValueError, OverflowError) as err:
            raise ValueError(f"field '{name}' ({fields[name]}): {str(err).splitlines()[0] if str(err) else value!r}") \
                from None
    return msg


def _converted(value: Any, current: Any, field_type: str) -> Any:
    """`value` as the type of the field's current value."""
    if isinstance(current, bool):
        if not isinstance(value, bool):
            raise ValueError(f"expected true or false, got {value!r}")
        return value
    if isinstance(current, float):
        return float(value)
    if isinstance(current, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"expected an integer, got {value!r}")
        low, high = _INT_RANGES.get(field_type, (-math.inf, math.inf))
        if not low <= value <= high:
            raise ValueError(f"{value} is outside [{low}, {high}]")
        return value
    if isinstance(current, str):
        return str(value)
    if not isinstance(value, (list, tuple)):
        raise ValueError(f"expected a list, got {value!r}")
    if isinstance(current, array.array):
        return array.array(current.typecode, value)
    if isinstance(current, np.ndarray):
        return np.array(value, dtype=current.dtype)
    item = field_type[len("sequence<"):-1].split(",")[0] if field_type.startswith("sequence<") \
        else field_type.rpartition("[")[0]
    if "/" in item:  # messages
        cls = message_class(_type_name(item))
        return [fill_message(cls(), v) for v in value]
    return list(value)


def _type_name(name: str) -> str:
    """'visualization_msgs/Marker' -> 'visualization_msgs/msg/Marker'; basic types unchanged."""
    parts = name.strip().split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else name.strip()


def _sequence_placeholder(value: Any, field_type: str) -> str:
    """ros2cli's --no-arr text for an array field, from its type string ('float[4]',
    'sequence<double>', 'sequence<int32, 8>', 'sequence<geometry_msgs/Point>')."""
    if field_type.startswith("sequence<"):
        item, _, bound = field_type[len("sequence<"):-1].partition(",")
        if bound:
            return f"<sequence type: {_type_name(item)}[{bound.strip()}], length: {len(value)}>"
        return f"<sequence type: {_type_name(item)}, length: {len(value)}>"
    item, _, size = field_type.rstrip("]").partition("[")
    return f"<array type: {_type_name(item)}[{size}]>"


def to_plain(value: Any, field_type: str | None = None, truncate_length: int | None = DEFAULT_TRUNCATE_LENGTH,
             no_arr: bool = False, no_str: bool = False) -> Any:
    """A message (or field value) as plain Python data: dicts, lists, str, int, float, bool.
    field_type: the field's type string (get_fields_and_field_types()), for no_arr."""
    cut = truncate_length
    if isinstance(value, bytes):
        text = "".join(chr(c) for c in (value if cut is None else value[:cut]))
        return text + "..." if cut is not None and len(value) > cut else text
    if isinstance(value, str):
        if no_str:
            return f"<string length: <{len(value)}>>"
        return value[:cut] + "..." if cut is not None and len(value) > cut else value
    if isinstance(value, (list, tuple, array.array, np.ndarray)):
        if no_arr and field_type is not None:
            return _sequence_placeholder(value, field_type)
        items = list(value) if cut is None else list(value[:cut])
        out = [to_plain(v, None, cut, no_arr, no_str) for v in items]
        return out + ["..."] if cut is not None and len(value) > cut else out
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (bool, int, float)) or value is None:
        return value
    return {name: to_plain(getattr(value, name), field, cut, no_arr, no_str)  # a message
            for name, field in value.get_fields_and_field_types().items()}


def to_yaml(data: Any, flow_style: bool = False) -> str:
    """YAML text of plain data (block style unless flow_style), keys in their order."""
    return yaml.safe_dump(data, allow_unicode=True, width=sys.maxsize, default_flow_style=flow_style,
                          sort_keys=False)

