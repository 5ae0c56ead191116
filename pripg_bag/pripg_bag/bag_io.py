"""Recording and replay of rosbag2 bags in MCAP storage (issue 7), over the `rosbags` library.

ROS-free (no rclpy): the recorder and replay nodes (record_node.py, replay_node.py) and the
tests use it to write and read bags that `ros2 bag` reads and writes.

Writer (BagWriter): a rosbag2 directory (metadata.yaml version 9 + one .mcap file), CDR
serialization, type names pkg/msg/Type (rosbag2's MCAP plugin takes the topic type from the
schema name), the offered QoS profiles of each topic recorded, the message definitions and
RIHS01 type hashes from a typestore that holds ROS 2 Jazzy's standard types plus the project's
own (pripg_msgs, unitree_api, mocap4r2_msgs), parsed from their .msg/.srv text found through the ament index
(share/<pkg>/msg) or, before installation, the package source folders of this repository.
Any other package's types are registered the same way on first use. Messages go into MCAP
chunks of at most `chunk_bytes`; flush() closes the open chunk and flushes the file, so a
recorder killed with SIGKILL loses only what came after its last flush.

Reader (BagReader): topics, types, counts and offered QoS of a bag, and its messages as
(topic, type, timestamp ns, raw CDR bytes) in time order. A complete bag is read through its
index (rosbags' reader: rosbag2 directories in MCAP or SQLite3 storage, or a bare .mcap). A
bag cut short by a kill (no metadata.yaml, or an .mcap without its summary and footer) is read
sequentially up to its last complete chunk (`complete` is False then); a file that holds no
complete chunk, or is no bag at all, raises BagError with a one-line reason.

Commands for other nodes (record_command, replay_command, start_recorder, stop_recorder): the
learner (`train --record DIR`) and the deploy node (`go2 --record DIR`) record by starting the
recorder as a child process, so that the learner process never subscribes to a privileged
topic itself.
"""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, NamedTuple

logger = logging.getLogger(__name__)

PROJECT_PACKAGES = ("pripg_msgs", "unitree_api", "mocap4r2_msgs")
DEFAULT_CHUNK_BYTES = 256 * 1024
_REPO = Path(__file__).resolve().parents[2]  # the repository root (source checkout)


class BagError(ValueError):
    """A bag that cannot be read or written (one-line message)."""


# ---------------------------------------------------------------------------- QoS profiles
# Offered QoS profiles are plain dicts in rosbag2's metadata.yaml (version 9) layout:
# history, depth, reliability, durability ("keep_last", "reliable", "transient_local", ...),
# deadline / lifespan / liveliness_lease_duration as {"sec", "nsec"}, liveliness,
# avoid_ros_namespace_conventions.
def qos_dict(reliability: str = "reliable", durability: str = "volatile", depth: int = 10,
             history: str = "keep_last", liveliness: str = "automatic") -> dict[str, Any]:
    """A QoS profile dict (rosbag2 v9 layout) with infinite deadline, lifespan and lease."""
    inf = {"sec": 2147483647, "nsec": 4294967295}
    return {"history": history, "depth": int(depth), "reliability": reliability, "durability": durability,
            "deadline": dict(inf), "lifespan": dict(inf), "liveliness": liveliness,
            "liveliness_lease_duration": dict(inf), "avoid_ros_namespace_conventions": False}


def _to_rosbags_qos(profile: Mapping[str, Any]) -> Any:
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    def enum(cls: Any, key: str, default: str) -> Any:
        value = str(profile.get(key, default)).upper()
        try:
            return cls[value]
        except KeyError:
            raise BagError(f"QoS {key} {profile.get(key)!r} is not one of "
                           f"{[m.name.lower() for m in cls]}") from None

    def time(key: str) -> Any:
        t = profile.get(key) or {"sec": 2147483647, "nsec": 4294967295}
        return QosTime(int(t.get("sec", 0)), int(t.get("nsec", 0)))

    return Qos(enum(QosHistory, "history", "keep_last"), int(profile.get("depth", 10)),
               enum(QosReliability, "reliability", "reliable"), enum(QosDurability, "durability", "volatile"),
               time("deadline"), time("lifespan"), enum(QosLiveliness, "liveliness", "automatic"),
               time("liveliness_lease_duration"), bool(profile.get("avoid_ros_namespace_conventions", False)))


def _from_rosbags_qos(profiles: Sequence[Any]) -> list[dict[str, Any]]:
    from rosbags.rosbag2.metadata import dump_qos_v9

    return [dict(p) for p in dump_qos_v9(list(profiles))]


# ------------------------------------------------------------------------------ typestore
def interface_dirs(package: str) -> list[Path]:
    """Folders that may hold `package`'s msg/ and srv/ definitions: the ament index's
    share/<package> (AMENT_PREFIX_PATH, then this interpreter's prefix), then the source
    folder <repo>/<package>."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    dirs = []
    for prefix in prefixes:
        share = Path(prefix) / "share" / package
        if (Path(prefix) / "share/ament_index/resource_index/packages" / package).exists() or share.is_dir():
            dirs.append(share)
    dirs.append(_REPO / package)
    return [d for d in dict.fromkeys(dirs) if d.is_dir()]


def _package_definitions(package: str) -> dict[str, str]:
    """msgtype -> .msg text of every message of `package` (srv: Name_Request, Name_Response)."""
    for base in interface_dirs(package):
        found: dict[str, str] = {}
        for path in sorted((base / "msg").glob("*.msg")):
            found[f"{package}/msg/{path.stem}"] = path.read_text()
        for path in sorted((base / "srv").glob("*.srv")):
            request, _, response = path.read_text().partition("\n---")
            found[f"{package}/srv/{path.stem}_Request"] = request
            found[f"{package}/srv/{path.stem}_Response"] = response.lstrip("-\n") if response else ""
        if found:
            return found
    return {}


def _referenced(fields: Any) -> Iterator[str]:
    from rosbags.typesys.base import Nodetype

    def walk(desc: Any) -> Iterator[str]:
        kind, arg = desc
        if kind == Nodetype.NAME:
            yield arg
        elif kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            yield from walk(arg[0])

    for _, desc in fields:
        yield from walk(desc)


def register_package(typestore: Any, package: str) -> list[str]:
    """Register every message of `package` (and the packages they use) from its .msg text."""
    from rosbags.typesys import get_types_from_msg

    types: dict[str, Any] = {}
    for name, text in _package_definitions(package).items():
        parsed = get_types_from_msg(text, name)
        if name not in parsed and len(parsed) == 1:  # rosbags files srv parts under pkg/srv/msg/
            parsed = {name: next(iter(parsed.values()))}
        types.update(parsed)
    if not types:
        return []
    typestore.register(types)
    for _, fields in types.values():
        for ref in _referenced(fields):
            if ref not in typestore.fielddefs:
                register_package(typestore, ref.split("/")[0])
    return list(types)


def ensure_type(typestore: Any, msgtype: str) -> None:
    """Make `msgtype` (pkg/msg/Type) known to `typestore`; BagError if no definition is found."""
    if msgtype in typestore.fielddefs:
        return
    parts = msgtype.split("/")
    if len(parts) != 3 or parts[1] not in ("msg", "srv", "action"):
        raise BagError(f"type name {msgtype!r} is not of the form pkg/msg/Type")
    register_package(typestore, parts[0])
    if msgtype not in typestore.fielddefs:
        raise BagError(f"no definition of {msgtype} found (searched {interface_dirs(parts[0]) or 'nothing'})")


@lru_cache(maxsize=1)
def project_typestore() -> Any:
    """ROS 2 Jazzy's standard types plus pripg_msgs, unitree_api and mocap4r2_msgs (cached)."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    for package in PROJECT_PACKAGES:
        if not register_package(store, package):
            logger.warning("no interface definitions of %s found", package)
    return store


# --------------------------------------------------------------------------------- writer
class BagWriter:
    """Writes one rosbag2 bag (MCAP storage, CDR) into a new directory `path`.

    add_topic() once per topic (type pkg/msg/Type, offered QoS dicts), then write() raw CDR
    bytes (e.g. rclpy.serialization.serialize_message or a raw subscription's data);
    close() writes the summary, the footer and metadata.yaml. `custom_data` goes into
    metadata.yaml's custom_data (strings).
    """

    def __init__(self, path: str | os.PathLike, *, chunk_bytes: int = DEFAULT_CHUNK_BYTES,
                 typestore: Any = None, custom_data: Mapping[str, str] | None = None) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer, WriterError

        if chunk_bytes < 1:
            raise BagError(f"chunk_bytes must be >= 1, got {chunk_bytes}")
        self.path = Path(path)
        self.chunk_bytes = int(chunk_bytes)
        self.typestore = typestore if typestore is not None else project_typestore()
        try:
            self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
            for key, value in (custom_data or {}).items():
                self._writer.set_custom_data(str(key), str(value))
            self._writer.open()
        except (WriterError, OSError) as err:
            raise BagError(f"cannot write a bag at {self.path}: {err}") from None
        self._connections: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self.closed = False

    def add_topic(self, topic: str, msgtype: str, offered_qos_profiles: Sequence[Mapping[str, Any]] = ()) -> None:
        if topic in self._connections:
            raise BagError(f"topic {topic} was added twice")
        ensure_type(self.typestore, msgtype)
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, typestore=self.typestore, serialization_format="cdr",
            offered_qos_profiles=[_to_rosbags_qos(p) for p in offered_qos_profiles])
        self.counts[topic] = 0

    @property
    def topics(self) -> list[str]:
        return list(self._connections)

    def write(self, topic: str, timestamp_ns: int, data: bytes | memoryview) -> None:
        if self.closed:
            raise BagError("the bag is closed")
        conn = self._connections.get(topic)
        if conn is None:
            raise BagError(f"topic {topic} was not added")
        self._writer.write(conn, int(timestamp_ns), bytes(data))
        self.counts[topic] += 1
        chunk = getattr(self._writer.storage, "chunk", None)
        if chunk is not None and chunk.bio.tell() >= self.chunk_bytes:
            self._writer.storage.close_chunk()

    def flush(self) -> None:
        """Close the open chunk (if it holds anything) and flush the file to the OS."""
        if self.closed:
            return
        storage = self._writer.storage
        chunk = getattr(storage, "chunk", None)
        if chunk is not None and chunk.msgs:
            storage.close_chunk()
        bio = getattr(storage, "bio", None)
        if bio is not None:
            bio.flush()

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._writer.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --------------------------------------------------------------------------------- reader
class BagMessage(NamedTuple):
    topic: str
    msgtype: str
    timestamp: int  # ns (receive time of the recorder)
    data: bytes  # CDR


@dataclass(frozen=True)
class TopicInfo:
    name: str
    msgtype: str
    count: int
    serialization_format: str = "cdr"
    offered_qos_profiles: list[dict[str, Any]] = field(default_factory=list)


def _mcap_file(path: Path) -> Path | None:
    if path.is_file():
        return path if path.suffix == ".mcap" else None
    files = sorted(path.glob("*.mcap"))
    return files[0] if files else None


class BagReader:
    """Reads a rosbag2 bag directory (MCAP or SQLite3) or a bare .mcap file.

    `topics` maps topic name -> TopicInfo; messages() yields BagMessage in time order.
    `complete` is False for a bag read by recovery (cut short: its last complete chunk).
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f"no bag at {self.path}")
        self.complete = True
        self.custom_data: dict[str, str] = {}
        self._recovery: Path | None = None
        if self.path.is_dir() and (self.path / "metadata.yaml").exists():
            try:
                self._open_indexed()
                return
            except Exception as err:  # noqa: BLE001  a damaged bag: try the sequential route
                why = str(err).splitlines()[0] if str(err) else type(err).__name__
        else:
            why = "no metadata.yaml"
        mcap = _mcap_file(self.path)
        if mcap is None:
            raise BagError(f"cannot read the bag at {self.path}: {why}, and no .mcap file to recover from")
        self._open_recovery(mcap)
        if not self.complete:
            logger.warning("bag %s is incomplete (%s); read up to its last complete chunk", self.path, why)

    # ------------------------------------------------------------- indexed (complete bags)
    def _open_indexed(self) -> None:
        from rosbags.rosbag2 import Reader

        self._reader = Reader(self.path)
        self._reader.open()
        counts: dict[str, int] = {}
        infos: dict[str, TopicInfo] = {}
        for conn in self._reader.connections:
            counts[conn.topic] = counts.get(conn.topic, 0) + conn.msgcount
            ext = conn.ext
            qos = _from_rosbags_qos(getattr(ext, "offered_qos_profiles", []) or [])
            infos[conn.topic] = TopicInfo(conn.topic, conn.msgtype, 0, getattr(ext, "serialization_format", "cdr"), qos)
        self.topics = {t: TopicInfo(i.name, i.msgtype, counts[t], i.serialization_format, i.offered_qos_profiles)
                       for t, i in infos.items()}
        from ruamel.yaml import YAML

        meta = YAML(typ="safe").load((self.path / "metadata.yaml").read_text()) or {}
        custom = (meta.get("rosbag2_bagfile_information") or {}).get("custom_data") or {}
        self.custom_data = {str(k): str(v) for k, v in custom.items()}

    def _indexed_messages(self, topics: set[str] | None) -> Iterator[BagMessage]:
        conns = [c for c in self._reader.connections if topics is None or c.topic in topics]
        for conn, timestamp, data in self._reader.messages(connections=conns):
            yield BagMessage(conn.topic, conn.msgtype, int(timestamp), bytes(data))

    # ----------------------------------------------------------- recovery (cut-short bags)
    def _scan(self, mcap: Path) -> Iterator[tuple[str, Any]]:
        """Records of the .mcap in file order up to the end of its last complete chunk."""
        from mcap.exceptions import InvalidMagic
        from mcap.records import Channel, Footer, Message, Schema
        from mcap.stream_reader import StreamReader

        self.complete = False
        with mcap.open("rb") as f:
            reader = StreamReader(f, emit_chunks=False, record_size_limit=1 << 31)
            try:
                for record in reader.records:
                    if isinstance(record, Footer):
                        self.complete = True
                    if isinstance(record, (Schema, Channel, Message)):
                        yield type(record).__name__, record
            except InvalidMagic:
                raise
            except Exception as err:  # noqa: BLE001  truncated: stop at the damage
                logger.info("%s ends in an incomplete record (%s)", mcap, type(err).__name__)

    def _open_recovery(self, mcap: Path) -> None:
        from mcap.exceptions import InvalidMagic

        self._recovery = mcap
        schemas: dict[int, str] = {}
        channels: dict[int, tuple[str, str, str, list[dict[str, Any]]]] = {}
        counts: dict[int, int] = {}
        try:
            for kind, rec in self._scan(mcap):
                if kind == "Schema":
                    schemas[rec.id] = rec.name
                elif kind == "Channel":
                    channels[rec.id] = (rec.topic, schemas.get(rec.schema_id, ""), rec.message_encoding,
                                        _qos_from_metadata(rec.metadata))
                else:
                    counts[rec.channel_id] = counts.get(rec.channel_id, 0) + 1
        except InvalidMagic:
            raise BagError(f"{mcap} is not an MCAP file") from None
        if not channels:
            raise BagError(f"{mcap} was cut short before its first complete chunk: no message can be read")
        self._channels = channels
        self.topics = {}
        for cid, (topic, msgtype, fmt, qos) in channels.items():
            prev = self.topics.get(topic)
            count = counts.get(cid, 0) + (prev.count if prev else 0)
            self.topics[topic] = TopicInfo(topic, msgtype, count, fmt, qos)

    def _recovery_messages(self, topics: set[str] | None) -> Iterator[BagMessage]:
        assert self._recovery is not None
        channels: dict[int, tuple[str, str]] = {}
        schemas: dict[int, str] = {}
        messages = []
        for kind, rec in self._scan(self._recovery):
            if kind == "Schema":
                schemas[rec.id] = rec.name
            elif kind == "Channel":
                channels[rec.id] = (rec.topic, schemas.get(rec.schema_id, ""))
            elif rec.channel_id in channels:
                topic, msgtype = channels[rec.channel_id]
                if topics is None or topic in topics:
                    messages.append(BagMessage(topic, msgtype, int(rec.log_time), bytes(rec.data)))
        messages.sort(key=lambda m: m.timestamp)  # stable: file order within one timestamp
        yield from messages

    # ------------------------------------------------------------------------- public
    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """Messages of `topics` (all when None) in time order."""
        wanted = None if topics is None else set(topics)
        unknown = set() if wanted is None else wanted - set(self.topics)
        if unknown:
            raise BagError(f"topic(s) {sorted(unknown)} not in the bag (it has {sorted(self.topics)})")
        if self._recovery is not None:
            return self._recovery_messages(wanted)
        return self._indexed_messages(wanted)

    def deserialize(self, message: BagMessage, typestore: Any = None) -> Any:
        """The message decoded by rosbags (a rosbags dataclass, not an rclpy message)."""
        store = typestore if typestore is not None else project_typestore()
        ensure_type(store, message.msgtype)
        return store.deserialize_cdr(message.data, message.msgtype)

    def close(self) -> None:
        reader = getattr(self, "_reader", None)
        if reader is not None:
            reader.close()
            self._reader = None

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _qos_from_metadata(metadata: Mapping[str, str]) -> list[dict[str, Any]]:
    text = metadata.get("offered_qos_profiles", "") if metadata else ""
    if not text.strip():
        return []
    try:
        from ruamel.yaml import YAML

        data = YAML(typ="safe").load(text)
    except Exception:  # noqa: BLE001  unreadable QoS: none known
        return []
    return [dict(p) for p in data] if isinstance(data, list) else []


# ------------------------------------------------------------------ commands for the nodes
def _ros2() -> list[str]:
    venv_ros2 = Path(sys.prefix) / "bin" / "ros2"
    return [str(venv_ros2)] if venv_ros2.exists() else ["ros2"]


def record_command(directory: str | os.PathLike, topics: Sequence[str] = (), *,
                   flush_period: float | None = None, custom_data: Mapping[str, str] | None = None,
                   node_name: str | None = None, stop_with_parent: bool = False,
                   ros_args: Sequence[str] = ()) -> list[str]:
    """argv that starts the recorder (`ros2 run pripg_bag record DIR --topics ...`).

    Empty `topics`: every topic of the graph. Relative topic names resolve in the recorder's
    namespace (pass e.g. ros_args=["-r", "__ns:=/sim1"]). Stop it with SIGINT or SIGTERM
    (stop_recorder) to get a complete bag; with stop_with_parent it also closes the bag and
    exits when the process that started it dies."""
    argv = [*_ros2(), "run", "pripg_bag", "record", str(directory)]
    if stop_with_parent:
        argv.append("--stop-with-parent")
    if topics:
        argv += ["--topics", *topics]
    if flush_period is not None:
        argv += ["--flush-period", str(float(flush_period))]
    for key, value in (custom_data or {}).items():
        argv += ["--meta", f"{key}={value}"]
    if node_name:
        argv += ["--node-name", node_name]
    if ros_args:
        argv += ["--ros-args", *ros_args]
    return argv


def replay_command(bag: str | os.PathLike, *, rate: float | None = None, fast: bool = False,
                   topics: Sequence[str] = (), wait_for_subscribers: float = 0.0,
                   min_subscribers: int = 1, ros_args: Sequence[str] = ()) -> list[str]:
    """argv that replays a bag into the graph (`ros2 run pripg_bag replay BAG ...`)."""
    argv = [*_ros2(), "run", "pripg_bag", "replay", str(bag)]
    if fast:
        argv.append("--fast")
    elif rate is not None:
        argv += ["--rate", str(float(rate))]
    if topics:
        argv += ["--topics", *topics]
    if wait_for_subscribers > 0:
        argv += ["--wait-for-subscribers", str(float(wait_for_subscribers))]
        if min_subscribers > 1:
            argv += ["--min-subscribers", str(int(min_subscribers))]
    if ros_args:
        argv += ["--ros-args", *ros_args]
    return argv


def start_recorder(directory: str | os.PathLike, topics: Sequence[str] = (), **kwargs: Any) -> subprocess.Popen:
    """Start the recorder as a child process (see record_command; stop_with_parent defaults
    to True here). It stays in the caller's process group, so a Ctrl-C in the terminal or a
    test harness that signals the caller's group reaches it too, and it closes its bag when
    the caller dies, even by SIGKILL."""
    kwargs.setdefault("stop_with_parent", True)
    return subprocess.Popen(record_command(directory, topics, **kwargs), stdin=subprocess.DEVNULL)


def stop_recorder(popen: subprocess.Popen, timeout: float = 10.0) -> int:
    """SIGINT the recorder (it closes the bag), SIGKILL after `timeout` s; its exit code."""
    if popen.poll() is None:
        popen.send_signal(signal.SIGINT)
        try:
            popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            popen.kill()
            popen.wait(timeout=5)
            logger.warning("recorder did not stop within %.1f s: killed, its bag is cut short", timeout)
    return int(popen.returncode)


