"""`ros2 bag info|record|play` for the pip route (rosbag2's CLI is not on PyPI), over pripg_bag:
info reads the bag with bag_io.BagReader, record runs record_node, play runs replay_node.
scripts/ros2 (installed as .venv/bin/ros2) dispatches `ros2 bag ...` here. The output of
`info` has rosbag2's shape.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path

from pripg_bag.bag_io import BagError, BagReader


def build_parser() -> argparse.ArgumentParser:
    fmt = argparse.ArgumentDefaultsHelpFormatter
    parser = argparse.ArgumentParser(prog="ros2 bag", description="Record, replay and inspect rosbag2 bags "
                                     "(MCAP storage) with pripg_bag.", formatter_class=fmt)
    verbs = parser.add_subparsers(dest="verb", required=True, metavar="VERB")

    p = verbs.add_parser("info", help="Print information about a bag to the screen", formatter_class=fmt)
    p.add_argument("bag_path", help="bag directory (or .mcap file)")
    p.set_defaults(func=cmd_info)

    p = verbs.add_parser("record", help="Record ROS data to a bag (pripg_bag record)", formatter_class=fmt)
    p.add_argument("topics", nargs="*", help="topics to record")
    p.add_argument("-a", "--all", action="store_true", help="record all topics (the default when none are given)")
    p.add_argument("-o", "--output", default=None,
                   help="bag directory to create (default: rosbag2_<date>-<time>)")
    p.set_defaults(func=cmd_record)

    p = verbs.add_parser("play", help="Play back ROS data from a bag (pripg_bag replay)", formatter_class=fmt)
    p.add_argument("bag_path", help="bag directory (or .mcap file)")
    p.add_argument("-r", "--rate", type=float, default=1.0, help="rate at which to play back messages")
    p.add_argument("--topics", nargs="+", default=[], help="topics to replay (default: all)")
    p.add_argument("-d", "--delay", type=float, default=0.0, help="seconds to sleep before playing")
    p.add_argument("--wait-for-subscribers", dest="wait_for_subscribers", type=float, default=0.0, metavar="SEC",
                   help="wait up to SEC for a subscriber on every replayed topic first (pripg_bag's own option)")
    p.set_defaults(func=cmd_play)
    return parser


def main(argv: Sequence[str]) -> int:
    """`ros2 bag VERB ...`; argv starts after 'bag'. A bad bag is one line on stderr, exit 1."""
    args = build_parser().parse_args(list(argv))
    try:
        return args.func(args) or 0
    except BagError as err:
        print(f"ros2 bag {args.verb}: error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 0


# --------------------------------------------------------------------------------- info
def _size(num_bytes: int) -> str:
    size = float(num_bytes)
    for unit in ("B", "KiB", "MiB"):
        if size < 1024:
            return f"{num_bytes} B" if unit == "B" else f"{size:.1f} {unit}"
        size /= 1024
    return f"{size:.1f} GiB"


def _time(ns: int) -> str:
    """rosbag2's 'Mon DD YYYY HH:MM:SS.nnnnnnnnn (sec.nsec)', in local time."""
    sec, nsec = divmod(int(ns), 1_000_000_000)
    local = datetime.fromtimestamp(sec, tz=UTC).astimezone()
    return f"{local.strftime('%b %d %Y %H:%M:%S')}.{nsec:09d} ({sec}.{nsec:09d})"


def info_text(path: str | Path) -> str:
    """rosbag2's `ros2 bag info` text for a bag: files, size, duration, start and end, and every
    topic's type, count and serialization format. Times are the messages' own (a bag cut short
    by a kill has no metadata.yaml; it is read up to its last complete chunk)."""
    path = Path(path)
    with BagReader(path) as reader:
        stamps = [m.timestamp for m in reader.messages()]
        topics = sorted(reader.topics.values(), key=lambda t: t.name)
        complete = reader.complete
    files = sorted(path.glob("*.mcap")) if path.is_dir() else [path]
    size = sum(f.stat().st_size for f in (path.iterdir() if path.is_dir() else [path]) if f.is_file())
    start, end = (min(stamps), max(stamps)) if stamps else (0, 0)
    duration = (end - start) / 1e9
    pad = " " * 19
    rows = [f"Topic: {t.name} | Type: {t.msgtype} | Count: {t.count} | Serialization Format: "
            f"{t.serialization_format}" for t in topics]
    lines = [
        "",
        f"Files:             {(chr(10) + pad).join(f.name for f in files)}",
        f"Bag size:          {_size(size)}",
        "Storage id:        mcap",
        f"Duration:          {duration:.9f}s",
        f"Start:             {_time(start)}",
        f"End:               {_time(end)}",
        f"Messages:          {len(stamps)}",
        f"Topic information: {(chr(10) + pad).join(rows)}",
    ]
    if not complete:
        lines.append("Complete:          no (cut short; read up to its last complete chunk)")
    return "\n".join(lines) + "\n"


def cmd_info(args: argparse.Namespace) -> int:
    sys.stdout.write(info_text(args.bag_path))
    return 0


# ----------------------------------------------------------------------- record, play
def cmd_record(args: argparse.Namespace) -> int:
    from pripg_bag.record_node import main as record_main

    if args.all and args.topics:
        raise BagError("give topics or --all, not both")
    out = args.output or time.strftime("rosbag2_%Y_%m_%d-%H_%M_%S")
    argv = ["ros2 bag record", out]
    if args.topics:
        argv += ["--topics", *args.topics]
    return record_main(argv)


def cmd_play(args: argparse.Namespace) -> int:
    from pripg_bag.replay_node import main as replay_main

    if not args.rate > 0:
        raise BagError(f"--rate must be > 0, got {args.rate}")
    argv = ["ros2 bag play", args.bag_path, "--rate", str(args.rate), "--delay", str(args.delay),
            "--wait-for-subscribers", str(args.wait_for_subscribers)]
    if args.topics:
        argv += ["--topics", *args.topics]
    return replay_main(argv)
