"""Configuration dataclasses <-> plain dicts, YAML files and dotted overrides (`--set a.b=v`).

One mechanism for every configuration dataclass of the project (the learner's RunConfig, the
planner's ReapConfig, the task's TaskConfig and its Arena): a YAML mapping or a `key.sub=value`
override is checked against the dataclass field types, and a wrong key or a value of the wrong
type is a one-line ConfigError that names the key. Dataclasses are never changed in place:
every merge returns a new object (so frozen ones work, and __post_init__ validates it).

Descriptions come from the dataclass docstring: each `name: text` (or `a, b: text`) line whose
names are fields, with its more-indented continuation lines (the Google "Attributes:" style).
Plain Python, no rclpy: the ROS parameter side of the same fields is pripg_ros.parameters.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import inspect
import re
import types
import typing
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import yaml


class ConfigError(ValueError):
    """A user mistake in a configuration file or override; the message names the key."""


class UnknownKey(ConfigError):
    """A key that names no field."""


# ----------------------------------------------------------------------------- YAML
class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader, plus floats written without a dot (1e6, 3e-4), which YAML 1.1
    (PyYAML) reads as strings and YAML 1.2 (and rcl's parameter parser) as numbers."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float", re.compile(r"^[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"))


def parse_value(text: str) -> Any:
    """A YAML scalar or flow collection ("128", "1e-4", "true", "null", "[0.0, 2.5]")."""
    try:
        return yaml.load(text, Loader=_Loader)  # noqa: S506 (a SafeLoader subclass)
    except yaml.YAMLError as err:
        raise ConfigError(f"cannot read {text!r} as a YAML value: {_one_line(err)}") from None


def load_yaml(path: str | Path) -> dict[str, Any]:
    """The mapping at the top of a YAML file (empty file: {})."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise ConfigError(f"{path}: {err.strerror or err}") from None
    try:
        data = yaml.load(text, Loader=_Loader)  # noqa: S506
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: not valid YAML: {_one_line(err)}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top, got {type(data).__name__}")
    return data


class _Dumper(yaml.SafeDumper):
    """Block mappings, flow lists ([0.0, 2.8])."""


_Dumper.add_representer(list, lambda dumper, data: dumper.represent_sequence(
    "tag:yaml.org,2002:seq", data, flow_style=True))
_Dumper.add_representer(tuple, lambda dumper, data: dumper.represent_sequence(
    "tag:yaml.org,2002:seq", list(data), flow_style=True))


def dump_yaml(data: Mapping[str, Any]) -> str:
    """YAML of a plain dict, keys in their order: block mappings, flow lists."""
    return yaml.dump(dict(data), Dumper=_Dumper, sort_keys=False, default_flow_style=False, width=100)


def parse_override(text: str) -> tuple[str, Any]:
    """`key.sub=value` -> ("key.sub", YAML value of "value")."""
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key or any(not part for part in key.split(".")):
        raise ConfigError(f"{text!r} is not KEY=VALUE (e.g. sac.batch_size=128)")
    return key, parse_value(value)


def _one_line(err: Exception) -> str:
    return " ".join(str(err).split())


# ----------------------------------------------------------------------- field types
@functools.cache
def field_types(cls: type) -> dict[str, Any]:
    """Resolved annotations of the dataclass `cls` (strings under `from __future__ import
    annotations`), init fields only."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls) if f.init}


def is_config(tp: Any) -> bool:
    """True for a dataclass type (a nested section of a configuration)."""
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def type_name(tp: Any) -> str:
    if tp is type(None):
        return "null"
    if isinstance(tp, type) and not typing.get_args(tp):
        return tp.__name__
    return str(tp).replace("typing.", "")


def check_value(tp: Any, value: Any, key: str) -> Any:
    """`value` as the field type `tp` wants it (int -> float, list -> tuple), or ConfigError."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        for arm in args:
            if arm is type(None):
                continue
            try:
                return check_value(arm, value, key)
            except ConfigError:
                continue
        raise _wrong_type(tp, value, key)
    if origin is tuple or tp is tuple:
        if not isinstance(value, (list, tuple)):
            raise _wrong_type(tp, value, key)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(check_value(args[0], v, f"{key}[{i}]") for i, v in enumerate(value))
        if args and len(value) != len(args):
            raise ConfigError(f"{key}: expected {len(args)} values ({type_name(tp)}), got {len(value)}")
        return tuple(check_value(a, v, f"{key}[{i}]") for i, (a, v) in enumerate(zip(args, value))) \
            if args else tuple(value)
    if tp is bool:
        if isinstance(value, bool):
            return value
    elif tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif tp is str:
        if isinstance(value, str):
            return value
    elif isinstance(tp, type) and isinstance(value, tp):
        return value
    raise _wrong_type(tp, value, key)


def _wrong_type(tp: Any, value: Any, key: str) -> ConfigError:
    return ConfigError(f"{key}: expected {type_name(tp)}, got {value!r} ({type(value).__name__})")


# ------------------------------------------------------------------ dicts and merges
def to_dict(config: Any) -> dict[str, Any]:
    """Plain nested dict (tuples as lists) of a dataclass: JSON, YAML and weights_only safe."""
    return _plain(dataclasses.asdict(config))


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def merge(config: Any, data: Mapping[str, Any], prefix: str = "") -> Any:
    """A copy of the dataclass `config` with the (nested, partial) mapping `data` applied.

    `prefix` is how the keys are named in errors ("sac." for RunConfig.sac's fields).
    """
    if not isinstance(data, Mapping):
        raise ConfigError(f"{prefix.rstrip('.') or type(config).__name__}: expected a mapping, got "
                          f"{data!r} ({type(data).__name__})")
    hints = field_types(type(config))
    changes: dict[str, Any] = {}
    for name, value in data.items():
        key = f"{prefix}{name}"
        if name not in hints:
            raise unknown_key(key, [f"{prefix}{n}" for n in hints])
        tp = hints[name]
        if is_config(tp) and not isinstance(value, tp):
            changes[name] = merge(getattr(config, name), value, f"{key}.")
        else:
            changes[name] = check_value(tp, value, key)
    try:
        return dataclasses.replace(config, **changes)
    except ConfigError:
        raise
    except (ValueError, TypeError) as err:  # the dataclass's own validation (__post_init__)
        where = prefix.rstrip(".")
        raise ConfigError(f"{where}: {_one_line(err)}" if where else _one_line(err)) from None


def from_dict(cls: type, data: Mapping[str, Any]) -> Any:
    """The dataclass `cls` from a (partial) mapping: defaults for what it leaves out."""
    return merge(cls(), data)


def nest(key: str, value: Any) -> dict[str, Any]:
    """"a.b.c", v -> {"a": {"b": {"c": v}}}."""
    out: Any = value
    for part in reversed(key.split(".")):
        out = {part: out}
    return out


def unflatten(values: Mapping[str, Any]) -> dict[str, Any]:
    """{"a.b": 1, "a.c": 2} -> {"a": {"b": 1, "c": 2}}."""
    out: dict[str, Any] = {}
    for key, value in values.items():
        *heads, last = key.split(".")
        branch = out
        for head in heads:
            branch = branch.setdefault(head, {})
        branch[last] = value
    return out


def override(config: Any, key: str, value: Any, prefix: str = "") -> Any:
    """A copy of `config` with the dotted field `key` set to `value` (checked)."""
    cls = type(config)
    parts = key.split(".")
    for i, part in enumerate(parts[:-1]):  # every part but the last must name a section
        hints = field_types(cls)
        here = prefix + ".".join(parts[:i + 1])
        if part not in hints:
            raise unknown_key(here, [f"{prefix}{'.'.join(parts[:i] + [n])}" for n in hints])
        if not is_config(hints[part]):
            raise UnknownKey(f"unknown key '{prefix}{key}': '{here}' has no sub-keys (it is a "
                             f"{type_name(hints[part])})")
        cls = hints[part]
    return merge(config, nest(key, value), prefix)


def unknown_key(key: str, known: list[str]) -> UnknownKey:
    close = difflib.get_close_matches(key, known, n=1)
    hint = f" (did you mean '{close[0]}'?)" if close else ""
    return UnknownKey(f"unknown key '{key}'{hint}")


# -------------------------------------------------------- several configs, one namespace
@dataclasses.dataclass(frozen=True)
class ConfigSet:
    """Several configuration dataclasses under one dotted namespace: the root's fields at the
    top level and every other config under its section name (RunConfig at the top, ReapConfig
    under `reap.`, TaskConfig under `task.`: `sac.batch_size`, `reap.max_iterations`,
    `task.arena.goal_radius`). The same shape is the YAML file, the `--set` keys and the
    resolved dict a run writes."""

    root: Any
    sections: Mapping[str, Any]

    def __post_init__(self) -> None:
        clash = set(self.sections) & set(field_types(type(self.root)))
        if clash:
            raise ValueError(f"section names {sorted(clash)} are also fields of {type(self.root).__name__}")

    def merge(self, data: Mapping[str, Any]) -> ConfigSet:
        if not isinstance(data, Mapping):
            raise ConfigError(f"expected a mapping, got {type(data).__name__}")
        root_part = {k: v for k, v in data.items() if k not in self.sections}
        root = merge(self.root, root_part) if root_part else self.root
        sections = dict(self.sections)
        for name, part in data.items():
            if name in sections:
                sections[name] = merge(sections[name], part, f"{name}.")
        return ConfigSet(root, sections)

    def override(self, key: str, value: Any) -> ConfigSet:
        head, _, rest = key.partition(".")
        if head in self.sections:
            if not rest:
                raise ConfigError(f"'{key}' is a section: set one of its keys ({key}.NAME=VALUE)")
            return ConfigSet(self.root, {**self.sections, head: override(self.sections[head], rest, value,
                                                                         f"{head}.")})
        if head not in field_types(type(self.root)):
            raise unknown_key(key, [*field_types(type(self.root)), *self.sections])
        return ConfigSet(override(self.root, key, value), self.sections)

    def to_dict(self) -> dict[str, Any]:
        return to_dict(self.root) | {name: to_dict(cfg) for name, cfg in self.sections.items()}


# ------------------------------------------------------------------ documentation
_ENTRY = re.compile(r"^(\s*)([A-Za-z_]\w*(?:\s*,\s*[A-Za-z_]\w*)*)\s*:\s+(\S.*)$")


@functools.cache
def describe_fields(cls: type) -> dict[str, str]:
    """Field name -> description, from the `name: text` lines of the docstring of `cls`."""
    names = {f.name for f in dataclasses.fields(cls)}
    out: dict[str, str] = {}
    current: tuple[list[str], int] | None = None
    for line in inspect.cleandoc(cls.__doc__ or "").splitlines():
        indent = len(line) - len(line.lstrip())
        match = _ENTRY.match(line)
        listed = [n.strip() for n in match.group(2).split(",")] if match else []
        if match and all(n in names for n in listed):
            current = (listed, indent)
            for n in listed:
                out[n] = match.group(3).strip()
        elif current is not None and line.strip() and indent > current[1]:
            for n in current[0]:
                out[n] += " " + line.strip()
        else:
            current = None
    return out


@dataclasses.dataclass(frozen=True)
class Leaf:
    """One non-section field of a configuration, by its dotted name."""

    name: str
    type: Any
    value: Any
    description: str


def leaves(config: Any, prefix: str = "") -> Iterator[Leaf]:
    """Every field of `config` that is not itself a section, depth first, in field order."""
    docs = describe_fields(type(config))
    for name, tp in field_types(type(config)).items():
        value = getattr(config, name)
        if is_config(tp):
            yield from leaves(value, f"{prefix}{name}.")
        else:
            yield Leaf(f"{prefix}{name}", tp, value, docs.get(name, ""))
