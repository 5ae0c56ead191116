"""`ros2 interface show TYPE`: a message or service definition as ros2cli prints it.

The text is the installed definition file (share/<pkg>/msg/<Type>.msg or srv/<Type>.srv, which
rosidl installs), comments included; every field of a message type is followed by that type's
definition, indented by a tab per level, without its comments and blank lines (ros2cli's
default; --all-comments keeps them, --no-comments drops the top level's too).
"""

from __future__ import annotations

import argparse
import os
import re

from .graph import CliError, run_verb

BUILTIN_TYPES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
                 "uint32", "int64", "uint64", "string", "wstring"}
_FIELD = re.compile(r"^\s*([A-Za-z][\w/]*)(<=\d+)?(\[[^\]]*\])?\s+[A-Za-z]\w*(\s|=|$)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ros2 interface", description="Show the definitions of interfaces.")
    verbs = parser.add_subparsers(dest="verb", required=True, metavar="VERB")
    p = verbs.add_parser("show", help="Output the interface definition")
    p.add_argument("type", help="the interface, e.g. 'pripg_msgs/srv/Plan' or 'pripg_msgs/msg/ActionBatch'")
    comments = p.add_mutually_exclusive_group()
    comments.add_argument("--all-comments", action="store_true", help="show the comments of nested types too")
    comments.add_argument("--no-comments", action="store_true", help="show no comments and no blank lines")
    p.set_defaults(func=cmd_show)
    return parser


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    return run_verb(args.func, args)


def definition_file(type_name: str) -> str:
    """The installed definition of 'pkg/msg/Type' or 'pkg/srv/Type'; CliError when none."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    parts = type_name.strip("/").split("/")
    if len(parts) != 3 or parts[1] not in ("msg", "srv") or not all(parts):
        raise CliError(f"Invalid name '{type_name}'. Expected <pkg>/msg/<Type> or <pkg>/srv/<Type>")
    pkg, kind, name = parts
    try:
        share = get_package_share_directory(pkg)
    except (PackageNotFoundError, ValueError):
        raise CliError(f"Unknown package '{pkg}'") from None
    path = os.path.join(share, kind, f"{name}.{kind}")
    if not os.path.isfile(path):
        raise CliError(f"Could not find the interface '{path}'")
    return path


def _nested_type(line: str, package: str) -> str | None:
    """'pkg/msg/Type' of a field line whose type is a message, else None."""
    match = _FIELD.match(line)
    if match is None:
        return None
    base = match.group(1)
    if base in BUILTIN_TYPES:
        return None
    if base == "Header":
        return "std_msgs/msg/Header"
    pkg, _, name = base.rpartition("/")
    return f"{pkg or package}/msg/{name}"


def _strip(line: str) -> str:
    """A line without its comment (a '#' outside a quoted string default starts one)."""
    quote = None
    for k, ch in enumerate(line):
        if quote is None and ch == "#":
            return line[:k].rstrip()
        if ch in "'\"":
            quote = None if quote == ch else (ch if quote is None else quote)
    return line.rstrip()


def expand(lines: list[str], package: str, depth: int, comments: bool, out: list[str]) -> None:
    """The definition lines, each message field followed by its type's definition (a tab deeper)."""
    for line in lines:
        shown = line.rstrip() if comments else _strip(line)
        if not shown.strip() and not comments:
            continue
        out.append("\t" * depth + shown)
        nested = _nested_type(line, package)
        if nested is not None:
            with open(definition_file(nested)) as f:
                expand(f.read().splitlines(), nested.split("/")[0], depth + 1, comments, out)


def cmd_show(args: argparse.Namespace) -> None:
    path = definition_file(args.type)
    package = args.type.strip("/").split("/")[0]
    with open(path) as f:
        lines = f.read().splitlines()
    out: list[str] = []
    top_comments = not args.no_comments
    for line in lines:
        if line.strip() == "---":
            out.append("---")
            continue
        shown = line.rstrip() if top_comments else _strip(line)
        if not top_comments and not shown.strip():
            continue
        out.append(shown)
        nested = _nested_type(line, package)
        if nested is not None:
            with open(definition_file(nested)) as f:
                expand(f.read().splitlines(), nested.split("/")[0], 1, args.all_comments, out)
    print("\n".join(out))
