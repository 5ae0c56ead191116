"""ROS parameters with descriptors (`ros2 param describe`), declared from configuration
dataclasses and from an executable's flags.

Every parameter gets an rcl_interfaces ParameterDescriptor: a description (a dataclass field's
from its docstring, see pripg_core.config_io.describe_fields; a flag's from its --help text),
a FloatingPointRange / IntegerRange where the caller gives one, the allowed values in
additional_constraints, and read_only unless the node applies a change at run time.

The precedence is the one every node here follows: a dataclass default, then the flag, then a
ROS parameter (`--ros-args -p name:=value` or a `--params-file` YAML in nav2's
`node_name: ros__parameters:` layout) overrides both. A value the parameter rejects (type,
range) or the dataclass rejects (its __post_init__) is a ValueError of one line that names the
parameter, for the run helper to print without a traceback.

Types: bool, int, float, str and their tuples map to the ROS types of the same kind; a tuple
of pairs (the arena's obstacle centres) is a flat double array x0, y0, x1, y1, .... A value of
None (a `float | None` field left at None) or an empty list is declared "not set" with dynamic
typing, and a value given for it is checked against the field's type here.
"""

from __future__ import annotations

import argparse
import array
import math
import types
import typing
from collections.abc import Iterable, Mapping
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.parameter import Parameter

from pripg_core import config_io

# A (low, high) bound pair; None is unbounded on that side.
Range = tuple[float | None, float | None]
_INT_MIN, _INT_MAX = -(2**63), 2**63 - 1
_SCALARS = {bool: Parameter.Type.BOOL, int: Parameter.Type.INTEGER, float: Parameter.Type.DOUBLE,
            str: Parameter.Type.STRING}
_ARRAYS = {bool: Parameter.Type.BOOL_ARRAY, int: Parameter.Type.INTEGER_ARRAY,
           float: Parameter.Type.DOUBLE_ARRAY, str: Parameter.Type.STRING_ARRAY}


def descriptor(name: str, description: str, ptype: Parameter.Type, *, read_only: bool = True,
               value_range: Range | None = None, choices: Iterable[Any] | None = None) -> ParameterDescriptor:
    """The descriptor `ros2 param describe` shows for one parameter."""
    d = ParameterDescriptor(name=name, type=ptype.value, description=description, read_only=read_only)
    if choices is not None:
        d.additional_constraints = "one of: " + ", ".join(str(c) for c in choices)
    if value_range is not None:
        lo, hi = value_range
        if ptype in (Parameter.Type.INTEGER, Parameter.Type.INTEGER_ARRAY):
            d.integer_range = [IntegerRange(from_value=_INT_MIN if lo is None else int(lo),
                                            to_value=_INT_MAX if hi is None else int(hi), step=0)]
        elif ptype in (Parameter.Type.DOUBLE, Parameter.Type.DOUBLE_ARRAY):
            d.floating_point_range = [FloatingPointRange(from_value=-math.inf if lo is None else float(lo),
                                                         to_value=math.inf if hi is None else float(hi),
                                                         step=0.0)]
    return d


def declare(node: Any, name: str, value: Any, ptype: Parameter.Type, description: str, *,
            read_only: bool = True, value_range: Range | None = None,
            choices: Iterable[Any] | None = None) -> Any:
    """Declare one parameter with its descriptor; returns its value: the params file's or -p's
    when one is given, else `value` (None or an empty list: declared "not set", see below)."""
    desc = descriptor(name, description, ptype, read_only=read_only, value_range=value_range,
                      choices=choices)
    unset = value is None or (isinstance(value, (list, tuple)) and not value)
    if unset:
        # rclpy infers no type from None or an empty list, and a typed parameter without a value
        # breaks GetParameters (`ros2 param dump`) for the whole node: declare it "not set",
        # dynamically typed, and check the type of a value given here
        desc.type, desc.dynamic_typing = Parameter.Type.NOT_SET.value, True
        desc.additional_constraints = "; ".join(
            [c for c in (f"type: {ptype.name.lower()}", desc.additional_constraints) if c])
    try:
        got = node.declare_parameter(name, None if unset else value, desc).value
    except ParameterException as err:
        raise ValueError(f"parameter {name}: {' '.join(str(err).split())}") from None
    if unset:
        if got is None:
            return value
        got = _checked(name, got, ptype)
    if choices is not None and got not in choices:
        raise ValueError(f"parameter {name}: {got!r} is not one of {', '.join(map(str, choices))}")
    return got


def _checked(name: str, value: Any, ptype: Parameter.Type) -> Any:
    """A value given for a dynamically typed parameter, as `ptype` (an integer for a double is
    fine), or a one-line ValueError."""
    given = Parameter.Type.from_parameter_value(value)
    if given == ptype:
        return value
    if ptype == Parameter.Type.DOUBLE and given == Parameter.Type.INTEGER:
        return float(value)
    if ptype == Parameter.Type.DOUBLE_ARRAY and given == Parameter.Type.INTEGER_ARRAY:
        return [float(v) for v in value]
    raise ValueError(f"parameter {name}: expected a {ptype.name.lower()}, got {value!r} ({given.name.lower()})")


# ------------------------------------------------------------------ dataclass fields
def ros_type(tp: Any) -> tuple[Parameter.Type, int]:
    """(ROS parameter type, width of a flattened tuple of tuples; 0 for none) of a field type."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        arms = [a for a in args if a is not type(None)]
        if len(arms) == 1:
            return ros_type(arms[0])
    if tp in _SCALARS:
        return _SCALARS[tp], 0
    if origin is tuple and args:
        item = args[0]
        if typing.get_origin(item) is tuple:  # tuple[tuple[float, float], ...]: flattened
            inner = typing.get_args(item)
            if inner and all(a is inner[0] for a in inner) and inner[0] in _ARRAYS:
                return _ARRAYS[inner[0]], len(inner)
        elif all(a is item or a is Ellipsis for a in args) and item in _ARRAYS:
            return _ARRAYS[item], 0
    raise TypeError(f"no ROS parameter type for the field type {tp}")


def _plain(value: Any) -> Any:
    """A parameter value with arrays as lists (rclpy returns array.array for some)."""
    return list(value) if isinstance(value, (list, tuple, array.array)) else value


def _to_ros(value: Any, width: int) -> Any:
    if isinstance(value, tuple):
        return [float(v) for pair in value for v in pair] if width else list(value)
    return value


def _from_ros(name: str, value: Any, width: int) -> Any:
    if value is None or not width:
        return value
    flat = list(value)
    if len(flat) % width:
        raise ValueError(f"parameter {name}: {len(flat)} values, need a multiple of {width} "
                         f"(flattened {width}-tuples)")
    return [flat[i:i + width] for i in range(0, len(flat), width)]


def declare_config(node: Any, config: Any, *, prefix: str = "", ranges: Mapping[str, Range] | None = None,
                   choices: Mapping[str, Iterable[Any]] | None = None, dynamic: Iterable[str] = (),
                   skip: Iterable[str] = ()) -> Any:
    """Declare every field of the dataclass `config` (nested sections as `section.field`)
    under `prefix`, but those in `skip` (which the node sets itself); returns `config` with the
    parameters' values applied (checked by the dataclass's own validation). Names in `ranges`,
    `choices`, `dynamic` and `skip` are the dotted field names without the prefix; `dynamic`
    fields are not read-only (the node must apply a change itself, in a parameter callback)."""
    ranges, choices, dynamic, skip = dict(ranges or {}), dict(choices or {}), set(dynamic), set(skip)
    changes: dict[str, Any] = {}
    for leaf in config_io.leaves(config):
        if leaf.name in skip:
            continue
        ptype, width = ros_type(leaf.type)
        description = leaf.description
        if typing.get_origin(leaf.type) in (typing.Union, types.UnionType) and leaf.value is None:
            description += " (not set: None)"
        if width:
            description += f" (flattened: {width} values per entry)"
        name = prefix + leaf.name
        default = _to_ros(leaf.value, width)
        value = _plain(declare(node, name, default, ptype, description, read_only=leaf.name not in dynamic,
                               value_range=ranges.get(leaf.name), choices=choices.get(leaf.name)))
        if value != default:
            changes[leaf.name] = _from_ros(name, value, width)
    return apply(config, changes, prefix)


def apply(config: Any, values: Mapping[str, Any], prefix: str = "") -> Any:
    """`config` with the dotted fields `values` (parameter values, without `prefix`) set at
    once (so that fields checked together, such as omega >= beta, may change together)."""
    try:
        return config_io.merge(config, config_io.unflatten(values), prefix)
    except config_io.ConfigError as err:
        raise ValueError(f"parameters: {err}") from None


def parameter_values(config: Any, prefix: str = "") -> dict[str, Any]:
    """Dotted parameter name -> ROS value of every field of `config`, as declare_config names
    them (a None or an empty tuple is left out: that parameter stays unset)."""
    out = {}
    for leaf in config_io.leaves(config):
        _, width = ros_type(leaf.type)
        if leaf.value is not None and leaf.value != ():
            out[prefix + leaf.name] = _to_ros(leaf.value, width)
    return out


def params_file(values: Mapping[str, Any], node: str = "/**") -> str:
    """A `--params-file` YAML (nav2 layout: node: ros__parameters: ...) setting `values`
    (dotted names nest); node "/**" matches every node of the process."""
    return config_io.dump_yaml({node: {"ros__parameters": config_io.unflatten(values)}})


# ---------------------------------------------------------------------------- flags
def _flag_type(action: argparse.Action, value: Any) -> Parameter.Type:
    if action.nargs == 0 and isinstance(action.default, bool):  # store_true/false, --x/--no-x
        return Parameter.Type.BOOL
    many = action.nargs in ("+", "*") or isinstance(action.nargs, int) or isinstance(value, (list, tuple))
    sample = (value[0] if value else None) if many and value is not None else value
    item = action.type if action.type in _SCALARS else type(sample) if sample is not None else str
    table = _ARRAYS if many else _SCALARS
    return table.get(item, table[str])


def flag_description(action: argparse.Action) -> str:
    """A flag's --help text, without the formatter's '%(default)s' placeholders."""
    text = (action.help or "").replace("%(default)s", str(action.default)).replace("%%", "%")
    return " ".join(text.split()) or f"--{action.dest.replace('_', '-')}"


def declare_flags(node: Any, flags: argparse.Namespace, parser: argparse.ArgumentParser,
                  names: Iterable[str], *, ranges: Mapping[str, Range] | None = None,
                  dynamic: Iterable[str] = ()) -> None:
    """Expose the flags `names` (their dest names) as ROS parameters with descriptors from the
    parser: the description is the flag's help, the type is the flag's, the allowed values its
    choices. A parameter overrides the flag; the resolved values are written back into `flags`."""
    actions = {a.dest: a for a in parser._actions}
    ranges, dynamic = dict(ranges or {}), set(dynamic)
    for name in names:
        action = actions[name]
        value = getattr(flags, name)
        ptype = _flag_type(action, value)
        ros_value = list(value) if isinstance(value, tuple) else value
        got = declare(node, name, ros_value, ptype, flag_description(action), read_only=name not in dynamic,
                      value_range=ranges.get(name), choices=action.choices)
        setattr(flags, name, _plain(got))


def warn_unused_overrides(node: Any) -> None:
    """Log the parameters a params file or -p gave this node that it does not declare (a typo
    in a YAML key is otherwise silently ignored). rclpy keeps the overrides in a private
    attribute, so this is best effort."""
    overrides = getattr(node, "_parameter_overrides", {}) or {}
    unused = sorted(name for name in overrides if not node.has_parameter(name))
    if unused:
        node.get_logger().warning(f"parameters given but not declared by this node (ignored): {', '.join(unused)}")
